"""COCO ground truth of a BOP split: ``scene_gt_coco.json`` as the BOP toolkit's ``scripts/calc_gt_coco.py``.

One file per scene, ``<split>/<scene>/scene_gt_coco.json`` (``scene_gt_coco_modal.json`` for modal boxes),
with the toolkit's rules (``calc_gt_coco.py`` + ``bop_toolkit_lib/pycoco_utils.py``):

- images: the scene's images in ``scene_gt.json`` order, only those named in the targets file unless
  ``use_all_gt``; ``file_name`` is the RGB path relative to the scene folder (``rgb/000003.png``;
  ``.jpg`` for ``*_pbr`` splits, as ``dataset_params.get_split_params``), width/height from the dataset.
- annotations: one per GT instance whose visible mask has a pixel (and, for amodal boxes, whose full
  mask has a pixel); ``id`` counts from 1 per scene and is not advanced by skipped instances;
  ``segmentation`` is the visible mask as an *uncompressed* RLE (``pycoco_utils.binary_mask_to_rle``),
  ``area`` its pixel count, ``bbox`` the tight box of the full mask (amodal) or of the visible mask
  (modal), ``ignore`` = visib_fract < 0.1 (the fork of pycocotools the toolkit runs keeps this flag).
- categories: every object id of the dataset, ``{"id", "name": str(id), "supercategory": dataset}``.

The uncompressed counts are computed with numpy (pycocotools only emits compressed RLE); the tests
check them against ``pycocotools.mask`` and against the toolkit's own output.

Stricter than ``calc_gt_coco.py``: every target must name an image of the split's ``scene_gt.json``
(the toolkit silently skips the others and writes a file with no image, on which ``eval_bop22_coco.py``
then fails), and no target at all is refused (an empty result from a split with images). The masks read
must be of the camera's size (:meth:`BopDataset.mask`).

**The record of inputs.** Beside each file, ``write_gt_coco`` writes ``scene_gt_coco[_modal].json.inputs``
(strict JSON; the toolkit's readers never open it, so the GT file itself stays byte-for-byte the
toolkit's format): the SHA-256 of the file as written and of every input it was derived from —
``scene_gt.json``, ``scene_gt_info.json``, the ``mask_visib/`` files (and ``mask/`` for amodal boxes),
with the evaluation stream's suffix, and the dataset facts (object ids, image size, image file names,
box type, :data:`RECORD_VERSION`) — plus the targets file's name and digest, for provenance.
:func:`gt_coco_state` compares a file with its record: ``current``, ``stale`` (an input changed, or the
file is not the one the record describes: edited by hand, or a write cut short between the file and its
record), ``unrecorded`` (no record: written by the BOP toolkit or an older hipose-bop) or ``missing``.
The targets are not part of the comparison: an image's COCO GT does not depend on which targets chose
it, so the evaluation checks instead that the file holds every image of its own targets.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipose_bop.data.bop import BopDataset
from hipose_bop.data.io import BopFormatError, file_sha256, load_json, save_json_atomic
from hipose_bop.deprecation import renamed_keywords

__all__ = [
    "IGNORE_VISIB_FRACT",
    "RECORD_SUFFIX",
    "RECORD_VERSION",
    "GtCocoOptions",
    "GtCocoState",
    "binary_mask_to_rle",
    "bbox_from_binary_mask",
    "target_images",
    "load_split_targets",
    "scene_gt_coco",
    "gt_coco_path",
    "gt_coco_record_path",
    "gt_coco_inputs",
    "gt_coco_state",
    "gt_coco_command",
    "write_gt_coco",
]

IGNORE_VISIB_FRACT = 0.1  # calc_gt_coco.py: "Add ignore flag for objects smaller than 10% visible"
RECORD_SUFFIX = ".inputs"  # scene_gt_coco.json.inputs: what the file was derived from
RECORD_VERSION = 1  # bump when the content of scene_gt_coco.json changes for the same inputs
DEFAULT_TARGETS = "test_targets_bop19.json"


@dataclass(frozen=True)
class GtCocoOptions:
    """calc_gt_coco.py's parameters: targets file, all GT instead of the targets, modal/amodal boxes."""

    targets_filename: str = "test_targets_bop19.json"
    use_all_gt: bool = False
    bbox_type: str = "amodal"

    def __post_init__(self) -> None:
        if self.bbox_type not in ("amodal", "modal"):
            raise ValueError(f"bbox_type must be 'amodal' or 'modal', got {self.bbox_type!r}")


