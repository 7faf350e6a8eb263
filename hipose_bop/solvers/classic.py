"""Classic solvers, the paper's baselines (Tab. 1 A0 Kabsch, A1 RANSAC; docs/method.md §5), and the optional
ICP post-step. (Not to be confused with ``baselines/``, the published numbers quoted in the tables.)

All of them map the 16-bit code points (model frame, mm) of the foreground points onto the
observed points (camera frame, mm) and return a ``SolverResult``; failures are explicit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hipose_bop.encoding.regions import RegionTables
from hipose_bop.geometry import kabsch, rt_to_matrix
from hipose_bop.solvers.hierarchical import hard_codes_from_probs
from hipose_bop.solvers.result import SolverResult, failure_result, validate_network_arrays

__all__ = [
    "RansacConfig",
    "IcpConfig",
    "ransac_grid",
    "correspondences_from_arrays",
    "bit_confidence_from_probs",
    "solve_kabsch",
    "solve_ransac",
    "refine_icp",
]

_MIN_POINTS = 4


def _single_threaded(o3d) -> None:
    """Limit open3d to one thread: with several, a seeded RANSAC (and, in the last digits, ICP) gives a
    different pose from run to run (seen on the demo's simulated predictions: A1, A1+icp,
    hipose+icp_plane), so the seed would not fix the result; with one thread it does."""
    o3d.utility.set_max_threads(1)


@dataclass(frozen=True)
class RansacConfig:
    """Open3D RANSAC + Kabsch (A1). Paper: 2 cm max distance, {4..30} points x {500..1500} iterations.

    ``confidence`` is not stated in the paper; Open3D's default 0.999 (also the original code's
    value) allows early termination. ``refit`` adds a Kabsch on all inliers of the RANSAC pose.
    """

    max_distance_mm: float = 20.0
    sample_size: int = 10
    iterations: int = 1000
    confidence: float = 0.999
    seed: int = 0
    refit: bool = True
    mask_threshold: float = 0.5


@dataclass(frozen=True)
class IcpConfig:
    """ICP post-step: model points (sampled encoding vertices, mm) against the observed points
    inside the predicted mask. ``method`` is 'point_to_point' or 'point_to_plane' (model normals
    from ``normal_knn`` neighbours)."""

    method: str = "point_to_point"
    max_distance_mm: float = 10.0
    iterations: int = 30
    n_model_points: int = 5000
    normal_knn: int = 20
    seed: int = 0
    mask_threshold: float = 0.5

    def __post_init__(self) -> None:
        if self.method not in ("point_to_point", "point_to_plane"):
            raise ValueError(f"IcpConfig.method must be 'point_to_point' or 'point_to_plane'; got {self.method!r}")


def ransac_grid(seed: int = 0) -> list[RansacConfig]:
    """The supplementary's preset sweep: sample sizes {4, 6, 8, 10, 20, 30} x iterations {500, 1000, 1500}."""
    return [
        RansacConfig(sample_size=n, iterations=it, seed=seed)
        for it in (500, 1000, 1500)
        for n in (4, 6, 8, 10, 20, 30)
    ]


def bit_confidence_from_probs(code_prob: NDArray[np.floating]) -> NDArray[np.float64]:
    """Per-point code confidence (N,) in [0.5, 1]: geometric mean over bits of max(p, 1 - p)."""
    c = np.maximum(code_prob, 1.0 - code_prob).astype(np.float64)
    return np.exp(np.log(np.clip(c, 1e-12, 1.0)).mean(axis=1))


