"""BOP pose errors with bop_toolkit's argument order and units (``bop_toolkit_lib/pose_error.py``).

Units: vertices, translations and depth in mm, rotations (3, 3), K (3, 3); errors in mm (add, adi,
mssd, te), px (mspd, proj), degrees (re) or unitless (vsd, cus). Semantics follow docs/bop_rules.md §2 to
the letter; speed comes from exact reformulations, not approximations:

- MSSD: for a fixed symmetry the distance ``|A x + b|`` is convex in x, so its maximum over the
  vertices is attained on a convex-hull vertex; the hull (scipy.spatial.ConvexHull) is computed once
  per model (:class:`PointModel`).
- MSSD and MSPD: symmetries are pruned with exact lower bounds. The maximum over a subset of vertices
  never exceeds the maximum over all vertices, so a symmetry whose subset maximum already reaches the
  best full value cannot be the minimiser and is skipped.
- ADI: the nearest-neighbour search structure is built once per model in the model frame (the query
  points are moved into the estimate's frame by R_e^T, which preserves distances for a rotation);
  bop_toolkit builds a new tree on every call. The structure (:mod:`hipose_bop.metrics.nearest`) is a
  grid whose cells list the only points that can be nearest to a query in the cell (provably, with
  float-rounding margins), scanned by a compiled kernel; queries far from the model use a cKDTree. The
  distances equal a full cKDTree query to float64 rounding. Non-orthonormal R_e falls back to
  bop_toolkit's construction, and a raw (N, 3) array to a tree on the estimated points per call.
- VSD: distances and visibility are evaluated only on the pixels where either rendered depth is
  non-zero; every other pixel is outside both visibility masks by definition.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull, QhullError, cKDTree

from hipose_bop._numba_cache import njit
from hipose_bop.metrics.symmetry import symmetries_to_arrays
from hipose_bop.visibility import (
    depth_to_dist_mm,
    estimate_visib_mask_est,
    estimate_visib_mask_gt,
    pixel_rays,
    ray_dist_mm,
)

if TYPE_CHECKING:
    from hipose_bop.metrics.nearest import NearestGrid

__all__ = [
    "DepthRenderer",
    "PointModel",
    "as_point_model",
    "add",
    "adi",
    "mssd",
    "mspd",
    "re",
    "te",
    "proj",
    "cus",
    "vsd",
    "vsd_from_depths",
    "depth_im_to_dist_im",
    "estimate_visib_mask_gt",
    "estimate_visib_mask_est",
    "overlapping_sphere_projections",
]


# ADI calls per PointModel answered by the bounded cKDTree query before the exact grid is built: the
# grid costs ~1.3 s once and then ~2 ms per call instead of ~25 ms, so it pays off after ~50 calls.
ADI_GRID_AFTER_CALLS = 32


class DepthRenderer(Protocol):
    """Anything with ``render_depth(obj_id, R, t_mm, K) -> (H, W) float32 mm`` (0 = background)."""

    def render_depth(self, obj_id: int, R: NDArray[np.float64], t_mm: NDArray[np.float64],
                     K: NDArray[np.float64]) -> NDArray[np.float32]: ...


def _vec3(name: str, value: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size != 3:
        raise ValueError(f"{name} must hold 3 numbers (mm); got shape {arr.shape}")
    return arr.reshape(3)


def _mat3(name: str, value: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3, 3) and arr.size != 9:
        raise ValueError(f"{name} must be a (3, 3) matrix; got shape {arr.shape}")
    arr = arr.reshape(3, 3)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values")
    return arr


def _farthest_point_subset(pts: NDArray[np.float64], count: int) -> NDArray[np.int64]:
    """Deterministic farthest-point sampling of ``count`` indices (starting at the point farthest from
    the centroid); spreads the pruning probes over the whole hull."""
    n = len(pts)
    if n <= count:
        return np.arange(n)
    chosen = np.empty(count, dtype=np.int64)
    chosen[0] = int(np.argmax(np.sum((pts - pts.mean(0)) ** 2, axis=1)))
    dist = np.sum((pts - pts[chosen[0]]) ** 2, axis=1)
    for k in range(1, count):  # loop over probes (<= 64), each step vectorised over points
        chosen[k] = int(np.argmax(dist))
        dist = np.minimum(dist, np.sum((pts - pts[chosen[k]]) ** 2, axis=1))
    return chosen


@dataclass
class PointModel:
    """Per-model precomputation shared by every error call.

    pts: (N, 3) float64 mm (the evaluation vertices, e.g. models_eval); hull_idx: (H,) indices of the
    convex-hull vertices (all points if the hull is degenerate); probe_idx: (P,) indices into pts of
    a farthest-point subset of the hull used for lower bounds.
    """

    pts: NDArray[np.float64]
    hull_idx: NDArray[np.int64]
    probe_idx: NDArray[np.int64]
    _tree: cKDTree | None = field(default=None, repr=False)
    _nearest: NearestGrid | None = field(default=None, repr=False)
    _adi_calls: int = field(default=0, repr=False)

    @classmethod
    def from_points(cls, pts: ArrayLike, n_probe: int = 48) -> PointModel:
        arr = np.ascontiguousarray(np.asarray(pts, dtype=np.float64))
        if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
            raise ValueError(f"model points must be a non-empty (N, 3) array (mm); got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError("model points contain non-finite values")
        try:
            hull_idx = np.asarray(ConvexHull(arr).vertices, dtype=np.int64)
        except (QhullError, ValueError):
            # Flat or tiny point sets have no 3D hull: every point stays a candidate (still exact).
            hull_idx = np.arange(len(arr), dtype=np.int64)
        probe_idx = hull_idx[_farthest_point_subset(arr[hull_idx], n_probe)]
        return cls(arr, hull_idx, probe_idx)

    @property
    def hull_pts(self) -> NDArray[np.float64]:
        return self.pts[self.hull_idx]

    @property
    def probe_pts(self) -> NDArray[np.float64]:
        return self.pts[self.probe_idx]

    @property
    def tree(self) -> cKDTree:
        """cKDTree on the model-frame points (built on first use)."""
        if self._tree is None:
            self._tree = cKDTree(self.pts)
        return self._tree

    @property
    def nearest(self) -> NearestGrid:
        """Exact nearest-point grid on the model-frame points, for ADI (built on first use: about 1.2-1.7 s
        and 45-80 MB for 30k points, at most ~100 MB; its fallback for far queries is :attr:`tree`)."""
        if self._nearest is None:
            from hipose_bop.metrics.nearest import NearestGrid  # numba loads only when ADI needs it

            self._nearest = NearestGrid.build(self.pts, tree=self.tree)
        return self._nearest


def as_point_model(pts: ArrayLike | PointModel) -> PointModel:
    """Pass a PointModel through; wrap a raw (N, 3) array (pass a PointModel to reuse the hull)."""
    return pts if isinstance(pts, PointModel) else PointModel.from_points(pts)


def _raw_points(pts: ArrayLike | PointModel) -> NDArray[np.float64]:
    if isinstance(pts, PointModel):
        return pts.pts
    arr = np.asarray(pts, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
        raise ValueError(f"pts must be a non-empty (N, 3) array (mm); got shape {arr.shape}")
    return arr


def _transform(pts: NDArray[np.float64], R: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    return pts @ R.T + t


def _project(pts: NDArray[np.float64], K: NDArray[np.float64], R: NDArray[np.float64],
             t: NDArray[np.float64]) -> NDArray[np.float64]:
    """bop_toolkit ``misc.project_pts``: P = K [R|t], then divide by the third row; (N, 2) px."""
    uvw = pts @ (K @ R).T + K @ t
    return uvw[:, :2] / uvw[:, 2:3]


def _project_many(pts: NDArray[np.float64], K: NDArray[np.float64], R: NDArray[np.float64],
                  t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Projections (S, N, 2) for S poses R (S, 3, 3), t (S, 3)."""
    KR = K[None] @ R
    Kt = t @ K.T
    uvw = pts[None] @ np.swapaxes(KR, 1, 2) + Kt[:, None, :]
    return uvw[..., :2] / uvw[..., 2:3]


