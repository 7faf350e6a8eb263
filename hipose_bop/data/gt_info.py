"""BOP GT visibility: ``scene_gt_info.json``, ``mask/`` and ``mask_visib/`` exactly as bop_toolkit.

Follows ``scripts/calc_gt_info.py`` and ``scripts/calc_gt_masks.py`` (docs/bop_rules.md §5.4, §8):

- each GT object is rendered *alone* on a 3W x 3H canvas with the principal point shifted by (W, H), so
  ``px_count_all`` and ``bbox_obj`` include the parts truncated by the image border;
- the W x H centre crop is the full mask; depth images are turned into distance images with integer
  pixel coordinates (``misc.depth_im_to_dist_im_fast``) and the visible mask is
  ``estimate_visib_mask_gt`` in ``bop19`` mode (missing sensor depth counts as visible), delta 15 mm by
  default (BOP uses 5 mm for ITODD and PBR images); both live in :mod:`hipose_bop.visibility`, which VSD
  uses too, and are re-exported here;
- boxes are ``misc.calc_2d_bbox``: [x_min, y_min, x_max - x_min, y_max - y_min] (no +1, not clipped),
  and both boxes are [-1, -1, -1, -1] when no pixel is visible;
- ``visib_fract = px_count_visib / px_count_all`` (0 when the object has no pixel at all).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from tqdm import tqdm

from hipose_bop.atomic import move_into_place, swap_in_folder
from hipose_bop.data.bop import BopDataset, GtInfo, GtInstance
from hipose_bop.data.io import BopFormatError, atomic_write, save_json_atomic, save_png_atomic
from hipose_bop.visibility import VISIB_MODES, depth_to_dist_mm, estimate_visib_mask_gt

if TYPE_CHECKING:  # the renderer is imported lazily: creating a GL context is only needed to compute
    from hipose_bop.render import Renderer

__all__ = [
    "VISIB_MODES",
    "GtInfoResult",
    "depth_to_dist_mm",
    "estimate_visib_mask_gt",
    "calc_2d_bbox",
    "mask_to_bbox",
    "compute_gt_info_for_image",
    "compute_gt_info_for_split",
]

_NO_BOX = (-1, -1, -1, -1)


@dataclass(frozen=True)
class GtInfoResult:
    """GT-info of one instance plus its masks (H, W) bool: ``mask`` = full silhouette cropped to the image,
    ``mask_visib`` = visible part."""

    gt_idx: int
    obj_id: int
    info: GtInfo
    mask: NDArray[np.bool_]
    mask_visib: NDArray[np.bool_]


def calc_2d_bbox(xs: ArrayLike, ys: ArrayLike) -> tuple[int, int, int, int]:
    """[x, y, w, h] of pixel coordinates xs, ys (N,) as bop_toolkit ``misc.calc_2d_bbox`` (clip=False):
    w = x_max - x_min, h = y_max - y_min (no +1)."""
    xs = np.asarray(xs)
    ys = np.asarray(ys)
    if xs.shape != ys.shape or xs.ndim != 1 or xs.size == 0:
        raise ValueError(f"calc_2d_bbox: xs and ys must be non-empty (N,) arrays; got {xs.shape}, {ys.shape}")
    x0, y0 = int(xs.min()), int(ys.min())
    return x0, y0, int(xs.max()) - x0, int(ys.max()) - y0


def mask_to_bbox(mask: ArrayLike, offset_xy: tuple[int, int] = (0, 0)) -> tuple[int, int, int, int]:
    """BOP box of a boolean mask (H, W) with pixel coordinates shifted by -offset_xy; [-1]*4 if empty."""
    ys, xs = np.nonzero(np.asarray(mask))
    if xs.size == 0:
        return _NO_BOX
    return calc_2d_bbox(xs - offset_xy[0], ys - offset_xy[1])


def _silhouette_inside_image(
    corners_mm: NDArray[np.float64], R: ArrayLike, t_mm: ArrayLike, K: NDArray[np.float64], width: int, height: int
) -> bool:
    """True when the projected 3D bbox (which contains the silhouette) lies within [0, W] x [0, H]: then
    no pixel centre outside the image can be covered and the W x H render equals the 3W x 3H crop."""
    pts = np.asarray(corners_mm) @ np.asarray(R, dtype=np.float64).T + np.asarray(t_mm, dtype=np.float64)
    if np.any(pts[:, 2] <= 0):
        return False
    uv = pts @ K.T
    u, v = uv[:, 0] / uv[:, 2], uv[:, 1] / uv[:, 2]
    return bool(u.min() >= 0 and v.min() >= 0 and u.max() <= width and v.max() <= height)


def _validate_image_inputs(
    K: ArrayLike, depth_mm: ArrayLike, im_size: tuple[int, int], delta_mm: float
) -> tuple[NDArray[np.float64], NDArray[Any], int, int]:
    """(K (3, 3) float64, depth (H, W), W, H) checked; ValueError naming the bad input."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ValueError(f"compute_gt_info_for_image: K must be a finite (3, 3) matrix; got {K.shape}")
    depth = np.asarray(depth_mm)
    if len(im_size) != 2:
        raise ValueError(f"compute_gt_info_for_image: im_size must be (W, H); got {im_size}")
    width, height = int(im_size[0]), int(im_size[1])
    if depth.shape != (height, width):
        raise ValueError(
            f"compute_gt_info_for_image: depth_mm must be (H, W) = ({height}, {width}) to match im_size; "
            f"got {depth.shape}"
        )
    if not delta_mm >= 0:
        raise ValueError(f"compute_gt_info_for_image: delta_mm must be >= 0; got {delta_mm}")
    return K, depth, width, height