def binary_mask_to_rle(mask: NDArray[np.bool_]) -> dict[str, Any]:
    """Uncompressed COCO RLE of an (H, W) mask, exactly as ``pycoco_utils.binary_mask_to_rle``.

    counts: run lengths in column-major order starting with a 0-run (a leading 0 is written when the
    first pixel is set); size: [H, W].
    """
    flat = np.asarray(mask, dtype=bool).ravel(order="F")
    counts: list[int] = []
    if flat.size and flat[0]:
        counts.append(0)
    if flat.size:
        changes = np.flatnonzero(np.concatenate(([True], flat[:-1] != flat[1:], [True])))
        counts.extend(np.diff(changes).tolist())
    return {"counts": counts, "size": [int(s) for s in mask.shape]}


def bbox_from_binary_mask(mask: NDArray[np.bool_]) -> list[int]:
    """[x, y, w, h] of the tightest box around the set pixels of an (H, W) mask (needs one pixel)."""
    rows = np.flatnonzero(np.any(mask, axis=1))
    cols = np.flatnonzero(np.any(mask, axis=0))
    return [int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1)]


def target_images(targets: Iterable[Mapping[str, Any]]) -> dict[int, dict[int, None]]:
    """{scene_id: {im_id: None}} in first-seen order (``misc.reorganize_targets`` without objects)."""
    out: dict[int, dict[int, None]] = {}
    for target in targets:
        out.setdefault(int(target["scene_id"]), {}).setdefault(int(target["im_id"]), None)
    return out


def _load_targets(ds: BopDataset, filename: str) -> list[dict[str, Any]]:
    path = ds.targets_path(filename)
    data = load_json(path)
    if not isinstance(data, list):
        raise BopFormatError(f"{path}: expected a list of {{scene_id, im_id, ...}} targets")
    for index, record in enumerate(data):
        if not isinstance(record, dict) or "scene_id" not in record or "im_id" not in record:
            raise BopFormatError(f"{path}: target {index}: expected a dict with 'scene_id' and 'im_id'")
        for key in ("scene_id", "im_id"):
            value = record[key]
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise BopFormatError(f"{path}: target {index} key '{key}' must be a non-negative integer; "
                                     f"got {value!r}")
    return data


def load_split_targets(ds: BopDataset, split: str, filename: str = DEFAULT_TARGETS) -> dict[int, dict[int, None]]:
    """The target images of a targets file as {scene_id: {im_id: None}} (first-seen order, as
    ``misc.reorganize_targets``), every one checked to be an image of the split's ``scene_gt.json``.

    Refused, naming the targets file: no target at all, and a target outside the split (its scene folder
    or its image missing: the toolkit would write or score a GT without that image)."""
    path = ds.targets_path(filename)
    targets = _load_targets(ds, filename)
    if not targets:
        raise BopFormatError(f"{path}: no target (expected a list of {{scene_id, im_id, ...}} targets of split "
                             f"'{split}', or --all-gt)")
    scenes = set(ds.scene_ids(split))
    images: dict[int, set[int]] = {}
    outside: list[tuple[int, int, int]] = []
    for index, target in enumerate(targets):
        scene_id, im_id = target["scene_id"], target["im_id"]
        if scene_id not in images:
            images[scene_id] = set(ds.scene_json(split, scene_id, "scene_gt")) if scene_id in scenes else set()
        if im_id not in images[scene_id]:
            outside.append((index, scene_id, im_id))
    if outside:
        index, scene_id, im_id = outside[0]
        where = (f"{ds.scene_source(split, scene_id, 'scene_gt')}" if scene_id in scenes
                 else f"split '{split}' (no scene folder {ds.scene_path(split, scene_id)})")
        raise BopFormatError(f"{path}: target {index} (scene {scene_id}, image {im_id}) is not an image of {where}; "
                             f"{len(outside)} of {len(targets)} target(s) lie outside the split (expected the "
                             f"targets of split '{split}')")
    return target_images(targets)


