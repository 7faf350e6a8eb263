"""BOP19 6D localization evaluation (bop_toolkit ``eval_bop19_pose.py`` -> ``eval_calc_errors.py`` ->
``eval_calc_scores.py``; docs/bop_rules.md §4), computed once into error tables and scored from them.

Stage 1 (:func:`compute_error_tables`, parallel over images, cached as parquet): for every BOP19 target
(scene, im, obj) the estimates are sorted by score (stable) and the first ``inst_count`` kept; each kept
estimate is compared with every GT instance of the object in the image: VSD (10 tau), MSSD and MSPD
with the bop_toolkit shortcuts. GT renders are made once per GT and reused for every estimate.
Stage 2 (:func:`score_error_tables`, instant): GT validity by visibility ranking, normalisation (MSSD
/ diameter, MSPD * 640 / W), greedy matching per threshold, recalls and the average recalls.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import json
import multiprocessing as mp
import os
import shutil
import signal
import threading
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from multiprocessing import resource_tracker
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from hipose_bop import __version__
from hipose_bop.atomic import atomic_folder, atomic_path, remove_stale_temps
from hipose_bop.data import BopDataset
from hipose_bop.data.bop import Mesh, load_mesh_geometry
from hipose_bop.data.gt_info import compute_gt_info_for_image
from hipose_bop.data.io import BopFormatError, dumps_strict, ensure_writable_dir, save_json_atomic
from hipose_bop.metrics.batch import metric_backend_device, mspd_batch, mssd_batch
from hipose_bop.metrics.pose_error import PointModel, mspd, mssd, overlapping_sphere_projections, vsd_from_depths
from hipose_bop.metrics.symmetry import get_symmetry_transformations, symmetries_to_arrays
from hipose_bop.results import PoseEstimate, estimates_to_image_times, load_bop19_csv, parse_result_filename

from .matching import calc_localization_scores, match_group_multi_threshold, valid_gt_mask

if TYPE_CHECKING:
    import pandas as pd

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

# Bump when the error computation changes (v2: VSD snaps to 1/256 px as GL; v3: meta holds the input
# warnings, repeated on a cache hit, and refused inputs (no estimate, none on a target image) are never cached).
ENGINE_VERSION = "bop19-errors-v3"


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
    from hipose_bop.render import Renderer  # here: after the platform is set, and only where a GL context is needed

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
    compute_vsd: bool = True  # False for BOP24 (MSSD and MSPD only): VSD columns NaN, nothing rendered


@contextlib.contextmanager
def _sigint_ignored_in_children() -> Iterator[None]:
    """Spawn workers with SIGINT blocked from their first instruction (the mask survives fork and exec;
    the worker then ignores SIGINT in ``_die_with_parent``, which discards a pending one), so a Ctrl-C
    to the process group cannot hit a worker that is still starting up, which would print a fatal
    interpreter error.

    Blocking SIGINT in this thread is not enough for the parent: another thread of the process (e.g.
    torch's) may take a process-directed signal, and Python then runs the handler in this thread at
    the next bytecode, possibly between exec'ing a worker and writing its start-up data, which makes
    the worker die with ``EOFError``. So SIGINT and SIGTERM are also only recorded here and raised
    again when the spawning is done."""
    # Start the resource tracker first: its start-up unblocks SIGINT in this thread when it is done,
    # which inside the block would let the workers spawned after it start with SIGINT deliverable.
    resource_tracker.ensure_running()
    deferred: list[int] = []
    previous: dict[signal.Signals, Any] = {}
    if threading.current_thread() is threading.main_thread():  # handlers can only be set from there
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda signum, _frame: deferred.append(signum))
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)  # None: set outside Python
        if deferred:
            signal.raise_signal(deferred[0])  # now handled as if it had come after the spawning


def _die_with_parent() -> None:
    """In a pool worker: ignore SIGINT (the parent tears the pool down; Ctrl-C reaches the whole process
    group) and, on Linux, get SIGTERM when the parent dies, so a killed evaluation leaves no orphan."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        if os.getppid() == 1:  # the parent died before prctl
            os._exit(1)
    except (OSError, AttributeError):
        pass


@dataclass
class _EvalModel:
    """One object's eval model as the error stage needs it."""

    mesh: Mesh  # vertices_mm (N, 3) and faces (F, 3) only (load_mesh_geometry)
    points: PointModel  # the vertices, indexed for the MSSD / MSPD nearest-point queries
    syms: tuple[NDArray[np.float64], NDArray[np.float64]]  # symmetries: R (S, 3, 3), t (S, 3) mm
    diameter: float  # mm


class _ImageWorker:
    """Per-process state of the error stage: the setup, the dataset, the eval models and renderers
    made on first use, and the target instance counts. A spawned pool worker holds one in
    ``_POOL_WORKER`` (set by :func:`_pool_init`); the in-process path makes its own."""

    def __init__(self, setup: _WorkerSetup, inst_counts: dict[tuple[int, int], dict[int, int]] | None = None) -> None:
        self.setup = setup
        self.ds = BopDataset(setup.root, setup.dataset)
        self.inst_counts: dict[tuple[int, int], dict[int, int]] = inst_counts or {}
        self.models: dict[int, _EvalModel] = {}
        self.renderer: Any = None  # the custom factory's or the GL renderer, made on first use
        self.renderer_objs: set[int] = set()
        self.cpu_renderer: Any = None  # CpuDepthRenderer, remade when the image size changes

    def model(self, obj_id: int) -> _EvalModel:
        if obj_id not in self.models:
            ds = self.ds
            info = ds.models_info("eval")
            if obj_id not in info:
                raise ValueError(f"{ds.models_dir('eval') / 'models_info.json'}: no entry for target object {obj_id}")
            mesh = load_mesh_geometry(ds.model_path(obj_id, "eval"))  # vertices + faces: no trimesh, no normals
            syms = symmetries_to_arrays(get_symmetry_transformations(info[obj_id], self.setup.config.max_sym_disc_step))
            self.models[obj_id] = _EvalModel(mesh=mesh, points=PointModel.from_points(mesh.vertices_mm), syms=syms,
                                             diameter=float(info[obj_id].diameter_mm))
        return self.models[obj_id]

    def gl_renderer(self, width: int, height: int, obj_id: int) -> Any:
        """The custom factory's renderer or the GL renderer, with ``obj_id`` loaded."""
        if self.renderer is None:
            factory = self.setup.renderer_factory or default_renderer_factory
            self.renderer = factory(width, height)
            self.renderer_objs = set()
        if obj_id not in self.renderer_objs:
            mesh = self.model(obj_id).mesh
            self.renderer.add_object(obj_id, mesh.vertices_mm, mesh.faces)
            self.renderer_objs.add(obj_id)
        return self.renderer

    def vsd_renderer(self, width: int, height: int, obj_id: int) -> Any:
        """Depth renderer for VSD: the custom factory's, the GL renderer or the CPU rasteriser."""
        setup = self.setup
        if setup.renderer_factory is not None or setup.config.vsd_renderer == "gl":
            return self.gl_renderer(width, height, obj_id)
        cpu = self.cpu_renderer
        if cpu is None or (cpu.width, cpu.height) != (width, height):
            from hipose_bop.render import CpuDepthRenderer  # lazy: numba kernels load only where VSD is computed

            # 8 subpixel bits: the silhouettes of the toolkit's vispy renderer (llvmpipe / GPUs snap vertices).
            cpu = self.cpu_renderer = CpuDepthRenderer(width, height, fallback=_LazyGlDepth(self, width, height),
                                                       subpixel_bits=8)
        if not cpu.has_object(obj_id):
            mesh = self.model(obj_id).mesh
            cpu.add_object(obj_id, mesh.vertices_mm, mesh.faces)
        return cpu

    def image_errors(self, job: _ImageJob) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        """Error rows and GT rows of one image."""
        ds, setup = self.ds, self.setup
        cfg = setup.config
        camera = ds.camera(setup.split, job.scene_id, job.im_id)
        K = camera.K
        gts = ds.gt(setup.split, job.scene_id, job.im_id)
        depth_test: NDArray | None = None
        n_taus = len(cfg.vsd_taus)
        rows: list[dict[str, Any]] = []
        for group in job.groups:
            model = self.model(group.obj_id)
            diameter = model.diameter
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
                    if not setup.compute_vsd:
                        errs = [float("nan")] * n_taus
                    elif overlapping_sphere_projections(0.5 * diameter, t_e, gt.t_mm):
                        if depth_test is None:
                            depth_test = ds.depth_mm(setup.split, job.scene_id, job.im_id)
                        renderer = self.vsd_renderer(camera.width, camera.height, group.obj_id)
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
                    row["mspd_px"] = _mspd(R_e, t_e, gt.R, gt.t_mm, K, model, setup.device, camera.model)
                    rows.append(row)
        gt_rows = self.gt_rows(job, gts, camera, K)
        return rows, gt_rows

    def gt_rows(self, job: _ImageJob, gts: Sequence[Any], camera: Any, K: NDArray) -> list[dict[str, Any]]:
        """GT records with visibility fractions where the ranking needs them (more instances than
        inst_count); taken from scene_gt_info.json when present, otherwise computed like calc_gt_info."""
        ds, setup = self.ds, self.setup
        counts: dict[int, int] = self.inst_counts.get((job.scene_id, job.im_id), {})
        obj_ids = [g.obj_id for g in gts]
        need = any(obj_ids.count(o) > c for o, c in counts.items())
        visib: list[float] = [float("nan")] * len(gts)
        if need:
            if ds.has_gt_info(setup.split, job.scene_id):
                visib = [info.visib_fract for info in ds.gt_info(setup.split, job.scene_id, job.im_id)]
            else:
                depth = ds.depth_mm(setup.split, job.scene_id, job.im_id)
                renderer = self.gl_renderer(camera.width, camera.height, next(iter(counts)))
                models = {o: self.model(o).mesh for o in counts}
                infos = compute_gt_info_for_image(renderer, models, gts, K, depth, (camera.width, camera.height))
                # Non-target objects may lack a model; they are never valid, so 0 keeps the ranking.
                visib = [0.0 if r is None else r.info.visib_fract for r in infos]
        return [
            {"scene_id": job.scene_id, "im_id": job.im_id, "gt_id": i, "obj_id": o, "visib_fract": visib[i]}
            for i, o in enumerate(obj_ids)
        ]


class _LazyGlDepth:
    """The worker's GL renderer, opened only when the CPU rasteriser hands a pose over."""

    def __init__(self, worker: _ImageWorker, width: int, height: int) -> None:
        self.worker, self.width, self.height = worker, width, height

    def render_depth(self, obj_id: int, R: Any, t_mm: Any, K: Any, im_size: Any = None) -> NDArray:
        return self.worker.gl_renderer(self.width, self.height, obj_id).render_depth(obj_id, R, t_mm, K,
                                                                                     im_size=im_size)


def _mssd(R_e: NDArray, t_e: NDArray, R_g: NDArray, t_g: NDArray, model: _EvalModel, device: str | None) -> float:
    if device is None:
        return mssd(R_e, t_e, R_g, t_g, model.points, model.syms)
    return float(mssd_batch(R_e[None], t_e[None], R_g[None], t_g[None], model.points, model.syms, device)[0])


def _mspd(R_e: NDArray, t_e: NDArray, R_g: NDArray, t_g: NDArray, K: NDArray, model: _EvalModel,
          device: str | None, camera_model: Any = None) -> float:
    if camera_model is not None:  # a fisheye camera (HOT3D): pose_error_htt.mspd, on the CPU as the toolkit
        return mspd(R_e, t_e, R_g, t_g, K, model.points, model.syms, project=camera_model.project)
    if device is None:
        return mspd(R_e, t_e, R_g, t_g, K, model.points, model.syms)
    return float(mspd_batch(R_e[None], t_e[None], R_g[None], t_g[None], K, model.points, model.syms, device)[0])


# The spawned pool worker's state (None in the parent process and before _pool_init has run).
_POOL_WORKER: _ImageWorker | None = None


def _pool_init(setup: _WorkerSetup, inst_counts: dict[tuple[int, int], dict[int, int]]) -> None:
    """Initializer of a spawned pool worker."""
    global _POOL_WORKER  # noqa: PLW0603 (one state object per worker process, set once here)
    _die_with_parent()
    _POOL_WORKER = _ImageWorker(setup, inst_counts)


def _worker_run(job: _ImageJob) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    if _POOL_WORKER is None:
        raise RuntimeError("_worker_run: this process was not initialised by _pool_init")
    return _POOL_WORKER.image_errors(job)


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


def _file_digest(h: Any, path: Path) -> None:
    """Feed a file's name and content (or its absence) into a hash."""
    h.update(path.name.encode() + b"\0")
    if not path.is_file():
        h.update(b"<absent>")
        return
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            h.update(chunk)


def digest_inputs(h: Any, results_csv: Path, ds: BopDataset, split: str, targets_filename: str,
                  obj_ids: Iterable[int], images: Sequence[tuple[int, int]], with_camera_and_depth: bool) -> None:
    """Feed ``h`` (a hashlib object) the content of the input files of an evaluation, in a fixed order:
    the results CSV, the targets file, models_info.json and each object's eval PLY, (the dataset camera
    file,) per scene of ``images`` scene_gt.json, scene_gt_info.json and scene_camera.json, (and each
    image's depth PNG). Shared by the BOP19 and BOP24 cache keys."""
    _file_digest(h, results_csv)
    _file_digest(h, ds.targets_path(targets_filename))
    _file_digest(h, ds.models_dir("eval") / "models_info.json")
    for obj_id in sorted(obj_ids):
        _file_digest(h, ds.model_path(obj_id, "eval"))
    camera_file = ds.camera_file_path(split)
    if with_camera_and_depth and camera_file is not None:
        _file_digest(h, camera_file)
    for scene_id in sorted({s for s, _ in images}):
        ds.digest_scene(h, split, scene_id, ("scene_gt", "scene_gt_info", "scene_camera"))
    if with_camera_and_depth:
        for scene_id, im_id in images:
            ds.digest_image(h, split, scene_id, im_id, "depth")


def _cache_key(results_csv: Path, ds: BopDataset, split: str, targets: Sequence[Any], cfg: Bop19Config,
               delta: float, allow_non_rotation: bool = False) -> str:
    """Content hash of every input the error tables depend on: the results CSV, the target list, the
    eval models (models_info.json + each target object's PLY), the dataset camera file and per target
    scene scene_gt.json, scene_gt_info.json and scene_camera.json (K, depth_scale), each target
    image's depth PNG, the dataset parameters, the evaluation parameters and the code version. The
    dataset's location is not part of it: a moved dataset keeps its cache, an edited one never hits."""
    h = hashlib.sha256()
    images = sorted({(t.scene_id, t.im_id) for t in targets})
    digest_inputs(h, results_csv, ds, split, cfg.targets_filename, {t.obj_id for t in targets}, images,
                  with_camera_and_depth=True)
    h.update(json.dumps([ENGINE_VERSION, __version__, ds.name, split, delta, repr(ds.params), cfg.vsd_taus,
                         cfg.vsd_normalized_by_diameter, cfg.vsd_cost, cfg.max_sym_disc_step,
                         cfg.targets_filename, cfg.vsd_renderer, allow_non_rotation]).encode())
    return h.hexdigest()[:20]


def _load_cached_tables(cache_path: Path) -> ErrorTables | None:
    """Error tables of a cache folder; None (with a warning, the folder removed) when it is corrupt."""
    if not cache_path.is_dir():
        return None
    try:
        meta = json.loads((cache_path / "meta.json").read_text(encoding="utf-8"))
        meta["diameters"] = {int(k): v for k, v in meta["diameters"].items()}
        import pandas as pd  # lazy: see compute_error_tables (spawned workers never need pandas)

        return ErrorTables(pd.read_parquet(cache_path / "errors.parquet"),
                           pd.read_parquet(cache_path / "gts.parquet"), meta)
    except Exception as error:  # any corruption (JSON, parquet, missing file): recompute
        warnings.warn(f"{cache_path}: corrupt evaluation cache ({type(error).__name__}: "
                      f"{str(error).splitlines()[0] if str(error) else ''}); recomputing", stacklevel=3)
        shutil.rmtree(cache_path, ignore_errors=True)
        return None


def _clean_stale_tmp(cache_dir: Path) -> None:
    """Remove ``errors_*`` stage folders (``.errors_<key>.tmp<PID>.<random>``; ``errors_<key>.tmp<PID>``
    from earlier versions) left by evaluations that were killed (PID no longer alive)."""
    remove_stale_temps(cache_dir, "errors_*", include_own=True)


def _check_target_models(ds: BopDataset, targets: Sequence[Any],
                         targets_filename: str = "test_targets_bop19.json") -> dict[int, Any]:
    """Every target object needs an eval model and a models_info entry (else its recall would be a silent 0)."""
    info = ds.models_info("eval")
    info_path = ds.models_dir("eval") / "models_info.json"
    for obj_id in sorted({t.obj_id for t in targets}):
        if obj_id not in info:
            raise BopFormatError(f"{info_path}: no entry for target object {obj_id} "
                                 f"(every object of {ds.targets_path(targets_filename)} needs one)")
        if not ds.has_model(obj_id, "eval"):
            raise BopFormatError(f"{ds.model_path(obj_id, 'eval')}: model of target object {obj_id} not found "
                                 "(every target object needs an eval model)")
    return info


def _untargeted_messages(estimates: Sequence[PoseEstimate], targets: Sequence[Any],
                         obj_ids: Sequence[int]) -> list[str]:
    """One message per kind of estimate that cannot score: unknown object, scene or image (bop_toolkit
    ignores them silently), with the count and the first one; without the file name (see :func:`_warn`)."""
    scenes = {t.scene_id for t in targets}
    images = {(t.scene_id, t.im_id) for t in targets}
    known = set(obj_ids)
    kinds: dict[str, list[PoseEstimate]] = {}
    for est in estimates:
        if est.obj_id not in known:
            kinds.setdefault("unknown object", []).append(est)
        elif est.scene_id not in scenes:
            kinds.setdefault("scene without targets", []).append(est)
        elif (est.scene_id, est.im_id) not in images:
            kinds.setdefault("image without targets", []).append(est)
    return [f"{len(ests)} estimate(s) for a {kind} are ignored (first: scene {ests[0].scene_id} image "
            f"{ests[0].im_id} object {ests[0].obj_id})" for kind, ests in kinds.items()]


def _warn(results_csv: Path, messages: Iterable[str]) -> None:
    """Warn ``results_csv: message`` for each message (computed now, or kept in a cached table's meta)."""
    for message in messages:
        warnings.warn(f"{results_csv}: {message}", stacklevel=3)


def _warn_untargeted(estimates: Sequence[PoseEstimate], targets: Sequence[Any], obj_ids: Sequence[int],
                     results_csv: Path) -> list[str]:
    """Warn about estimates that cannot score (:func:`_untargeted_messages`); returns the messages."""
    messages = _untargeted_messages(estimates, targets, obj_ids)
    _warn(results_csv, messages)
    return messages


def require_estimates_on_targets(estimates: Sequence[PoseEstimate], images: Iterable[tuple[int, int]],
                                 results_csv: Path, split: str, targets_path: Path) -> None:
    """Refuse a results file that cannot score anything: no estimate at all (``check-submission``
    refuses it too), or none on an image of the targets file (another split, image set or dataset: the
    toolkit would score 0 without a word). Estimates only partly outside the targets are warned about
    (:func:`_untargeted_messages`)."""
    if not estimates:
        raise BopFormatError(f"{results_csv}: the result file holds no estimates (only the header); "
                             "expected one line per pose estimate")
    target_images = set(images)
    if any((e.scene_id, e.im_id) in target_images for e in estimates):
        return
    est_images = {(e.scene_id, e.im_id) for e in estimates}
    first = min(est_images)
    raise BopFormatError(
        f"{results_csv}: none of its {len(estimates)} estimates on {len(est_images)} images (first: scene "
        f"{first[0]} image {first[1]}) falls on one of the {len(target_images)} target images of {targets_path} "
        f"(split '{split}'); it would score 0. Check the dataset and split of the file name "
        "(METHOD_DATASET-SPLIT.csv), --dataset, --split and the targets file")


def dataset_and_split(results_csv: Path, dataset_root: str | os.PathLike[str], dataset: str | None,
                      split: str | None) -> tuple[BopDataset, str]:
    """The dataset and split a results file is scored on: the arguments when given, else its BOP file
    name (``METHOD_DATASET-SPLIT[_TYPE].csv``); a name that does not parse is an error only when
    ``dataset`` is not given. A ``split`` that is not the one the name gives is refused
    (:func:`_check_split_of_name`)."""
    name = None
    try:
        name = parse_result_filename(results_csv)
    except ValueError:
        if dataset is None:
            raise
    ds = BopDataset(dataset_root, dataset or name.dataset)  # type: ignore[union-attr]  # name set unless dataset
    if name is not None and split is not None and name.dataset == ds.name:  # a name of another dataset says nothing
        _check_split_of_name(results_csv, ds, name.split, name.split_type, split)
    return ds, _resolve_split(ds, name.split if name else None, name.split_type if name else None, split)


def _check_split_of_name(results_csv: Path, ds: BopDataset, name_split: str, name_split_type: str | None,
                         split: str) -> None:
    """A split asked for must be the one the file name gives (the toolkit scores a file on the split of its
    name and nothing else): the same split folder when the name has a split type, else any type of the
    same split (``hb-test`` with ``test_kinect``). Another split has other GT under the same scene and
    image ids (a PBR split), so its score would be wrong without a word."""
    if name_split_type is not None:
        named = ds.resolve_split(name_split, name_split_type)
        if split == named:
            return
    else:
        named = name_split
        if split == name_split or split.startswith(f"{name_split}_"):
            return
    raise BopFormatError(f"{results_csv}: the file name gives split '{named}' but split '{split}' was asked for "
                         "(--split); a results file is scored on the split of its name "
                         "(METHOD_DATASET-SPLIT[-TYPE].csv): rename the file or leave --split out")


def _resolve_split(ds: BopDataset, name_split: str | None, name_split_type: str | None, split: str | None) -> str:
    """The split folder: ``--split``, else the file name's split and split type, the split type
    defaulting to the registry's (``hb-test`` -> ``test_primesense``, ``tudl-train`` -> ``train_render``),
    as bop_toolkit's ``get_split_params``."""
    return split if split is not None else ds.resolve_split(name_split, name_split_type)


def scene_image_widths(ds: BopDataset, split: str, scene_ids: Iterable[int]) -> dict[str, int]:
    """{scene id: W of the evaluation images} (MSPD's 640/W factor is per scene: HOT3D's Quest3 and Aria
    scenes differ), as JSON-ready string keys."""
    return {str(int(s)): int(ds.image_size(split, int(s))[0]) for s in scene_ids}


def mspd_scale(meta: dict[str, Any], scene_ids: Any) -> NDArray[np.float64]:
    """640 / W per row of ``scene_ids`` (eval_calc_scores: MSPD thresholds scale with the image width)."""
    scenes = np.asarray(scene_ids, dtype=np.int64)
    widths = meta.get("im_widths") or {}
    if not widths:
        return np.full(len(scenes), 640.0 / float(meta["im_width"]))
    items = sorted((int(k), 640.0 / float(v)) for k, v in widths.items())  # one per scene, not per row
    known = np.array([k for k, _ in items], dtype=np.int64)
    factor = np.array([f for _, f in items], dtype=np.float64)
    pos = np.clip(np.searchsorted(known, scenes), 0, len(known) - 1)  # vectorised lookup: one per row
    return np.where(known[pos] == scenes, factor[pos], 640.0 / float(meta["im_width"]))


def compute_error_tables(
    results_csv: str | os.PathLike[str],
    dataset_root: str | os.PathLike[str],
    *,
    dataset: str | None = None,
    split: str | None = None,
    config: Bop19Config | None = None,
    n_workers: int | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    renderer_factory: Callable[[int, int], Any] | None = None,
    progress: bool = True,
    device: str | None = None,
    allow_non_rotation: bool = False,
) -> ErrorTables:
    """Stage 1: per-estimate VSD / MSSD / MSPD errors against every GT of the same object, for the
    BOP19 targets only. n_workers: processes, one image per task (None = automatic: in this process
    for small submissions, else up to all cores; 1 = in this process; more than one spawns
    interpreters, so scripts must call this under an ``if __name__ == "__main__":`` guard);
    cache_dir: where the error tables are cached (keyed by the content of every input, see
    :func:`_cache_key`; checked writable before any computation);
    allow_non_rotation: score rotation matrices that are not rotations, with a warning."""
    cfg = config or Bop19Config()
    results_csv = Path(results_csv)
    root = Path(dataset_root)
    ds, split = dataset_and_split(results_csv, root, dataset, split)
    dataset = ds.name
    refusal = ds.entry.bop19_refusal()
    if refusal is not None:
        raise BopFormatError(f"{results_csv}: {refusal}")
    delta = float(cfg.vsd_delta_mm if cfg.vsd_delta_mm is not None else ds.params.vsd_delta_mm)  # type: ignore[arg-type]

    targets = ds.targets_bop19(cfg.targets_filename)
    _check_target_models(ds, targets, cfg.targets_filename)
    cache_path = None
    if cache_dir is not None:
        cache_root = ensure_writable_dir(cache_dir, "evaluation cache folder")
        _clean_stale_tmp(cache_root)
        key = _cache_key(results_csv, ds, split, targets, cfg, delta, allow_non_rotation)
        cache_path = cache_root / f"errors_{key}"
        cached = _load_cached_tables(cache_path)
        if cached is not None:
            _warn(results_csv, cached.meta.get("warnings", []))
            return cached

    estimates = load_bop19_csv(results_csv, allow_non_rotation=allow_non_rotation)
    require_estimates_on_targets(estimates, ((t.scene_id, t.im_id) for t in targets), results_csv, split,
                                 ds.targets_path(cfg.targets_filename))
    times = estimates_to_image_times(estimates, results_csv)
    input_warnings = _warn_untargeted(estimates, targets, ds.params.obj_ids or list(ds.models_info("eval")),
                                      results_csv)
    jobs = _build_jobs(estimates, targets)
    inst_counts: dict[tuple[int, int], dict[int, int]] = {}
    for t in targets:
        inst_counts.setdefault((t.scene_id, t.im_id), {})[t.obj_id] = t.inst_count
    setup = _WorkerSetup(str(root), dataset, split, cfg, delta, renderer_factory, metric_backend_device(device))

    n_pairs = sum(len(g.est_ids) * inst_counts.get((j.scene_id, j.im_id), {}).get(g.obj_id, 1)
                  for j in jobs for g in j.groups)  # a lower bound: GTs beyond inst_count are not known yet
    n_workers = _auto_workers(n_workers, len(jobs), n_pairs, with_vsd=True)
    rows: list[dict[str, Any]] = []
    gt_rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(jobs), desc=f"BOP19 errors {dataset}/{split}", unit="im", disable=not progress)
    for r, g in iter_image_errors(jobs, setup, inst_counts, n_workers):
        rows.extend(r)
        gt_rows.extend(g)
        bar.update(1)
    bar.close()

    import pandas as pd  # here, not at module level: spawned workers never need it (~1 s of start-up each)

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
        "im_widths": scene_image_widths(ds, split, scene_ids),
        "vsd_delta_mm": delta,
        "vsd_taus": list(cfg.vsd_taus),
        "diameters": {int(o): float(i.diameter_mm) for o, i in info.items()},
        "obj_ids": [int(o) for o in ds.params.obj_ids] or sorted(info),
        "scene_ids": [int(s) for s in scene_ids],
        "average_time_per_image": -1.0 if times is None else float(np.mean(list(times.values()))),
        "n_estimates": len(estimates),
        "warnings": input_warnings,  # repeated on a cache hit, prefixed with the results file
    }
    tables = ErrorTables(errors, gts, meta)
    if cache_path is not None:
        _save_tables_atomic(cache_path, tables)
    return tables


