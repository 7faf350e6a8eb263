"""Typed network configuration and the named presets (`docs/method.md` §6.1, §12, §14.6).

The `convnext_base` and `convnext_large` presets rebuild the original HiPose network exactly
(72,791,373 and 150,940,813 parameters; the checkpoint layouts of docs/method.md §6.6). The original's test
configs and its released checkpoints use `convnext_base` (the paper's ConvNeXt-B); its train
configs name `convnext_large` (docs/method.md §12, §17.10); both are offered (training presets `lmo` /
`lmo_large`, ...). `convnext_tiny` / `convnext_small` keep the original widths after the backbone, and
`demo` is a reduced network (ConvNeXt-atto, narrow decoder and point branch) that trains on two
CPU cores in minutes. ``NetworkConfig.preset(name, **overrides)`` / ``to_dict`` / ``NetworkConfig.from_dict``
are the one serialiser pattern of the package's configs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hipose_bop.config_loading import load_dataclass
from hipose_bop.deprecation import deprecated_alias

__all__ = [
    "NetworkConfig",
    "NETWORK_PRESETS",
    "preset_names",
    "get_preset",
    "n_points_for_crop",
    "RGB_DS_STRIDES",
    "RGB_UP_STRIDES",
]

# Stride of the RGB feature map at each fusion level, fixed by the architecture: ConvNeXt stem /4,
# stages 1-2 /8 and /16, PSP keeps /16 (`r2p_ds_nei_idx*`, `p2r_ds_nei_idx*` use these grids).
RGB_DS_STRIDES: tuple[int, int, int, int] = (4, 8, 16, 16)
# Decoder fusion levels: up_1 -> /8, up_2 -> /4, final -> /4 (`*_up_nei_idx*`).
RGB_UP_STRIDES: tuple[int, int, int] = (8, 4, 4)


def n_points_for_crop(crop_size: int) -> int:
    """Number of sampled points of the original pipeline, ``int(crop_size**2 / 24)`` (2730 at 256)."""
    return int(crop_size * crop_size / 24)


@dataclass(frozen=True)
class NetworkConfig:
    """Hyper-parameters of :class:`hipose_bop.model.network.HiPoseNet`.

    Attributes:
        name: preset name (informative only).
        backbone: timm ConvNeXt name (``convnext_base``, ``convnext_atto``, ...); the stem and
            stages 0-2 are used.
        backbone_weights: ImageNet weights of the backbone (:mod:`hipose_bop.model.backbone_weights`):
            a local timm- or torchvision-layout file (``.pth``/``.safetensors``, checked key by key),
            ``"timm"`` (timm's download, only with ``allow_download``) or None = random init.
        psp_sizes: pyramid pooling sizes of the PSP module.
        psp_out_channels: PSP bottleneck width (1024 in the original).
        up_rgb_channels: widths of the three RGB decoder fusion levels (256, 64, 64); the last two
            must be equal because the original shares one `final` conv between two stages.
        rndla_d_out: RandLA ``d_out`` per encoder level (block output is 2x this).
        rndla_k: neighbours per point (16).
        sub_sampling_ratio: point decimation per level (4, 4, 4, 4).
        in_point_channels: channels of ``cld_rgb_nrm`` (xyz m + colour + normal = 9).
        n_code_bits: d, number of code logits per point (16).
        head_channels: width of the 3 hidden Conv1d layers of the head (128).
        crop_size: side of the square RGB crop in pixels (256).
        n_points: sampled points per crop (2730 = 256**2 // 24).
        psp_dropout / up_dropout: Dropout2d after PSP (0.3) and after up_1/up_2 (0.15).
        randla_bn_eps / randla_bn_momentum: RandLA BatchNorm; 0.99 is *PyTorch* momentum, so running
            statistics follow the last batch. Kept for parity (`docs/method.md` §6.3, §17.4).
    """

    name: str = "convnext_base"
    backbone: str = "convnext_base"
    backbone_weights: Path | str | None = None
    psp_sizes: tuple[int, ...] = (1, 2, 3, 6)
    psp_out_channels: int = 1024
    up_rgb_channels: tuple[int, int, int] = (256, 64, 64)
    rndla_d_out: tuple[int, int, int, int] = (32, 64, 128, 256)
    rndla_k: int = 16
    sub_sampling_ratio: tuple[int, int, int, int] = (4, 4, 4, 4)
    in_point_channels: int = 9
    n_code_bits: int = 16
    head_channels: int = 128
    crop_size: int = 256
    n_points: int = 2730
    psp_dropout: float = 0.3
    up_dropout: float = 0.15
    randla_bn_eps: float = 1e-6
    randla_bn_momentum: float = 0.99

    def __post_init__(self) -> None:
        if not self.backbone.startswith("convnext"):
            raise ValueError(f"NetworkConfig.backbone must be a timm ConvNeXt name; got {self.backbone!r}")
        if len(self.up_rgb_channels) != 3 or self.up_rgb_channels[1] != self.up_rgb_channels[2]:
            raise ValueError(
                "NetworkConfig.up_rgb_channels must be 3 ints (c0, c1, c1) with the last two equal "
                f"(the shared `final` conv); got {self.up_rgb_channels}"
            )
        if len(self.rndla_d_out) != 4 or len(self.sub_sampling_ratio) != 4:
            raise ValueError("NetworkConfig.rndla_d_out and sub_sampling_ratio must have 4 entries (4 levels)")
        if self.crop_size % 16 != 0 or self.crop_size <= 0:
            raise ValueError(f"NetworkConfig.crop_size must be a positive multiple of 16; got {self.crop_size}")
        n = self.n_points
        for ratio in self.sub_sampling_ratio:
            n //= ratio
        if n < 1:
            raise ValueError(
                f"NetworkConfig.n_points={self.n_points} vanishes after sub-sampling {self.sub_sampling_ratio}"
            )
        if self.rndla_k < 1 or self.n_code_bits < 1:
            raise ValueError("NetworkConfig.rndla_k and n_code_bits must be >= 1")
        # Every level searches rndla_k neighbours among its own points and among the stride-16 grid.
        n3 = self.n_points
        for ratio in self.sub_sampling_ratio[:3]:
            n3 //= ratio
        if n3 < self.rndla_k:
            raise ValueError(
                f"NetworkConfig.n_points={self.n_points} leaves {n3} points at level 3, fewer than "
                f"rndla_k={self.rndla_k} neighbours (need n_points >= {self.rndla_k * 64} with ratios 4)"
            )
        if (self.crop_size // 16) ** 2 < self.rndla_k:
            raise ValueError(
                f"NetworkConfig.crop_size={self.crop_size}: the stride-16 grid has fewer than "
                f"rndla_k={self.rndla_k} pixels"
            )
        if self.backbone_weights is not None:
            text = str(self.backbone_weights)
            value = None if text.lower() in ("", "none") else "timm" if text.lower() == "timm" else Path(text)
            object.__setattr__(self, "backbone_weights", value)

    @property
    def n_outputs(self) -> int:
        """Head outputs per point: 1 mask logit + d code logits."""
        return 1 + self.n_code_bits

    @property
    def level_sizes(self) -> tuple[int, ...]:
        """Points per level N_0..N_4, e.g. (2730, 682, 170, 42, 10)."""
        sizes = [self.n_points]
        for ratio in self.sub_sampling_ratio:
            sizes.append(sizes[-1] // ratio)
        return tuple(sizes)

    @classmethod
    def preset(cls, preset_name: str, /, **overrides: Any) -> NetworkConfig:
        """The preset ``preset_name`` (:data:`NETWORK_PRESETS`) with optional field overrides (e.g.
        ``backbone_weights=Path(...)``)."""
        if preset_name not in NETWORK_PRESETS:
            raise ValueError(f"unknown network preset {preset_name!r}; expected one of {cls.preset_names()}")
        config = NETWORK_PRESETS[preset_name]
        return config.replace(**overrides) if overrides else config

    @staticmethod
    def preset_names() -> list[str]:
        """Names accepted by :meth:`preset`."""
        return list(NETWORK_PRESETS)

    def replace(self, **changes: Any) -> NetworkConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain-python form (YAML/JSON friendly)."""
        out = dataclasses.asdict(self)
        out["backbone_weights"] = None if self.backbone_weights is None else str(self.backbone_weights)
        for key, value in out.items():
            if isinstance(value, tuple):
                out[key] = list(value)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "NetworkConfig") -> NetworkConfig:
        """Inverse of :meth:`to_dict` through :func:`hipose_bop.config_loading.load_dataclass`: an
        unknown key or a wrongly typed value raises a one-line ValueError naming it (and ``source``)."""
        return load_dataclass(cls, data, source=source)


NETWORK_PRESETS: dict[str, NetworkConfig] = {
    # Exact original (test configs, released checkpoints): 72,791,373 parameters.
    "convnext_base": NetworkConfig(name="convnext_base", backbone="convnext_base"),
    # Exact original (train configs): 150,940,813 parameters.
    "convnext_large": NetworkConfig(name="convnext_large", backbone="convnext_large"),
    # Smaller timm backbones with the original decoder/point branch/head.
    "convnext_tiny": NetworkConfig(name="convnext_tiny", backbone="convnext_tiny"),
    "convnext_small": NetworkConfig(name="convnext_small", backbone="convnext_small"),
    # CPU demo: ConvNeXt-atto (dims 40/80/160) and narrow decoder/point branch, same inputs.
    "demo": NetworkConfig(
        name="demo",
        backbone="convnext_atto",
        psp_out_channels=128,
        up_rgb_channels=(64, 32, 32),
        rndla_d_out=(8, 16, 32, 64),
        head_channels=64,
    ),
}


# Deprecated spellings (one release): NetworkConfig.preset / NetworkConfig.preset_names.
preset_names = deprecated_alias(NetworkConfig.preset_names, "hipose_bop.model.presets.preset_names",
                                "NetworkConfig.preset_names")
get_preset = deprecated_alias(NetworkConfig.preset, "hipose_bop.model.presets.get_preset", "NetworkConfig.preset")
