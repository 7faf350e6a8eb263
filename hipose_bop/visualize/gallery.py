"""Per-image pictures of pose estimates and the HTML gallery that shows them.

Correctness (BOP'19 thresholds, ``Bop19Config``): an estimate is correct under MSSD when
MSSD / diameter < the middle MSSD threshold and under MSPD when MSPD * 640 / W < the middle MSPD
threshold; "middle" is the lower median of the grid, ``ths[(n - 1) // 2]``, i.e. 0.25 (of the
diameter) and 25 px for the BOP'19 grids 0.05..0.5 and 5..50 px. Each estimate is compared with the GT
instance of its object that has the lowest MSSD in the error tables (the same rows the evaluation
scores); an estimate whose object has no GT in the image is drawn too, wrong under both, its errors
n/a (infinite; ``null`` in the JSON, "no GT" in the gallery) and counted.

Each picture is three panels side by side, each W x H: the RGB image with the GT silhouettes'
contours (cyan), the RGB image with the estimates' contours coloured by correctness (green: both,
yellow: MSSD only, magenta: MSPD only, red: neither), and the depth of the rendered estimates minus
the sensor depth (blue: estimate in front, red: behind, clipped at +-depth_range_mm; grey where no
estimate is rendered, dark where the sensor has no depth). Contours are the inner band of the
silhouette rendered alone (not occluded), drawn with exact colours (no blending).

The whole output folder (``index.html``, ``images/``, ``errors/``) is built in a stage folder beside
it and swapped in whole (:func:`hipose_bop.atomic.atomic_folder`): a run that fails part-way leaves
the previous gallery as it was, complete. Because the folder is replaced, an output folder that
holds anything but a gallery is refused.
"""

from __future__ import annotations

import glob
import html
import json
import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from matplotlib import colormaps
from numpy.typing import NDArray
from scipy import ndimage

from hipose_bop.atomic import atomic_folder, remove_stale_temps
from hipose_bop.data import BopDataset, atomic_write
from hipose_bop.data.io import save_png_atomic
from hipose_bop.deprecation import renamed_keywords
from hipose_bop.eval.bop19 import Bop19Config, compute_error_tables
from hipose_bop.eval.error_tables import ErrorTables
from hipose_bop.eval.error_types import mspd_scale
from hipose_bop.results import PoseEstimate, load_bop19_csv, parse_result_filename

__all__ = [
    "COLORS",
    "EstimateView",
    "ImageView",
    "VisualizeConfig",
    "contour_mask",
    "estimate_views",
    "render_image_panels",
    "visualize_results",
]

COLORS: dict[str, tuple[int, int, int]] = {
    "gt": (0, 200, 255),
    "both": (0, 255, 0),
    "mssd": (255, 255, 0),
    "mspd": (255, 0, 255),
    "none": (255, 0, 0),
}