@njit(cache=True)
def _max_projection_distances(pts, P_e, P_g):  # pragma: no cover - numba
    """max over the points of |pi(P_e x) - pi(P_g[s] x)| px for each s: pts (N, 3), P_e (3, 4), P_g (S, 3, 4)
    (P = [K R | K t]); one pass, no (S, N, 3) temporaries."""
    n_syms, n_pts = P_g.shape[0], pts.shape[0]
    out = np.zeros(n_syms)
    for i in range(n_pts):
        x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
        w = P_e[2, 0] * x + P_e[2, 1] * y + P_e[2, 2] * z + P_e[2, 3]
        ue = (P_e[0, 0] * x + P_e[0, 1] * y + P_e[0, 2] * z + P_e[0, 3]) / w
        ve = (P_e[1, 0] * x + P_e[1, 1] * y + P_e[1, 2] * z + P_e[1, 3]) / w
        for s in range(n_syms):
            P = P_g[s]
            wg = P[2, 0] * x + P[2, 1] * y + P[2, 2] * z + P[2, 3]
            du = ue - (P[0, 0] * x + P[0, 1] * y + P[0, 2] * z + P[0, 3]) / wg
            dv = ve - (P[1, 0] * x + P[1, 1] * y + P[1, 2] * z + P[1, 3]) / wg
            d2 = du * du + dv * dv
            if d2 > out[s] or d2 != d2:  # NaN propagates, as np.max does
                out[s] = d2
    return np.sqrt(out)


