"""ImageNet weights of the ConvNeXt backbone: ``none``, ``timm`` (download, only when allowed) or a file.

The original builds its RGB branch with ``timm.models.convnext.convnext_base(pretrained=True)``
(HiPose ``models/ffb6d.py``), so a retrained network starts from ImageNet weights; with timm >= 0.9
those are ``convnext_base.fb_in22k_ft_in1k``. Starting from random weights costs a lot of accuracy
(the warning of :data:`RANDOM_INIT_WARNING`). Three choices, by ``model.backbone_weights``:

- a local file (``.pth`` / ``.pt`` / ``.bin`` / ``.safetensors``) in **timm** layout
  (``stem.0.weight``, ``stages.1.downsample.1.weight``, ``stages.0.blocks.0.conv_dw.weight``, ...)
  or **torchvision** layout (``features.0.0.weight``, ``features.1.0.block.0.weight``,
  ``features.1.0.layer_scale``, ...), optionally wrapped in ``state_dict`` / ``model``; every key
  of the stem and stages 0-2 (the part HiPose uses) is checked by name and shape, and a mismatch is
  a ValueError naming the file and the key;
- ``timm``: ``timm.create_model(name, pretrained=True)``, which downloads from the Hugging Face hub;
  refused unless the caller passes ``allow_download=True`` (``hipose-bop train --allow-download``);
- ``none``: random initialisation (no file, no download).

The choice, the file and its SHA-256 are returned as :class:`BackboneWeights` and recorded in the
training checkpoints' ``meta["backbone_weights"]``.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from hipose_bop.data.io import file_sha256
from hipose_bop.model.torch_file import load_torch_file

__all__ = [
    "BackboneWeights",
    "RANDOM_INIT_WARNING",
    "TIMM_DEFAULT_TAGS",
    "backbone_choice",
    "detect_layout",
    "file_sha256",
    "load_trunk_weights",
    "read_state_dict",
    "timm_pretrained_model",
    "to_timm_layout",
    "trunk_state_keys",
]

# timm >= 0.9 default pretrained tags (what `pretrained=True` downloads).
TIMM_DEFAULT_TAGS = {
    "convnext_atto": "convnext_atto.d2_in1k",
    "convnext_tiny": "convnext_tiny.in12k_ft_in1k",
    "convnext_small": "convnext_small.in12k_ft_in1k_384",
    "convnext_base": "convnext_base.fb_in22k_ft_in1k",
    "convnext_large": "convnext_large.fb_in22k_ft_in1k",
}

RANDOM_INIT_WARNING = (
    "model.backbone_weights is 'none': the ConvNeXt backbone starts from random weights, while the "
    "original loads ImageNet weights through timm; expect a network far below the paper's accuracy. "
    "Use model.backbone_weights=timm with --allow-download, or a local timm/torchvision weights file."
)

_STAGES_USED = 3  # stem + stages 0-2 feed the PSP module (the original's cnn_ds_stages)


@dataclass(frozen=True)
class BackboneWeights:
    """What initialised the backbone: choice "none" | "timm" | "file"; for a file its path, SHA-256
    and layout ("timm" | "torchvision"); for timm the model tag."""

    choice: str
    path: str | None = None
    sha256: str | None = None
    layout: str | None = None
    timm_tag: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def backbone_choice(value: str | Path | None) -> str:
    """"none" (also None / ""), "timm", or "file" for anything else (a path)."""
    if value is None or str(value).strip().lower() in ("", "none", "null"):
        return "none"
    if str(value).strip().lower() == "timm":
        return "timm"
    return "file"


def read_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """Tensors of a weights file (``.safetensors`` or a torch file read with ``weights_only``),
    unwrapped from a ``state_dict`` / ``model`` / ``state_dict_ema`` entry when present."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"backbone_weights: no such file {path} (expected a timm or torchvision "
                                f"ConvNeXt .pth/.safetensors, or 'timm' / 'none')")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file  # lazy: safetensors comes with timm, not a declared dependency

        data: Any = load_file(str(path))
    else:
        data = load_torch_file(path, expected="a timm or torchvision ConvNeXt weights file (.pth / .safetensors)")
    for key in ("state_dict", "model", "state_dict_ema"):
        if isinstance(data, dict) and isinstance(data.get(key), dict):
            data = data[key]
            break
    if not isinstance(data, dict) or not all(isinstance(v, torch.Tensor) for v in data.values()):
        raise ValueError(f"{path}: expected a mapping of parameter names to tensors (a state dict)")
    return {str(k).removeprefix("module."): v for k, v in data.items()}