def compute_gt_info_for_image(
    renderer: Renderer,
    models: Mapping[int, Any] | None,
    gt_instances: Sequence[GtInstance],
    K: ArrayLike,
    depth_mm: ArrayLike,
    im_size: tuple[int, int],
    delta_mm: float = 15.0,
    visib_mode: str = "bop19",
    large_canvas: str = "auto",
) -> list[GtInfoResult | None]:
    """GT-info and masks of every GT instance of one image, in ``gt_instances`` order.

    ``renderer`` is a :class:`hipose_bop.render.Renderer` (any default size: the 3W x 3H canvas is passed
    per call). ``models`` maps obj_id to a mesh record (``vertices_mm``, ``faces``) and is uploaded to
    the renderer when it does not hold that id yet; None uses only the objects already added.
    **Instances whose object has no model are skipped: their entry is None** (e.g. the real LM-O frame,
    which ships only the can). ``depth_mm`` (H, W) is the sensor depth in mm (float32 as BOP loads it,
    0 = missing) and ``im_size`` is (W, H).

    ``large_canvas="always"`` renders every object on the 3W x 3H canvas as bop_toolkit does. "auto"
    (default) renders at W x H when the projected 3D bounding box lies inside the image, so nothing can
    be truncated, and on the large canvas otherwise: 9x fewer pixels for most objects, the same masks
    and counts (the rendered depth differs only by float32 rounding, ~1e-3 mm).
    """
    K_cam, depth, width, height = _validate_image_inputs(K, depth_mm, im_size, delta_mm)
    if large_canvas not in ("auto", "always"):
        raise ValueError(
            f"compute_gt_info_for_image: large_canvas must be 'auto' or 'always'; got {large_canvas!r}"
        )
    models = {} if models is None else models
    K_large = K_cam.copy()
    K_large[0, 2] += width  # principal point shifted by (W, H) on the 3W x 3H canvas, as calc_gt_info.py
    K_large[1, 2] += height
    dist_test = depth_to_dist_mm(depth, K_cam)
    results: list[GtInfoResult | None] = []
    for gt_idx, gt in enumerate(gt_instances):
        if not renderer.has_object(gt.obj_id):
            if gt.obj_id not in models:
                results.append(None)
                continue
            renderer.add_mesh(gt.obj_id, models[gt.obj_id])
        corners = renderer.bbox_corners_mm(gt.obj_id)
        if large_canvas == "auto" and _silhouette_inside_image(corners, gt.R, gt.t_mm, K_cam, width, height):
            depth_gt = renderer.render_depth(gt.obj_id, gt.R, gt.t_mm, K_cam, im_size=(width, height))
            mask_large, offset = depth_gt > 0, (0, 0)
        else:
            depth_large = renderer.render_depth(
                gt.obj_id, gt.R, gt.t_mm, K_large, im_size=(3 * width, 3 * height)
            )
            depth_gt = depth_large[height : 2 * height, width : 2 * width]
            mask_large, offset = depth_large > 0, (width, height)
        dist_gt = depth_to_dist_mm(depth_gt, K_cam)
        mask_visib = estimate_visib_mask_gt(dist_test, dist_gt, delta_mm, visib_mode)
        mask = dist_gt > 0
        px_all = int(mask_large.sum())
        px_valid = int((dist_test[mask] > 0).sum())
        px_visib = int(mask_visib.sum())
        visible = px_visib > 0  # bop_toolkit leaves *both* boxes at -1 when nothing is visible
        info = GtInfo(
            bbox_obj=mask_to_bbox(mask_large, offset) if visible else _NO_BOX,
            bbox_visib=mask_to_bbox(mask_visib) if visible else _NO_BOX,
            px_count_all=px_all,
            px_count_valid=px_valid,
            px_count_visib=px_visib,
            visib_fract=px_visib / float(px_all) if px_all > 0 else 0.0,
        )
        results.append(GtInfoResult(gt_idx, int(gt.obj_id), info, mask, mask_visib))
    return results