# With this few symmetries the hull/probe lower bounds cannot prune: one compiled pass over every vertex.
_MSPD_DIRECT_MAX_SYMS = 4


def _min_of_max_pruned(
    n_syms: int,
    levels: Sequence[Callable[[NDArray[np.int64]], NDArray[np.float64]]],
    chunk: int = 16,
) -> float:
    """min over s of f(s) where ``levels[-1](ids)`` is the exact f and every earlier level returns a
    lower bound of f (the max over a vertex subset). Exact: a symmetry is discarded only when one of
    its lower bounds is already >= a value f(s') actually attained."""
    ids = np.arange(n_syms)
    exact = levels[-1]
    if len(levels) == 1 or n_syms <= chunk:
        return float(np.min(exact(ids)))
    lb = levels[0](ids)
    order = np.argsort(lb, kind="stable")
    best = float(exact(order[:1])[0])
    cand = order[1:]
    cand_lb = lb[cand]
    for level in levels[1:-1]:
        cand = cand[cand_lb < best]
        if cand.size == 0:
            return best
        cand_lb = level(cand)
        resort = np.argsort(cand_lb, kind="stable")
        cand, cand_lb = cand[resort], cand_lb[resort]
    for start in range(0, cand.size, chunk):  # chunks of candidates, cheapest bound first
        if cand_lb[start] >= best:
            break  # sorted bounds: no later candidate can beat best
        block = cand[start : start + chunk]
        block = block[cand_lb[start : start + chunk] < best]
        best = min(best, float(np.min(exact(block))))
    return best


# ----------------------------------------------------------------------------------------- errors


def add(R_e: ArrayLike, t_e: ArrayLike, R_g: ArrayLike, t_g: ArrayLike, pts: ArrayLike | PointModel) -> float:
    """Average Distance of model points (ADD) [mm]: mean over x of |(R_e x + t_e) - (R_g x + t_g)|."""
    P = _raw_points(pts)
    e = _transform(P, _mat3("R_e", R_e), _vec3("t_e", t_e)) - _transform(P, _mat3("R_g", R_g), _vec3("t_g", t_g))
    return float(np.linalg.norm(e, axis=1).mean())


def _is_rotation(R: NDArray[np.float64], tol: float = 1e-9) -> bool:
    return bool(np.max(np.abs(R.T @ R - np.eye(3))) < tol and np.linalg.det(R) > 0)


