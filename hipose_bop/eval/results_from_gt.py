"""Results files made from the ground truth: the BOP toolkit's ``scripts/create_pose_results_file_from_gt.py``
and ``scripts/create_coco_results_file_from_gt.py``.

A GT results file is the first check when scores look wrong: scored by the evaluation, it must give
BOP19 AR 1, BOP24 mAP 1 and COCO AP 1 (bbox and segm), exactly as the toolkit's own GT file does.

Pose (BOP19 CSV, ``create_pose_results_file_from_gt.py``):

- images: those of the targets file (``test_targets_bop24.json`` by default; only ``scene_id`` and
  ``im_id`` of each record are read, so a BOP19 file works too), scenes in the order they first appear,
  the images of a scene in the order they first appear (``misc.reorganize_targets``);
- rows: every GT instance of those images whose ``visib_fract >= min_visib_gt`` (0.0 by default, so
  every GT instance, of every object: not only the targets' objects), in ``scene_gt.json`` order;
- fields: the GT R and t, ``score`` 1.0, ``time`` -1.0 (unknown);
- optional noise as the toolkit draws it: one ``numpy.random.default_rng(seed)`` for the whole file and,
  per kept instance, first ``R @ exp(rotvec)`` with ``rotvec ~ N(0, stdo_rad)`` (if ``stdo_rad > 0``),
  then ``t + N(0, stdt_mm)`` (if ``stdt_mm > 0``); ``n_first`` keeps the first rows;
- file: ``METHOD_DATASET-SPLIT_pose.csv`` (``..._stdt=S_stdo=O_pose.csv`` with noise), METHOD
  ``gt-results`` by default.

COCO (BOP'22 COCO results list, ``create_coco_results_file_from_gt.py``):

- the toolkit copies the annotations of ``scene_gt_coco.json`` (``scene_gt_coco_modal.json`` for
  ``bbox_type="modal"``) whose image is in the targets file (``test_targets_bop19.json`` by default);
  ``gt_source`` picks that file ("file"), the same annotations built from the masks ("compute", the
  rules of ``calc_gt_coco.py``: :mod:`hipose_bop.data.gt_coco`), or the file where present ("auto",
  as ``evaluate-coco``);
- from the masks: one record per GT instance whose visible mask has a pixel (and, amodal, whose full
  mask has one), GT with ``visib_fract < 0.1`` included (the evaluation ignores them); ``bbox`` is the
  tight box of the full mask (amodal) or of the visible mask (modal), not ``bbox_obj`` / ``bbox_visib``
  of ``scene_gt_info.json``; ``segmentation`` the visible mask as the toolkit's uncompressed RLE;
- fields: ``scene_id``, ``image_id`` (the BOP image id), ``category_id`` (the object id), ``bbox``,
  ``score`` 1.0, ``time`` -1 (an integer, as the toolkit writes it), and ``segmentation`` unless
  ``ann_type="bbox"``; scenes in targets order, annotations in the order of the scene's file (image id
  order when computed);
- file: ``METHOD_DATASET-SPLIT_coco.json`` (``.json.gz`` with ``compress``).

Differences (stricter): a GT list and a GT-info list of different lengths are refused (the toolkit's
``zip`` silently drops the extra instances), and an empty result is refused instead of written. The
split of the file name is the folder's with "_" as "-" (``train-pbr``), except the dataset's test split,
which is named ``test`` as the toolkit names it (``tless-test`` for ``test_primesense``); our evaluations
read both back to the same folder.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from hipose_bop.atomic import write_gzip_atomic, write_text_atomic
from hipose_bop.data import BopDataset, load_json
from hipose_bop.data.gt_coco import bbox_from_binary_mask, binary_mask_to_rle, gt_coco_path
from hipose_bop.data.io import BopFormatError, dumps_strict
from hipose_bop.deprecation import renamed_keywords
from hipose_bop.eval.targets import load_targets_bop24
from hipose_bop.geometry import axis_angle_to_matrix
from hipose_bop.results import PoseEstimate, save_bop19_csv_atomic

__all__ = [
    "DEFAULT_METHOD",
    "FORMATS",
    "CocoFromGt",
    "PoseFromGt",
    "coco_results_from_gt",
    "pose_results_from_gt",
    "resolve_split",
    "results_filename",
    "split_label",
    "write_results_from_gt",
]

DEFAULT_METHOD = "gt-results"  # the toolkit's "results_name"
FORMATS = ("bop19-csv", "coco-json")
GT_SOURCES = ("auto", "file", "compute")


def _check_number(name: str, value: float, minimum: float | None = 0.0) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number; got {value!r}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum:g}; got {value!r}")


@dataclass(frozen=True)
class PoseFromGt:
    """``create_pose_results_file_from_gt.py``'s parameters (noise in mm and radians)."""

    targets_filename: str = "test_targets_bop24.json"
    min_visib_gt: float = 0.0
    stdt_mm: float = 0.0
    stdo_rad: float = 0.0
    seed: int = 0
    n_first: int | None = None

    def __post_init__(self) -> None:
        _check_number("min_visib_gt", self.min_visib_gt, None)
        _check_number("stdt_mm", self.stdt_mm)
        _check_number("stdo_rad", self.stdo_rad)
        if self.n_first is not None and (isinstance(self.n_first, bool) or not isinstance(self.n_first, int)
                                         or self.n_first < 0):
            raise ValueError(f"n_first must be a non-negative integer or None; got {self.n_first!r}")

    @property
    def noisy(self) -> bool:
        return self.stdt_mm > 0.0 or self.stdo_rad > 0.0


