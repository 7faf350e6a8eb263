"""Typed training configuration loaded from YAML (docs/method.md §11, §12).

A YAML file mirrors :class:`TrainConfig`: top-level ``name``, ``device`` and the sections
``dataset``, ``model``, ``loss``, ``optim``, ``schedule``, ``logging``. Keys missing from the file
take the defaults below (the paper's values); an unknown key or a wrongly typed value is a
``ValueError`` naming the file, the dotted key and the expected form. Presets are the training YAML
files of ``hipose_bop/configs`` (``lmo``, ``ycbv``, ``tless``, ``lmo_all``, ``demo``, ...: those with a
training section; the folder also holds the runs file and the demo dataset configs, which are not).
``TrainConfig.preset`` (= :func:`load_config`) takes a preset name or a path, plus ``key.sub=value``
overrides (values parsed as YAML); ``to_dict`` / ``TrainConfig.from_dict`` are the plain-dict forms.
"""

from __future__ import annotations

import dataclasses
import os
import re
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from hipose_bop.config_loading import load_dataclass
from hipose_bop.data.io import atomic_write, read_text
from hipose_bop.deprecation import deprecated_alias
from hipose_bop.model.backbone_weights import RANDOM_INIT_WARNING, backbone_choice
from hipose_bop.train.recipe import BIT_WEIGHT_SCHEDULES, LR_SCHEDULES

__all__ = [
    "DatasetConfig",
    "ModelConfig",
    "LossConfig",
    "OptimConfig",
    "ScheduleConfig",
    "LoggingConfig",
    "TrainConfig",
    "preset_names",
    "preset_path",
    "dict_to_config",
    "config_to_dict",
    "apply_overrides",
    "load_config",
    "save_config",
    "SELECTIONS",
    "backbone_weights_warning",
]


