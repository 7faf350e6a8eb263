"""BOP'22 2D detection / instance segmentation evaluation: the BOP toolkit's ``scripts/eval_bop22_coco.py``.

The AP maths is pycocotools' COCOeval. The toolkit runs a fork of pycocotools
(github.com/MartinSmeyer/cocoapi) whose only behavioural change to COCOeval is in ``_prepare``: it
keeps each GT annotation's ``ignore`` flag, where upstream overwrites it with ``iscrowd``
(``gt['ignore'] = 'iscrowd' in gt and gt['iscrowd']``). ``scene_gt_coco.json`` sets
``ignore`` = visib_fract < 0.1, so such a GT neither counts as a miss nor makes the detection matched
to it a false positive. :class:`BopCOCOeval` reproduces that on top of upstream pycocotools. (The
fork's other differences are not behavioural: ``COCO()`` also accepts a dict, a Python-2 shim, a
matplotlib import, ``np.float64`` for ``float`` in ``accumulate``.)

Rules of ``eval_bop22_coco.py`` reproduced here:

- only the images of the targets file are scored; the scenes are taken in the order they first appear
  in the targets and merged with ``pycoco_utils.merge_coco_annotations`` (image ids of each further
  scene offset by max(image id so far) + 1, annotation ids by max(annotation id so far) + 1) and the
  results with ``merge_coco_results`` (same image-id offset);
- a results record counts for ``bbox`` if its bbox is non-empty and for ``segm`` if its segmentation is;
  results of images outside the targets are dropped;
- the detection area pycocotools uses for the small/medium/large ranges is the box area w*h when the
  records carry a box (``COCO.loadRes``), for segm too;
- ``average_time_per_image`` is the mean over the (scene, image) times of all records, keyed as the
  toolkit keys them after ``merge_coco_results`` has shifted the image ids in place, or -1 when a
  record has no time or a negative one; no result to score gives -1 for every score.

Stricter than the toolkit (refused with the record named, ``DetectionFormatError``): missing keys
(``bbox`` included, which the BOP'22 format requires), a bad RLE (counts that do not parse or do not
sum to H*W, checked by the loader; a size other than the image's), a (scene, image) that is not in the
split, and times that differ by more than 1 ms within an image (the toolkit's ``check_consistent_timings``).
A target outside the split is refused naming the targets file
(:func:`hipose_bop.data.gt_coco.load_split_targets`).

Where the toolkit only logs, or says nothing, a warning names the results file with the count and the
first record: records on images without targets (dropped, as the toolkit drops them), records of a
``category_id`` that is no object of the dataset (they can match no GT), no record left to score (every
score -1, the toolkit's "Error when loading the result") and target images without any GT to score
against (COCOeval's -1).

The GT (``gt_source``): ``compute`` builds it from the masks (:mod:`hipose_bop.data.gt_coco`); ``file``
reads ``scene_gt_coco[_modal].json`` as the toolkit does, refusing a file whose record of inputs says it
is out of date (with the ``gt-coco`` command that rewrites it) and reading a file without a record (the
toolkit's own) as given, with one warning; ``auto`` reads a current file and computes the GT of every
other scene — a stale file (one warning with the count), a missing one, and a file without a record
whenever its masks are there to compute from (the computed GT is what ``calc_gt_coco.py`` writes; the
file is read, with the warning, only where the masks are absent). Every file read must hold every target
image of its scene.
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from hipose_bop.data import BopDataset, BopFormatError, load_json, save_json_atomic
from hipose_bop.data.gt_coco import (
    gt_coco_command,
    gt_coco_path,
    gt_coco_state,
    load_split_targets,
    scene_gt_coco,
)
from hipose_bop.deprecation import renamed_keywords
from hipose_bop.detections import Detection, DetectionFormatError, DetectionSet, load_detections
from hipose_bop.results import parse_result_filename

__all__ = [
    "RES_TYPES",
    "TIME_TOLERANCE_S",
    "BopCOCOeval",
    "CocoConfig",
    "CocoScores",
    "compare_detections",
    "comparison_markdown",
    "evaluate_coco",
    "evaluate_coco_detections",
    "validate_coco_detections",
    "scores_filename",
    "write_coco_scores",
]

# Order of COCOeval.stats, with eval_bop22_coco.py's names.
RES_TYPES = ("AP", "AP50", "AP75", "AP_small", "AP_medium", "AP_large",
             "AR1", "AR10", "AR100", "AR_small", "AR_medium", "AR_large")
TIME_TOLERANCE_S = 0.001  # inout.check_consistent_timings


def _quiet() -> contextlib.AbstractContextManager[Any]:
    # pycocotools prints progress and the summary table; the CLI prints its own.
    return contextlib.redirect_stdout(io.StringIO())


class _BopCOCOeval(COCOeval):
    """COCOeval that keeps each GT's ``ignore`` flag, as the BOP toolkit's fork of pycocotools."""

    def __init__(self, cocoGt: Any = None, cocoDt: Any = None, iouType: str = "segm") -> None:  # noqa: N803
        super().__init__(cocoGt, cocoDt, iouType)  # type: ignore[arg-type]  # a str checked by CocoConfig
        # Upstream _prepare overwrites ann['ignore'] in place, so keep the flags as loaded.
        anns = cocoGt.anns.values() if cocoGt is not None else ()
        self._bop_ignore = {ann["id"]: ann.get("ignore", 0) for ann in anns}

    def _prepare(self) -> None:
        # _prepare and _gts are COCOeval internals that its stub leaves out
        super()._prepare()  # type: ignore[misc]
        for gts in self._gts.values():  # type: ignore[attr-defined]
            for gt in gts:
                # The fork: ignore kept (0 when absent), iscrowd normalised, keypoints rule unchanged.
                gt["ignore"] = self._bop_ignore.get(gt["id"], 0)
                gt["iscrowd"] = "iscrowd" in gt and gt["iscrowd"]
                if self.params.iouType == "keypoints":
                    gt["ignore"] = (gt["num_keypoints"] == 0) or gt["ignore"]


def BopCOCOeval(cocoGt: Any, cocoDt: Any, iouType: str) -> Any:  # noqa: N802, N803 - pycocotools' names
    """A COCOeval (upstream pycocotools) with the BOP toolkit fork's ``ignore`` handling."""
    return _BopCOCOeval(cocoGt, cocoDt, iouType)