@dataclass(frozen=True)
class CocoFromGt:
    """``create_coco_results_file_from_gt.py``'s parameters, plus where the COCO GT comes from."""

    targets_filename: str = "test_targets_bop19.json"
    bbox_type: str = "amodal"
    ann_type: str = "segm"
    gt_source: str = "auto"
    compress: bool = False

    def __post_init__(self) -> None:
        if self.bbox_type not in ("amodal", "modal"):
            raise ValueError(f"bbox_type must be 'amodal' or 'modal'; got {self.bbox_type!r}")
        if self.ann_type not in ("segm", "bbox"):
            raise ValueError(f"ann_type must be 'segm' or 'bbox'; got {self.ann_type!r}")
        if self.gt_source not in GT_SOURCES:
            raise ValueError(f"gt_source must be one of {', '.join(GT_SOURCES)}; got {self.gt_source!r}")


# ------------------------------------------------------------------------------------ shared steps


def resolve_split(ds: BopDataset, split: str | None) -> str:
    """The split folder: the dataset's test split by default; a bare split takes the registry's default
    split type (``test`` is ``test_primesense`` for T-LESS, as in the toolkit); the folder must exist."""
    if split is None or (split in ("train", "val", "test") and not ds.split_path(split).is_dir()):
        split = ds.resolve_split(split)
    path = ds.split_path(split)
    if not path.is_dir():
        raise BopFormatError(f"{path}: split folder not found (dataset {ds.name}; its test split is "
                             f"{ds.params.test_split!r})")
    return split


def split_label(ds: BopDataset, split: str) -> str:
    """The SPLIT[-TYPE] of a result file name: ``test`` for the dataset's test split (the toolkit's name),
    else the folder with "_" as "-" (``train_pbr`` -> ``train-pbr``)."""
    if split == ds.params.test_split and "_" in split:
        return split.split("_", 1)[0]
    return split.replace("_", "-")


def _check_method(method: str) -> None:
    if not method or "_" in method or "/" in method or os.sep in method:
        raise ValueError(f"method name must be non-empty without '_' or '/' (METHOD_DATASET-SPLIT file names); "
                         f"got {method!r}")


def results_filename(ds: BopDataset, split: str, options: PoseFromGt | CocoFromGt,
                     method: str = DEFAULT_METHOD) -> str:
    """The toolkit's file name: ``METHOD_DATASET-SPLIT_pose.csv`` (``..._stdt=S_stdo=O_pose.csv`` with
    noise) or ``METHOD_DATASET-SPLIT_coco.json`` (``.json.gz`` compressed)."""
    _check_method(method)
    stem = f"{method}_{ds.name}-{split_label(ds, split)}"
    if isinstance(options, PoseFromGt):
        if options.noisy:
            return f"{stem}_stdt={float(options.stdt_mm)}_stdo={float(options.stdo_rad)}_pose.csv"
        return f"{stem}_pose.csv"
    return f"{stem}_coco.json" + (".gz" if options.compress else "")


def _target_images(ds: BopDataset, targets_filename: str) -> dict[int, list[int]]:
    """{scene_id: [im_id, ...]}: ``misc.reorganize_targets`` order (scenes, then images, first seen)."""
    out: dict[int, list[int]] = {}
    for scene_id, im_id in load_targets_bop24(ds.targets_path(targets_filename)):
        out.setdefault(scene_id, []).append(im_id)
    return out


