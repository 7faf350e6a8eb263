"""BOP19 6D localization evaluation (bop_toolkit ``eval_bop19_pose.py`` -> ``eval_calc_errors.py`` ->
``eval_calc_scores.py``; bop_protocol §4), computed once into error tables and scored from them.

Stage 1 (:func:`compute_error_tables`, parallel over images, cached as parquet): for every BOP19 target
(scene, im, obj) the estimates are sorted by score (stable) and the first ``inst_count`` kept; each kept
estimate is compared with every GT instance of the object in the image: VSD (10 tau), MSSD and MSPD
with the bop_toolkit shortcuts. GT renders are made once per GT and reused for every estimate.
Stage 2 (:func:`score_error_tables`, instant): GT validity by visibility ranking, normalisation (MSSD
/ diameter, MSPD * 640 / W), greedy matching per threshold, recalls and the average recalls.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from tqdm import tqdm

from hipose_bop.data import BopDataset
from hipose_bop.metrics.batch import mspd_batch, mssd_batch, resolve_device
from hipose_bop.metrics.pose_error import PointModel, mspd, mssd, overlapping_sphere_projections, vsd_from_depths
from hipose_bop.metrics.symmetry import get_symmetry_transformations, symmetries_to_arrays
from hipose_bop.results import PoseEstimate, estimates_to_image_times, load_bop19_csv, parse_result_filename

from .matching import calc_localization_scores, match_group_multi_threshold, valid_gt_mask

__all__ = [
    "Bop19Config",
    "ErrorTables",
    "Scores",
    "default_renderer_factory",
    "compute_error_tables",
    "score_error_tables",
    "evaluate_bop19",
    "write_scores",
]

ENGINE_VERSION = "bop19-errors-v1"  # bump when the error computation changes (invalidates caches)


def _grid(start: float, stop: float, step: float) -> tuple[float, ...]:
    # np.arange reproduces bop_toolkit's raw float values (0.15000000000000002, ...).
    return tuple(float(v) for v in np.arange(start, stop, step))


@dataclass(frozen=True)
class Bop19Config:
    """BOP19 parameters (eval_bop19_pose.py): tau and theta grids, VSD delta (None = per dataset)."""

    vsd_taus: tuple[float, ...] = field(default_factory=lambda: _grid(0.05, 0.51, 0.05))
    vsd_ths: tuple[float, ...] = field(default_factory=lambda: _grid(0.05, 0.51, 0.05))
    mssd_ths: tuple[float, ...] = field(default_factory=lambda: _grid(0.05, 0.51, 0.05))
    mspd_ths: tuple[float, ...] = field(default_factory=lambda: _grid(5, 51, 5))
    vsd_delta_mm: float | None = None
    vsd_normalized_by_diameter: bool = True
    vsd_cost: str = "step"
    max_sym_disc_step: float = 0.01
    targets_filename: str = "test_targets_bop19.json"
    # VSD depth renders: "cpu" = hipose_bop.render.CpuDepthRenderer (same BOP pixel conventions,
    # ~2 ms instead of 10-40 ms on llvmpipe; poses reaching the camera plane fall back to GL) or
    # "gl" = the OpenGL Renderer. A renderer_factory passed to evaluate_bop19 overrides both.
    vsd_renderer: str = "cpu"

    def __post_init__(self) -> None:
        if self.vsd_renderer not in ("cpu", "gl"):
            raise ValueError(f"Bop19Config.vsd_renderer must be 'cpu' or 'gl'; got {self.vsd_renderer!r}")


@dataclass
class ErrorTables:
    """errors: one row per (estimate, GT of the same object) with columns scene_id, im_id, obj_id,
    est_id, gt_id, score, vsd_0..vsd_9 (per tau), mssd_mm, mspd_px; gts: one row per GT of every
    target image with scene_id, im_id, gt_id, obj_id, visib_fract (NaN = not needed), valid;
    meta: dataset, split, im_width, diameters, obj_ids, scene_ids, times."""

    errors: pd.DataFrame
    gts: pd.DataFrame
    meta: dict[str, Any]


@dataclass
class Scores:
    """BOP19 scores: the four average recalls, the average time per image (-1 if unknown), recall
    per threshold, and per-object / per-scene average recalls."""

    ar: float
    ar_vsd: float
    ar_mssd: float
    ar_mspd: float
    average_time_per_image: float
    recalls: dict[str, dict[str, float]]
    per_object: dict[int, dict[str, float]]
    per_scene: dict[int, dict[str, float]]
    tables: ErrorTables | None = None

    def bop_json(self) -> dict[str, float]:
        """``scores_bop19.json`` content with bop_toolkit's key names."""
        return {
            "bop19_average_recall": self.ar,
            "bop19_average_recall_mspd": self.ar_mspd,
            "bop19_average_recall_mssd": self.ar_mssd,
            "bop19_average_recall_vsd": self.ar_vsd,
            "bop19_average_time_per_image": self.average_time_per_image,
        }