# Start-up cost of one spawned worker (interpreter, numpy/scipy/pandas/numba imports, cached numba
# functions, dataset JSON) and the cost of one (estimate, GT) pair, measured on 2 loaded cores (see
# benchmarks/bench_small_submission.py): spawning pays off only when the pairs take longer than that.
_SPAWN_S = 2.5
_PAIR_S = {True: 0.006, False: 0.0008}  # with VSD (CPU rasteriser, 2 renders shared per GT), MSSD+MSPD only


def _auto_workers(n_workers: int | None, n_jobs: int, n_pairs: int, with_vsd: bool) -> int:
    """Processes for the error stage, one image per task: ``n_workers`` when given (at most one per
    image); None = automatic: 1 (no spawn at all) while the work of ``n_pairs`` pairs is below twice the
    start-up cost of a worker, else about one worker per start-up cost of work, up to all cores."""
    if n_workers is not None:
        return max(1, min(int(n_workers), n_jobs))
    work_s = n_pairs * _PAIR_S[with_vsd]
    if work_s < 2 * _SPAWN_S:
        return 1
    return max(1, min(os.cpu_count() or 1, n_jobs, int(work_s // _SPAWN_S)))


def iter_image_errors(jobs: Sequence[Any], setup: _WorkerSetup, inst_counts: dict,
                      n_workers: int) -> Iterator[tuple[list[dict[str, Any]], list[dict[str, Any]]]]:
    """(error rows, GT rows) of each job, in completion order: in this process (``n_workers <= 1``,
    with a worker object of its own) or in spawned workers, which are torn down on any error, signal
    or early exit of the consumer (shared by the BOP19 and BOP24 stages)."""
    if n_workers <= 1:
        worker = _ImageWorker(setup, inst_counts)
        for job in jobs:
            yield worker.image_errors(job)
        return
    # Fresh interpreters (spawn): GL contexts do not survive fork. An executor, unlike mp.Pool, fails
    # with BrokenProcessPool instead of hanging when a worker dies (e.g. a script calling this
    # outside an `if __name__ == "__main__":` guard).
    with _sigint_ignored_in_children():
        pool = ProcessPoolExecutor(n_workers, mp_context=mp.get_context("spawn"), initializer=_pool_init,
                                   initargs=(setup, inst_counts))
    try:
        with _sigint_ignored_in_children():
            futures = [pool.submit(_worker_run, job) for job in jobs]  # the workers are spawned here
        for future in as_completed(futures):
            yield future.result()
    except BaseException:
        _kill_pool(pool)  # SIGINT/SIGTERM, a failed image or a consumer that stopped: no worker may outlive this
        raise
    pool.shutdown(wait=True)


def _kill_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel pending images and terminate the workers now (shutdown(wait=True) would finish them all)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        if proc.is_alive():
            proc.terminate()
    for proc in processes:
        proc.join(timeout=5)
        if proc.is_alive():
            proc.kill()
            proc.join(timeout=5)


def _error_columns(n_taus: int) -> list[str]:
    return (["scene_id", "im_id", "obj_id", "est_id", "gt_id", "score"]
            + [f"vsd_{k}" for k in range(n_taus)] + ["mssd_mm", "mspd_px"])


def _group_positions(frame: pd.DataFrame, keys: list[str], *,
                     sort: bool) -> list[tuple[tuple[Any, ...], NDArray[np.intp]]]:
    """(key values, row positions (n,)) of every group of ``frame.groupby(keys)``, in pandas' order.
    The casts only tell the type checker what pandas returns (its stub: a Hashable key, loose positions)."""
    return [(cast(tuple[Any, ...], key), cast(NDArray[np.intp], idx))
            for key, idx in frame.groupby(keys, sort=sort).indices.items()]


def _valid_flags(gts: pd.DataFrame, inst_counts: dict[tuple[int, int], dict[int, int]]) -> NDArray[np.bool_]:
    valid = np.zeros(len(gts), dtype=bool)
    for (scene_id, im_id), idx in _group_positions(gts, ["scene_id", "im_id"], sort=False):
        sub = gts.iloc[idx]
        visib = sub["visib_fract"].to_numpy()
        counts = inst_counts.get((int(scene_id), int(im_id)), {})
        valid[idx] = valid_gt_mask(sub["obj_id"].to_numpy(), None if np.isnan(visib).all() else visib, counts)
    return valid


def _save_tables_atomic(path: Path, tables: ErrorTables) -> None:
    """Cache the tables as one folder, swapped in whole; if another run cached the same key first,
    theirs stays. A cache that cannot be written (OSError) is skipped: it only saves time."""
    with contextlib.suppress(OSError), atomic_folder(path, if_exists="keep") as stage:
        tables.errors.to_parquet(stage / "errors.parquet", index=False)
        tables.gts.to_parquet(stage / "gts.parquet", index=False)
        (stage / "meta.json").write_text(dumps_strict(tables.meta, where=str(path / "meta.json"), indent=1,
                                                      sort_keys=True))


# ------------------------------------------------------------------------------------ stage 2


def _match_groups(tables: ErrorTables) -> list[tuple[NDArray, NDArray, NDArray, int, int, NDArray, NDArray]]:
    """Per (scene, im, obj) group of the error table: row indices, estimate / GT position of each row,
    the group's shape, the estimates' scores and the GT rows in ``tables.gts``. Computed once per
    table and reused by every error column (plain arrays: pandas indexing per group was most of stage 2)."""
    cached = getattr(tables, "_match_groups_cache", None)
    if cached is not None and cached[0] is tables.errors:
        return cached[1]
    gts, err = tables.gts, tables.errors
    gt_index = {key: i for i, key in enumerate(zip(gts["scene_id"].tolist(), gts["im_id"].tolist(),
                                                   gts["gt_id"].tolist()))}
    scene, im = err["scene_id"].to_numpy(), err["im_id"].to_numpy()
    est, gt, score = err["est_id"].to_numpy(), err["gt_id"].to_numpy(), err["score"].to_numpy(dtype=np.float64)
    groups = []
    for _, idx in _group_positions(err, ["scene_id", "im_id", "obj_id"], sort=False):
        est_ids, est_pos = np.unique(est[idx], return_inverse=True)
        gt_ids, gt_pos = np.unique(gt[idx], return_inverse=True)
        scores = np.zeros(len(est_ids))
        scores[est_pos] = score[idx]
        s0, i0 = int(scene[idx[0]]), int(im[idx[0]])
        rows = np.array([gt_index[(s0, i0, int(g))] for g in gt_ids])
        groups.append((idx, est_pos.reshape(-1), gt_pos.reshape(-1), len(est_ids), len(gt_ids), scores, rows))
    tables._match_groups_cache = (tables.errors, groups)  # type: ignore[attr-defined]  # a private cache slot
    return groups


def _match_all(tables: ErrorTables, column: str, ths: NDArray[np.float64], scale: NDArray[np.float64]) -> NDArray:
    """Matched flags (T, n_gts) for one error column (errors multiplied by ``scale`` per row)."""
    gts = tables.gts
    matched = np.zeros((len(ths), len(gts)), dtype=bool)
    if len(tables.errors) == 0:
        return matched
    valid = gts["valid"].to_numpy()
    values = tables.errors[column].to_numpy(dtype=np.float64) * scale
    for idx, est_pos, gt_pos, n_est, n_gt, scores, rows in _match_groups(tables):
        E = np.full((n_est, n_gt), np.inf)
        E[est_pos, gt_pos] = values[idx]
        # est_id = file order, so a stable sort by score over est_id order breaks ties like bop_toolkit.
        matched[:, rows] |= match_group_multi_threshold(scores, E, ths, valid[rows])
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
    collect("mspd", "", _match_all(tables, "mspd_px", np.asarray(cfg.mspd_ths), mspd_scale(meta, err["scene_id"])),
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
            with atomic_path(out / name) as tmp:
                frame.to_parquet(tmp, index=False)
    return out / "scores_bop19.json"


def evaluate_bop19(
    results_csv: str | os.PathLike[str],
    dataset_root: str | os.PathLike[str],
    *,
    dataset: str | None = None,
    split: str | None = None,
    config: Bop19Config | None = None,
    n_workers: int | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    renderer_factory: Callable[[int, int], Any] | None = None,
    progress: bool = True,
    device: str | None = None,
    allow_non_rotation: bool = False,
) -> Scores:
    """Full BOP19 evaluation of a results CSV: dataset from the file name (METHOD_DATASET-SPLIT.csv)
    unless given; errors cached in ``cache_dir`` so re-scoring with other thresholds is instant.
    device: None = numpy (pruned, fastest per CPU core), "cuda" / "cpu" = the torch brute-force MSSD
    and MSPD (same values), "auto" = "cuda" when available."""
    tables = compute_error_tables(results_csv, dataset_root, dataset=dataset, split=split, config=config,
                                  n_workers=n_workers, cache_dir=cache_dir, renderer_factory=renderer_factory,
                                  progress=progress, device=device, allow_non_rotation=allow_non_rotation)
    return score_error_tables(tables, config)


def config_to_json(config: Bop19Config) -> dict[str, Any]:
    """Plain-JSON form of a config (for logs)."""
    return asdict(config)