def _images(per_scene: Mapping[int, list[int]], progress: bool, desc: str) -> Iterator[tuple[int, int]]:
    total = sum(len(v) for v in per_scene.values())
    pairs = ((scene_id, im_id) for scene_id, im_ids in per_scene.items() for im_id in im_ids)
    yield from tqdm(pairs, total=total, desc=desc, unit="im", disable=not progress)


# ------------------------------------------------------------------------------------ pose


def pose_results_from_gt(
    ds: BopDataset,
    split: str,
    targets_filename: str = "test_targets_bop24.json",
    *,
    min_visib_gt: float = 0.0,
    stdt_mm: float = 0.0,
    stdo_rad: float = 0.0,
    seed: int = 0,
    n_first: int | None = None,
    progress: bool = False,
) -> list[PoseEstimate]:
    """The rows of ``create_pose_results_file_from_gt.py`` (see the module docstring)."""
    options = PoseFromGt(targets_filename, min_visib_gt, stdt_mm, stdo_rad, seed, n_first)
    return _pose_results(ds, split, options, progress)


def _pose_results(ds: BopDataset, split: str, options: PoseFromGt, progress: bool) -> list[PoseEstimate]:
    rng = np.random.default_rng(options.seed)
    out: list[PoseEstimate] = []
    per_scene = _target_images(ds, options.targets_filename)
    for scene_id, im_id in _images(per_scene, progress, "GT poses"):
        gts = ds.gt(split, scene_id, im_id)
        infos = ds.gt_info(split, scene_id, im_id)
        if len(infos) != len(gts):
            raise BopFormatError(
                f"{ds.scene_path(split, scene_id)}: image {im_id} has {len(infos)} GT-info records and {len(gts)} "
                "GT instances; expected one scene_gt_info record per scene_gt instance")
        visib = np.array([info.visib_fract for info in infos], dtype=np.float64)
        for k in np.flatnonzero(visib >= options.min_visib_gt):
            gt = gts[int(k)]
            R, t = gt.R, gt.t_mm
            if options.stdo_rad > 0.0:  # a local perturbation, drawn before the translation's, as the toolkit
                R = R @ axis_angle_to_matrix(rng.normal(loc=0.0, scale=options.stdo_rad * np.ones(3)))
            if options.stdt_mm > 0.0:
                t = t + rng.normal(loc=0.0, scale=options.stdt_mm * np.ones(3))
            out.append(PoseEstimate(scene_id, im_id, gt.obj_id, 1.0, R, t, -1.0))
    return out if options.n_first is None else out[: options.n_first]


# ------------------------------------------------------------------------------------ COCO


def coco_results_from_gt(
    ds: BopDataset,
    split: str,
    targets_filename: str = "test_targets_bop19.json",
    *,
    bbox_type: str = "amodal",
    ann_type: str = "segm",
    gt_source: str = "auto",
    progress: bool = False,
) -> list[dict[str, Any]]:
    """The records of ``create_coco_results_file_from_gt.py`` (see the module docstring)."""
    options = CocoFromGt(targets_filename, bbox_type, ann_type, gt_source)
    return _coco_results(ds, split, options, progress)


def _record(scene_id: int, image_id: int, category_id: int, bbox: Any, segmentation: Any,
            ann_type: str) -> dict[str, Any]:
    record: dict[str, Any] = {"image_id": image_id, "bbox": bbox, "score": 1.0, "category_id": category_id,
                              "time": -1, "scene_id": scene_id}
    if ann_type == "segm":
        record["segmentation"] = segmentation
    return record


def _file_annotations(path: Path, scene_id: int, images: set[int], ann_type: str) -> list[dict[str, Any]]:
    data = load_json(path)
    annotations = data.get("annotations") if isinstance(data, dict) else None
    if not isinstance(annotations, list):
        raise BopFormatError(f"{path}: expected a COCO dict with an 'annotations' list")
    keys = ("image_id", "category_id", "bbox") + (("segmentation",) if ann_type == "segm" else ())
    out = []
    for index, ann in enumerate(annotations):
        missing = [k for k in keys if not isinstance(ann, dict) or k not in ann]
        if missing:
            raise BopFormatError(f"{path}: annotation {index} is missing key '{missing[0]}'")
        if ann["image_id"] in images:
            out.append(_record(scene_id, ann["image_id"], ann["category_id"], ann["bbox"], ann.get("segmentation"),
                               ann_type))
    return out