def default_renderer_factory(width: int, height: int) -> Any:
    """hipose_bop.render.Renderer(width, height) (imported lazily: it opens a GL context)."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from hipose_bop.render import Renderer

    return Renderer(width, height)


# ------------------------------------------------------------------------------------ stage 1


@dataclass
class _Group:
    obj_id: int
    est_ids: list[int]
    scores: list[float]
    R: NDArray[np.float64]  # (E, 3, 3)
    t: NDArray[np.float64]  # (E, 3)


@dataclass
class _ImageJob:
    scene_id: int
    im_id: int
    groups: list[_Group]


@dataclass
class _WorkerSetup:
    root: str
    dataset: str
    split: str
    config: Bop19Config
    delta_mm: float
    renderer_factory: Callable[[int, int], Any] | None
    device: str | None = None


_STATE: dict[str, Any] = {}


def _worker_init(setup: _WorkerSetup) -> None:
    _STATE.clear()
    _STATE["setup"] = setup
    _STATE["ds"] = BopDataset(setup.root, setup.dataset)
    _STATE["models"] = {}
    _STATE["renderer"] = None
    _STATE["cpu_renderer"] = None


def _model(obj_id: int) -> dict[str, Any]:
    models = _STATE["models"]
    if obj_id not in models:
        ds: BopDataset = _STATE["ds"]
        setup: _WorkerSetup = _STATE["setup"]
        info = ds.models_info("eval")
        if obj_id not in info:
            raise ValueError(f"{ds.models_dir('eval') / 'models_info.json'}: no entry for target object {obj_id}")
        mesh = ds.load_model(obj_id, "eval")
        syms = symmetries_to_arrays(get_symmetry_transformations(info[obj_id], setup.config.max_sym_disc_step))
        models[obj_id] = {
            "mesh": mesh,
            "points": PointModel.from_points(mesh.vertices_mm),
            "syms": syms,
            "diameter": float(info[obj_id].diameter_mm),
        }
    return models[obj_id]


def _renderer(width: int, height: int, obj_id: int) -> Any:
    setup: _WorkerSetup = _STATE["setup"]
    if _STATE["renderer"] is None:
        factory = setup.renderer_factory or default_renderer_factory
        _STATE["renderer"] = factory(width, height)
        _STATE["renderer_objs"] = set()
    renderer = _STATE["renderer"]
    if obj_id not in _STATE["renderer_objs"]:
        mesh = _model(obj_id)["mesh"]
        renderer.add_object(obj_id, mesh.vertices_mm, mesh.faces)
        _STATE["renderer_objs"].add(obj_id)
    return renderer


class _LazyGlDepth:
    """The worker's GL renderer, opened only when the CPU rasteriser hands a pose over."""

    def __init__(self, width: int, height: int) -> None:
        self.width, self.height = width, height

    def render_depth(self, obj_id: int, R: Any, t_mm: Any, K: Any, im_size: Any = None) -> NDArray:
        return _renderer(self.width, self.height, obj_id).render_depth(obj_id, R, t_mm, K, im_size=im_size)