@dataclass(frozen=True)
class CocoConfig:
    """eval_bop22_coco.py parameters."""

    ann_type: str = "bbox"
    bbox_type: str = "amodal"
    targets_filename: str = "test_targets_bop19.json"

    def __post_init__(self) -> None:
        if self.ann_type not in ("bbox", "segm"):
            raise ValueError(f"ann_type must be 'bbox' or 'segm', got {self.ann_type!r}")
        if self.bbox_type not in ("amodal", "modal"):
            raise ValueError(f"bbox_type must be 'amodal' or 'modal', got {self.bbox_type!r}")


@dataclass
class CocoScores:
    """scores: the toolkit's ``scores_bop22_coco_<ann_type>.json`` (RES_TYPES + average_time_per_image);
    per_object: {obj_id: {RES_TYPES: value}} (-1 where the object has no GT in the targets)."""

    scores: dict[str, float]
    per_object: dict[int, dict[str, float]]
    config: CocoConfig
    dataset: str
    split: str
    n_results: int
    n_images: int
    source: str = ""
    per_object_n_gt: dict[int, int] = field(default_factory=dict)


# ------------------------------------------------------------------------------------ validation


def _split_images(ds: BopDataset, split: str, scene_id: int) -> set[int]:
    if not ds.split_path(split).is_dir() or scene_id not in ds.scene_ids(split):
        return set()
    return set(ds.image_ids(split, scene_id))


def _record_name(dets: DetectionSet, index: int, det: Detection) -> str:
    kind = "record" if dets.format == "coco" else "detection"
    return f"{dets.source}: {kind} {index} (scene {det.scene_id}, image {det.im_id})"


def _check_rle(rle: Mapping[str, Any], height: int, width: int) -> str | None:
    """None if the RLE is of the image size, else what is wrong.

    The loader (``hipose_bop.detections``) has already checked the RLE itself (counts parse, runs
    non-negative and summing to H * W), so nothing here hands pycocotools a corrupt string.
    """
    size = list(rle["size"])
    if size != [height, width]:
        return f"segmentation size {size} is not the image size [H, W] = [{height}, {width}]"
    return None