def _mask_records(ds: BopDataset, split: str, scene_id: int, im_id: int, options: CocoFromGt) -> list[dict[str, Any]]:
    """``calc_gt_coco.py``'s annotations of one image, as result records."""
    out = []
    for gt_idx, gt in enumerate(ds.gt(split, scene_id, im_id)):
        visib = ds.mask(split, scene_id, im_id, gt_idx, visible=True)
        if not visib.any():
            continue
        if options.bbox_type == "amodal":
            full = ds.mask(split, scene_id, im_id, gt_idx, visible=False)
            if not full.any():
                continue
            bbox = bbox_from_binary_mask(full)
        else:
            bbox = bbox_from_binary_mask(visib)
        rle = binary_mask_to_rle(visib) if options.ann_type == "segm" else None
        out.append(_record(scene_id, im_id, int(gt.obj_id), bbox, rle, options.ann_type))
    return out


def _coco_results(ds: BopDataset, split: str, options: CocoFromGt, progress: bool) -> list[dict[str, Any]]:
    per_scene = _target_images(ds, options.targets_filename)
    computed: dict[int, list[int]] = {}
    from_file: dict[int, list[dict[str, Any]]] = {}
    for scene_id, im_ids in per_scene.items():
        path = gt_coco_path(ds, split, scene_id, options.bbox_type)
        if options.gt_source == "file" or (options.gt_source == "auto" and path.is_file()):
            from_file[scene_id] = _file_annotations(path, scene_id, set(im_ids), options.ann_type)
        else:
            computed[scene_id] = sorted(set(im_ids))  # the COCO file lists images in scene_gt.json order
    by_image: dict[tuple[int, int], list[dict[str, Any]]] = {}
    for scene_id, im_id in _images(computed, progress, "GT masks"):
        by_image[(scene_id, im_id)] = _mask_records(ds, split, scene_id, im_id, options)
    out: list[dict[str, Any]] = []
    for scene_id in per_scene:
        if scene_id in from_file:
            out += from_file[scene_id]
        else:
            for im_id in computed[scene_id]:
                out += by_image[(scene_id, im_id)]
    return out


def _coco_text(records: list[dict[str, Any]], where: str) -> str:
    # inout.save_json's layout: one record per line, keys sorted (strict JSON).
    lines = [dumps_strict(r, "error", f"{where}:[{i}]", sort_keys=True) for i, r in enumerate(records)]
    return "[\n" + ",\n".join(lines) + "\n]"


# ------------------------------------------------------------------------------------ writer


@renamed_keywords(dataset_root="datasets_root")
def write_results_from_gt(
    datasets_root: str | os.PathLike[str],
    dataset: str,
    out_dir: str | os.PathLike[str],
    options: PoseFromGt | CocoFromGt | None = None,
    *,
    split: str | None = None,
    method: str = DEFAULT_METHOD,
    progress: bool = False,
) -> Path:
    """Write the GT results file into ``out_dir`` under the toolkit's name (atomic: temp file + rename).

    options: :class:`PoseFromGt` (BOP19 CSV, the default) or :class:`CocoFromGt` (COCO JSON). The split
    defaults to the dataset's test split. Raises ValueError (BopFormatError) on a missing dataset, split
    or targets file, and when no GT falls in the target images.
    """
    opts = options if options is not None else PoseFromGt()
    _check_method(method)
    ds = BopDataset(datasets_root, dataset)
    split = resolve_split(ds, split)
    path = Path(out_dir) / results_filename(ds, split, opts, method)
    if isinstance(opts, PoseFromGt):
        estimates = _pose_results(ds, split, opts, progress)
        _check_not_empty(ds, split, opts, len(estimates))
        return save_bop19_csv_atomic(path, estimates)
    records = _coco_results(ds, split, opts, progress)
    _check_not_empty(ds, split, opts, len(records))
    text = _coco_text(records, str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    if opts.compress:
        return write_gzip_atomic(path, text.encode("utf-8"))
    return write_text_atomic(path, text)


def _check_not_empty(ds: BopDataset, split: str, options: PoseFromGt | CocoFromGt, count: int) -> None:
    if count == 0:
        raise ValueError(f"{ds.targets_path(options.targets_filename)}: no GT instance in the target images of split "
                         f"{split!r}; nothing to write")