def _model_kind(dataset: BopDataset, obj_ids: set[int], model_kind: str) -> str:
    if model_kind in ("full", "eval"):
        return model_kind
    if model_kind != "auto":
        raise ValueError(f"compute_gt_info_for_split: model_kind must be 'auto', 'full' or 'eval'; got {model_kind!r}")
    # bop_toolkit renders GT-info with the full models; fall back to models_eval when they are absent.
    return "full" if all(dataset.has_model(o, "full") for o in obj_ids) else "eval"


def compute_gt_info_for_split(
    dataset: BopDataset,
    split: str,
    scene_ids: Sequence[int] | None = None,
    delta_mm: float = 15.0,
    write_masks: bool = True,
    progress: bool = True,
    model_kind: str = "auto",
    renderer: Renderer | None = None,
    large_canvas: str = "auto",
) -> dict[int, dict[int, list[GtInfo]]]:
    """Compute and write ``scene_gt_info.json`` (and ``mask/``, ``mask_visib/`` PNGs, 0/255) for each
    scene of ``split`` (all scenes when ``scene_ids`` is None). The outputs of a scene are staged and
    swapped in whole after its last image, so a failure or a kill leaves the scene's old files
    untouched. The canvas is the camera's size; a depth PNG of another size, one that is not 16-bit and a
    ``scene_camera`` record without ``depth_scale`` are refused (:meth:`BopDataset.depth_mm`), before
    anything is written.
    Every GT object needs a model here (BopFormatError names the missing
    file); ``model_kind="auto"`` uses ``models/`` when complete, else ``models_eval/``.
    ``renderer`` (optional) is reused instead of creating one; ``large_canvas`` is passed to
    :func:`compute_gt_info_for_image`. Returns {scene_id: {im_id: [GtInfo, ...]}}.
    """
    from hipose_bop.render import Renderer  # lazy: the OpenGL/EGL stack loads only where something is rendered

    dataset.require_scenewise(split, "scene_gt_info")
    scenes = list(dataset.scene_ids(split)) if scene_ids is None else [int(s) for s in scene_ids]
    for scene_id in scenes:
        if not dataset.has_depth(split, scene_id):
            raise BopFormatError(f"{dataset.scene_path(split, scene_id)}: dataset {dataset.name} has no depth in this "
                                 "scene's evaluation stream, so its GT visibility cannot be computed (BOP ships it)")
    work = [(s, im) for s in scenes for im in dataset.image_ids(split, s)]
    gts = {key: dataset.gt(split, *key) for key in work}
    obj_ids = {g.obj_id for gt in gts.values() for g in gt}
    kind = _model_kind(dataset, obj_ids, model_kind)
    missing = sorted(o for o in obj_ids if not dataset.has_model(o, kind))
    if missing:
        raise BopFormatError(
            f"{dataset.models_dir(kind)}: no model for object ids {missing} (needed for scene_gt_info)"
        )
    models = {o: dataset.load_model(o, kind) for o in sorted(obj_ids)}
    own_renderer = renderer is None
    if renderer is None:
        width, height = dataset.params.im_size  # only the default size: every call passes its canvas
        renderer = Renderer(width, height)
    out: dict[int, dict[int, list[GtInfo]]] = {s: {} for s in scenes}
    bar = tqdm(total=len(work), desc=f"gt_info {dataset.name}/{split}", disable=not progress)
    try:
        for scene_id in scenes:
            suffix = dataset.annotation_suffix(split, scene_id)  # multi-sensor: scene_gt_info_photoneo.json
            with _SceneStage(dataset.scene_path(split, scene_id), write_masks, suffix) as stage:
                for im_id in dataset.image_ids(split, scene_id):
                    camera = dataset.camera(split, scene_id, im_id)
                    depth = dataset.depth_mm(split, scene_id, im_id)
                    size = (camera.width, camera.height)  # the canvas is the camera's, never the PNG's
                    if depth.shape != (camera.height, camera.width):
                        raise BopFormatError(
                            f"{dataset.depth_ref(split, scene_id, im_id).where}: depth image is {depth.shape[1]}x"
                            f"{depth.shape[0]}; expected the camera's {camera.width}x{camera.height}"
                        )
                    results = compute_gt_info_for_image(
                        renderer, models, gts[(scene_id, im_id)], camera.K, depth, size, delta_mm,
                        large_canvas=large_canvas,
                    )
                    out[scene_id][im_id] = [r.info for r in results if r is not None]
                    if write_masks:
                        for r in results:
                            assert r is not None  # every model was loaded above
                            for visible, mask in ((False, r.mask), (True, r.mask_visib)):
                                name = dataset.mask_path(split, scene_id, im_id, r.gt_idx, visible).name
                                save_png_atomic(stage.mask_dir(visible) / name, mask.astype(np.uint8) * 255)
                    bar.update(1)
                stage.commit({im: [i.to_json() for i in infos] for im, infos in out[scene_id].items()})
    finally:
        bar.close()
        if own_renderer:
            renderer.close()
    return out