def _image_file_name(ds: BopDataset, split: str, scene_id: int, im_id: int) -> str:
    """calc_gt_coco.py's ``file_name``: the image path relative to the scene folder, through the
    toolkit's ``rgb_tpath`` (classic datasets: ``rgb/`` even for gray ones) or the evaluation stream's
    ``{modality}_{sensor}_tpath``; extensions from the registry (JPG for PBR splits and HANDAL)."""
    _, split_type = ds.split_and_type(split)
    stream = ds.eval_stream(split, scene_id)
    modality = "rgb" if stream is None else stream[1]
    ext = ds.entry.image_ext(modality, split_type, None if stream is None else stream[0])
    return f"{ds.image_folder(split, scene_id, modality)}/{im_id:06d}{ext}"


def _info(ds: BopDataset, split: str) -> dict[str, Any]:
    now = datetime.datetime.now(datetime.timezone.utc)
    return {
        "description": f"{ds.name}_{split}",
        "url": "https://github.com/thodan/bop_toolkit",
        "version": "0.1.0",
        "year": now.year,
        "contributor": "",
        "date_created": now.isoformat(" "),
    }


def gt_coco_path(ds: BopDataset, split: str, scene_id: int, bbox_type: str = "amodal") -> Path:
    """``<split>/<scene>/scene_gt_coco.json`` (``scene_gt_coco_modal.json`` for modal boxes; with the
    evaluation stream's suffix in multi-sensor datasets, ``scene_gt_coco_modal_photoneo.json``)."""
    path = ds.scene_file(split, scene_id, "scene_gt_coco")
    if bbox_type == "modal":  # calc_gt_coco.py: replace("scene_gt_coco", "scene_gt_coco_modal") on the path
        path = path.with_name(path.name.replace("scene_gt_coco", "scene_gt_coco_modal"))
    return path


def gt_coco_record_path(path: Path) -> Path:
    """The record of inputs beside a ``scene_gt_coco*.json``: ``scene_gt_coco.json.inputs``."""
    return path.with_name(path.name + RECORD_SUFFIX)


def gt_coco_inputs(ds: BopDataset, split: str, scene_id: int, bbox_type: str = "amodal") -> dict[str, str]:
    """{input: SHA-256} of everything a scene's COCO GT is derived from: the scene's ``scene_gt.json``,
    ``scene_gt_info.json``, the ``mask_visib/`` files and (amodal boxes) the ``mask/`` files, each with
    the evaluation stream's suffix (name + content of every file, or its absence), and ``dataset``: the
    object ids (categories), the image size, the image file names, the box type and the format version."""
    suffix = ds.annotation_suffix(split, scene_id)
    out: dict[str, str] = {}
    for part in ("scene_gt", "scene_gt_info", "mask_visib", *(("mask",) if bbox_type == "amodal" else ())):
        digest = hashlib.sha256()
        ds.digest_scene(digest, split, scene_id, (part,))
        out[f"{part}{suffix}.json" if part.startswith("scene_") else f"{part}{suffix}/"] = digest.hexdigest()
    facts = {"version": RECORD_VERSION, "dataset": ds.name, "categories": [int(o) for o in ds.params.obj_ids],
             "image_size": [int(v) for v in ds.image_size(split, scene_id)], "bbox_type": bbox_type,
             "file_name": _image_file_name(ds, split, scene_id, 0)}
    out["dataset"] = hashlib.sha256(json.dumps(facts, sort_keys=True).encode()).hexdigest()
    return out


def gt_coco_command(ds: BopDataset, split: str, bbox_type: str = "amodal",
                    targets_filename: str = DEFAULT_TARGETS) -> str:
    """The ``hipose-bop gt-coco`` command line that rewrites a split's files (with their records)."""
    command = f"hipose-bop gt-coco --datasets-root {ds.root} --dataset {ds.name} --split {split}"
    if bbox_type == "modal":
        command += " --bbox-type modal"
    if targets_filename != DEFAULT_TARGETS:
        command += f" --targets {targets_filename}"
    return command