def validate_coco_detections(dets: DetectionSet, ds: BopDataset, split: str, ann_type: str) -> None:
    """Refuse what eval_bop22_coco.py would refuse or mis-score, naming the record.

    Checks: at least one record (the toolkit's check_coco_results); every record's (scene, image)
    exists in the split; for ``segm`` every record has an RLE of the image size; times within an image
    agree to TIME_TOLERANCE_S.
    """
    if not dets.detections:
        raise DetectionFormatError(f"{dets.source}: no detection records (bop_toolkit refuses empty results)")
    images: dict[int, set[int]] = {}
    sizes: dict[int, tuple[int, int]] = {}  # (W, H) per scene: HOT3D's Quest3 and Aria scenes differ
    first_time: dict[tuple[int, int], tuple[float, int]] = {}
    for index, det in enumerate(dets.detections):
        if det.scene_id not in images:
            images[det.scene_id] = _split_images(ds, split, det.scene_id)
        if det.im_id not in images[det.scene_id]:
            raise DetectionFormatError(
                f"{_record_name(dets, index, det)}: image not in split '{split}' of {ds.name} "
                f"(expected a scene folder and an image id of its scene_camera.json)")
        if det.segmentation_rle is not None:
            if det.scene_id not in sizes:
                sizes[det.scene_id] = ds.image_size(split, det.scene_id)
            width, height = sizes[det.scene_id]
            problem = _check_rle(det.segmentation_rle, height, width)
            if problem:
                raise DetectionFormatError(f"{_record_name(dets, index, det)}: {problem}")
        elif ann_type == "segm":
            raise DetectionFormatError(
                f"{_record_name(dets, index, det)}: missing field 'segmentation' "
                "(ann_type segm needs an RLE {'counts', 'size'} in every record)")
        if not math.isnan(det.time_s):
            seen = first_time.setdefault(det.image_key, (det.time_s, index))
            if abs(seen[0] - det.time_s) > TIME_TOLERANCE_S:
                raise DetectionFormatError(
                    f"{_record_name(dets, index, det)}: time {det.time_s} s differs from {seen[0]} s of "
                    f"record {seen[1]} of the same image (all records of an image need one time)")


# ------------------------------------------------------------------------------------ toolkit steps


def _result_record(det: Detection) -> dict[str, Any]:
    record: dict[str, Any] = {
        "scene_id": det.scene_id,
        "image_id": det.im_id,
        "category_id": det.obj_id,
        "score": det.score,
        "bbox": [float(v) for v in det.bbox_xywh],
        "time": -1.0 if math.isnan(det.time_s) else det.time_s,
    }
    if det.segmentation_rle is not None:
        record["segmentation"] = copy.deepcopy(det.segmentation_rle)
    return record


def _merge_annotations(existing: dict[str, Any], new: dict[str, Any], where: str) -> int:
    """pycoco_utils.merge_coco_annotations, in place on ``existing``; returns the image-id offset."""
    for cat in new["categories"]:
        if cat not in existing["categories"]:
            existing["categories"].append(cat)
    if not existing["images"]:
        raise DetectionFormatError(f"{where}: no target image in the scenes merged so far (bop_toolkit fails here)")
    image_offset = max(image["id"] for image in existing["images"]) + 1
    for image in new["images"]:
        image["id"] += image_offset
    existing["images"].extend(new["images"])
    ann_offset = max(ann["id"] for ann in existing["annotations"]) + 1 if existing["annotations"] else 0
    for ann in new["annotations"]:
        ann["id"] += ann_offset
        ann["image_id"] += image_offset
    existing["annotations"].extend(new["annotations"])
    return image_offset


def _average_time(records: Sequence[dict[str, Any]]) -> float:
    """inout.check_consistent_timings over all records (image ids as shifted by the merge), then the mean."""
    times: dict[tuple[int, int], float] = {}
    available = True
    for record in records:
        time_s = record["time"]
        if time_s < 0:
            available = False
            continue
        key = (record["scene_id"], record["image_id"])
        if key in times:
            if abs(times[key] - time_s) > TIME_TOLERANCE_S:
                break  # the toolkit returns early with the times collected so far
        else:
            times[key] = time_s
    return float(np.mean(list(times.values()))) if available else -1.0