def adi(R_e: ArrayLike, t_e: ArrayLike, R_g: ArrayLike, t_g: ArrayLike, pts: ArrayLike | PointModel) -> float:
    """ADD-S / ADI [mm]: mean over GT-posed vertices of the distance to the nearest estimate-posed
    vertex (bop_toolkit: cKDTree on the estimated points, queried with the GT points, k = 1)."""
    R_e, t_e, R_g, t_g = _mat3("R_e", R_e), _vec3("t_e", t_e), _mat3("R_g", R_g), _vec3("t_g", t_g)
    model = pts if isinstance(pts, PointModel) else None
    P = _raw_points(pts)
    if model is not None and _is_rotation(R_e):
        # Nearest neighbour is rigid-invariant: search the model-frame points with R_e^T (x_gt - t_e).
        model._adi_calls += 1
        if model._nearest is not None or model._adi_calls > ADI_GRID_AFTER_CALLS:
            # The precomputed exact grid (terms in the grid's order; the mean is the same).
            return float(model.nearest.rigid_distances(R_g, t_g, R_e, t_e).mean())
        # Few calls so far: the grid's one-off build (~1.3 s for 30k points) would not pay off yet.
        query = (_transform(P, R_g, t_g) - t_e) @ R_e
        # |q_i - x_i| is attained by a model point (x_i itself): an exact starting bound per query.
        bound = float(np.sqrt(np.sum((query - P) ** 2, axis=1)).max()) * (1 + 1e-9) + 1e-9
        # Queries in the tree's leaf order (x_i's position) keep consecutive searches in cache.
        order = model.tree.indices
        return float(np.mean(model.tree.query(query[order], k=1, distance_upper_bound=bound)[0]))
    pts_gt = _transform(P, R_g, t_g)
    pts_est = _transform(P, R_e, t_e)
    dist, _ = cKDTree(pts_est).query(pts_gt, k=1)
    return float(np.mean(dist))


def mssd(R_e: ArrayLike, t_e: ArrayLike, R_g: ArrayLike, t_g: ArrayLike, pts: ArrayLike | PointModel,
         syms: Any) -> float:
    """Maximum Symmetry-aware Surface Distance [mm]:
    min over s of max over x of |(R_e x + t_e) - (R_g (R_s x + t_s) + t_g)|.

    syms: bop-style list of {"R", "t"} (see get_symmetry_transformations) or (R (S,3,3), t (S,3)).
    """
    R_e, t_e, R_g, t_g = _mat3("R_e", R_e), _vec3("t_e", t_e), _mat3("R_g", R_g), _vec3("t_g", t_g)
    model = as_point_model(pts)
    R_s, t_s = symmetries_to_arrays(syms)
    R_gs = R_g[None] @ R_s
    t_gs = t_s @ R_g.T + t_g
    probe, hull = model.probe_pts, model.hull_pts
    hull_est = _transform(hull, R_e, t_e)
    probe_est = _transform(probe, R_e, t_e)

    def max_dist(points: NDArray[np.float64], points_est: NDArray[np.float64]) -> Callable:
        def fn(ids: NDArray[np.int64]) -> NDArray[np.float64]:
            moved = points[None] @ np.swapaxes(R_gs[ids], 1, 2) + t_gs[ids][:, None, :]
            return np.sqrt(np.max(np.sum((points_est[None] - moved) ** 2, axis=2), axis=1))
        return fn

    return _min_of_max_pruned(len(R_s), [max_dist(probe, probe_est), max_dist(hull, hull_est)])


