"""Test targets of a split (bop_toolkit ``scripts/enumerate_test_targets.py``) and the BOP24 target list.

BOP19 (``test_targets_bop19.json``): per scene (the dataset's test scenes), per image in increasing id,
one record per object with at least one GT instance of ``visib_fract >= min_visib_fract`` (0.1), in
the order the objects first appear in ``scene_gt.json``; ``inst_count`` = the number of such
instances. Records are ``{"im_id", "inst_count", "obj_id", "scene_id"}`` (keys sorted, as the toolkit's
``inout.save_json`` writes them).

BOP24 (``test_targets_bop24.json``): one ``{"im_id", "scene_id"}`` record per image. The toolkit at
the pinned commit has no BOP24 mode in ``enumerate_test_targets.py``; its ``eval_bop24_pose.py`` uses
only the (scene_id, im_id) of each record (``targets_org[scene_id][im_id]``) and takes the objects
from the image's GT. We list the images that hold at least one BOP19 target, which is what the
official ``test_targets_bop24.json`` of the classic BOP datasets lists, in the same order.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from hipose_bop.data import BopDataset
from hipose_bop.data.io import BopFormatError, load_json, save_json_atomic
from hipose_bop.deprecation import renamed_keywords

__all__ = [
    "TARGETS_FILENAMES",
    "check_min_visib_fract",
    "enumerate_targets_bop19",
    "enumerate_targets_bop24",
    "load_targets_bop24",
    "write_targets",
]

TARGETS_FILENAMES = {"bop19": "test_targets_bop19.json", "bop24": "test_targets_bop24.json"}


def _split_scene_ids(ds: BopDataset, split: str) -> list[int]:
    """bop_toolkit ``dp_split["scene_ids"]``: the dataset's test scenes, else the split's scene folders."""
    if split == ds.params.test_split and ds.params.test_scene_ids:
        return list(ds.params.test_scene_ids)
    return ds.scene_ids(split)


def check_min_visib_fract(min_visib_fract: float) -> float:
    """``min_visib_fract`` as a float in [0, 1]; NaN, infinities and values outside are refused (NaN or
    anything above 1 would select no GT instance and write an empty target list)."""
    value = float(min_visib_fract)
    if not (0.0 <= value <= 1.0):  # also False for NaN
        raise ValueError(f"--min-visib-fract (min_visib_fract) must be a visible fraction in [0, 1]; "
                         f"got {value!r}")
    return value


def enumerate_targets_bop19(ds: BopDataset, split: str, min_visib_fract: float = 0.1,
                            scene_ids: Sequence[int] | None = None) -> list[dict[str, int]]:
    """BOP19 target records of a split (see the module docstring); needs ``scene_gt_info.json``."""
    min_visib_fract = check_min_visib_fract(min_visib_fract)
    out: list[dict[str, int]] = []
    for scene_id in (scene_ids if scene_ids is not None else _split_scene_ids(ds, split)):
        info_path = ds.scene_file(split, scene_id, "scene_gt_info")
        if not ds.has_gt_info(split, scene_id):
            raise BopFormatError(f"{info_path}: not found (run `hipose-bop gt-info` first)")
        scene_gt = ds.scene_json(split, scene_id, "scene_gt")
        for im_id in sorted(scene_gt):
            gts = ds.gt(split, scene_id, im_id)
            infos = ds.gt_info(split, scene_id, im_id)
            if len(infos) != len(gts):
                raise BopFormatError(f"{info_path}: image {im_id} has {len(infos)} records; "
                                     f"expected {len(gts)} (one per scene_gt.json instance)")
            counts: dict[int, int] = {}  # insertion order = first appearance in scene_gt, as the toolkit
            for gt, info in zip(gts, infos):
                if info.visib_fract >= min_visib_fract:
                    counts[gt.obj_id] = counts.get(gt.obj_id, 0) + 1
            out.extend({"im_id": int(im_id), "inst_count": int(n), "obj_id": int(o), "scene_id": int(scene_id)}
                       for o, n in counts.items())
    return out


def enumerate_targets_bop24(ds: BopDataset, split: str, min_visib_fract: float = 0.1,
                            scene_ids: Sequence[int] | None = None) -> list[dict[str, int]]:
    """BOP24 target records: the images of the BOP19 targets, in their order."""
    seen: dict[tuple[int, int], None] = {}
    for rec in enumerate_targets_bop19(ds, split, min_visib_fract, scene_ids):
        seen.setdefault((rec["scene_id"], rec["im_id"]), None)
    return [{"im_id": im_id, "scene_id": scene_id} for scene_id, im_id in seen]


@renamed_keywords(dataset_root="datasets_root")
def write_targets(datasets_root: str | os.PathLike[str], dataset: str, task: str = "bop19",
                  split: str | None = None, min_visib_fract: float = 0.1,
                  out: str | os.PathLike[str] | None = None) -> Path:
    """Write the targets file of ``task`` ("bop19" | "bop24"), by default into the dataset folder."""
    if task not in TARGETS_FILENAMES:
        raise ValueError(f"targets task must be one of {sorted(TARGETS_FILENAMES)}; got {task!r}")
    ds = BopDataset(datasets_root, dataset)
    split = split or ds.params.test_split
    if split == "test" and ds.params.test_split != "test":
        split = ds.params.test_split  # e.g. tless: test -> test_primesense, the toolkit's default split type
    min_visib_fract = check_min_visib_fract(min_visib_fract)
    fn = enumerate_targets_bop19 if task == "bop19" else enumerate_targets_bop24
    records = fn(ds, split, min_visib_fract)
    path = Path(out) if out is not None else ds.targets_path(TARGETS_FILENAMES[task])
    if not records:
        _refuse_empty_targets(ds, split, min_visib_fract, path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_json_atomic(path, records)
    return path


def _refuse_empty_targets(ds: BopDataset, split: str, min_visib_fract: float, path: Path) -> None:
    """An empty target list from a split that has GT instances would make every submission score 0:
    refuse it, saying how many instances there are and how visible the most visible one is. A split
    without any GT instance has no targets, and its empty list is written."""
    n_instances, n_images, most = 0, 0, 0.0
    for scene_id in _split_scene_ids(ds, split):
        scene_gt = ds.scene_json(split, scene_id, "scene_gt")
        for im_id in sorted(scene_gt):
            infos = ds.gt_info(split, scene_id, im_id)
            n_images += 1
            n_instances += len(infos)
            most = max([most, *(info.visib_fract for info in infos)])
    if n_instances == 0:
        return
    raise BopFormatError(f"{path}: not written: no GT instance of split '{split}' of {ds.path} has visib_fract >= "
                         f"{min_visib_fract} ({n_instances} instances in {n_images} images, the most visible "
                         f"{most:.3f}); an empty target list would score every submission 0")


def load_targets_bop24(path: str | os.PathLike[str]) -> list[tuple[int, int]]:
    """(scene_id, im_id) of a BOP24 targets file, deduplicated in order of first appearance (the
    toolkit's ``targets_org`` dict order). Extra keys (obj_id, inst_count of a BOP19 file) are ignored,
    as the toolkit does, so a ``test_targets_bop19.json`` works too."""
    path = Path(path)
    if not path.is_file():
        raise BopFormatError(f"{path}: targets file not found (write it with `hipose-bop targets --task bop24`)")
    data = load_json(path)
    if not isinstance(data, list):
        raise BopFormatError(f"{path}: expected a list of {{\"im_id\": int, \"scene_id\": int}} records")
    seen: dict[tuple[int, int], None] = {}
    for idx, rec in enumerate(data):
        if not isinstance(rec, dict) or not all(isinstance(rec.get(k), int) for k in ("scene_id", "im_id")):
            raise BopFormatError(f"{path}: target {idx}: expected {{\"im_id\": int, \"scene_id\": int}}; got {rec!r}")
        seen.setdefault((int(rec["scene_id"]), int(rec["im_id"])), None)
    return list(seen)
