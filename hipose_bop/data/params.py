"""Dataset parameters: the registry's facts (:mod:`hipose_bop.dataset_registry`, bop_toolkit
``dataset_params``) as the reader uses them, and the BOP rules for the parameter values in the files.

A dataset the registry does not know (the generated demo included) gets a generic entry read from its
files: object ids from ``models_info.json``, image size from ``camera.json``, symmetric objects = those
with symmetries in ``models_info.json``; ``DatasetParams.guessed`` lists what was guessed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipose_bop.data.io import BopFormatError, load_json
from hipose_bop.dataset_registry import REGISTRY, DatasetEntry, parse_split_folder

__all__ = [
    "DatasetParams",
    "KNOWN_DATASETS",
    "get_dataset_params",
    "check_depth_scale",
    "check_positive_number",
    "check_positive_int",
    "check_cam_K",
]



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
    """Static facts about one BOP dataset: a view of its registry entry
    (:class:`hipose_bop.dataset_registry.DatasetEntry`, the one home of every dataset fact), or of a
    generic entry read from the dataset's files (``entry.guessed`` names what was guessed)."""

    entry: DatasetEntry

    @property
    def name(self) -> str:
        return self.entry.name

    @property
    def obj_ids(self) -> tuple[int, ...]:
        return self.entry.obj_ids

    @property
    def symmetric_obj_ids(self) -> tuple[int, ...]:
        return self.entry.symmetric_obj_ids

    @property
    def test_split(self) -> str:
        return self.entry.test_split

    @property
    def test_scene_ids(self) -> tuple[int, ...]:
        return self.entry.split_scene_ids("test", self.entry.test_split_type) or ()

    @property
    def im_size(self) -> tuple[int, int]:
        """(W, H) of the test split's evaluation images (the first evaluation stream for HOT3D)."""
        split, split_type = parse_split_folder(self.test_split)
        scenes = self.test_scene_ids
        return self.entry.eval_im_size(split, split_type, scenes[0] if scenes else 0)

    @property
    def vsd_delta_mm(self) -> float | None:
        return self.entry.vsd_delta_mm

    @property
    def camera_file(self) -> str | None:
        return self.entry.camera_filename(self.entry.test_split_type)

    @property
    def depth_range_mm(self) -> tuple[float, float] | None:
        return self.entry.depth_range_mm

    @property
    def obj_names(self) -> Mapping[int, str]:
        return self.entry.obj_names

    @property
    def guessed(self) -> tuple[str, ...]:
        return self.entry.guessed


# Every dataset of the registry, as DatasetParams.
KNOWN_DATASETS: dict[str, DatasetParams] = {name: DatasetParams(entry) for name, entry in REGISTRY.items()}


def _generic_entry(dataset_path: Path, name: str) -> DatasetEntry:
    """A registry entry for a dataset the registry does not know (the generated demo among them), read
    from its files; what cannot be read is guessed, with the BOP defaults, and listed in ``guessed``."""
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
    guessed = ["symmetric_obj_ids (objects with symmetries in models_info.json)", "vsd_delta_mm (15, the BOP default)",
               "test split (test)", "modalities (rgb, depth; .png)"]
    im_size = (640, 480)
    cam_path = dataset_path / "camera.json"
    if cam_path.is_file():
        cam = load_json(cam_path)
        if not isinstance(cam, dict) or "width" not in cam or "height" not in cam:
            raise BopFormatError(f"{cam_path}: missing key 'width' or 'height' (expected width and height)")
        im_size = (check_positive_int(cam["width"], cam_path, "width"),
                   check_positive_int(cam["height"], cam_path, "height"))
    else:
        guessed.append("image size (640x480: no camera.json)")
    scenes: tuple[int, ...] = ()
    test_path = dataset_path / "test"
    if test_path.is_dir():
        scenes = tuple(sorted(int(p.name) for p in test_path.iterdir() if p.is_dir() and p.name.isdigit()))
    return DatasetEntry(
        name=name, display_name=name, obj_ids=obj_ids, symmetric_obj_ids=symmetric,
        scene_ids={"test": scenes, "*": None}, im_size={"*": im_size}, guessed=tuple(guessed),
    )


def get_dataset_params(name: str, dataset_path: str | Path | None = None) -> DatasetParams:
    """Parameters of a registry dataset, else read generically from ``dataset_path``."""
    if name in KNOWN_DATASETS:
        return KNOWN_DATASETS[name]
    if dataset_path is None:
        raise ValueError(f"unknown dataset '{name}' (known: {sorted(KNOWN_DATASETS)}); give its path")
    return DatasetParams(_generic_entry(Path(dataset_path), name))