def correspondences_from_arrays(
    xyz_m: ArrayLike, mask_prob: ArrayLike, code_prob: ArrayLike, tables: RegionTables, mask_threshold: float = 0.5
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Foreground 16-bit correspondences with a defined code point.

    Returns model points (M, 3) mm, observed points (M, 3) mm, their indices (M,) into the input,
    and weights (M,) = mask_prob x bit confidence.
    """
    xyz, mask, code = validate_network_arrays(xyz_m, mask_prob, code_prob, "baseline solver")
    idx = np.flatnonzero(mask > mask_threshold)
    codes = hard_codes_from_probs(code[idx])
    model = tables.code_points_mm[codes]
    ok = ~np.isnan(model[:, 0])
    idx, model = idx[ok], model[ok]
    observed = 1000.0 * xyz[idx].astype(np.float64)
    weights = mask[idx].astype(np.float64) * bit_confidence_from_probs(code[idx])
    return model, observed, idx, weights


def _result_from_fit(
    R: NDArray[np.float64], t: NDArray[np.float64], n_input: int, used: NDArray[np.int64], start: float, **diag
) -> SolverResult:
    mask = np.zeros(n_input, dtype=bool)
    mask[used] = True
    diagnostics = {"n_final": int(used.size), "time_s": time.perf_counter() - start, **diag}
    return SolverResult(R=R, t_mm=t, success=True, inlier_mask=mask, diagnostics=diagnostics)


def solve_kabsch(
    xyz_m: ArrayLike,
    mask_prob: ArrayLike,
    code_prob: ArrayLike,
    tables: RegionTables,
    weighted: bool = False,
    mask_threshold: float = 0.5,
) -> SolverResult:
    """A0: one (optionally confidence-weighted) Kabsch on all foreground 16-bit correspondences."""
    start = time.perf_counter()
    model, observed, idx, weights = correspondences_from_arrays(xyz_m, mask_prob, code_prob, tables, mask_threshold)
    n_input = np.asarray(xyz_m).shape[0]
    if idx.size < _MIN_POINTS:
        return failure_result(n_input, "too few points with a defined code", n_foreground=int(idx.size))
    fit = kabsch(model, observed, weights if weighted else None)
    if not fit.success:
        return failure_result(n_input, "degenerate (collinear) correspondences", n_foreground=int(idx.size))
    return _result_from_fit(fit.R, fit.t, n_input, idx, start, n_foreground=int(idx.size))


def solve_ransac(
    xyz_m: ArrayLike,
    mask_prob: ArrayLike,
    code_prob: ArrayLike,
    tables: RegionTables,
    config: RansacConfig = RansacConfig(),
) -> SolverResult:
    """A1: Open3D ``registration_ransac_based_on_correspondence`` (identity correspondences,
    point-to-point, no scaling), seeded with ``o3d.utility.random.seed``, then a Kabsch refit on
    the correspondences within ``max_distance_mm`` of the RANSAC pose."""
    import open3d as o3d  # heavy import: only when RANSAC is used

    _single_threaded(o3d)
    start = time.perf_counter()
    model, observed, idx, _ = correspondences_from_arrays(
        xyz_m, mask_prob, code_prob, tables, config.mask_threshold
    )
    n_input = np.asarray(xyz_m).shape[0]
    if idx.size < max(_MIN_POINTS, 3):
        return failure_result(n_input, "too few points with a defined code", n_foreground=int(idx.size))
    check = kabsch(model, observed)  # cheap rank check: RANSAC cannot fix collinear input
    if not check.success:
        return failure_result(n_input, "degenerate (collinear) correspondences", n_foreground=int(idx.size))
    reg = o3d.pipelines.registration
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model))
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(observed))
    corres = o3d.utility.Vector2iVector(np.repeat(np.arange(idx.size, dtype=np.int32)[:, None], 2, axis=1))
    o3d.utility.random.seed(int(config.seed))
    result = reg.registration_ransac_based_on_correspondence(
        source,
        target,
        corres,
        float(config.max_distance_mm),
        reg.TransformationEstimationPointToPoint(False),
        int(min(config.sample_size, idx.size)),
        [],
        reg.RANSACConvergenceCriteria(int(config.iterations), float(config.confidence)),
    )
    T = np.asarray(result.transformation)
    R, t = T[:3, :3].copy(), T[:3, 3].copy()
    residual = np.linalg.norm(model @ R.T + t - observed, axis=1)
    inliers = np.flatnonzero(residual < config.max_distance_mm)
    if inliers.size < _MIN_POINTS:
        return failure_result(n_input, "RANSAC found fewer than 4 inliers", n_foreground=int(idx.size))
    if config.refit:
        fit = kabsch(model[inliers], observed[inliers])
        if not fit.success:
            return failure_result(n_input, "degenerate inlier set", n_foreground=int(idx.size))
        R, t = fit.R, fit.t
    return _result_from_fit(
        R, t, n_input, idx[inliers], start, n_foreground=int(idx.size), ransac_fitness=float(result.fitness)
    )


def refine_icp(
    result: SolverResult,
    xyz_m: ArrayLike,
    mask_prob: ArrayLike,
    model_points_mm: ArrayLike,
    config: IcpConfig = IcpConfig(),
) -> SolverResult:
    """Refine any solver's pose with Open3D ICP between the model points (mm, model frame) and the
    observed points inside the predicted mask (mm, camera frame).

    The observed (partial) cloud is registered onto the full model and the result inverted: every
    observed point has a true match on the model, whereas model points on the hidden side would
    drag a model-to-scene ICP off. Point-to-plane uses model normals from ``normal_knn`` neighbours.
    A failed input stays failed; an ICP without a finite pose keeps the input pose.
    """
    import open3d as o3d  # heavy import (~2 s): only when ICP is used

    _single_threaded(o3d)
    if not result.success:
        return result
    start = time.perf_counter()
    xyz = np.asarray(xyz_m, dtype=np.float64)
    mask = np.asarray(mask_prob)
    observed = 1000.0 * xyz[mask > config.mask_threshold]
    model = np.asarray(model_points_mm, dtype=np.float64)
    if model.ndim != 2 or model.shape[1] != 3:
        raise ValueError(f"refine_icp: model_points_mm must be (M, 3); got {model.shape}")
    if observed.shape[0] < _MIN_POINTS or model.shape[0] < _MIN_POINTS:
        return result
    if model.shape[0] > config.n_model_points:
        rng = np.random.default_rng(config.seed)
        model = model[rng.choice(model.shape[0], config.n_model_points, replace=False)]
    reg = o3d.pipelines.registration
    scene = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(observed))
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model))
    estimation: o3d.pipelines.registration.TransformationEstimation
    if config.method == "point_to_plane":
        target.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(config.normal_knn))
        estimation = reg.TransformationEstimationPointToPlane()
    else:
        estimation = reg.TransformationEstimationPointToPoint(False)
    icp = reg.registration_icp(
        scene,
        target,
        float(config.max_distance_mm),
        np.linalg.inv(rt_to_matrix(result.R, result.t_mm)),
        estimation,
        reg.ICPConvergenceCriteria(max_iteration=int(config.iterations)),
    )
    T_scene_to_model = np.asarray(icp.transformation, dtype=np.float64)
    if not np.isfinite(T_scene_to_model).all() or icp.fitness == 0.0:
        return result
    T = np.linalg.inv(T_scene_to_model).astype(np.float64, copy=False)  # float64 already: no copy
    diagnostics = dict(result.diagnostics)
    diagnostics.update(
        icp_fitness=float(icp.fitness),
        icp_rmse_mm=float(icp.inlier_rmse),
        time_s=float(diagnostics.get("time_s", 0.0)) + time.perf_counter() - start,
    )
    return SolverResult(
        R=T[:3, :3].copy(),
        t_mm=T[:3, 3].copy(),
        success=True,
        inlier_mask=result.inlier_mask,
        diagnostics=diagnostics,
        levels=result.levels,
    )
