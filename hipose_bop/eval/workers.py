"""The error stage's workers, shared by the BOP'19 and BOP'24 engines: the per-image jobs, the per-process
worker that measures every (estimate, GT) pair of an image (the measurements of
:mod:`hipose_bop.eval.error_types`), the process pool that runs it (spawned interpreters, torn down on any
error or signal) and the rule that decides whether spawning pays off at all.

A worker keeps its dataset, eval models and renderers for every image it is handed; the GT depth renders
are made once per GT and reused for every estimate of its object.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing as mp
import os
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import resource_tracker
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipose_bop.data import BopDataset
from hipose_bop.data.bop import Mesh, load_mesh_geometry
from hipose_bop.data.gt_info import compute_gt_info_for_image
from hipose_bop.metrics.pose_error import PointModel
from hipose_bop.metrics.symmetry import get_symmetry_transformations, symmetries_to_arrays

from .error_types import MEASUREMENTS, ErrorConfig

__all__ = [
    "EstimateGroup",
    "EvalModel",
    "ImageJob",
    "ImageWorker",
    "WorkerSetup",
    "auto_workers",
    "default_renderer_factory",
    "iter_image_errors",
    "sigint_ignored_in_children",
    "spawn_pool",
]

Rows = list[dict[str, Any]]


@dataclass
class EstimateGroup:
    """The kept estimates of one object in one image, in est_id order."""

    obj_id: int
    est_ids: list[int]  # index in file order within the (scene, im, obj) group
    scores: list[float]
    R: NDArray[np.float64]  # (E, 3, 3)
    t: NDArray[np.float64]  # (E, 3) mm


@dataclass
class ImageJob:
    """One task of the error stage: the estimate groups of one image."""

    scene_id: int
    im_id: int
    groups: list[EstimateGroup]


@dataclass
class WorkerSetup:
    """What a worker needs to measure the pairs of any image (pickled into every spawned worker)."""

    datasets_root: str
    dataset: str
    split: str
    config: ErrorConfig  # a Bop19Config
    delta_mm: float  # VSD delta, resolved for the dataset
    renderer_factory: Callable[[int, int], Any] | None
    device: str | None = None
    # MEASUREMENTS to compute; the columns of the others are NaN (BOP'24: no VSD, nothing rendered).
    measurements: tuple[str, ...] = tuple(MEASUREMENTS)


def default_renderer_factory(width: int, height: int) -> Any:
    """hipose_bop.render.Renderer(width, height) (imported lazily: it opens a GL context)."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from hipose_bop.render import Renderer  # here: after the platform is set, and only where a GL context is needed

    return Renderer(width, height)


# --------------------------------------------------------------------------------------- the worker


@dataclass
class EvalModel:
    """One object's eval model as the error stage needs it."""

    mesh: Mesh  # vertices_mm (N, 3) and faces (F, 3) only (load_mesh_geometry)
    points: PointModel  # the vertices, indexed for the MSSD / MSPD nearest-point queries
    syms: tuple[NDArray[np.float64], NDArray[np.float64]]  # symmetries: R (S, 3, 3), t (S, 3) mm
    diameter: float  # mm