def detect_layout(state: dict[str, torch.Tensor], path: str | Path = "<state dict>") -> str:
    """"timm" (``stem.0.weight``) or "torchvision" (``features.0.0.weight``); ValueError otherwise."""
    if "stem.0.weight" in state:
        return "timm"
    if "features.0.0.weight" in state:
        return "torchvision"
    sample = sorted(state)[:3]
    raise ValueError(f"{path}: neither timm ConvNeXt keys (stem.0.weight, stages.*) nor torchvision ones "
                     f"(features.0.0.weight, ...); first keys {sample}")


_TV_BLOCK = {"block.0": "conv_dw", "block.2": "norm", "block.3": "mlp.fc1", "block.5": "mlp.fc2"}


def _torchvision_key(key: str, value: torch.Tensor) -> tuple[str, torch.Tensor] | None:
    """One torchvision ConvNeXt key -> the timm key (None for the classifier)."""
    match = re.fullmatch(r"features\.(\d+)\.(\d+)\.(.+)", key)
    if match is None:
        return None
    feature, index, rest = int(match.group(1)), int(match.group(2)), match.group(3)
    if feature == 0:  # stem: conv, LayerNorm2d
        return f"stem.{index}.{rest}", value
    if feature % 2 == 0:  # downsample before stage feature/2: LayerNorm2d, conv
        return f"stages.{feature // 2}.downsample.{index}.{rest}", value
    stage = (feature - 1) // 2
    if rest == "layer_scale":  # (C, 1, 1) in torchvision, (C,) in timm
        return f"stages.{stage}.blocks.{index}.gamma", value.reshape(-1)
    for tv, timm_name in _TV_BLOCK.items():
        if rest.startswith(tv + "."):
            return f"stages.{stage}.blocks.{index}.{timm_name}{rest[len(tv):]}", value
    return None


def to_timm_layout(state: dict[str, torch.Tensor], layout: str) -> dict[str, torch.Tensor]:
    """A state dict in timm ConvNeXt naming (torchvision keys renamed, layer scales reshaped)."""
    if layout == "timm":
        return dict(state)
    if layout != "torchvision":
        raise ValueError(f"unknown backbone weights layout {layout!r}; expected 'timm' or 'torchvision'")
    out = {}
    for key, value in state.items():
        mapped = _torchvision_key(key, value)
        if mapped is not None:
            out[mapped[0]] = mapped[1]
    return out


def trunk_state_keys(model: nn.Module) -> list[str]:
    """Keys of a timm ConvNeXt that HiPose uses: the stem and stages 0-2."""
    prefixes = ("stem.",) + tuple(f"stages.{i}." for i in range(_STAGES_USED))
    return [k for k in model.state_dict() if k.startswith(prefixes)]


def load_trunk_weights(model: nn.Module, path: str | Path, backbone: str = "convnext") -> BackboneWeights:
    """Load the stem and stages 0-2 of a timm ConvNeXt ``model`` from a weights file, key by key
    (name and shape); ValueError naming the file and the first missing or mismatched key."""
    path = Path(path)
    state = read_state_dict(path)
    layout = detect_layout(state, path)
    state = to_timm_layout(state, layout)
    own = model.state_dict()
    wanted = trunk_state_keys(model)
    missing = [k for k in wanted if k not in state]
    if missing:
        raise ValueError(f"{path}: {layout}-layout weights lack {len(missing)} of the {len(wanted)} keys of the "
                         f"{backbone} stem and stages 0-2, first '{missing[0]}' (a different backbone?)")
    for key in wanted:
        if tuple(state[key].shape) != tuple(own[key].shape):
            raise ValueError(f"{path}: key '{key}' has shape {tuple(state[key].shape)}, the {backbone} backbone "
                             f"needs {tuple(own[key].shape)} (weights of another ConvNeXt size?)")
    with torch.no_grad():
        for key in wanted:
            own[key].copy_(state[key].to(own[key].dtype))
    return BackboneWeights("file", str(path), file_sha256(path), layout, None)


def timm_pretrained_model(backbone: str, allow_download: bool) -> tuple[nn.Module, BackboneWeights]:
    """``timm.create_model(backbone, pretrained=True)`` (ImageNet weights from the Hugging Face hub);
    ValueError unless ``allow_download``: nothing is downloaded without it."""
    tag = TIMM_DEFAULT_TAGS.get(backbone, backbone)
    if not allow_download:
        raise ValueError(f"model.backbone_weights=timm downloads the ImageNet weights {tag} through timm: pass "
                         f"--allow-download (or --set model.allow_download=true), give a local weights file, "
                         f"or set 'none' (random init, far below the paper)")
    import timm  # lazy: heavy (~5 s with torchvision and the hub client), only to build a network

    model = timm.create_model(backbone, pretrained=True)
    cfg = getattr(model, "pretrained_cfg", None) or {}
    name = cfg.get("architecture") if isinstance(cfg, dict) else None
    tag_found = f"{name}.{cfg.get('tag')}" if name and cfg.get("tag") else tag
    return model, BackboneWeights("timm", None, None, "timm", tag_found)