@dataclass
class _GtNotes:
    """What the GT choice of each scene is told once per evaluation: stale files recomputed (auto),
    files without a record read as given."""

    stale: list[tuple[Path, str]] = field(default_factory=list)
    unrecorded: list[Path] = field(default_factory=list)


def _computable(ds: BopDataset, split: str, scene_id: int, bbox_type: str) -> bool:
    """Whether the scene's COCO GT can be built from its files (scene_gt, scene_gt_info and masks)."""
    return (ds.has_scene_json(split, scene_id, "scene_gt") and ds.has_gt_info(split, scene_id)
            and ds.has_masks(split, scene_id, visible=True)
            and (bbox_type == "modal" or ds.has_masks(split, scene_id, visible=False)))


def _check_gt_file(path: Path, data: Any, images: Mapping[int, Any], ann_type: str, rewrite: str) -> None:
    """A COCO GT file as the evaluation uses it: its structure, and every target image of the scene."""
    if not isinstance(data, dict) or not {"images", "annotations", "categories"} <= set(data):
        raise DetectionFormatError(f"{path}: expected a COCO dict with images, annotations and categories")
    for key, fields in (("images", ("id",)), ("categories", ("id",)),
                        ("annotations", ("id", "image_id", "category_id", "bbox", "area",
                                         *(("segmentation",) if ann_type == "segm" else ())))):
        entries = data[key]
        if not isinstance(entries, list):
            raise BopFormatError(f"{path}: key '{key}' must be a list; got {type(entries).__name__}")
        for index, entry in enumerate(entries):
            missing = [f for f in fields if not isinstance(entry, dict) or f not in entry]
            if missing:
                raise BopFormatError(f"{path}: {key}[{index}] is missing key '{missing[0]}'")
            for f in ("id", "image_id", "category_id"):
                if f in entry and (not isinstance(entry[f], int) or isinstance(entry[f], bool)):
                    raise BopFormatError(f"{path}: key '{key}[{index}]/{f}' must be an integer; got {entry[f]!r}")
    present = {image["id"] for image in data["images"]}
    lacking = [im_id for im_id in images if im_id not in present]
    if lacking:
        raise BopFormatError(f"{path}: lacks {len(lacking)} of the {len(images)} target image(s) of its scene (first "
                             f"image {lacking[0]}); rewrite it with `{rewrite}`")


def _scene_annotations(ds: BopDataset, split: str, scene_id: int, images: Mapping[int, Any],
                       cfg: CocoConfig, gt_source: str, notes: _GtNotes) -> dict[str, Any]:
    bbox_type = cfg.bbox_type if cfg.ann_type == "bbox" else "amodal"  # the toolkit: modal only for bbox
    if gt_source == "compute":
        return scene_gt_coco(ds, split, scene_id, images, bbox_type)
    state = gt_coco_state(ds, split, scene_id, bbox_type)
    path = state.path
    rewrite = gt_coco_command(ds, split, bbox_type, cfg.targets_filename)
    if state.state == "missing":
        if gt_source == "file":
            raise BopFormatError(f"{path}: COCO GT file not found; write it with `{rewrite}` (or use --gt compute)")
        return scene_gt_coco(ds, split, scene_id, images, bbox_type)
    if state.state == "stale":
        if gt_source == "file":
            raise BopFormatError(f"{path}: out of date: {state.reason}; rewrite it with `{rewrite}` (or use --gt "
                                 "compute)")
        notes.stale.append((path, state.reason))
        return scene_gt_coco(ds, split, scene_id, images, bbox_type)
    if state.state == "unrecorded":
        if gt_source == "auto" and _computable(ds, split, scene_id, bbox_type):
            return scene_gt_coco(ds, split, scene_id, images, bbox_type)  # what calc_gt_coco.py writes
        notes.unrecorded.append(path)
    data: dict[str, Any] = load_json(path)
    _check_gt_file(path, data, images, cfg.ann_type, rewrite)
    return data