@dataclass
class DatasetConfig:
    """Training data (BOP layout) and the input pipeline.

    root: BOP datasets root holding ``<name>/``; split: training split (PBR only, as the paper);
    obj_ids: objects to train on (None = all of the dataset); per_object: one network per object
    (paper) or one network for all ``obj_ids`` (its head then has 17 channels per object);
    visib_fract_min: instance filter (original 0.2); val_fraction: share of the *training*
    images held out for validation (never the test split), drawn with ``schedule.seed``;
    code_labels_dir: folder under ``<root>/<name>`` with the per-instance GT code PNGs
    (``{split}`` is substituted; original layout ``<scene>/<im>_<inst>.png``, id = R | G<<8 | B<<16);
    color_order: "bgr" (parity with the original and its checkpoints) or "rgb";
    depth_aug: "none" or "megapose" (paper; the released configs had it off).
    """

    root: str = "datasets"
    name: str = "lmo"
    split: str = "train_pbr"
    obj_ids: list[int] | None = None
    per_object: bool = True
    visib_fract_min: float = 0.2
    val_fraction: float = 0.02
    val_max_samples: int = 256
    max_scenes: int | None = None
    code_labels_dir: str = "{split}_GT"
    crop_size: int = 256
    padding: float = 1.5
    n_points: int = 2730
    color_order: str = "bgr"
    color_aug: bool = True
    color_aug_prob: float = 0.8
    depth_aug: str = "megapose"
    depth_aug_prob: float = 0.3
    box_jitter: bool = True
    jitter_scale: float = 0.25
    jitter_shift: float = 0.25
    num_workers: int = 4

    def __post_init__(self) -> None:
        if self.color_order not in ("bgr", "rgb"):
            raise ValueError(f"dataset.color_order must be 'bgr' or 'rgb'; got {self.color_order!r}")
        if self.depth_aug not in ("none", "megapose"):
            raise ValueError(f"dataset.depth_aug must be 'none' or 'megapose'; got {self.depth_aug!r}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"dataset.val_fraction must be in [0, 1); got {self.val_fraction}")


HEADS = ("per_object", "shared")


@dataclass
class ModelConfig:
    """Network: a preset of ``hipose_bop.model.presets`` plus field overrides.

    backbone_weights (:mod:`hipose_bop.model.backbone_weights`): ``timm`` (ImageNet weights through
    timm, as the original; downloads, so only with ``allow_download`` / ``train --allow-download``),
    a local timm- or torchvision-layout file, or ``none`` (random init: a paper preset warns, the
    network ends far below the paper). The choice and the file's SHA-256 go into the checkpoints.
    Released checkpoints and the original's test configs use ``convnext_base``; its train configs
    ``convnext_large`` (presets ``lmo`` and ``lmo_large``, ...).
    head (one network over several objects only): "per_object" (17 head channels per object, the
    sample's own object's channels read) or "shared" (one 17-channel head for every object: the
    network must tell the objects apart itself).
    """

    preset: str = "convnext_base"
    backbone_weights: str | None = None
    allow_download: bool = False
    overrides: dict[str, Any] = field(default_factory=dict)
    head: str = "per_object"

    def __post_init__(self) -> None:
        if self.head not in HEADS:
            raise ValueError(f"model.head must be one of {list(HEADS)}; got {self.head!r}")


@dataclass
class LossConfig:
    """kind: "bce" (original code) or "l1" (paper); alpha: code-loss weight (3);
    code_mask: points of the code loss, "predicted" (both), "gt" or "none";
    bit_weight_decay: bit j of the code loss is weighted gamma^j (normalised to mean 1); 1.0 =
    uniform, as the original; mask_kind: "l1" (original, on the sigmoid) or "bce" (does not saturate);
    bit_weight_schedule (:data:`hipose_bop.train.recipe.BIT_WEIGHT_SCHEDULES`): "fixed" (gamma^j all
    run), "anneal" (gamma goes linearly to 1 = uniform) or "curriculum" (the levels open one after
    another, bit 0 first); bit_schedule_fraction: share of the run the anneal / curriculum takes."""

    kind: str = "bce"
    alpha: float = 3.0
    code_mask: str = "predicted"
    bit_weight_decay: float = 1.0
    mask_kind: str = "l1"
    bit_weight_schedule: str = "fixed"
    bit_schedule_fraction: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("bce", "l1"):
            raise ValueError(f"loss.kind must be 'bce' or 'l1'; got {self.kind!r}")
        if self.code_mask not in ("predicted", "gt", "none"):
            raise ValueError(f"loss.code_mask must be 'predicted', 'gt' or 'none'; got {self.code_mask!r}")
        if self.mask_kind not in ("l1", "bce"):
            raise ValueError(f"loss.mask_kind must be 'l1' or 'bce'; got {self.mask_kind!r}")
        if not 0.0 < float(self.bit_weight_decay) <= 1.0:
            raise ValueError(f"loss.bit_weight_decay must be in (0, 1]; got {self.bit_weight_decay!r}")
        if self.bit_weight_schedule not in BIT_WEIGHT_SCHEDULES:
            raise ValueError(f"loss.bit_weight_schedule must be one of {list(BIT_WEIGHT_SCHEDULES)}; "
                             f"got {self.bit_weight_schedule!r}")
        if not 0.0 < float(self.bit_schedule_fraction) <= 1.0:
            raise ValueError(f"loss.bit_schedule_fraction must be in (0, 1]; got {self.bit_schedule_fraction!r}")


@dataclass
class OptimConfig:
    """Adam; learning rate ``lr`` (paper: 1e-4, constant). amp: mixed precision on CUDA only (bf16
    where supported, else fp16 with a grad scaler); a named choice of this toolkit for speed: the
    original trains in fp32 (``amp: false``) and the paper does not say.

    lr_schedule (:data:`hipose_bop.train.recipe.LR_SCHEDULES`): "constant" (paper), "cosine" (to
    ``lr * lr_min_fraction`` at the last step) or "step" (times ``lr_step_gamma`` at each of
    ``lr_step_milestones``, fractions of the run); warmup_steps: linear warm-up (cosine and step)."""

    name: str = "adam"
    lr: float = 1e-4
    weight_decay: float = 0.0
    grad_clip_norm: float | None = None
    amp: bool = True
    lr_schedule: str = "constant"
    warmup_steps: int = 0
    lr_min_fraction: float = 0.0
    lr_step_milestones: list[float] = field(default_factory=lambda: [0.6, 0.85])
    lr_step_gamma: float = 0.1

    def __post_init__(self) -> None:
        if self.name not in ("adam", "adamw"):
            raise ValueError(f"optim.name must be 'adam' or 'adamw'; got {self.name!r}")
        if self.lr <= 0:
            raise ValueError(f"optim.lr must be > 0; got {self.lr}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"optim.lr_schedule must be one of {list(LR_SCHEDULES)}; got {self.lr_schedule!r}")
        if self.warmup_steps < 0:
            raise ValueError(f"optim.warmup_steps must be >= 0; got {self.warmup_steps}")
        if not 0.0 <= self.lr_min_fraction <= 1.0:
            raise ValueError(f"optim.lr_min_fraction must be in [0, 1]; got {self.lr_min_fraction}")
        if not 0.0 < self.lr_step_gamma <= 1.0:
            raise ValueError(f"optim.lr_step_gamma must be in (0, 1]; got {self.lr_step_gamma}")
        if any(not 0.0 < float(m) < 1.0 for m in self.lr_step_milestones):
            raise ValueError(f"optim.lr_step_milestones must be fractions of the run in (0, 1); "
                             f"got {self.lr_step_milestones}")


SELECTIONS = ("last", "best_val", "best_on_test_original")


@dataclass
class ScheduleConfig:
    """Iterations and intervals (paper: batch 32, 380k iterations; original saves every 1000).

    select: which weights become ``model_final.pt``: ``last`` (default), ``best_val`` (best
    validation ``code_acc`` on the held-out *training* images) or ``best_on_test_original`` (the
    original's rule in hipose/train.py: best score on the *test* split; here scored with the same
    validation metrics on the test split's GT code labels; optimistic, and every table says so).
    """

    batch_size: int = 32
    iterations: int = 380_000
    checkpoint_every: int = 1000
    keep_last: int = 3
    val_every: int = 1000
    val_batches: int = 8
    log_every: int = 20
    seed: int = 0
    select: str = "last"

    def __post_init__(self) -> None:
        if self.select not in SELECTIONS:
            raise ValueError(f"schedule.select must be one of {list(SELECTIONS)}; got {self.select!r}")
        for key in ("batch_size", "iterations", "checkpoint_every", "keep_last", "val_every", "log_every"):
            if getattr(self, key) < 1:
                raise ValueError(f"schedule.{key} must be >= 1; got {getattr(self, key)}")


@dataclass
class LoggingConfig:
    """out_dir/<run_name>: checkpoints/, train.csv, val.csv, tensorboard/, config.yaml."""

    out_dir: str = "results/train"
    run_name: str | None = None
    tensorboard: bool = True
    csv: bool = True
    progress: bool = True


@dataclass
class TrainConfig:
    """The whole training run; ``device``: "auto" (CUDA if present), "cpu" or "cuda[:i]";
    ``torch_threads``: intra-op CPU threads of the training process (None = torch's default;
    1 is much faster on a small shared CPU, see the demo preset)."""

    name: str = "hipose"
    device: str = "auto"
    torch_threads: int | None = None
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)

    @classmethod
    def preset(cls, name_or_path: str | Path, /, overrides: list[str] | None = None) -> TrainConfig:
        """A training preset (:meth:`preset_names`) or a YAML file, with ``key.sub=value`` overrides:
        :func:`load_config`."""
        return _load_config(name_or_path, overrides, stacklevel=3)

    @staticmethod
    def preset_names() -> list[str]:
        """Names of the training presets shipped in ``hipose_bop/configs`` (sorted)."""
        return sorted(p.stem for p in _configs_dir().glob("*.yaml") if _is_train_preset(p))

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (YAML-serialisable)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<dict>") -> TrainConfig:
        """A nested mapping -> TrainConfig through :func:`hipose_bop.config_loading.load_dataclass`;
        ``source`` names the file in error messages."""
        return load_dataclass(cls, data, source=source)


# A training config has at least one of these sections; the other YAML files of hipose_bop/configs
# (the runs file, the demo dataset configs) have none, so they are no training presets.
_TRAIN_SECTIONS = ("dataset", "model", "loss", "optim", "schedule", "logging")


def _configs_dir() -> Path:
    return Path(str(resources.files("hipose_bop") / "configs"))


def _is_train_preset(path: Path) -> bool:
    """Whether a shipped YAML file is a training config (by content: a mapping with a training
    section). A shipped file with a typo in a key still counts: loading it names the key."""
    try:
        data = yaml.safe_load(read_text(path, "YAML config"))
    except (yaml.YAMLError, ValueError):
        return False
    return isinstance(data, dict) and any(section in data for section in _TRAIN_SECTIONS)


def preset_path(name_or_path: str | Path) -> Path:
    """A preset name (``demo``) or a YAML path -> the file path; ValueError if neither exists."""
    path = Path(name_or_path)
    text = str(name_or_path)
    has_separator = "/" in text or os.sep in text
    candidate = _configs_dir() / f"{name_or_path}.yaml"
    is_preset = (path.suffix not in (".yaml", ".yml") and not has_separator and candidate.is_file()
                 and _is_train_preset(candidate))
    # A bare preset name wins over whatever is in the current folder (a folder named 'demo' must not
    # shadow the preset); a YAML suffix or a path with a separator always means a file.
    if not is_preset and (path.suffix in (".yaml", ".yml") or path.exists()):
        if not path.is_file():
            raise ValueError(f"config file {path} does not exist" if not path.exists()
                             else f"config {path} is a folder; expected a YAML file or a preset "
                                  f"{TrainConfig.preset_names()}")
        return path
    if not is_preset:
        raise ValueError(f"unknown config {name_or_path!r}: not a file and not a preset {TrainConfig.preset_names()}")
    return candidate


# Deprecated spellings (one release): the serialiser pattern is TrainConfig.preset / to_dict / from_dict.
dict_to_config = deprecated_alias(TrainConfig.from_dict, "hipose_bop.train.config.dict_to_config",
                                  "TrainConfig.from_dict")
config_to_dict = deprecated_alias(TrainConfig.to_dict, "hipose_bop.train.config.config_to_dict", "TrainConfig.to_dict")
preset_names = deprecated_alias(TrainConfig.preset_names, "hipose_bop.train.config.preset_names",
                                "TrainConfig.preset_names")


_SCIENTIFIC = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def apply_overrides(data: dict[str, Any], overrides: list[str] | None) -> dict[str, Any]:
    """Apply ``section.key=value`` strings to a nested dict (values parsed with YAML)."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for item in overrides or []:
        if "=" not in item:
            raise ValueError(f"override {item!r} must have the form key.sub=value")
        key, raw = item.split("=", 1)
        parts = [p for p in key.strip().split(".") if p]
        if not parts:
            raise ValueError(f"override {item!r} has an empty key")
        node = out
        for part in parts[:-1]:
            child = node.get(part)
            if child is None:
                child = {}
            elif not isinstance(child, dict):
                raise ValueError(f"override {item!r}: '{part}' is not a section")
            node[part] = dict(child)
            node = node[part]
        value = yaml.safe_load(raw)
        # YAML 1.1 reads "4e-3" (no dot) as a string; on the command line it always means a number.
        if isinstance(value, str) and _SCIENTIFIC.fullmatch(value.strip()):
            value = float(value)
        node[parts[-1]] = value
    return out


def load_config(name_or_path: str | Path, overrides: list[str] | None = None) -> TrainConfig:
    """Load a preset name or YAML file, apply overrides, validate -> TrainConfig (= :meth:`TrainConfig.preset`)."""
    return _load_config(name_or_path, overrides, stacklevel=3)


def _load_config(name_or_path: str | Path, overrides: list[str] | None, stacklevel: int) -> TrainConfig:
    path = preset_path(name_or_path)
    try:
        data = yaml.safe_load(read_text(path, "YAML config")) or {}  # names the file on a decode error
    except yaml.YAMLError as error:
        raise ValueError(f"{path}: not valid YAML ({error})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: top level must be a mapping; got {type(data).__name__}")
    source = str(path) + (" (with overrides)" if overrides else "")
    config = TrainConfig.from_dict(apply_overrides(data, overrides), source)
    message = backbone_weights_warning(config)
    if message is not None:
        warnings.warn(message, UserWarning, stacklevel=stacklevel)  # the caller of load_config / preset
    return config


def backbone_weights_warning(config: TrainConfig) -> str | None:
    """The warning for a paper-size network (any preset but ``demo``) trained from random backbone
    weights, else None."""
    if config.model.preset != "demo" and backbone_choice(config.model.backbone_weights) == "none":
        return f"{config.name}: {RANDOM_INIT_WARNING}"
    return None


def save_config(config: TrainConfig, path: str | Path) -> Path:
    """Write the config as YAML atomically."""
    path = Path(path)
    with atomic_write(path) as handle:
        handle.write(yaml.safe_dump(config.to_dict(), sort_keys=False))
    return path