class ImageWorker:
    """Per-process state of the error stage: the setup, the dataset, the eval models and renderers
    made on first use, and the target instance counts. A spawned pool worker holds one in
    ``_POOL_WORKER`` (set by :func:`_pool_init`); the in-process path makes its own."""

    def __init__(self, setup: WorkerSetup, inst_counts: dict[tuple[int, int], dict[int, int]] | None = None) -> None:
        self.setup = setup
        self.ds = BopDataset(setup.datasets_root, setup.dataset)
        self.inst_counts: dict[tuple[int, int], dict[int, int]] = inst_counts or {}
        self.models: dict[int, EvalModel] = {}
        self.renderer: Any = None  # the custom factory's or the GL renderer, made on first use
        self.renderer_objs: set[int] = set()
        self.cpu_renderer: Any = None  # CpuDepthRenderer, remade when the image size changes

    def model(self, obj_id: int) -> EvalModel:
        if obj_id not in self.models:
            ds = self.ds
            info = ds.models_info("eval")
            if obj_id not in info:
                raise ValueError(f"{ds.models_dir('eval') / 'models_info.json'}: no entry for target object {obj_id}")
            mesh = load_mesh_geometry(ds.model_path(obj_id, "eval"))  # vertices + faces: no trimesh, no normals
            syms = symmetries_to_arrays(get_symmetry_transformations(info[obj_id], self.setup.config.max_sym_disc_step))
            self.models[obj_id] = EvalModel(mesh=mesh, points=PointModel.from_points(mesh.vertices_mm), syms=syms,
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

    def image_errors(self, job: ImageJob) -> tuple[Rows, Rows]:
        """Error rows (one per estimate and GT of its object) and GT rows of one image."""
        ds, setup = self.ds, self.setup
        camera = ds.camera(setup.split, job.scene_id, job.im_id)
        gts = ds.gt(setup.split, job.scene_id, job.im_id)
        taus = setup.config.vsd_taus
        measured = [(m, [c for c, _ in m.columns(taus)]) for name, m in MEASUREMENTS.items()
                    if name in setup.measurements]
        not_measured = {c: float("nan") for name, m in MEASUREMENTS.items() if name not in setup.measurements
                        for c, _ in m.columns(taus)}
        depths = _ImageDepths(self, job, camera.width, camera.height, camera.K)
        rows: Rows = []
        for group in job.groups:
            model = self.model(group.obj_id)
            gt_ids = [i for i, g in enumerate(gts) if g.obj_id == group.obj_id]
            depths.start_group(group.obj_id)
            for e in range(len(group.est_ids)):
                for gt_id in gt_ids:
                    gt = gts[gt_id]
                    pair = _Pair(group.R[e], group.t[e], gt.R, gt.t_mm, camera, model, setup, depths, e, gt_id)
                    row: dict[str, Any] = {
                        "scene_id": job.scene_id, "im_id": job.im_id, "obj_id": group.obj_id,
                        "est_id": group.est_ids[e], "gt_id": gt_id, "score": group.scores[e], **not_measured,
                    }
                    for measurement, columns in measured:
                        row.update(zip(columns, measurement.measure(pair)))
                    rows.append(row)
        return rows, self.gt_rows(job, gts, camera, camera.K)

    def gt_rows(self, job: ImageJob, gts: Sequence[Any], camera: Any, K: NDArray) -> Rows:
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


class _ImageDepths:
    """The depth maps VSD needs in one image, each made on first use: the test depth (once per image)
    and, for the current estimate group, each estimate's and each GT's render (once per group)."""

    def __init__(self, worker: ImageWorker, job: ImageJob, width: int, height: int, K: NDArray) -> None:
        self.worker, self.job, self.width, self.height, self.K = worker, job, width, height, K
        self.test: NDArray | None = None
        self.obj_id = -1  # the current group's object
        self.est: dict[int, NDArray] = {}  # estimate index in the group -> render
        self.gt: dict[int, NDArray] = {}  # gt_id -> render

    def start_group(self, obj_id: int) -> None:
        self.obj_id, self.est, self.gt = obj_id, {}, {}

    def image(self) -> NDArray:
        if self.test is None:
            setup = self.worker.setup
            self.test = self.worker.ds.depth_mm(setup.split, self.job.scene_id, self.job.im_id)
        return self.test

    def render(self, cache: dict[int, NDArray], key: int, R: NDArray, t_mm: NDArray) -> NDArray:
        if key not in cache:
            renderer = self.worker.vsd_renderer(self.width, self.height, self.obj_id)
            cache[key] = renderer.render_depth(self.obj_id, R, t_mm, self.K)
        return cache[key]


class _Pair:
    """One (estimate, GT) pair of an image (the :class:`~hipose_bop.eval.error_types.Pair` a measurement reads)."""

    __slots__ = ("R_est", "t_est_mm", "R_gt", "t_gt_mm", "K", "camera_model", "diameter_mm", "points", "syms",
                 "device", "config", "vsd_delta_mm", "_depths", "_est_index", "_gt_id")

    def __init__(self, R_est: NDArray, t_est_mm: NDArray, R_gt: NDArray, t_gt_mm: NDArray, camera: Any,
                 model: EvalModel, setup: WorkerSetup, depths: _ImageDepths, est_index: int, gt_id: int) -> None:
        self.R_est, self.t_est_mm, self.R_gt, self.t_gt_mm = R_est, t_est_mm, R_gt, t_gt_mm
        self.K, self.camera_model = camera.K, camera.model
        self.diameter_mm, self.points, self.syms = model.diameter, model.points, model.syms
        self.device, self.config, self.vsd_delta_mm = setup.device, setup.config, setup.delta_mm
        self._depths, self._est_index, self._gt_id = depths, est_index, gt_id

    def image_depth_mm(self) -> NDArray:
        return self._depths.image()

    def est_depth_mm(self) -> NDArray:
        return self._depths.render(self._depths.est, self._est_index, self.R_est, self.t_est_mm)

    def gt_depth_mm(self) -> NDArray:
        return self._depths.render(self._depths.gt, self._gt_id, self.R_gt, self.t_gt_mm)


class _LazyGlDepth:
    """The worker's GL renderer, opened only when the CPU rasteriser hands a pose over."""

    def __init__(self, worker: ImageWorker, width: int, height: int) -> None:
        self.worker, self.width, self.height = worker, width, height

    def render_depth(self, obj_id: int, R: Any, t_mm: Any, K: Any, im_size: Any = None) -> NDArray:
        return self.worker.gl_renderer(self.width, self.height, obj_id).render_depth(obj_id, R, t_mm, K,
                                                                                     im_size=im_size)


# ----------------------------------------------------------------------------------------- the pool


@contextlib.contextmanager
def sigint_ignored_in_children() -> Iterator[None]:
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


# The spawned pool worker's state (None in the parent process and before _pool_init has run).
_POOL_WORKER: ImageWorker | None = None


def _pool_init(setup: WorkerSetup, inst_counts: dict[tuple[int, int], dict[int, int]]) -> None:
    """Initializer of a spawned pool worker."""
    global _POOL_WORKER  # noqa: PLW0603 (one state object per worker process, set once here)
    _die_with_parent()
    _POOL_WORKER = ImageWorker(setup, inst_counts)


def _worker_run(job: ImageJob) -> tuple[Rows, Rows]:
    if _POOL_WORKER is None:
        raise RuntimeError("_worker_run: this process was not initialised by _pool_init")
    return _POOL_WORKER.image_errors(job)


def spawn_pool(n_workers: int, setup: WorkerSetup,
               inst_counts: dict[tuple[int, int], dict[int, int]]) -> ProcessPoolExecutor:
    """A pool of ``n_workers`` spawned interpreters, each holding an :class:`ImageWorker` of ``setup``
    (fresh interpreters: GL contexts do not survive fork). An executor, unlike mp.Pool, fails with
    BrokenProcessPool instead of hanging when a worker dies (e.g. a script calling this outside an
    ``if __name__ == "__main__":`` guard). The workers start on the first submit: do that inside
    :func:`sigint_ignored_in_children`."""
    with sigint_ignored_in_children():
        return ProcessPoolExecutor(n_workers, mp_context=mp.get_context("spawn"), initializer=_pool_init,
                                   initargs=(setup, inst_counts))


def iter_image_errors(jobs: Sequence[ImageJob], setup: WorkerSetup, inst_counts: dict[tuple[int, int], dict[int, int]],
                      n_workers: int) -> Iterator[tuple[Rows, Rows]]:
    """(error rows, GT rows) of each job, in completion order: in this process (``n_workers <= 1``,
    with a worker object of its own) or in spawned workers, which are torn down on any error, signal
    or early exit of the consumer (shared by the BOP19 and BOP24 stages)."""
    if n_workers <= 1:
        worker = ImageWorker(setup, inst_counts)
        for job in jobs:
            yield worker.image_errors(job)
        return
    pool = spawn_pool(n_workers, setup, inst_counts)
    try:
        with sigint_ignored_in_children():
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


# Start-up cost of one spawned worker (interpreter, numpy/scipy/pandas/numba imports, cached numba
# functions, dataset JSON) and the cost of one (estimate, GT) pair, measured on 2 loaded cores (see
# benchmarks/bench_small_submission.py): spawning pays off only when the pairs take longer than that.
_SPAWN_S = 2.5
_PAIR_S = {True: 0.006, False: 0.0008}  # with VSD (CPU rasteriser, 2 renders shared per GT), MSSD+MSPD only


def auto_workers(n_workers: int | None, n_jobs: int, n_pairs: int, with_vsd: bool) -> int:
    """Processes for the error stage, one image per task: ``n_workers`` when given (at most one per
    image); None = automatic: 1 (no spawn at all) while the work of ``n_pairs`` pairs is below twice the
    start-up cost of a worker, else about one worker per start-up cost of work, up to all cores."""
    if n_workers is not None:
        return max(1, min(int(n_workers), n_jobs))
    work_s = n_pairs * _PAIR_S[with_vsd]
    if work_s < 2 * _SPAWN_S:
        return 1
    return max(1, min(os.cpu_count() or 1, n_jobs, int(work_s // _SPAWN_S)))