@dataclass(frozen=True)
class GtCocoState:
    """What :func:`gt_coco_state` found: ``state`` is ``current``, ``stale`` (``reason`` says why),
    ``unrecorded`` (a file without a record: the BOP toolkit's) or ``missing``."""

    path: Path
    state: str
    reason: str = ""


def gt_coco_state(ds: BopDataset, split: str, scene_id: int, bbox_type: str = "amodal") -> GtCocoState:
    """Whether a scene's ``scene_gt_coco[_modal].json`` is what :func:`write_gt_coco` would write now,
    according to its record of inputs (the module docstring says what is compared)."""
    path = gt_coco_path(ds, split, scene_id, bbox_type)
    if not path.is_file():
        return GtCocoState(path, "missing")
    record_path = gt_coco_record_path(path)
    if not record_path.is_file():
        return GtCocoState(path, "unrecorded")
    try:
        record = load_json(record_path)
    except BopFormatError as error:
        return GtCocoState(path, "stale", f"its record cannot be read ({error})")
    if not isinstance(record, dict) or not isinstance(record.get("inputs"), dict):
        return GtCocoState(path, "stale", f"its record {record_path.name} is not a record of inputs")
    if record.get("version") != RECORD_VERSION:
        return GtCocoState(path, "stale", f"written by another version of gt-coco (record version "
                                          f"{record.get('version')!r}, now {RECORD_VERSION})")
    if record.get("file_sha256") != file_sha256(path):
        return GtCocoState(path, "stale", "the file is not the one its record describes (edited since gt-coco "
                                          "wrote it, or a write cut short)")
    now = gt_coco_inputs(ds, split, scene_id, bbox_type)
    then = record["inputs"]
    differ = [name for name in sorted(set(now) | set(then)) if now.get(name) != then.get(name)]
    if differ:
        return GtCocoState(path, "stale", f"{', '.join(differ)} changed since gt-coco wrote it")
    return GtCocoState(path, "current")


def _write_record(ds: BopDataset, path: Path, opts: GtCocoOptions, inputs: dict[str, str]) -> None:
    targets = None
    if not opts.use_all_gt:
        targets = {"file": opts.targets_filename, "sha256": file_sha256(ds.targets_path(opts.targets_filename))}
    save_json_atomic(gt_coco_record_path(path), {
        "written_by": "hipose-bop gt-coco", "version": RECORD_VERSION, "file": path.name,
        "file_sha256": file_sha256(path), "bbox_type": opts.bbox_type, "targets": targets,
        "inputs": inputs,
    })


