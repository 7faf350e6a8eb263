"""Dataset parameters (bop_toolkit ``dataset_params`` for the datasets HiPose reports on).

Values are those of ``docs/bop_rules.md`` §9. Any other dataset (the generated demo included) gets a
generic record read from its files: object ids from ``models_info.json``, image size from
``camera*.json``, symmetric objects = those with symmetries in ``models_info.json``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipose_bop.data.io import BopFormatError, load_json

__all__ = [
    "DatasetParams",
    "KNOWN_DATASETS",
    "get_dataset_params",
    "VSD_DELTA_MM",
    "check_depth_scale",
    "check_positive_number",
    "check_positive_int",
    "check_cam_K",
]

# bop_toolkit eval_bop19_pose.py: itodd 5 mm, every other dataset 15 mm.
VSD_DELTA_MM = {"itodd": 5.0}
_DEFAULT_VSD_DELTA_MM = 15.0


# ------------------------------------------------------------------ BOP rules for dataset parameters
# (bop_toolkit docs/bop_datasets_format.md): depth_scale multiplies the raw depth to give mm, so it is a
# finite number > 0; cam_K is a finite 3x3 with fx, fy > 0 and last row (0, 0, 1); image sizes are
# positive integers; model diameters are finite and > 0; ids are non-negative integers.


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_positive_number(value: Any, path: Path | str, key: str, expected: str = "a finite number > 0") -> float:
    """``value`` as float when it is a finite number > 0, else BopFormatError naming file and key."""
    if not _is_number(value) or not math.isfinite(value) or value <= 0:
        raise BopFormatError(f"{path}: key '{key}' must be {expected}; got {value!r}")
    return float(value)


def check_depth_scale(value: Any, path: Path | str, key: str = "depth_scale") -> float:
    """BOP depth_scale (raw depth x scale = mm): a finite number > 0 (0, negatives, null are refused)."""
    return check_positive_number(value, path, key, "a finite number > 0 (mm per depth unit)")


def check_positive_int(value: Any, path: Path | str, key: str) -> int:
    """A positive integer (image width/height, inst_count), else BopFormatError naming file and key."""
    if not _is_number(value) or not float(value).is_integer() or value <= 0:
        raise BopFormatError(f"{path}: key '{key}' must be a positive integer; got {value!r}")
    return int(value)


def check_cam_K(K: NDArray[np.float64], path: Path | str, key: str) -> NDArray[np.float64]:
    """A BOP intrinsic matrix (3, 3): finite, fx > 0, fy > 0, last row (0, 0, 1)."""
    K = np.asarray(K, dtype=np.float64).reshape(3, 3)
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0.0, 0.0, 1.0]):
        raise BopFormatError(
            f"{path}: key '{key}' must be a finite [fx, 0, cx, 0, fy, cy, 0, 0, 1] with fx, fy > 0; "
            f"got {K.reshape(-1).tolist()}"
        )
    return K


@dataclass(frozen=True)
class DatasetParams:
    """Static facts about one BOP dataset."""

    name: str
    obj_ids: tuple[int, ...]
    symmetric_obj_ids: tuple[int, ...]
    test_split: str
    im_size: tuple[int, int]  # (W, H) of the test split
    test_scene_ids: tuple[int, ...] = ()
    vsd_delta_mm: float = _DEFAULT_VSD_DELTA_MM
    camera_file: str = "camera.json"
    train_pbr_im_size: tuple[int, int] | None = None
    depth_range_mm: tuple[float, float] | None = None
    obj_names: dict[int, str] = field(default_factory=dict)


KNOWN_DATASETS: dict[str, DatasetParams] = {
    "lmo": DatasetParams(
        name="lmo",
        obj_ids=(1, 5, 6, 8, 9, 10, 11, 12),
        symmetric_obj_ids=(10, 11),
        test_split="test",
        im_size=(640, 480),
        test_scene_ids=(2,),
        camera_file="camera.json",
        train_pbr_im_size=(640, 480),
        depth_range_mm=(346.31, 1499.84),
        obj_names={1: "ape", 5: "can", 6: "cat", 8: "driller", 9: "duck", 10: "eggbox", 11: "glue",
                   12: "holepuncher"},
    ),
    "ycbv": DatasetParams(
        name="ycbv",
        obj_ids=tuple(range(1, 22)),
        symmetric_obj_ids=(1, 13, 14, 16, 18, 19, 20, 21),
        test_split="test",
        im_size=(640, 480),
        test_scene_ids=tuple(range(48, 60)),
        camera_file="camera_uw.json",
        train_pbr_im_size=(640, 480),
        depth_range_mm=(612.92, 1243.59),
    ),
    "tless": DatasetParams(
        name="tless",
        obj_ids=tuple(range(1, 31)),
        symmetric_obj_ids=tuple(range(1, 31)),
        test_split="test_primesense",
        im_size=(720, 540),
        test_scene_ids=tuple(range(1, 21)),
        camera_file="camera_primesense.json",
        train_pbr_im_size=(720, 540),
        depth_range_mm=(649.89, 940.04),
    ),
}


def _generic_params(dataset_path: Path, name: str) -> DatasetParams:
    info_path = None
    for sub in ("models_eval", "models"):
        candidate = dataset_path / sub / "models_info.json"
        if candidate.is_file():
            info_path = candidate
            break
    if info_path is None:
        raise BopFormatError(
            f"{dataset_path}: unknown dataset '{name}' and no models_eval/models_info.json or "
            "models/models_info.json to read its object ids from"
        )
    info = load_json(info_path, keys_to_int=True)
    obj_ids = tuple(sorted(k for k in info if isinstance(k, int)))
    symmetric = tuple(
        k for k in obj_ids if info[k].get("symmetries_discrete") or info[k].get("symmetries_continuous")
    )
    camera_file = "camera.json"
    im_size = (640, 480)
    cam_path = dataset_path / camera_file
    if cam_path.is_file():
        cam = load_json(cam_path)
        if not isinstance(cam, dict) or "width" not in cam or "height" not in cam:
            raise BopFormatError(f"{cam_path}: missing key 'width' or 'height' (expected width and height)")
        im_size = (check_positive_int(cam["width"], cam_path, "width"),
                   check_positive_int(cam["height"], cam_path, "height"))
    test_split = "test"
    scenes: tuple[int, ...] = ()
    test_path = dataset_path / test_split
    if test_path.is_dir():
        scenes = tuple(sorted(int(p.name) for p in test_path.iterdir() if p.is_dir() and p.name.isdigit()))
    return DatasetParams(
        name=name,
        obj_ids=obj_ids,
        symmetric_obj_ids=symmetric,
        test_split=test_split,
        im_size=im_size,
        test_scene_ids=scenes,
        vsd_delta_mm=VSD_DELTA_MM.get(name, _DEFAULT_VSD_DELTA_MM),
        camera_file=camera_file,
    )


def get_dataset_params(name: str, dataset_path: str | Path | None = None) -> DatasetParams:
    """Parameters of a known dataset (lmo, ycbv, tless), else read generically from ``dataset_path``."""
    if name in KNOWN_DATASETS:
        return KNOWN_DATASETS[name]
    if dataset_path is None:
        raise ValueError(f"unknown dataset '{name}' (known: {sorted(KNOWN_DATASETS)}); give its path")
    return _generic_params(Path(dataset_path), name)