def _warn_gt_notes(notes: _GtNotes, rewrite: str) -> None:
    if notes.stale:
        path, reason = notes.stale[0]
        warnings.warn(f"{len(notes.stale)} scene_gt_coco file(s) are out of date and were recomputed from "
                      f"scene_gt.json, scene_gt_info.json and the masks (first: {path}: {reason}); rewrite them "
                      f"with `{rewrite}`", stacklevel=3)
    if notes.unrecorded:
        warnings.warn(f"{len(notes.unrecorded)} scene_gt_coco file(s) have no record of their inputs (written by "
                      "the BOP toolkit or an older hipose-bop) and are read as given, unchecked against "
                      f"scene_gt.json, scene_gt_info.json and the masks (first: {notes.unrecorded[0]}); "
                      f"`{rewrite}` rewrites them with a record", stacklevel=3)


def _warn_records(dets: DetectionSet, targets_org: Mapping[int, Mapping[int, Any]], categories: set[int],
                  dataset: str) -> None:
    """The records the toolkit drops or cannot match without a word: one warning per kind, with the count
    and the first record."""
    off_target: list[int] = []
    unknown: list[int] = []
    for index, det in enumerate(dets.detections):
        if det.im_id not in targets_org.get(det.scene_id, {}):
            off_target.append(index)
        elif det.obj_id not in categories:
            unknown.append(index)

    def first(indices: list[int]) -> str:
        det = dets.detections[indices[0]]
        return f"record {indices[0]} (scene {det.scene_id}, image {det.im_id}, category_id {det.obj_id})"

    if off_target:
        warnings.warn(f"{dets.source}: {len(off_target)} record(s) on images without targets are ignored, as "
                      f"bop_toolkit ignores them (first: {first(off_target)})", stacklevel=3)
    if unknown:
        warnings.warn(f"{dets.source}: {len(unknown)} record(s) of a category_id that is no object of {dataset} "
                      f"match no GT and count for no object (first: {first(unknown)}; known: "
                      f"{sorted(categories)})", stacklevel=3)


def _per_object(coco_eval: Any) -> dict[int, dict[str, float]]:
    """Per-category stats: pycocotools' own summarize() on one category's slice of the accumulated eval."""
    full = coco_eval.eval
    out: dict[int, dict[str, float]] = {}
    for k, cat_id in enumerate(coco_eval.params.catIds):
        coco_eval.eval = dict(full, precision=full["precision"][:, :, k:k + 1],
                              recall=full["recall"][:, k:k + 1])
        with _quiet():
            coco_eval.summarize()
        out[int(cat_id)] = {name: float(v) for name, v in zip(RES_TYPES, coco_eval.stats)}
    coco_eval.eval = full
    with _quiet():
        coco_eval.summarize()
    return out