def mspd(R_e: ArrayLike, t_e: ArrayLike, R_g: ArrayLike, t_g: ArrayLike, K: ArrayLike,
         pts: ArrayLike | PointModel, syms: Any,
         project: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None) -> float:
    """Maximum Symmetry-aware Projection Distance [px]:
    min over s of max over x of |pi(K, R_e, t_e, x) - pi(K, R_g R_s, R_g t_s + t_g, x)|.

    project: a non-pinhole camera's projection of camera-frame points (..., 3) mm to pixels (..., 2)
    (HOT3D's fisheye cameras, as bop_toolkit ``pose_error_htt.mspd``); None projects with K."""
    R_e, t_e, R_g, t_g = _mat3("R_e", R_e), _vec3("t_e", t_e), _mat3("R_g", R_g), _vec3("t_g", t_g)
    K = _mat3("K", K)
    model = as_point_model(pts)
    R_s, t_s = symmetries_to_arrays(syms)
    R_gs = R_g[None] @ R_s
    t_gs = t_s @ R_g.T + t_g
    project_many: Callable[..., NDArray[np.float64]]
    if project is None and len(R_s) <= _MSPD_DIRECT_MAX_SYMS:
        P_e = np.concatenate([K @ R_e, (K @ t_e)[:, None]], axis=1)
        P_g = np.concatenate([K[None] @ R_gs, (t_gs @ K.T)[:, :, None]], axis=2)
        return float(np.min(_max_projection_distances(model.pts, P_e, P_g)))
    if project is None:
        proj_est = _project(model.pts, K, R_e, t_e)
        project_many = functools.partial(_project_many, K=K)
    else:
        camera_project = project
        proj_est = camera_project(model.pts @ R_e.T + t_e)

        def project_many(points: NDArray[np.float64], R: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray:
            return camera_project(points[None] @ np.swapaxes(R, 1, 2) + t[:, None, :])

    def max_px(index: NDArray[np.int64] | None) -> Callable:
        points = model.pts if index is None else model.pts[index]
        est = proj_est if index is None else proj_est[index]

        def fn(ids: NDArray[np.int64]) -> NDArray[np.float64]:
            out = np.empty(len(ids))
            step = max(1, 2_000_000 // (3 * len(points)))  # bound the (S, N, 3) temporaries
            for start in range(0, len(ids), step):
                sub = ids[start : start + step]
                moved = project_many(points, R=R_gs[sub], t=t_gs[sub])
                out[start : start + step] = np.sqrt(np.max(np.sum((est[None] - moved) ** 2, axis=2), axis=1))
            return out
        return fn

    # Projection distances are not convex in x, so the exact level is every vertex; the hull and its
    # probes only provide lower bounds.
    return _min_of_max_pruned(len(R_s), [max_px(model.probe_idx), max_px(model.hull_idx), max_px(None)], chunk=4)


def re(R_e: ArrayLike, R_g: ArrayLike) -> float:
    """Rotational error [deg]: arccos((tr(R_e inv(R_g)) - 1) / 2), clipped, with np.linalg.inv as
    in bop_toolkit (GT rotations are not exactly orthonormal)."""
    R_e, R_g = _mat3("R_e", R_e), _mat3("R_g", R_g)
    error_cos = float(0.5 * (np.trace(R_e.dot(np.linalg.inv(R_g))) - 1.0))
    error_cos = min(1.0, max(-1.0, error_cos))
    return float(np.rad2deg(np.arccos(error_cos)))


def te(t_e: ArrayLike, t_g: ArrayLike) -> float:
    """Translational error [mm]: |t_g - t_e|."""
    return float(np.linalg.norm(_vec3("t_g", t_g) - _vec3("t_e", t_e)))


def proj(R_e: ArrayLike, t_e: ArrayLike, R_g: ArrayLike, t_g: ArrayLike, K: ArrayLike,
         pts: ArrayLike | PointModel) -> float:
    """Average projection distance [px]: mean over x of |pi_e(x) - pi_g(x)|."""
    P = _raw_points(pts)
    K = _mat3("K", K)
    e = _project(P, K, _mat3("R_e", R_e), _vec3("t_e", t_e)) - _project(P, K, _mat3("R_g", R_g), _vec3("t_g", t_g))
    return float(np.linalg.norm(e, axis=1).mean())


def cus(R_e: ArrayLike, t_e: ArrayLike, R_g: ArrayLike, t_g: ArrayLike, K: ArrayLike,
        renderer: DepthRenderer, obj_id: int) -> float:
    """Complement over Union of rendered Silhouettes: 1 - |M_e & M_g| / |M_e | M_g| (1 if empty)."""
    K = _mat3("K", K)
    mask_e = renderer.render_depth(obj_id, _mat3("R_e", R_e), _vec3("t_e", t_e), K) > 0
    mask_g = renderer.render_depth(obj_id, _mat3("R_g", R_g), _vec3("t_g", t_g), K) > 0
    union = int(np.count_nonzero(mask_e | mask_g))
    if union == 0:
        return 1.0
    return 1.0 - int(np.count_nonzero(mask_e & mask_g)) / float(union)


# -------------------------------------------------------------------------------------------- VSD
# Distance images and visibility masks are hipose_bop.visibility's (shared with GT-info); the toolkit's
# names are kept here: depth_im_to_dist_im, estimate_visib_mask_gt, estimate_visib_mask_est.
depth_im_to_dist_im = depth_to_dist_mm


def _check_depth(name: str, depth: ArrayLike, shape: tuple[int, ...] | None) -> NDArray:
    arr = np.asarray(depth)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be an (H, W) depth image in mm; got shape {arr.shape}")
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} has shape {arr.shape}; expected {shape} like depth_test")
    return arr


def vsd_from_depths(
    depth_est: ArrayLike,
    depth_gt: ArrayLike,
    depth_test: ArrayLike,
    K: ArrayLike,
    delta: float,
    taus: Sequence[float] | ArrayLike,
    normalized_by_diameter: bool,
    diameter: float,
    cost_type: str = "step",
) -> list[float]:
    """VSD for already rendered depths (H, W) [mm]; one error per tau (docs/bop_rules.md §2, vsd steps 2-4).

    Only pixels where depth_est > 0 or depth_gt > 0 can be visible, so the distance images and masks
    are computed there alone (same values as the full-image computation).
    """
    d_test_im = _check_depth("depth_test", depth_test, None)
    d_est_im = _check_depth("depth_est", depth_est, d_test_im.shape)
    d_gt_im = _check_depth("depth_gt", depth_gt, d_test_im.shape)
    K = _mat3("K", K)
    taus_arr = np.asarray(taus, dtype=np.float64).reshape(-1)
    if cost_type not in ("step", "tlinear"):
        raise ValueError(f"vsd: cost_type must be 'step' or 'tlinear'; got {cost_type!r}")
    flat_est, flat_gt = d_est_im.reshape(-1), d_gt_im.reshape(-1)
    roi = np.flatnonzero((flat_est > 0) | (flat_gt > 0))
    if roi.size == 0:
        return [1.0] * len(taus_arr)
    width = d_test_im.shape[1]
    ray_x, ray_y = pixel_rays(roi % width, roi // width, K)
    dist_test = ray_dist_mm(ray_x, ray_y, d_test_im.reshape(-1)[roi])
    dist_gt = ray_dist_mm(ray_x, ray_y, flat_gt[roi])
    dist_est = ray_dist_mm(ray_x, ray_y, flat_est[roi])
    visib_gt = estimate_visib_mask_gt(dist_test, dist_gt, delta)
    visib_est = estimate_visib_mask_est(dist_test, dist_est, visib_gt, delta)
    inter = visib_gt & visib_est
    union_count = int(np.count_nonzero(visib_gt | visib_est))
    if union_count == 0:
        return [1.0] * len(taus_arr)
    comp_count = union_count - int(np.count_nonzero(inter))
    dists = np.abs(dist_gt[inter] - dist_est[inter])
    if normalized_by_diameter:
        dists /= diameter
    if cost_type == "step":
        # count(d >= tau) for every tau at once from the sorted distances (exact).
        below = np.searchsorted(np.sort(dists), taus_arr, side="left")
        costs = dists.size - below
    else:
        costs = np.minimum(dists[None, :] / taus_arr[:, None], 1.0).sum(axis=1)
    return [float((c + comp_count) / float(union_count)) for c in costs]


def vsd(
    R_est: ArrayLike,
    t_est: ArrayLike,
    R_gt: ArrayLike,
    t_gt: ArrayLike,
    depth_test: ArrayLike,
    K: ArrayLike,
    delta: float,
    taus: Sequence[float] | ArrayLike,
    normalized_by_diameter: bool,
    diameter: float,
    renderer: DepthRenderer,
    obj_id: int,
    cost_type: str = "step",
) -> list[float]:
    """Visible Surface Discrepancy (bop_toolkit argument order): renders both poses with
    ``renderer.render_depth`` and returns one error per tau (1.0 for each tau when nothing is visible).

    depth_test: (H, W) measured depth in mm (float32 as BOP loads it); delta [mm]; taus relative to
    the diameter when ``normalized_by_diameter``.
    """
    K = _mat3("K", K)
    depth_est = renderer.render_depth(obj_id, _mat3("R_est", R_est), _vec3("t_est", t_est), K)
    depth_gt = renderer.render_depth(obj_id, _mat3("R_gt", R_gt), _vec3("t_gt", t_gt), K)
    return vsd_from_depths(depth_est, depth_gt, depth_test, K, delta, taus, normalized_by_diameter,
                           diameter, cost_type)


def overlapping_sphere_projections(radius: float, p1: ArrayLike, p2: ArrayLike) -> bool:
    """bop_toolkit ``misc.overlapping_sphere_projections``: whether the image projections of two
    spheres of ``radius`` centred at p1, p2 (camera frame, mm) may overlap (False if a z is 0)."""
    p1, p2 = _vec3("p1", p1), _vec3("p2", p2)
    if p1[2] == 0 or p2[2] == 0:
        return False
    proj1 = (p1 / p1[2])[:2]
    proj2 = (p2 / p2[2])[:2]
    proj_dist = np.linalg.norm(proj1 - proj2)
    proj_dist_thresh = radius * (1.0 / p1[2] + 1.0 / p2[2])
    return bool(proj_dist < proj_dist_thresh)
