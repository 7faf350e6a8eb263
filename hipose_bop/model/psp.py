"""PSPNet decoder pieces of the RGB branch, as in HiPose `models/cnn/pspnet.py` (`docs/method.md` §6.3).

Attribute names (`stages`, `bottleneck`, `conv`) match the original so checkpoints load by identity.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["PSPModule", "PSPUpsample", "LogSoftmaxConv"]


class PSPModule(nn.Module):
    """Pyramid pooling: (B, C, H, W) -> (B, out_channels, H, W).

    Each pyramid level is AdaptiveAvgPool(size) + 1x1 conv (no bias), upsampled bilinearly
    (align_corners=False, the torch default the original relies on), concatenated with the input and
    fused by a 1x1 conv with bias + ReLU.
    """

    def __init__(self, in_channels: int, out_channels: int = 1024, sizes: tuple[int, ...] = (1, 2, 3, 6)) -> None:
        super().__init__()
        self.stages = nn.ModuleList(
            nn.Sequential(nn.AdaptiveAvgPool2d((size, size)), nn.Conv2d(in_channels, in_channels, 1, bias=False))
            for size in sizes
        )
        self.bottleneck = nn.Conv2d(in_channels * (len(sizes) + 1), out_channels, kernel_size=1)
        self.relu = nn.ReLU()

    def forward(self, feats: Tensor) -> Tensor:
        h, w = feats.shape[2], feats.shape[3]
        priors = [
            F.interpolate(stage(feats), size=(h, w), mode="bilinear", align_corners=False) for stage in self.stages
        ]
        return self.relu(self.bottleneck(torch.cat([*priors, feats], dim=1)))


class PSPUpsample(nn.Module):
    """x2 bilinear upsample (align_corners=True) + 3x3 conv + BN + PReLU: (B, C_in, H, W) -> (B, C_out, 2H, 2W)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.conv = nn.Sequential(
            nn.Upsample(scale_factor=2, mode="bilinear", align_corners=True),
            nn.Conv2d(in_channels, out_channels, 3, padding=1),
            nn.BatchNorm2d(out_channels),
            nn.PReLU(),
        )

    def forward(self, x: Tensor) -> Tensor:
        return self.conv(x)


class LogSoftmaxConv(nn.Sequential):
    """The original `final` head of PSPNet: 1x1 conv (with bias) + LogSoftmax over channels (dim 1).

    The original writes ``nn.LogSoftmax()`` without ``dim``; for 4-D inputs torch's legacy rule picks
    dim=1, made explicit here. Keys: ``0.weight``, ``0.bias``.
    """

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__(nn.Conv2d(in_channels, out_channels, kernel_size=1), nn.LogSoftmax(dim=1))
