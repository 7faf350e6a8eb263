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
"""

from __future__ import annotations

import datetime
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipose_bop.data.bop import BopDataset
from hipose_bop.data.io import BopFormatError, load_json, save_json_atomic

__all__ = [
    "IGNORE_VISIB_FRACT",
    "GtCocoOptions",
    "binary_mask_to_rle",
    "bbox_from_binary_mask",
    "target_images",
    "scene_gt_coco",
    "gt_coco_path",
    "write_gt_coco",
]

IGNORE_VISIB_FRACT = 0.1  # calc_gt_coco.py: "Add ignore flag for objects smaller than 10% visible"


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
    path = ds.path / filename
    data = load_json(path)
    if not isinstance(data, list):
        raise BopFormatError(f"{path}: expected a list of {{scene_id, im_id, ...}} targets")
    for index, record in enumerate(data):
        if not isinstance(record, dict) or "scene_id" not in record or "im_id" not in record:
            raise BopFormatError(f"{path}: target {index}: expected a dict with 'scene_id' and 'im_id'")
    return data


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
            if not isinstance(instance, dict) or "obj_id" not in instance or "visib_fract" not in infos[gt_idx]:
                raise BopFormatError(
                    f"{scene_dir}: image {im_id} instance {gt_idx}: expected 'obj_id' in scene_gt.json "
                    "and 'visib_fract' in scene_gt_info.json")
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
                "category_id": int(instance["obj_id"]),
                "iscrowd": 0,
                "area": int(visib_mask.sum()),
                "bbox": bbox,
                "segmentation": binary_mask_to_rle(visib_mask),
                "width": int(visib_mask.shape[1]),
                "height": int(visib_mask.shape[0]),
                "ignore": bool(float(infos[gt_idx]["visib_fract"]) < IGNORE_VISIB_FRACT),
            })
            annotation_id += 1
    return out


def write_gt_coco(
    dataset_root: str | os.PathLike[str],
    dataset: str,
    split: str = "test",
    options: GtCocoOptions | None = None,
    scene_ids: Iterable[int] | None = None,
) -> list[Path]:
    """Write ``scene_gt_coco[_modal].json`` for every scene of the split (atomic, toolkit layout).

    scene_ids: scenes to write (default: every scene folder of the split). Returns the written paths.
    """
    opts = options or GtCocoOptions()
    ds = BopDataset(dataset_root, dataset)
    ds.require_scenewise(split, "scene_gt_coco")
    per_scene = None if opts.use_all_gt else target_images(_load_targets(ds, opts.targets_filename))
    written = []
    for scene_id in (ds.scene_ids(split) if scene_ids is None else scene_ids):
        images = None if per_scene is None else per_scene.get(int(scene_id), {})
        content = scene_gt_coco(ds, split, int(scene_id), images, opts.bbox_type)
        path = gt_coco_path(ds, split, int(scene_id), opts.bbox_type)
        save_json_atomic(path, content)
        written.append(path)
    return written
