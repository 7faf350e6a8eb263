"""``validate-dataset``: read any BOP dataset folder back through :class:`BopDataset` and list its problems.

The checks follow the BOP format (docs/bop_rules.md; bop_toolkit ``docs/bop_datasets_format.md``)
and hold for every dataset, real or generated:

- models: ``models_eval/`` and/or ``models/`` exist, their ``models_info.json`` parses (diameter > 0,
  min/size, symmetries), both list the same objects, and every listed object has a PLY that loads;
- splits: every split folder (a folder holding numbered scene folders) has, per scene,
  ``scene_camera.json``, ``scene_gt.json`` and ``scene_gt_info.json`` whose image ids agree and whose
  per-image GT and GT-info lists have the same length; every GT ``obj_id`` has a model;
- images: every image has an rgb (or gray, 8-bit) and a depth image (16-bit, with the record's
  ``depth_scale``) of the camera's size (the registry's, or ``camera.json``'s), and per GT instance a
  ``mask/`` and a ``mask_visib/`` PNG of that size; the visible mask has ``px_count_visib`` pixels,
  lies inside the full mask, and the full mask (cut by the image border) has at most ``px_count_all``;
- ``test_targets_bop19.json`` (when present): every target names an image of the test split and an
  object with a model, and asks for no more instances than that image's GT has.

A generator's own stricter checks (the synthetic demo's exact GT-info re-rendering, its model
construction rules) live with the generator: :func:`hipose_bop.synth.validate.validate_demo_dataset`.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from hipose_bop.data.bop import BopDataset, ImageSizeError, load_mesh_geometry
from hipose_bop.data.io import BopFormatError
from hipose_bop.data.stores import detect_layout

__all__ = ["dataset_location", "split_names", "validate_bop_dataset"]

_SCENE_STEMS = ("scene_camera", "scene_gt", "scene_gt_info")


def dataset_location(root: str | Path, name: str) -> tuple[Path, str]:
    """(datasets root, dataset name) for ``root`` given as the datasets root holding ``name/`` or as
    the dataset folder itself (recognised by its ``models_eval/`` or ``models/`` info file)."""
    root = Path(root)
    is_dataset = any((root / sub / "models_info.json").is_file() for sub in ("models_eval", "models"))
    if is_dataset and not (root / name).is_dir():
        return root.parent, root.name
    return root, name


def _is_scene_folder(path: Path) -> bool:
    # scene_camera.json, or a sensor's / stream's scene_camera_photoneo.json (BOP-Industrial, HOT3D)
    return path.is_dir() and path.name.isdigit() and (
        any(any(path.glob(f"{stem}*.json")) for stem in _SCENE_STEMS)
        or any((path / d).is_dir() for d in ("rgb", "gray", "depth")))


def split_names(dataset: BopDataset) -> list[str]:
    """Folders of the dataset that hold numbered scene folders with scene files or images
    (``train_pbr``, ``test``, ...), sorted; folders of other numbered files (the training code labels
    ``<split>_GT/<scene>/``) are not splits."""
    return sorted(p.name for p in dataset.path.iterdir()
                  if p.is_dir() and (any(_is_scene_folder(s) for s in p.iterdir()) or _is_keyed_split(p)))


def _is_keyed_split(path: Path) -> bool:
    """An imagewise or webdataset split folder (``KEY.camera.json`` files, ``shard-*.tar``)."""
    try:
        return detect_layout(path) in ("imagewise", "webdataset")
    except BopFormatError:
        return False


def _check_models(ds: BopDataset) -> tuple[list[str], set[int]]:
    """Problems of models/ and models_eval/, and the object ids that have a model."""
    problems: list[str] = []
    listed: dict[str, set[int]] = {}
    for kind in ("eval", "full"):
        folder = ds.models_dir(kind)
        if not folder.is_dir():
            continue
        try:
            info = ds.models_info(kind)
        except (ValueError, OSError) as error:
            problems.append(f"{folder.name}: {error}")
            continue
        listed[kind] = set(info)
        for obj_id in info:
            try:
                # Vertices and faces (the geometry reader falls back to the full reader for any file
                # it does not read directly, so a broken file is reported with the reader's message).
                load_mesh_geometry(ds.model_path(obj_id, kind))
            except (ValueError, OSError) as error:
                problems.append(f"obj {obj_id} ({folder.name}): {error}")
                listed[kind].discard(obj_id)
    if not listed and not problems:
        problems.append(f"{ds.path}: no models_eval/ or models/ folder with a models_info.json")
    if len(listed) == 2 and listed["eval"] != listed["full"]:
        problems.append(f"{ds.models_dir('full').name}/ and models_eval/ list different objects: "
                        f"{sorted(listed['full'])} vs {sorted(listed['eval'])}")
    return problems, set().union(*listed.values()) if listed else set()


def _check_image(ds: BopDataset, split: str, scene_id: int, im_id: int, model_ids: set[int],
                 present: set[str]) -> list[str]:
    """Problems of one image; ``present``: the scene JSON files that exist (GT and GT-info checks are
    skipped when their file is missing, which the scene check already reported)."""
    where = f"{split}/{scene_id:06d}/{im_id:06d}"
    problems = []
    try:
        cam = ds.camera(split, scene_id, im_id)
        shape = (cam.height, cam.width)
        # The readers refuse an image of another size than the camera's (ImageSizeError, naming the file);
        # both images are read so that the line gives both shapes.
        wrong: list[ImageSizeError] = []
        rgb_shape = _shape_or_size_error(lambda: ds.rgb(split, scene_id, im_id), wrong)
        depth_shape = (_shape_or_size_error(lambda: ds.depth_mm(split, scene_id, im_id), wrong)
                       if ds.has_depth(split, scene_id) else None)
    except (ValueError, OSError) as error:
        return [f"{where}: {error}"]
    if wrong or rgb_shape[:2] != shape or (depth_shape is not None and depth_shape != shape):
        # (without a reader's error: a dataset whose image size is guessed, no camera.json)
        problems.append(f"{where}: rgb {rgb_shape} / depth {depth_shape} do not match camera {shape}"
                        + "".join(f": {e}" if i == 0 else f"; {e}" for i, e in enumerate(wrong)))
    if "scene_gt" not in present:
        return problems
    try:
        gts = ds.gt(split, scene_id, im_id)
    except (ValueError, OSError) as error:
        return problems + [f"{where}: {error}"]
    problems += [f"{where} gt {k}: obj_id {gt.obj_id} has no model" for k, gt in enumerate(gts)
                 if gt.obj_id not in model_ids]
    if "scene_gt_info" not in present:
        return problems
    try:
        infos = ds.gt_info(split, scene_id, im_id)
        masks = [ds.mask(split, scene_id, im_id, k) for k in range(len(gts))]
        masks_visib = [ds.mask(split, scene_id, im_id, k, visible=True) for k in range(len(gts))]
    except (ValueError, OSError) as error:
        return problems + [f"{where}: {error}"]
    if len(infos) != len(gts):
        return problems + [f"{where}: {len(gts)} GT instances but {len(infos)} GT-info records"]
    for k, (info, m, mv) in enumerate(zip(infos, masks, masks_visib)):
        if m.shape != shape or mv.shape != shape:  # a dataset whose image size is guessed (no camera.json)
            problems.append(f"{where} gt {k}: masks {m.shape} / {mv.shape} do not match camera {shape}")
            continue
        if int(mv.sum()) != info.px_count_visib or not np.all(m[mv]):
            problems.append(f"{where} gt {k}: mask_visib disagrees with px_count_visib / mask")
        if int(m.sum()) > info.px_count_all:
            problems.append(f"{where} gt {k}: mask has more pixels than px_count_all")
    return problems


def _shape_or_size_error(read: Callable[[], NDArray[Any]], wrong: list[ImageSizeError]) -> tuple[int, ...]:
    """The shape of what ``read`` reads, or, when the reader refuses its size, the shape it refused (the
    error is added to ``wrong``); every other error propagates."""
    try:
        return tuple(read().shape)
    except ImageSizeError as error:
        wrong.append(error)
        return error.shape


def _check_scene_files(ds: BopDataset, split: str, scene_id: int) -> tuple[list[str], set[str]]:
    """Problems of the three scene JSON files of the evaluation stream (missing, unreadable, image ids
    that disagree) and the stems of those that could be read."""
    keys: dict[str, set[int]] = {}
    problems = []
    try:
        paths = {stem: ds.scene_source(split, scene_id, stem) for stem in _SCENE_STEMS}
    except (ValueError, OSError) as error:  # a scene the registry places in no evaluation stream
        return [str(error)], set()
    for stem in paths:
        try:
            keys[stem] = set(ds.scene_json(split, scene_id, stem))
        except (ValueError, OSError) as error:
            problems.append(str(error))  # names the file
            continue
    ref = keys.get("scene_camera")
    for stem, ids in keys.items():
        if ref is not None and ids != ref:
            diff = sorted(ids ^ ref)[:5]
            camera_name = paths["scene_camera"].rsplit("/", 1)[-1]
            problems.append(f"{paths[stem]}: lists other image ids than {camera_name} (first "
                            f"differences {diff})")
    return problems, set(keys)


def _check_targets(ds: BopDataset, gt_counts: dict[tuple[int, int], Counter[int]], model_ids: set[int]) -> list[str]:
    path = ds.targets_path("test_targets_bop19.json")
    if not path.is_file():
        return []
    try:
        targets = ds.targets_bop19()
    except (ValueError, OSError) as error:
        return [f"test_targets_bop19.json: {error}"]
    problems = []
    for target in targets:
        key = (target.scene_id, target.im_id)
        name = f"test_targets_bop19.json: target scene {target.scene_id} image {target.im_id} obj {target.obj_id}"
        if key not in gt_counts:
            problems.append(f"{name}: no such image in {ds.params.test_split}/")
        elif target.obj_id not in model_ids:
            problems.append(f"{name}: the object has no model")
        elif target.inst_count > gt_counts[key][target.obj_id]:
            problems.append(f"{name}: inst_count {target.inst_count} > {gt_counts[key][target.obj_id]} GT instances")
    return problems


def validate_bop_dataset(root: str | Path, name: str, *, splits: list[str] | None = None,
                         progress: bool = False) -> list[str]:
    """Every problem of the BOP dataset ``root/name`` (or ``root`` as the dataset folder itself), in
    the order found; empty when the dataset is valid. ``splits``: the split folders to check
    (default: every folder holding scenes). Each problem is one line naming the file or the
    ``split/scene/image [gt k]`` it concerns. The checks are listed in the module docstring."""
    root, name = dataset_location(root, name)
    try:
        ds = BopDataset(root, name)
    except (ValueError, OSError) as error:
        return [f"cannot open the dataset: {error}"]
    problems, model_ids = _check_models(ds)
    splits = split_names(ds) if splits is None else splits
    if not splits:
        problems.append(f"{ds.path}: no split folder with numbered scene folders")
    test_counts: dict[tuple[int, int], Counter[int]] = {}
    for split in splits:
        if not ds.split_path(split).is_dir():
            problems.append(f"split {split}: folder {ds.split_path(split)} not found")
            continue
        for scene_id in ds.scene_ids(split):
            scene_problems, present = _check_scene_files(ds, split, scene_id)
            problems += scene_problems
            if "scene_camera" not in present:
                continue  # the images of the scene are listed there
            for im_id in tqdm(ds.image_ids(split, scene_id), desc=f"validate {split}/{scene_id:06d}",
                              disable=not progress):
                problems += _check_image(ds, split, scene_id, im_id, model_ids, present)
                if split == ds.params.test_split and "scene_gt" in present:
                    try:
                        test_counts[(scene_id, im_id)] = Counter(g.obj_id for g in ds.gt(split, scene_id, im_id))
                    except (ValueError, OSError):
                        pass  # reported by _check_image
    if ds.params.test_split in splits:
        problems += _check_targets(ds, test_counts, model_ids)
    return problems