@renamed_keywords(dataset_root="datasets_root")
def evaluate_coco_detections(
    dets: DetectionSet,
    datasets_root: str | os.PathLike[str],
    dataset: str,
    split: str,
    config: CocoConfig | None = None,
    gt_source: str = "auto",
) -> CocoScores:
    """Score a DetectionSet as eval_bop22_coco.py does.

    gt_source: "file" reads ``scene_gt_coco[_modal].json`` (as the toolkit; refused when its record says
    it is out of date), "compute" builds it from the masks in memory (``hipose_bop.data.gt_coco``), "auto"
    reads a current file and computes the others (the module docstring has the rules).
    """
    cfg = config or CocoConfig()
    if gt_source not in ("auto", "file", "compute"):
        raise ValueError(f"gt_source must be 'auto', 'file' or 'compute', got {gt_source!r}")
    ds = BopDataset(datasets_root, dataset)
    validate_coco_detections(dets, ds, split, cfg.ann_type)
    targets_org = load_split_targets(ds, split, cfg.targets_filename)

    all_records = [_result_record(d) for d in dets.detections]
    by_scene: dict[int, list[dict[str, Any]]] = {}
    for record in all_records:
        if (cfg.ann_type == "bbox" and record["bbox"]) or (cfg.ann_type == "segm" and record.get("segmentation")):
            by_scene.setdefault(record["scene_id"], []).append(record)

    merged_ann: dict[str, Any] = {}
    merged_results: list[dict[str, Any]] = []
    notes = _GtNotes()
    for i, (scene_id, images) in enumerate(targets_org.items()):
        ann = _scene_annotations(ds, split, scene_id, images, cfg, gt_source, notes)
        ann["images"] = [img for img in ann["images"] if img["id"] in images]
        ann["annotations"] = [a for a in ann["annotations"] if a["image_id"] in images]
        results = [r for r in by_scene.get(scene_id, []) if r["image_id"] in images]
        if i == 0:
            merged_ann, merged_results = ann, results
        else:
            offset = _merge_annotations(merged_ann, ann, str(gt_coco_path(ds, split, scene_id)))
            for record in results:
                record["image_id"] += offset  # in place, as merge_coco_results (the time keys see it)
            merged_results += results

    bbox_type = cfg.bbox_type if cfg.ann_type == "bbox" else "amodal"
    _warn_gt_notes(notes, gt_coco_command(ds, split, bbox_type, cfg.targets_filename))
    average_time = _average_time(all_records)
    with _quiet():
        coco_gt = COCO()
        coco_gt.dataset = merged_ann  # type: ignore[assignment]  # a plain dict in the stub's _Dataset layout
        coco_gt.createIndex()
    cat_ids = sorted(coco_gt.getCatIds())
    n_gt = {int(c): sum(1 for a in merged_ann["annotations"] if a["category_id"] == c and not a.get("ignore"))
            for c in cat_ids}
    _warn_records(dets, targets_org, {int(c) for c in cat_ids}, dataset)
    if not merged_results:
        warnings.warn(f"{dets.source}: no record is left to score ({len(dets.detections)} record(s), none on a "
                      f"target image of {ds.targets_path(cfg.targets_filename)}): every score is -1, as bop_toolkit "
                      "writes it", stacklevel=2)
    elif not any(n_gt.values()):
        warnings.warn(f"{dets.source}: the target images have no GT annotation to score against (every GT is "
                      "ignored or has no visible pixel): every AP and AR is -1", stacklevel=2)
    if not merged_results:
        # loadRes([]) raises IndexError; the toolkit then writes -1 everywhere.
        scores = {name: -1.0 for name in RES_TYPES}
        scores["average_time_per_image"] = -1.0
        per_object = {int(c): {name: -1.0 for name in RES_TYPES} for c in cat_ids}
    else:
        with _quiet():
            coco_dt = coco_gt.loadRes(merged_results)
            coco_eval = BopCOCOeval(coco_gt, coco_dt, cfg.ann_type)
            coco_eval.params.imgIds = sorted(coco_gt.getImgIds())
            coco_eval.evaluate()
            coco_eval.accumulate()
            coco_eval.summarize()
        scores = {name: float(v) for name, v in zip(RES_TYPES, coco_eval.stats)}
        scores["average_time_per_image"] = average_time
        per_object = _per_object(coco_eval)
    return CocoScores(scores=scores, per_object=per_object, config=cfg, dataset=dataset, split=split,
                      n_results=len(merged_results), n_images=len(merged_ann.get("images", [])),
                      source=dets.source, per_object_n_gt=n_gt)


def _resolve(results: Path, dataset: str | None, split: str | None, datasets_root: Path) -> tuple[str, str, str]:
    name = None
    try:
        name = parse_result_filename(results)
    except ValueError:
        if dataset is None:
            raise
    dataset = dataset or name.dataset  # type: ignore[union-attr]  # name is set unless dataset was given
    ds = BopDataset(datasets_root, dataset)
    if split is None:
        split = ds.resolve_split(name.split if name else None, name.split_type if name else None)
    result_name = results.name.split(".")[0]
    return dataset, split, result_name


@renamed_keywords(dataset_root="datasets_root")
def evaluate_coco(
    results: str | os.PathLike[str],
    datasets_root: str | os.PathLike[str],
    ann_type: str = "bbox",
    dataset: str | None = None,
    split: str | None = None,
    config: CocoConfig | None = None,
    gt_source: str = "auto",
) -> CocoScores:
    """Load a results file (BOP'22 COCO list, or a dict-format detection file) and score it.

    The dataset and split come from ``METHOD_DATASET-SPLIT[...].json`` unless given.
    """
    results = Path(results)
    cfg = config or CocoConfig(ann_type=ann_type)
    dataset, split, _ = _resolve(results, dataset, split, Path(datasets_root))
    dets = load_detections(results)
    return evaluate_coco_detections(dets, datasets_root, dataset, split, cfg, gt_source)