def _vsd_renderer(width: int, height: int, obj_id: int) -> Any:
    """Depth renderer for VSD: the custom factory's, the GL renderer or the CPU rasteriser."""
    setup: _WorkerSetup = _STATE["setup"]
    if setup.renderer_factory is not None or setup.config.vsd_renderer == "gl":
        return _renderer(width, height, obj_id)
    cpu = _STATE.get("cpu_renderer")
    if cpu is None or (cpu.width, cpu.height) != (width, height):
        from hipose_bop.render import CpuDepthRenderer

        cpu = _STATE["cpu_renderer"] = CpuDepthRenderer(width, height, fallback=_LazyGlDepth(width, height))
    if not cpu.has_object(obj_id):
        mesh = _model(obj_id)["mesh"]
        cpu.add_object(obj_id, mesh.vertices_mm, mesh.faces)
    return cpu


def _image_errors(job: _ImageJob) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Error rows and GT rows of one image (runs in a worker)."""
    ds: BopDataset = _STATE["ds"]
    setup: _WorkerSetup = _STATE["setup"]
    cfg = setup.config
    camera = ds.camera(setup.split, job.scene_id, job.im_id)
    K = camera.K
    gts = ds.gt(setup.split, job.scene_id, job.im_id)
    depth_test: NDArray | None = None
    n_taus = len(cfg.vsd_taus)
    rows: list[dict[str, Any]] = []
    for group in job.groups:
        model = _model(group.obj_id)
        diameter = model["diameter"]
        gt_ids = [i for i, g in enumerate(gts) if g.obj_id == group.obj_id]
        gt_depth_cache: dict[int, NDArray] = {}
        for e in range(len(group.est_ids)):
            R_e, t_e = group.R[e], group.t[e]
            est_depth: NDArray | None = None
            for gt_id in gt_ids:
                gt = gts[gt_id]
                row: dict[str, Any] = {
                    "scene_id": job.scene_id, "im_id": job.im_id, "obj_id": group.obj_id,
                    "est_id": group.est_ids[e], "gt_id": gt_id, "score": group.scores[e],
                }
                # VSD shortcut: spheres of radius d/2 whose projections cannot overlap -> error 1.
                if overlapping_sphere_projections(0.5 * diameter, t_e, gt.t_mm):
                    if depth_test is None:
                        depth_test = ds.depth_mm(setup.split, job.scene_id, job.im_id)
                    renderer = _vsd_renderer(camera.width, camera.height, group.obj_id)
                    if est_depth is None:
                        est_depth = renderer.render_depth(group.obj_id, R_e, t_e, K)
                    if gt_id not in gt_depth_cache:
                        gt_depth_cache[gt_id] = renderer.render_depth(group.obj_id, gt.R, gt.t_mm, K)
                    errs = vsd_from_depths(est_depth, gt_depth_cache[gt_id], depth_test, K, setup.delta_mm,
                                           cfg.vsd_taus, cfg.vsd_normalized_by_diameter, diameter, cfg.vsd_cost)
                else:
                    errs = [1.0] * n_taus
                for k, value in enumerate(errs):
                    row[f"vsd_{k}"] = value
                # MSSD shortcut: translation error >= diameter -> inf. MSPD has none.
                if np.linalg.norm(t_e - gt.t_mm) >= diameter:
                    row["mssd_mm"] = float("inf")
                else:
                    row["mssd_mm"] = _mssd(R_e, t_e, gt.R, gt.t_mm, model, setup.device)
                row["mspd_px"] = _mspd(R_e, t_e, gt.R, gt.t_mm, K, model, setup.device)
                rows.append(row)
    gt_rows = _gt_rows(job, gts, camera, K)
    return rows, gt_rows


def _mssd(R_e: NDArray, t_e: NDArray, R_g: NDArray, t_g: NDArray, model: dict[str, Any], device: str | None) -> float:
    if device is None:
        return mssd(R_e, t_e, R_g, t_g, model["points"], model["syms"])
    return float(mssd_batch(R_e[None], t_e[None], R_g[None], t_g[None], model["points"], model["syms"], device)[0])


def _mspd(R_e: NDArray, t_e: NDArray, R_g: NDArray, t_g: NDArray, K: NDArray, model: dict[str, Any],
          device: str | None) -> float:
    if device is None:
        return mspd(R_e, t_e, R_g, t_g, K, model["points"], model["syms"])
    return float(mspd_batch(R_e[None], t_e[None], R_g[None], t_g[None], K, model["points"], model["syms"], device)[0])


def _gt_rows(job: _ImageJob, gts: Sequence[Any], camera: Any, K: NDArray) -> list[dict[str, Any]]:
    """GT records with visibility fractions where the ranking needs them (more instances than
    inst_count); taken from scene_gt_info.json when present, otherwise computed like calc_gt_info."""
    ds: BopDataset = _STATE["ds"]
    setup: _WorkerSetup = _STATE["setup"]
    counts: dict[int, int] = _STATE.get("inst_counts", {}).get((job.scene_id, job.im_id), {})
    obj_ids = [g.obj_id for g in gts]
    need = any(obj_ids.count(o) > c for o, c in counts.items())
    visib: list[float] = [float("nan")] * len(gts)
    if need:
        if ds.has_gt_info(setup.split, job.scene_id):
            visib = [info.visib_fract for info in ds.gt_info(setup.split, job.scene_id, job.im_id)]
        else:
            from hipose_bop.data.gt_info import compute_gt_info_for_image

            depth = ds.depth_mm(setup.split, job.scene_id, job.im_id)
            renderer = _renderer(camera.width, camera.height, next(iter(counts)))
            models = {o: _model(o)["mesh"] for o in counts}
            infos = compute_gt_info_for_image(renderer, models, gts, K, depth, (camera.width, camera.height))
            # Non-target objects may lack a model; they are never valid, so 0 keeps the ranking.
            visib = [0.0 if r is None else r.info.visib_fract for r in infos]
    return [
        {"scene_id": job.scene_id, "im_id": job.im_id, "gt_id": i, "obj_id": o, "visib_fract": visib[i]}
        for i, o in enumerate(obj_ids)
    ]


def _worker_run(job: _ImageJob) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    return _image_errors(job)


def _build_jobs(estimates: Sequence[PoseEstimate], targets: Sequence[Any]) -> list[_ImageJob]:
    """Top inst_count estimates by score (stable) per target; est_id = index in file order within
    the (scene, im, obj) group."""
    by_key: dict[tuple[int, int, int], list[tuple[int, PoseEstimate]]] = {}
    for est in estimates:
        key = (est.scene_id, est.im_id, est.obj_id)
        group = by_key.setdefault(key, [])
        group.append((len(group), est))
    jobs: dict[tuple[int, int], _ImageJob] = {}
    for target in targets:
        key_im = (target.scene_id, target.im_id)
        job = jobs.setdefault(key_im, _ImageJob(target.scene_id, target.im_id, []))
        ests = by_key.get((target.scene_id, target.im_id, target.obj_id), [])
        kept = sorted(ests, key=lambda item: item[1].score, reverse=True)[: target.inst_count]
        if not kept:
            continue
        job.groups.append(
            _Group(
                obj_id=target.obj_id,
                est_ids=[i for i, _ in kept],
                scores=[float(e.score) for _, e in kept],
                R=np.stack([e.R for _, e in kept]),
                t=np.stack([e.t_mm for _, e in kept]),
            )
        )
    return sorted(jobs.values(), key=lambda j: (j.scene_id, j.im_id))


def _cache_key(results_csv: Path, root: Path, dataset: str, split: str, cfg: Bop19Config, delta: float) -> str:
    h = hashlib.sha256()
    h.update(results_csv.read_bytes())
    h.update(json.dumps([ENGINE_VERSION, str(root.resolve()), dataset, split, delta, cfg.vsd_taus,
                         cfg.vsd_normalized_by_diameter, cfg.vsd_cost, cfg.max_sym_disc_step,
                         cfg.targets_filename, cfg.vsd_renderer]).encode())
    return h.hexdigest()[:20]


def _resolve_split(ds: BopDataset, name_split: str | None, name_split_type: str | None, split: str | None) -> str:
    if split is not None:
        return split
    if name_split is None:
        return ds.params.test_split
    if name_split_type:
        return f"{name_split}_{name_split_type}"
    if name_split == "test":
        return ds.params.test_split  # e.g. tless -> test_primesense, as bop_toolkit's default split_type
    return name_split


def compute_error_tables(
    results_csv: str | os.PathLike[str],
    dataset_root: str | os.PathLike[str],
    dataset: str | None = None,
    split: str | None = None,
    config: Bop19Config | None = None,
    n_workers: int | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    renderer_factory: Callable[[int, int], Any] | None = None,
    progress: bool = True,
    device: str | None = None,
) -> ErrorTables:
    """Stage 1: per-estimate VSD / MSSD / MSPD errors against every GT of the same object, for the
    BOP19 targets only. n_workers: processes, one image per task (None = all cores, 1 = in this
    process; more than one spawns interpreters, so scripts must call this under an
    ``if __name__ == "__main__":`` guard); cache_dir: where the error tables are cached (keyed by the
    results file content and the parameters)."""
    cfg = config or Bop19Config()
    results_csv = Path(results_csv)
    root = Path(dataset_root)
    name = None
    try:
        name = parse_result_filename(results_csv)
    except ValueError:
        if dataset is None:
            raise
    dataset = dataset or (name.dataset if name else None)
    assert dataset is not None
    ds = BopDataset(root, dataset)
    split = _resolve_split(ds, name.split if name else None, name.split_type if name else None, split)
    delta = float(cfg.vsd_delta_mm if cfg.vsd_delta_mm is not None else ds.params.vsd_delta_mm)

    cache_path = None
    if cache_dir is not None:
        key = _cache_key(results_csv, root, dataset, split, cfg, delta)
        cache_path = Path(cache_dir) / f"errors_{key}"
        if (cache_path / "meta.json").is_file():
            meta = json.loads((cache_path / "meta.json").read_text())
            meta["diameters"] = {int(k): v for k, v in meta["diameters"].items()}
            return ErrorTables(pd.read_parquet(cache_path / "errors.parquet"),
                               pd.read_parquet(cache_path / "gts.parquet"), meta)

    estimates = load_bop19_csv(results_csv)
    times = estimates_to_image_times(estimates)
    targets = ds.targets_bop19(cfg.targets_filename)
    jobs = _build_jobs(estimates, targets)
    inst_counts: dict[tuple[int, int], dict[int, int]] = {}
    for t in targets:
        inst_counts.setdefault((t.scene_id, t.im_id), {})[t.obj_id] = t.inst_count
    setup = _WorkerSetup(str(root), dataset, split, cfg, delta, renderer_factory, resolve_device(device))

    n_workers = (os.cpu_count() or 1) if n_workers is None else max(1, int(n_workers))
    n_workers = min(n_workers, len(jobs))  # spawning costs seconds per worker
    rows: list[dict[str, Any]] = []
    gt_rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(jobs), desc=f"BOP19 errors {dataset}/{split}", unit="im", disable=not progress)
    if n_workers <= 1:
        saved = dict(_STATE)
        _worker_init(setup)
        _STATE["inst_counts"] = inst_counts
        try:
            for job in jobs:
                r, g = _image_errors(job)
                rows.extend(r)
                gt_rows.extend(g)
                bar.update(1)
        finally:
            _STATE.clear()
            _STATE.update(saved)
    else:
        # Fresh interpreters (spawn): GL contexts do not survive fork. An executor, unlike mp.Pool, fails
        # with BrokenProcessPool instead of hanging when a worker dies (e.g. a script calling this
        # outside an `if __name__ == "__main__":` guard).
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(n_workers, mp_context=ctx, initializer=_pool_init,
                                 initargs=(setup, inst_counts)) as pool:
            futures = [pool.submit(_worker_run, job) for job in jobs]
            for future in as_completed(futures):
                r, g = future.result()
                rows.extend(r)
                gt_rows.extend(g)
                bar.update(1)
    bar.close()

    errors = pd.DataFrame(rows, columns=_error_columns(len(cfg.vsd_taus)))
    errors = errors.sort_values(["scene_id", "im_id", "obj_id", "est_id", "gt_id"], kind="stable")
    errors = errors.reset_index(drop=True)
    gts = pd.DataFrame(gt_rows, columns=["scene_id", "im_id", "gt_id", "obj_id", "visib_fract"])
    gts = gts.sort_values(["scene_id", "im_id", "gt_id"], kind="stable").reset_index(drop=True)
    gts["valid"] = _valid_flags(gts, inst_counts)
    info = ds.models_info("eval")
    scene_ids = list(ds.params.test_scene_ids) or sorted({t.scene_id for t in targets})
    scene_ids = sorted(set(scene_ids) | {t.scene_id for t in targets})
    meta = {
        "dataset": dataset,
        "split": split,
        "im_width": int(ds.params.im_size[0]),
        "vsd_delta_mm": delta,
        "vsd_taus": list(cfg.vsd_taus),
        "diameters": {int(o): float(i.diameter_mm) for o, i in info.items()},
        "obj_ids": [int(o) for o in ds.params.obj_ids] or sorted(info),
        "scene_ids": [int(s) for s in scene_ids],
        "average_time_per_image": -1.0 if times is None else float(np.mean(list(times.values()))),
        "n_estimates": len(estimates),
    }
    tables = ErrorTables(errors, gts, meta)
    if cache_path is not None:
        _save_tables_atomic(cache_path, tables)
    return tables


def _pool_init(setup: _WorkerSetup, inst_counts: dict) -> None:
    _worker_init(setup)
    _STATE["inst_counts"] = inst_counts


def _error_columns(n_taus: int) -> list[str]:
    return (["scene_id", "im_id", "obj_id", "est_id", "gt_id", "score"]
            + [f"vsd_{k}" for k in range(n_taus)] + ["mssd_mm", "mspd_px"])


def _valid_flags(gts: pd.DataFrame, inst_counts: dict[tuple[int, int], dict[int, int]]) -> NDArray[np.bool_]:
    valid = np.zeros(len(gts), dtype=bool)
    for (scene_id, im_id), idx in gts.groupby(["scene_id", "im_id"], sort=False).indices.items():
        sub = gts.iloc[idx]
        visib = sub["visib_fract"].to_numpy()
        counts = inst_counts.get((int(scene_id), int(im_id)), {})
        valid[idx] = valid_gt_mask(sub["obj_id"].to_numpy(), None if np.isnan(visib).all() else visib, counts)
    return valid


def _save_tables_atomic(path: Path, tables: ErrorTables) -> None:
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.mkdir(parents=True, exist_ok=True)
    tables.errors.to_parquet(tmp / "errors.parquet", index=False)
    tables.gts.to_parquet(tmp / "gts.parquet", index=False)
    (tmp / "meta.json").write_text(json.dumps(tables.meta, indent=1, sort_keys=True))
    try:
        os.replace(tmp, path)
    except OSError:  # another run cached the same key first; keep theirs
        for f in tmp.iterdir():
            f.unlink()
        tmp.rmdir()


# ------------------------------------------------------------------------------------ stage 2


def _match_all(tables: ErrorTables, column: str, ths: NDArray[np.float64], scale: NDArray[np.float64]) -> NDArray:
    """Matched flags (T, n_gts) for one error column (errors multiplied by ``scale`` per row)."""
    gts = tables.gts
    matched = np.zeros((len(ths), len(gts)), dtype=bool)
    if len(tables.errors) == 0:
        return matched
    gt_index = {key: i for i, key in enumerate(zip(gts["scene_id"], gts["im_id"], gts["gt_id"]))}
    valid = gts["valid"].to_numpy()
    err = tables.errors
    values = err[column].to_numpy(dtype=np.float64) * scale
    for _, idx in err.groupby(["scene_id", "im_id", "obj_id"], sort=False).indices.items():
        sub = err.iloc[idx]
        est_ids, est_pos = np.unique(sub["est_id"].to_numpy(), return_inverse=True)
        gt_ids, gt_pos = np.unique(sub["gt_id"].to_numpy(), return_inverse=True)
        E = np.full((len(est_ids), len(gt_ids)), np.inf)
        E[est_pos, gt_pos] = values[idx]
        scores = np.zeros(len(est_ids))
        scores[est_pos] = sub["score"].to_numpy()
        # est_id = file order, so a stable sort by score over est_id order breaks ties like bop_toolkit.
        rows = np.array([gt_index[(int(sub["scene_id"].iloc[0]), int(sub["im_id"].iloc[0]), int(g))] for g in gt_ids])
        m = match_group_multi_threshold(scores, E, ths, valid[rows])
        matched[:, rows] |= m
    return matched


def score_error_tables(tables: ErrorTables, config: Bop19Config | None = None) -> Scores:
    """Stage 2: BOP19 recalls and average recalls from error tables (any thresholds, instant)."""
    cfg = config or Bop19Config()
    err, gts, meta = tables.errors, tables.gts, tables.meta
    n_taus = len(meta["vsd_taus"])
    diam = err["obj_id"].map(meta["diameters"]).to_numpy(dtype=np.float64) if len(err) else np.zeros(0)
    ones = np.ones(len(err))
    obj_ids, scene_ids = meta["obj_ids"], meta["scene_ids"]
    g_scene, g_obj, g_valid = gts["scene_id"].to_numpy(), gts["obj_id"].to_numpy(), gts["valid"].to_numpy()

    recalls: dict[str, dict[str, float]] = {}
    per_obj: dict[int, dict[str, list[float]]] = {o: {} for o in obj_ids}
    per_scene: dict[int, dict[str, list[float]]] = {s: {} for s in scene_ids}

    def collect(kind: str, label: str, matched: NDArray[np.bool_], ths: Sequence[float]) -> None:
        for k, th in enumerate(ths):
            sc = calc_localization_scores(scene_ids, obj_ids, g_scene, g_obj, g_valid, matched[k])
            recalls.setdefault(kind, {})[f"{label}th={th}"] = sc.recall
            for o, r in sc.obj_recalls.items():
                per_obj[o].setdefault(kind, []).append(r)
            for s, r in sc.scene_recalls.items():
                per_scene[s].setdefault(kind, []).append(r)

    vsd_ths = np.asarray(cfg.vsd_ths, dtype=np.float64)
    for k in range(n_taus):
        collect("vsd", f"tau={meta['vsd_taus'][k]}_", _match_all(tables, f"vsd_{k}", vsd_ths, ones), cfg.vsd_ths)
    collect("mssd", "", _match_all(tables, "mssd_mm", np.asarray(cfg.mssd_ths), 1.0 / diam if len(err) else ones),
            cfg.mssd_ths)
    collect("mspd", "", _match_all(tables, "mspd_px", np.asarray(cfg.mspd_ths), ones * 640.0 / meta["im_width"]),
            cfg.mspd_ths)

    def mean(values: dict[str, float] | list[float]) -> float:
        vals = list(values.values()) if isinstance(values, dict) else values
        return float(np.mean(vals)) if vals else 0.0

    ar_vsd, ar_mssd, ar_mspd = (mean(recalls.get(k, {})) for k in ("vsd", "mssd", "mspd"))

    def summarize(table: dict[int, dict[str, list[float]]]) -> dict[int, dict[str, float]]:
        out = {}
        for key, kinds in table.items():
            row = {f"ar_{k}": mean(kinds.get(k, [])) for k in ("vsd", "mssd", "mspd")}
            row["ar"] = (row["ar_vsd"] + row["ar_mssd"] + row["ar_mspd"]) / 3.0
            row["targets"] = int((g_valid & ((g_obj if table is per_obj else g_scene) == key)).sum())
            out[int(key)] = row
        return out

    return Scores(
        ar=(ar_vsd + ar_mssd + ar_mspd) / 3.0,
        ar_vsd=ar_vsd,
        ar_mssd=ar_mssd,
        ar_mspd=ar_mspd,
        average_time_per_image=float(meta["average_time_per_image"]),
        recalls=recalls,
        per_object=summarize(per_obj),
        per_scene=summarize(per_scene),
        tables=tables,
    )


def write_scores(scores: Scores, out_dir: str | os.PathLike[str]) -> Path:
    """Write ``scores_bop19.json`` (bop_toolkit keys), ``scores_bop19_details.json`` (recall per
    threshold, per-object and per-scene average recalls) and ``errors_bop19.parquet`` /
    ``gt_bop19.parquet`` (the per-estimate error table), each atomically."""
    from hipose_bop.data.io import save_json_atomic

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_json_atomic(out / "scores_bop19.json", scores.bop_json())
    details = {
        "recalls": scores.recalls,
        "per_object": {str(k): v for k, v in scores.per_object.items()},
        "per_scene": {str(k): v for k, v in scores.per_scene.items()},
    }
    if scores.tables is not None:
        details["meta"] = {k: v for k, v in scores.tables.meta.items() if k != "diameters"}
    save_json_atomic(out / "scores_bop19_details.json", details)
    if scores.tables is not None:
        for name, frame in (("errors_bop19.parquet", scores.tables.errors), ("gt_bop19.parquet", scores.tables.gts)):
            tmp = out / f".{name}.tmp{os.getpid()}"
            frame.to_parquet(tmp, index=False)
            os.replace(tmp, out / name)
    return out / "scores_bop19.json"


def evaluate_bop19(
    results_csv: str | os.PathLike[str],
    dataset_root: str | os.PathLike[str],
    dataset: str | None = None,
    split: str | None = None,
    n_workers: int | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    renderer_factory: Callable[[int, int], Any] | None = None,
    config: Bop19Config | None = None,
    progress: bool = True,
    device: str | None = None,
) -> Scores:
    """Full BOP19 evaluation of a results CSV: dataset from the file name (METHOD_DATASET-SPLIT.csv)
    unless given; errors cached in ``cache_dir`` so re-scoring with other thresholds is instant.
    device: None = numpy (pruned, fastest per CPU core), "cuda" / "cpu" = the torch brute-force MSSD
    and MSPD (same values), "auto" = "cuda" when available."""
    tables = compute_error_tables(results_csv, dataset_root, dataset, split, config, n_workers, cache_dir,
                                  renderer_factory, progress, device)
    return score_error_tables(tables, config)


def config_to_json(config: Bop19Config) -> dict[str, Any]:
    """Plain-JSON form of a config (for logs)."""
    return asdict(config)