def scene_gt_coco(
    ds: BopDataset,
    split: str,
    scene_id: int,
    images: Mapping[int, Any] | None,
    bbox_type: str = "amodal",
) -> dict[str, Any]:
    """The COCO dict of one scene (``calc_gt_coco.py``'s ``coco_scene_output``).

    images: image ids to keep (the targets of this scene), or None for every image with GT.
    """
    scene_dir = ds.scene_path(split, scene_id)
    scene_gt = ds.scene_json(split, scene_id, "scene_gt")
    gt_info_path = ds.scene_file(split, scene_id, "scene_gt_info")
    scene_gt_info = ds.scene_json(split, scene_id, "scene_gt_info")
    width, height = (int(v) for v in ds.image_size(split, scene_id))
    out: dict[str, Any] = {
        "info": _info(ds, split),
        "licenses": [],
        "categories": [{"id": int(o), "name": str(o), "supercategory": ds.name} for o in ds.params.obj_ids],
        "images": [],
        "annotations": [],
    }
    annotation_id = 1
    for im_id, instances in scene_gt.items():
        if images is not None and im_id not in images:
            continue
        out["images"].append({
            "id": int(im_id),
            "file_name": _image_file_name(ds, split, scene_id, im_id),
            "width": width,
            "height": height,
            "date_captured": datetime.datetime.now(datetime.timezone.utc).replace(tzinfo=None).isoformat(" "),
            "license": 1,
            "coco_url": "",
            "flickr_url": "",
        })
        if im_id not in scene_gt_info:
            raise BopFormatError(f"{gt_info_path}: no entry for image id {im_id} (key '{im_id}')")
        infos = scene_gt_info[im_id]
        if not isinstance(instances, list) or not isinstance(infos, list) or len(infos) < len(instances):
            raise BopFormatError(f"{gt_info_path}: image {im_id} must list one record per GT instance of scene_gt.json")
        for gt_idx, instance in enumerate(instances):
            info = infos[gt_idx]
            if (not isinstance(instance, dict) or not isinstance(info, dict) or "obj_id" not in instance
                    or "visib_fract" not in info):
                raise BopFormatError(
                    f"{scene_dir}: image {im_id} instance {gt_idx}: expected 'obj_id' in scene_gt.json "
                    "and 'visib_fract' in scene_gt_info.json")
            obj_id, visib_fract = instance["obj_id"], info["visib_fract"]
            if not isinstance(obj_id, int) or isinstance(obj_id, bool) or obj_id < 0:
                raise BopFormatError(f"{ds.scene_source(split, scene_id, 'scene_gt')}: key '{im_id}/{gt_idx}/obj_id' "
                                     f"must be a non-negative integer; got {obj_id!r}")
            if not isinstance(visib_fract, (int, float)) or isinstance(visib_fract, bool) \
                    or not np.isfinite(visib_fract):
                raise BopFormatError(f"{gt_info_path}: key '{im_id}/{gt_idx}/visib_fract' must be a finite number; "
                                     f"got {visib_fract!r}")
            visib_mask = ds.mask(split, scene_id, im_id, gt_idx, visible=True)
            if not visib_mask.any():
                continue
            if bbox_type == "amodal":
                full_mask = ds.mask(split, scene_id, im_id, gt_idx, visible=False)
                if not full_mask.any():
                    continue
                bbox = bbox_from_binary_mask(full_mask)
            else:
                bbox = bbox_from_binary_mask(visib_mask)
            out["annotations"].append({
                "id": annotation_id,
                "image_id": int(im_id),
                "category_id": int(obj_id),
                "iscrowd": 0,
                "area": int(visib_mask.sum()),
                "bbox": bbox,
                "segmentation": binary_mask_to_rle(visib_mask),
                "width": int(visib_mask.shape[1]),
                "height": int(visib_mask.shape[0]),
                "ignore": bool(float(visib_fract) < IGNORE_VISIB_FRACT),
            })
            annotation_id += 1
    return out


@renamed_keywords(dataset_root="datasets_root")
def write_gt_coco(
    datasets_root: str | os.PathLike[str],
    dataset: str,
    split: str = "test",
    options: GtCocoOptions | None = None,
    scene_ids: Iterable[int] | None = None,
) -> list[Path]:
    """Write ``scene_gt_coco[_modal].json`` for every scene of the split (atomic, toolkit layout), each
    with its record of inputs ``<file>.inputs`` (written after the file; a kill in between leaves a record
    that does not describe the file, which :func:`gt_coco_state` reports as stale).

    scene_ids: scenes to write (default: every scene folder of the split). Returns the written paths.
    The targets are checked before anything is written (:func:`load_split_targets`); a scene without
    targets gets a file with no image, as the toolkit writes it.
    """
    opts = options or GtCocoOptions()
    ds = BopDataset(datasets_root, dataset)
    ds.require_scenewise(split, "scene_gt_coco")
    per_scene = None if opts.use_all_gt else load_split_targets(ds, split, opts.targets_filename)
    scenes = [int(s) for s in (ds.scene_ids(split) if scene_ids is None else scene_ids)]
    if per_scene is not None and scenes and not any(per_scene.get(s) for s in scenes):
        raise BopFormatError(f"{ds.targets_path(opts.targets_filename)}: no target in scene(s) {scenes} of split "
                             f"'{split}': every file would have no image (expected targets of these scenes, or "
                             "--all-gt)")
    written = []
    for scene_id in scenes:
        images = None if per_scene is None else per_scene.get(scene_id, {})
        # Inputs digested before they are read: an input that changes meanwhile makes the record stale.
        inputs = gt_coco_inputs(ds, split, scene_id, opts.bbox_type)
        content = scene_gt_coco(ds, split, scene_id, images, opts.bbox_type)
        path = gt_coco_path(ds, split, scene_id, opts.bbox_type)
        save_json_atomic(path, content)
        _write_record(ds, path, opts, inputs)
        written.append(path)
    return written