def _middle(ths: Sequence[float]) -> float:
    return float(ths[(len(ths) - 1) // 2])


@dataclass(frozen=True)
class VisualizeConfig:
    """What to draw: objects (None = all), the N worst images, at most N images, thresholds, heat-map range."""

    obj_ids: tuple[int, ...] | None = None
    worst: int | None = None
    max_images: int | None = None
    mssd_th: float = field(default_factory=lambda: _middle(Bop19Config().mssd_ths))
    mspd_th_px: float = field(default_factory=lambda: _middle(Bop19Config().mspd_ths))
    depth_range_mm: float = 50.0
    contour_px: int = 2

    def __post_init__(self) -> None:
        for name in ("worst", "max_images"):
            value = getattr(self, name)
            if value is not None and int(value) < 1:
                raise ValueError(f"VisualizeConfig.{name} = {value!r}: expected an int >= 1 or None")
        if not (self.mssd_th > 0 and self.mspd_th_px > 0 and self.depth_range_mm > 0 and self.contour_px >= 1):
            raise ValueError("VisualizeConfig: thresholds, depth_range_mm and contour_px must be positive")


@dataclass
class EstimateView:
    """One scored estimate and its errors against its closest GT (``gt_id`` None: no GT of the object).

    mssd_rel: MSSD / diameter; mspd_norm_px: MSPD * 640 / image width (as BOP'19 scores it);
    error: max(mssd_rel / mssd_th, mspd_norm_px / mspd_th_px), 1 = at the thresholds.
    """

    scene_id: int
    im_id: int
    obj_id: int
    est_id: int
    score: float
    gt_id: int | None
    mssd_mm: float
    mssd_rel: float
    mspd_px: float
    mspd_norm_px: float
    mssd_correct: bool
    mspd_correct: bool
    error: float
    R: NDArray[np.float64] = field(repr=False)
    t_mm: NDArray[np.float64] = field(repr=False)

    @property
    def status(self) -> str:
        """Key of COLORS: "both", "mssd", "mspd" or "none" (which errors are below the thresholds)."""
        if self.mssd_correct and self.mspd_correct:
            return "both"
        return "mssd" if self.mssd_correct else "mspd" if self.mspd_correct else "none"

    def to_json(self) -> dict[str, Any]:
        out = {k: v for k, v in asdict(self).items() if k not in ("R", "t_mm")}
        out = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}
        out["status"] = self.status
        out["R"] = [float(v) for v in np.asarray(self.R).reshape(-1)]
        out["t_mm"] = [float(v) for v in self.t_mm]
        return out


@dataclass
class ImageView:
    """One gallery row: the image's estimates and where its picture and error numbers were written."""

    scene_id: int
    im_id: int
    estimates: list[EstimateView]
    image_path: str = ""
    errors_path: str = ""

    @property
    def key(self) -> str:
        return f"{self.scene_id:06d}_{self.im_id:06d}"

    @property
    def worst_error(self) -> float:
        return max((e.error for e in self.estimates), default=0.0)


def _finite(value: float) -> float:
    return float(value) if math.isfinite(value) else math.inf


def estimate_views(tables: ErrorTables, estimates: Sequence[PoseEstimate],
                   config: VisualizeConfig | None = None) -> list[EstimateView]:
    """The scored estimates (rows of ``tables.errors``) with their closest GT and correctness flags,
    and, wrong under both with infinite errors and ``gt_id`` None, every estimate of a target image
    (an image of ``tables.gts``) whose object has no GT in that image (the evaluation has no row for
    it). Estimates the evaluation ignores otherwise (an unknown object, an image without targets,
    beyond a target's ``inst_count``) are not shown.

    estimates: the results file's estimates in file order (``est_id`` indexes them within their
    (scene, im, obj) group, as the evaluation engine numbers them).
    """
    cfg = config or VisualizeConfig()
    groups: dict[tuple[int, int, int], list[PoseEstimate]] = {}
    for est in estimates:
        groups.setdefault((est.scene_id, est.im_id, est.obj_id), []).append(est)
    diameters = {int(k): float(v) for k, v in tables.meta["diameters"].items()}
    errors = tables.errors
    views = []
    if len(errors):
        keys = ["scene_id", "im_id", "obj_id", "est_id"]
        for key, rows in errors.groupby(keys, sort=True):
            scene_id, im_id, obj_id, est_id = cast(tuple[Any, Any, Any, Any], key)  # one value per grouping key
            if cfg.obj_ids is not None and int(obj_id) not in cfg.obj_ids:
                continue
            est = groups[(int(scene_id), int(im_id), int(obj_id))][int(est_id)]
            mssd_all = rows["mssd_mm"].to_numpy(dtype=np.float64)
            best = int(np.lexsort((rows["mspd_px"].to_numpy(dtype=np.float64), mssd_all))[0])
            row = rows.iloc[best]
            mssd_rel = _finite(float(row["mssd_mm"])) / diameters[int(obj_id)]
            mspd_norm = _finite(float(row["mspd_px"])) * float(mspd_scale(tables.meta, [scene_id])[0])
            views.append(EstimateView(
                scene_id=int(scene_id), im_id=int(im_id), obj_id=int(obj_id), est_id=int(est_id),
                score=float(row["score"]), gt_id=int(row["gt_id"]), mssd_mm=float(row["mssd_mm"]),
                mssd_rel=mssd_rel, mspd_px=float(row["mspd_px"]), mspd_norm_px=mspd_norm,
                mssd_correct=bool(mssd_rel < cfg.mssd_th), mspd_correct=bool(mspd_norm < cfg.mspd_th_px),
                error=max(mssd_rel / cfg.mssd_th, mspd_norm / cfg.mspd_th_px),
                R=np.asarray(est.R, dtype=np.float64), t_mm=np.asarray(est.t_mm, dtype=np.float64)))
    views.extend(_views_without_gt(tables, groups, diameters, cfg))
    return sorted(views, key=lambda v: (v.scene_id, v.im_id, v.obj_id, v.est_id))


def _views_without_gt(tables: ErrorTables, groups: dict[tuple[int, int, int], list[PoseEstimate]],
                      diameters: dict[int, float], cfg: VisualizeConfig) -> list[EstimateView]:
    """Estimates of a target image whose object (one with a model) has no GT there: wrong, errors inf."""
    gts = tables.gts
    images = {(int(s), int(i)) for s, i in zip(gts["scene_id"], gts["im_id"], strict=True)}
    with_gt = {(int(s), int(i), int(o)) for s, i, o in zip(gts["scene_id"], gts["im_id"], gts["obj_id"], strict=True)}
    known = {int(o) for o in tables.meta.get("obj_ids", diameters)} & set(diameters)
    views = []
    for (scene_id, im_id, obj_id), ests in groups.items():
        if (scene_id, im_id) not in images or (scene_id, im_id, obj_id) in with_gt or obj_id not in known:
            continue
        if cfg.obj_ids is not None and obj_id not in cfg.obj_ids:
            continue
        for est_id, est in enumerate(ests):
            views.append(EstimateView(
                scene_id=scene_id, im_id=im_id, obj_id=obj_id, est_id=est_id, score=float(est.score), gt_id=None,
                mssd_mm=math.inf, mssd_rel=math.inf, mspd_px=math.inf, mspd_norm_px=math.inf,
                mssd_correct=False, mspd_correct=False, error=math.inf,
                R=np.asarray(est.R, dtype=np.float64), t_mm=np.asarray(est.t_mm, dtype=np.float64)))
    return views


# ------------------------------------------------------------------------------------ pictures


def contour_mask(mask: NDArray[np.bool_], width_px: int = 2) -> NDArray[np.bool_]:
    """(H, W) inner band of a silhouette: mask pixels within width_px (chessboard) of its outside."""
    mask = np.asarray(mask, dtype=bool)
    inner = ndimage.binary_erosion(mask, structure=np.ones((3, 3), bool), iterations=width_px, border_value=0)
    return mask & ~inner


def _paint(image: NDArray[np.uint8], where: NDArray[np.bool_], color: tuple[int, int, int]) -> None:
    image[where] = np.asarray(color, dtype=np.uint8)


def _depth_heat_map(rgb: NDArray[np.uint8], est_depth_mm: NDArray[np.float32], sensor_depth_mm: NDArray[np.float32],
                    range_mm: float) -> NDArray[np.uint8]:
    """(H, W, 3): estimate depth minus sensor depth where both exist, coolwarm over [-range, range]."""
    grey = (0.5 * rgb.astype(np.float32).mean(axis=2, keepdims=True)).repeat(3, axis=2).astype(np.uint8)
    out = grey
    rendered = est_depth_mm > 0
    both = rendered & (sensor_depth_mm > 0)
    diff = np.clip((est_depth_mm - sensor_depth_mm) / range_mm, -1.0, 1.0)
    # Negative = the estimate is in front of the measured surface: blue end of coolwarm.
    colours = (colormaps["coolwarm"](0.5 + 0.5 * diff[both])[:, :3] * 255).round().astype(np.uint8)
    out[both] = colours
    out[rendered & ~both] = (40, 40, 40)
    return out


def render_image_panels(renderer: Any, rgb: NDArray[np.uint8], depth_mm: NDArray[np.float32], K: NDArray[np.float64],
                        gts: Sequence[tuple[int, NDArray[np.float64], NDArray[np.float64]]],
                        estimates: Sequence[EstimateView], config: VisualizeConfig | None = None) -> NDArray[np.uint8]:
    """(H, 3W, 3) uint8: [RGB + GT contours | RGB + estimate contours | depth-difference heat map].

    renderer: a ``hipose_bop.render.Renderer`` holding every object drawn; gts: (obj_id, R, t_mm) of the
    GT instances to outline; estimates drawn in ascending score (the best ends on top).
    """
    cfg = config or VisualizeConfig()
    gt_panel = rgb.copy()
    for obj_id, R, t_mm in gts:
        mask = renderer.render_depth(obj_id, R, t_mm, K) > 0
        _paint(gt_panel, contour_mask(mask, cfg.contour_px), COLORS["gt"])
    est_panel = rgb.copy()
    for est in sorted(estimates, key=lambda e: e.score):
        mask = renderer.render_depth(est.obj_id, est.R, est.t_mm, K) > 0
        _paint(est_panel, contour_mask(mask, cfg.contour_px), COLORS[est.status])
    if estimates:
        together = renderer.render([(e.obj_id, e.R, e.t_mm) for e in estimates], K, modes=("depth",)).depth_mm
    else:
        together = np.zeros(depth_mm.shape, np.float32)
    heat = _depth_heat_map(rgb, together, depth_mm, cfg.depth_range_mm)
    return np.concatenate([gt_panel, est_panel, heat], axis=1)


# ------------------------------------------------------------------------------------ selection and gallery


def _select_images(views: Sequence[EstimateView], cfg: VisualizeConfig) -> list[ImageView]:
    images: dict[tuple[int, int], ImageView] = {}
    for view in views:
        images.setdefault((view.scene_id, view.im_id), ImageView(view.scene_id, view.im_id, [])).estimates.append(view)
    rows = sorted(images.values(), key=lambda r: (r.scene_id, r.im_id))
    if cfg.worst is not None:
        rows = sorted(rows, key=lambda r: -r.worst_error)[: cfg.worst]
    if cfg.max_images is not None:
        rows = rows[: cfg.max_images]
    return rows


_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font-family: sans-serif; margin: 1em; }} table {{ border-collapse: collapse; }}
td, th {{ border-bottom: 1px solid #ccc; padding: 4px 8px; vertical-align: top; text-align: left; }}
img.pic {{ width: 960px; max-width: 100%; }} .both {{ color: #080; }} .mssd {{ color: #aa0; }}
.mspd {{ color: #a0a; }} .none {{ color: #c00; }} #filters label {{ margin-right: 1em; }}
</style></head><body>
<h1>{title}</h1>
<p>{legend}</p>
<div id="filters">
<label>object <select id="f-obj"><option value="">all</option>{obj_options}</select></label>
<label>error <select id="f-metric"><option value="error">max(MSSD/th, MSPD/th)</option>
<option value="mssd_rel">MSSD / diameter</option><option value="mspd_norm_px">MSPD (px at 640)</option></select>
from <input id="f-min" type="number" step="any" size="6"> to <input id="f-max" type="number" step="any" size="6">
</label>
<label>worst <input id="f-worst" type="number" min="1" size="4"> images</label>
<span id="f-count"></span>
</div>
<table id="gallery"><thead><tr><th>image</th><th>estimates</th><th>picture (GT | estimates | depth difference)</th></tr>
</thead><tbody>
{rows}
</tbody></table>
<script id="gallery-data" type="application/json">{data}</script>
<script>
(function () {{
  var data = JSON.parse(document.getElementById("gallery-data").textContent);
  var rows = Array.prototype.slice.call(document.querySelectorAll("#gallery tbody tr"));
  function num(id) {{ var v = document.getElementById(id).value; return v === "" ? null : parseFloat(v); }}
  function apply() {{
    var obj = document.getElementById("f-obj").value, metric = document.getElementById("f-metric").value;
    var lo = num("f-min"), hi = num("f-max"), worst = num("f-worst");
    var keep = data.images.map(function (im) {{
      var ests = im.estimates.filter(function (e) {{ return obj === "" || String(e.obj_id) === obj; }});
      if (!ests.length) return null;
      var value = Math.max.apply(null, ests.map(function (e) {{ return e[metric] === null ? Infinity : e[metric]; }}));
      if ((lo !== null && value < lo) || (hi !== null && value > hi)) return null;
      return value;
    }});
    var order = keep.map(function (v, i) {{ return [v, i]; }}).filter(function (p) {{ return p[0] !== null; }});
    order.sort(function (a, b) {{ return b[0] - a[0]; }});
    var shown = {{}};
    order.slice(0, worst === null ? order.length : worst).forEach(function (p) {{ shown[p[1]] = true; }});
    rows.forEach(function (row, i) {{ row.style.display = shown[i] ? "" : "none"; }});
    document.getElementById("f-count").textContent = Object.keys(shown).length + " of " + rows.length + " images";
  }}
  ["f-obj", "f-metric", "f-min", "f-max", "f-worst"].forEach(function (id) {{
    document.getElementById(id).addEventListener("input", apply);
  }});
  apply();
}})();
</script>
</body></html>
"""


def _fmt(value: float | None, digits: int) -> str:
    return "inf" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _row_html(row: ImageView) -> str:
    lines = []
    for e in sorted(row.estimates, key=lambda e: -e.score):
        if e.gt_id is None:
            lines.append(f'<span class="{e.status}">obj {e.obj_id} (score {e.score:.3f}): no GT of this object in '
                         f"the image (MSSD/d and MSPD n/a), {e.status}</span>")
            continue
        lines.append(f'<span class="{e.status}">obj {e.obj_id} (score {e.score:.3f}): MSSD/d {_fmt(e.mssd_rel, 3)}, '
                     f"MSPD {_fmt(e.mspd_norm_px, 1)} px, {e.status}</span>")
    href = html.escape(row.errors_path)
    pic = html.escape(row.image_path)
    return (f'<tr id="im-{row.key}"><td>scene {row.scene_id}<br>image {row.im_id}<br>'
            f'<a href="{href}">error numbers (JSON)</a></td><td>{"<br>".join(lines)}</td>'
            f'<td><a href="{pic}"><img class="pic" src="{pic}" '
            f'alt="scene {row.scene_id} image {row.im_id}"></a></td></tr>')


def _write_gallery(out: Path, rows: Sequence[ImageView], cfg: VisualizeConfig, title: str) -> Path:
    obj_ids = sorted({e.obj_id for r in rows for e in r.estimates})
    legend = (f"Correct under MSSD: MSSD / diameter &lt; {cfg.mssd_th:g}; under MSPD: MSPD &times; 640 / W &lt; "
              f"{cfg.mspd_th_px:g} px (the middle BOP'19 thresholds). Contours: "
              '<span style="color:#00c8ff">GT</span>, <span class="both">both correct</span>, '
              '<span class="mssd">MSSD only</span>, <span class="mspd">MSPD only</span>, '
              f'<span class="none">neither</span>. Depth difference: estimate minus sensor, blue = in front, '
              f"red = behind, clipped at &plusmn;{cfg.depth_range_mm:g} mm.")
    data = {"images": [{"scene_id": r.scene_id, "im_id": r.im_id, "image": r.image_path, "errors": r.errors_path,
                        "estimates": [e.to_json() for e in r.estimates]} for r in rows]}
    page = _PAGE.format(
        title=html.escape(title), legend=legend,
        obj_options="".join(f'<option value="{o}">{o}</option>' for o in obj_ids),
        rows="\n".join(_row_html(r) for r in rows),
        data=json.dumps(data, allow_nan=False).replace("</", "<\\/"),
    )
    path = out / "index.html"
    with atomic_write(path) as handle:
        handle.write(page)
    return path


_GALLERY_ENTRIES = frozenset({"index.html", "images", "errors"})


def _gallery_folder(out_dir: str | os.PathLike[str]) -> Path:
    """The folder the gallery replaces: absent, empty, or a gallery (only ``index.html``, ``images/``,
    ``errors/``); anything else is refused (a ValueError naming the folder) so that the swap never takes
    other files with it. A symlink is followed (the gallery replaces the folder it points to)."""
    out = Path(out_dir)
    if out.is_symlink():
        out = out.resolve()
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: is not a folder; expected a new, empty or gallery folder for the gallery")
    if out.is_dir():
        names = {p.name for p in out.iterdir()}
        foreign = sorted(names - _GALLERY_ENTRIES)
        if foreign or (names and "index.html" not in names):
            what = f"it holds {foreign[0]!r}" if foreign else "it holds no index.html"
            raise ValueError(f"{out}: is not a gallery written by visualize ({what}); the gallery replaces the "
                             "whole folder, so give a new or empty folder, or the folder of an earlier gallery")
    return out


@renamed_keywords(dataset_root="datasets_root")
def visualize_results(
    results_csv: str | os.PathLike[str],
    datasets_root: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    dataset: str | None = None,
    split: str | None = None,
    config: VisualizeConfig | None = None,
    tables: ErrorTables | None = None,
    n_workers: int | None = 1,
    cache_dir: str | os.PathLike[str] | None = None,
    progress: bool = False,
) -> tuple[Path, list[ImageView]]:
    """Pictures of a BOP'19 results CSV and their gallery ``out_dir/index.html``.

    The errors come from the BOP'19 engine (``compute_error_tables``, or ``tables`` if already
    computed); pictures go to ``out_dir/images/<scene>_<im>.png`` and the error numbers of each row to
    ``out_dir/errors/<scene>_<im>.json``. The folder is built beside ``out_dir`` and swapped in whole
    when everything is written (a failure leaves an earlier gallery untouched); ``out_dir`` must be
    absent, empty or an earlier gallery. Returns the gallery path and its rows.
    """
    from hipose_bop.render import Renderer  # lazy: the OpenGL/EGL stack loads only where something is rendered

    cfg = config or VisualizeConfig()
    results_csv = Path(results_csv)
    out = _gallery_folder(out_dir)
    remove_stale_temps(out.parent, glob.escape(out.name))  # stages of killed runs
    if tables is None:
        tables = compute_error_tables(results_csv, datasets_root, dataset=dataset, split=split, n_workers=n_workers,
                                      cache_dir=cache_dir, progress=progress)
    dataset, split = str(tables.meta["dataset"]), str(tables.meta["split"])
    ds = BopDataset(datasets_root, dataset)
    rows = _select_images(estimate_views(tables, load_bop19_csv(results_csv), cfg), cfg)
    width, height = (int(v) for v in ds.params.im_size)
    needed = sorted({e.obj_id for r in rows for e in r.estimates})
    try:
        title = f"{parse_result_filename(results_csv).method} on {dataset}/{split}"
    except ValueError:
        title = f"{results_csv.name} on {dataset}/{split}"
    with atomic_folder(out) as stage:
        renderer = Renderer(width, height)
        try:
            for obj_id in needed:
                mesh = ds.load_model(obj_id, "eval")
                renderer.add_object(obj_id, mesh.vertices_mm, mesh.faces)
            for row in rows:
                _write_row(stage, row, renderer, ds, dataset, split, cfg)
        finally:
            renderer.close()
        _write_gallery(stage, rows, cfg, title)
    return out / "index.html", rows


def _write_row(stage: Path, row: ImageView, renderer: Any, ds: BopDataset, dataset: str, split: str,
               cfg: VisualizeConfig) -> None:
    """The picture and the error numbers of one gallery row, into the stage folder."""
    camera = ds.camera(split, row.scene_id, row.im_id)
    shown = {e.obj_id for e in row.estimates}
    all_gts = ds.gt(split, row.scene_id, row.im_id)
    gts = [(g.obj_id, g.R, g.t_mm) for g in all_gts if g.obj_id in shown]
    rgb = ds.rgb(split, row.scene_id, row.im_id)
    depth_mm = ds.depth_mm(split, row.scene_id, row.im_id)
    picture = render_image_panels(renderer, rgb, depth_mm, camera.K, gts, row.estimates, cfg)
    row.image_path = f"images/{row.key}.png"
    row.errors_path = f"errors/{row.key}.json"
    save_png_atomic(stage / row.image_path, picture)
    record = {"scene_id": row.scene_id, "im_id": row.im_id, "dataset": dataset, "split": split,
              "thresholds": {"mssd_rel": cfg.mssd_th, "mspd_px_at_640": cfg.mspd_th_px},
              "gt": [{"gt_id": i, "obj_id": g.obj_id} for i, g in enumerate(all_gts) if g.obj_id in shown],
              "estimates": [e.to_json() for e in row.estimates]}
    with atomic_write(stage / row.errors_path) as handle:
        json.dump(record, handle, indent=1, allow_nan=False)