_OUTPUTS = ("mask", "mask_visib")
_JOURNAL = ".gt_info.journal"  # holds the stage's tag, then the annotation suffix of its files


class _SceneStage:
    """Staged outputs of one scene: masks go to hidden ``.mask.stage<PID>`` / ``.mask_visib.stage<PID>``
    folders and the JSON to ``.scene_gt_info.json.stage<PID>``. :meth:`commit` writes a journal naming
    the stage, then renames the staged outputs over the old ones. The renames are replayed idempotently
    (:func:`_roll_forward`) if the commit is cut short, here or by the next run after a kill, so the
    scene ends either fully old or fully new. Leaving the block before the commit (an error, a kill)
    removes the stage and keeps the old files."""

    def __init__(self, scene_dir: Path, write_masks: bool, suffix: str = "") -> None:
        self.scene_dir = scene_dir
        self.write_masks = write_masks
        self.suffix = suffix
        self.tag = f"stage{os.getpid()}"
        self.dirs = {v: scene_dir / f".{'mask_visib' if v else 'mask'}.{self.tag}" for v in (False, True)}

    def mask_dir(self, visible: bool) -> Path:
        return self.dirs[visible]

    def __enter__(self) -> _SceneStage:
        _recover(self.scene_dir)
        for d in self.dirs.values():
            shutil.rmtree(d, ignore_errors=True)
            if self.write_masks:
                d.mkdir(parents=True)
        return self

    def commit(self, records: dict[int, Any]) -> None:
        save_json_atomic(self.scene_dir / f".scene_gt_info.json.{self.tag}", records)
        with atomic_write(self.scene_dir / _JOURNAL) as handle:  # from here on, the new outputs win
            handle.write(self.tag + ("\n" + self.suffix if self.suffix else ""))
        _roll_forward(self.scene_dir, self.tag, self.suffix)

    def __exit__(self, *exc: object) -> None:
        if (self.scene_dir / _JOURNAL).is_file():
            _roll_forward(self.scene_dir, self.tag, self.suffix)  # a commit cut short by an exception: finish it
        for d in self.dirs.values():
            shutil.rmtree(d, ignore_errors=True)
        (self.scene_dir / f".scene_gt_info.json.{self.tag}").unlink(missing_ok=True)


def _roll_forward(scene_dir: Path, tag: str, suffix: str = "") -> None:
    """Move the outputs staged under ``tag`` into place (``mask{suffix}/``, ``mask_visib{suffix}/``,
    ``scene_gt_info{suffix}.json``); safe to repeat after a crash at any point."""
    for name in _OUTPUTS:
        staged = scene_dir / f".{name}.{tag}"
        if staged.is_dir():  # the old folder goes aside, the stage in, the old one away
            swap_in_folder(staged, scene_dir / f"{name}{suffix}", aside=scene_dir / f".{name}.old-{tag}")
    staged_json = scene_dir / f".scene_gt_info.json.{tag}"
    if staged_json.is_file():
        move_into_place(staged_json, scene_dir / f"scene_gt_info{suffix}.json")
    for name in _OUTPUTS:  # an aside left by a crash between the two renames of a swap
        shutil.rmtree(scene_dir / f".{name}.old-{tag}", ignore_errors=True)
    (scene_dir / _JOURNAL).unlink(missing_ok=True)


def _recover(scene_dir: Path) -> None:
    """Finish a commit that a killed run left journaled, then drop stages that never reached a commit."""
    journal = scene_dir / _JOURNAL
    if journal.is_file():
        tag, _, suffix = journal.read_text().strip().partition("\n")
        _roll_forward(scene_dir, tag, suffix)
    for leftover in scene_dir.glob(".*.stage*"):
        if leftover.is_dir():
            shutil.rmtree(leftover, ignore_errors=True)
        else:
            leftover.unlink(missing_ok=True)
