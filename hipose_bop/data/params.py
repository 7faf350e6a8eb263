"""Dataset parameters (bop_toolkit ``dataset_params`` for the datasets HiPose reports on).

Values are those of ``bop_protocol.md`` §9. Any other dataset (the generated demo included) gets a
generic record read from its files: object ids from ``models_info.json``, image size from
``camera*.json``, symmetric objects = those with symmetries in ``models_info.json``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hipose_bop.data.io import BopFormatError, load_json

__all__ = ["DatasetParams", "KNOWN_DATASETS", "get_dataset_params", "VSD_DELTA_MM"]

# bop_toolkit eval_bop19_pose.py: itodd 5 mm, every other dataset 15 mm.
VSD_DELTA_MM = {"itodd": 5.0}
_DEFAULT_VSD_DELTA_MM = 15.0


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
        try:
            im_size = (int(cam["width"]), int(cam["height"]))
        except KeyError as error:
            raise BopFormatError(f"{cam_path}: missing key {error} (expected width and height)") from error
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