def scores_filename(config: CocoConfig) -> str:
    """``scores_bop22_coco_<ann_type>.json`` (``..._modal.json`` for modal boxes), as the toolkit."""
    name = f"scores_bop22_coco_{config.ann_type}.json"
    if config.ann_type == "bbox" and config.bbox_type == "modal":
        name = name.replace(".json", "_modal.json")
    return name


def write_coco_scores(scores: CocoScores, out_dir: str | os.PathLike[str]) -> Path:
    """Write the toolkit's scores file and ``<same stem>_per_object.json`` into out_dir; returns the first."""
    out = Path(out_dir)
    path = out / scores_filename(scores.config)
    save_json_atomic(path, scores.scores)
    per_object = {str(k): dict(v, n_gt=scores.per_object_n_gt.get(k, 0)) for k, v in scores.per_object.items()}
    save_json_atomic(path.with_name(path.stem + "_per_object.json"), per_object)
    return path


# ------------------------------------------------------------------------------------ comparing detectors


def _detector_name(path: Path) -> str:
    return path.name.split(".")[0]


@renamed_keywords(dataset_root="datasets_root")
def compare_detections(
    files: Sequence[str | os.PathLike[str]],
    datasets_root: str | os.PathLike[str],
    dataset: str | None = None,
    split: str | None = None,
    config: CocoConfig | None = None,
    names: Sequence[str] | None = None,
    gt_source: str = "auto",
) -> dict[str, Any]:
    """COCO scores of several detection files on the same dataset and targets.

    Files may be BOP'22 COCO lists or dict-format files (HiPose / FCOS / YOLOX); the dataset and split
    come from the first file name that parses, unless given. Returns {"dataset", "split", "ann_type",
    "obj_ids", "detectors": [{"name", "source", "scores", "per_object": {obj_id: AP}}]}.
    """
    cfg = config or CocoConfig()
    paths = [Path(f) for f in files]
    if not paths:
        raise ValueError("compare-detections: give at least one detection file")
    if names is not None and len(names) != len(paths):
        raise ValueError(f"compare-detections: {len(names)} names for {len(paths)} files")
    if dataset is None:
        for path in paths:
            try:
                dataset, split, _ = _resolve(path, None, split, Path(datasets_root))
                break
            except ValueError:
                continue
        else:
            raise ValueError(f"{paths[0]}: no file name is METHOD_DATASET-SPLIT.json; give --dataset")
    elif split is None:
        split = BopDataset(datasets_root, dataset).params.test_split
    rows = []
    obj_ids: set[int] = set()
    for i, path in enumerate(paths):
        scores = evaluate_coco_detections(load_detections(path), datasets_root, dataset, split, cfg, gt_source)
        obj_ids |= {o for o, n in scores.per_object_n_gt.items() if n > 0}
        rows.append({"name": names[i] if names else _detector_name(path), "source": str(path),
                     "scores": scores.scores, "per_object": {int(o): v["AP"] for o, v in scores.per_object.items()},
                     "n_results": scores.n_results})
    return {"dataset": dataset, "split": split, "ann_type": cfg.ann_type, "bbox_type": cfg.bbox_type,
            "targets": cfg.targets_filename, "obj_ids": sorted(obj_ids), "detectors": rows}


def comparison_markdown(table: Mapping[str, Any]) -> str:
    """The comparison as a Markdown table: one row per detector; AP, AP50, AP75, AR100, then AP per object."""
    def cell(value: float) -> str:
        return "-" if value is None or value < 0 else f"{100 * value:.1f}"

    obj_ids = list(table["obj_ids"])
    head = ["detector", "AP", "AP50", "AP75", "AR100"] + [f"obj {o}" for o in obj_ids]
    lines = [f"COCO {table['ann_type']} ({table['bbox_type']}) on {table['dataset']}/{table['split']}, "
             f"targets {table['targets']}, in %:", "",
             "| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
    for row in table["detectors"]:
        s = row["scores"]
        cells = [row["name"]] + [cell(s[k]) for k in ("AP", "AP50", "AP75", "AR100")]
        cells += [cell(row["per_object"].get(o, -1.0)) for o in obj_ids]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
