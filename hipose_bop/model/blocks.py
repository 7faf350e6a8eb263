"""The 1x1 conv -> batch norm -> activation block of both branches (one implementation).

The original has it twice, RandLA-Net's ``pytorch_utils.Conv1d/Conv2d`` and FFB6D's: they differ only
in the name of the BN wrapper (``bn`` / ``normlayer``, each an ``nn.Sequential`` whose one child is
``bn``), the BN's eps and momentum, and the activation (LeakyReLU(0.2) / ReLU). Those are arguments
here, so the state-dict keys stay the original's: ``conv.weight`` [, ``conv.bias`` without BN],
``<norm_name>.bn.{weight,bias,running_mean,running_var,num_batches_tracked}``.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable

from torch import Tensor, nn

__all__ = ["ConvNormAct"]


class ConvNormAct(nn.Module):
    """1x1 conv (no bias with BN; Kaiming-normal weight, zero bias, as the original) -> BN -> activation.

    Input (B, C_in, N) for ``dim=1`` or (B, C_in, N, K) for ``dim=2``. ``norm_name``: the attribute
    holding the BN wrapper (``None`` without BN); ``activation``: a factory of the activation module,
    None for none.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        *,
        dim: int = 2,
        bn: bool = True,
        norm_name: str = "bn",
        bn_eps: float = 1e-5,
        bn_momentum: float = 0.1,
        activation: Callable[[], nn.Module] | None = None,
    ) -> None:
        super().__init__()
        conv_cls = nn.Conv1d if dim == 1 else nn.Conv2d
        bn_cls = nn.BatchNorm1d if dim == 1 else nn.BatchNorm2d
        self.conv = conv_cls(in_channels, out_channels, kernel_size=1, bias=not bn)
        nn.init.kaiming_normal_(self.conv.weight)
        if self.conv.bias is not None:
            nn.init.zeros_(self.conv.bias)
        self.norm_name = norm_name
        # Registered in this order (conv, norm, activation), as the original: same keys, same init draws.
        setattr(self, norm_name,
                nn.Sequential(OrderedDict(bn=bn_cls(out_channels, eps=bn_eps, momentum=bn_momentum))) if bn else None)
        self.activation = activation() if activation is not None else None

    def forward(self, x: Tensor) -> Tensor:
        x = self.conv(x)
        norm = getattr(self, self.norm_name)
        if norm is not None:
            x = norm(x)
        if self.activation is not None:
            x = self.activation(x)
        return x
