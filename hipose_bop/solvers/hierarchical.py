"""HiPose hierarchical correspondence pruning (paper §3.2-3.4; original code: docs/method.md §4.3).

One vectorised implementation serves the exact reference (``solve_reference``, the configuration
``HierarchicalConfig()`` with ``cumulative=False``) and every ablation variant. Parity notes, all
deliberate (docs/method.md §4.5 / §17.6):

* each level's percentile split runs over **all** foreground points and the next level's Kabsch uses
  only that level's keep (non-cumulative); the pruning accumulates only in the final intersection;
* bit ``initial_bit`` is always trusted; bits below it are never checked;
* a point's prefix gets one bit finer per level starting from its own trust depth;
* points whose trust depth exceeds ``initial_bit + i`` are exempt from pruning at level i;
* the Kabsch here is the original ``best_fit_transform`` (reflection fixed by negating the last row
  of Vt), not ``geometry.kabsch``, because the two can differ in the last bits.

Distances are written component by component (no BLAS matmul) so that their rounding does not
depend on the batch layout: the slow loop implementation in the tests must agree bit for bit.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hipose_bop.encoding.regions import RegionTables, build_region_tables
from hipose_bop.solvers.result import (
    N_BITS,
    LevelStats,
    SolverResult,
    failure_result,
    validate_network_arrays,
)

__all__ = [
    "HierarchicalConfig",
    "kabsch_reference",
    "hard_codes_from_probs",
    "trust_depth_from_probs",
    "solve_hierarchical_arrays",
    "solve_reference",
    "gt_inliers_from_codes",
    "percentile_linear",
]

_MIN_POINTS = 4  # the original fails for <= 4 points
_RANK_TOL = 1e-9


@dataclass(frozen=True)
class HierarchicalConfig:
    """Settings of the hierarchical solver; the defaults are the paper's A2 = the original code.

    Attributes:
        initial_bit: region_bit n in [0, 16]; level 0 uses prefixes of k_p + 1 >= n + 1 bits.
            16 means "directly use the 16th bit": no pruning, one Kabsch on all 16-bit points.
        percentile: inlier threshold percentile over all foreground distances (50 = median).
        use_mean: use the mean distance instead of the percentile (ablation C0).
        trust_band: a bit is uncertain iff 0.5 - band < p < 0.5 + band (B0-B2: 0.08, 0.06, 0.04).
        mask_threshold: foreground iff mask_prob > this.
        cumulative: improvement (not in the original): each level's Kabsch uses only the points
            never marked as outliers so far (paper Eq. 3 read cumulatively) instead of the last keep.
        gt_tolerance_mm: a correspondence is true when within this distance of GT (paper Tab. 2).
        exact_distances: True computes ||R q + t - x|| as the original does; False uses the
            equivalent ||q - R^T (x - t)|| (one transform per point instead of per region member,
            about 2x faster distances, same maths, different last-bit rounding).
    """

    initial_bit: int = 10
    percentile: float = 50.0
    use_mean: bool = False
    trust_band: float = 0.02
    mask_threshold: float = 0.5
    cumulative: bool = False
    gt_tolerance_mm: float = 10.0
    exact_distances: bool = True

    def __post_init__(self) -> None:
        if not 0 <= self.initial_bit <= N_BITS:
            raise ValueError(f"HierarchicalConfig.initial_bit must be in [0, 16]; got {self.initial_bit}")
        if not 0.0 <= self.percentile <= 100.0:
            raise ValueError(f"HierarchicalConfig.percentile must be in [0, 100]; got {self.percentile}")
        if not 0.0 <= self.trust_band <= 0.5:
            raise ValueError(f"HierarchicalConfig.trust_band must be in [0, 0.5]; got {self.trust_band}")


def kabsch_reference(
    A: NDArray[np.float64], B: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The original ``best_fit_transform``: R (3, 3), t (3,), singular values (3,) with B ≈ R A + t.

    A, B: (M, 3) float64, M >= 1. Reflections are fixed by negating the last row of Vt (as in the
    original), which differs from ``geometry.kabsch``'s diag(1, 1, det) only in rounding.
    Centroids are ``sum / M``, which is exactly what ``np.mean`` computes, without its overhead;
    the sign of det(R) comes from the 3x3 cofactor formula (|det R| = 1, so the sign is robust).
    """
    count = A.shape[0]
    centroid_a = A.sum(axis=0) / count
    centroid_b = B.sum(axis=0) / count
    AA = A - centroid_a
    BB = B - centroid_b
    H = np.dot(AA.T, BB)
    U, S, Vt = np.linalg.svd(H)
    R = np.dot(Vt.T, U.T)
    if _det3(R) < 0:
        Vt[2, :] *= -1
        R = np.dot(Vt.T, U.T)
    t = centroid_b - np.dot(R, centroid_a)
    return R, t, S


def _det3(M: NDArray[np.float64]) -> float:
    return float(
        M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1])
        - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2] * M[2, 0])
        + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0])
    )


def percentile_linear(values: NDArray[np.float64], pct: float) -> float:
    """``np.percentile(values, pct)`` (method 'linear') for a 1-D float64 array, bit for bit, with
    one partition and none of the generic overhead (numpy's own formula: virtual index
    (n - 1) q, floor/next indices, lerp with the t >= 0.5 branch). NaN input gives NaN. The tests
    check it against ``np.percentile`` bit for bit, so a numpy change would be caught."""
    n = values.shape[0]
    q = np.true_divide(pct, 100)
    virtual = (n - 1) * q
    previous = int(np.floor(virtual))
    gamma = virtual - previous
    previous = min(max(previous, 0), n - 1)
    following = min(previous + 1, n - 1)
    if virtual < 0:
        previous = following = 0
        gamma = 0.0
    elif virtual >= n - 1:
        previous = following = n - 1
        gamma = 0.0
    part = np.partition(values, (previous, following))
    if np.isnan(values).any():
        return float("nan")
    a, b = part[previous], part[following]
    diff = b - a
    return float(b - diff * (1 - gamma)) if gamma >= 0.5 else float(a + diff * gamma)


def hard_codes_from_probs(code_prob: NDArray[np.floating], bit_threshold: float = 0.5) -> NDArray[np.int64]:
    """Integer codes (N,) from bit probabilities (N, 16), bit 0 = MSB, bit set iff p > threshold."""
    weights = np.int64(1) << np.arange(N_BITS - 1, -1, -1, dtype=np.int64)
    return (code_prob > bit_threshold).astype(np.int64) @ weights


def trust_depth_from_probs(code_prob: NDArray[np.floating], initial_bit: int, trust_band: float) -> NDArray[np.int64]:
    """Trust depth k_p (N,) in [n, 15]: the last index of the first confident run from bit n
    (k_p = n when bit n itself is uncertain; bits < n are never checked; docs/method.md §4.3)."""
    n = initial_bit
    tail = code_prob[:, n:]
    # Comparisons against Python floats run in the array's dtype (float32 stays float32), as in the original.
    uncertain = (tail > 0.5 - trust_band) & (tail < 0.5 + trust_band)
    first = np.where(uncertain.any(axis=1), uncertain.argmax(axis=1), N_BITS - n)
    return n + np.maximum(first - 1, 0)


def gt_inliers_from_codes(
    X_mm: NDArray[np.float64],
    codes: NDArray[np.int64],
    code_points_mm: NDArray[np.float64],
    R_gt: ArrayLike,
    t_gt_mm: ArrayLike,
    tolerance_mm: float = 10.0,
) -> NDArray[np.bool_]:
    """(N,) bool: the 16-bit code point under the GT pose lies within tolerance of the observed point."""
    R_gt = np.asarray(R_gt, dtype=np.float64)
    t_gt = np.asarray(t_gt_mm, dtype=np.float64).reshape(3)
    model = code_points_mm[codes]
    err = np.linalg.norm(model @ R_gt.T + t_gt - X_mm, axis=1)
    return np.nan_to_num(err, nan=np.inf) < tolerance_mm


_CHUNK_ELEMENTS = 1 << 20  # bounds the (P, width) work arrays to 8 MB (coarse initial bits)


def _chunked(groups: list[tuple[int, int, int]]) -> list[tuple[int, int, int]]:
    """Split (length, start, stop) slices so that rows x region width stays under _CHUNK_ELEMENTS."""
    out = []
    for length, lo, hi in groups:
        rows = max(1, _CHUNK_ELEMENTS >> (N_BITS - length))
        out += [(length, a, min(a + rows, hi)) for a in range(lo, hi, rows)]
    return out


def _region_min_distance(
    R: NDArray[np.float64],
    t: NDArray[np.float64],
    X_sorted: NDArray[np.float64],
    prefixes_sorted: NDArray[np.int64],
    groups: list[tuple[int, int, int]],
    tables: RegionTables,
) -> NDArray[np.float64]:
    """min over the members q of each point's region of ||R q + t - X_p|| (P,), in mm.

    Points come sorted by trust depth, so every prefix length is one contiguous slice
    ``groups = [(length, start, stop), ...]``; each slice gathers dense (P_l, 2^(16-len)) blocks per
    coordinate. The original pads every region to 2^(15-n) rows by repeating row 0, which leaves the
    min unchanged. The arithmetic is (((R0 gx + R1 gy) + R2 gz) + t) - x per coordinate, in place,
    and the sqrt is taken after the min (sqrt is monotonic and correctly rounded: same bits).
    """
    d = np.empty(X_sorted.shape[0])
    for length, lo, hi in _chunked(groups):
        width = 1 << (N_BITS - length)
        idx = (prefixes_sorted[lo:hi] * width)[:, None] + np.arange(width)
        planes = tables.filled_planar_mm[length]
        g = [planes[a].take(idx) for a in range(3)]
        total = None
        tmp = np.empty_like(g[0])
        for row in range(3):
            acc = np.multiply(g[0], R[row, 0])
            np.multiply(g[1], R[row, 1], out=tmp)
            acc += tmp
            np.multiply(g[2], R[row, 2], out=tmp)
            acc += tmp
            acc += t[row]
            acc -= X_sorted[lo:hi, row : row + 1]
            acc *= acc
            if total is None:
                total = acc
            else:
                total += acc
        assert total is not None  # the loop over the three rows ran
        d[lo:hi] = np.sqrt(total.min(axis=1))
    return d


def _region_min_distance_fast(
    R: NDArray[np.float64],
    t: NDArray[np.float64],
    X_sorted: NDArray[np.float64],
    prefixes_sorted: NDArray[np.int64],
    groups: list[tuple[int, int, int]],
    tables: RegionTables,
) -> NDArray[np.float64]:
    """Same distances as ``_region_min_distance`` via the model frame: rotations preserve norms,
    so ||R q + t - x|| = ||q - R^T (x - t)||; the observed points are moved once, not every member."""
    Y = (X_sorted - t) @ R  # rows: R^T (x - t)
    d = np.empty(X_sorted.shape[0])
    for length, lo, hi in _chunked(groups):
        width = 1 << (N_BITS - length)
        idx = (prefixes_sorted[lo:hi] * width)[:, None] + np.arange(width)
        planes = tables.filled_planar_mm[length]
        total = None
        for row in range(3):
            diff = planes[row].take(idx)
            diff -= Y[lo:hi, row : row + 1]
            diff *= diff
            if total is None:
                total = diff
            else:
                total += diff
        assert total is not None  # the loop over the three rows ran
        d[lo:hi] = np.sqrt(total.min(axis=1))
    return d


def _is_degenerate(S: NDArray[np.float64]) -> bool:
    # Collinear (or coincident) correspondences: the rotation about the line is undetermined.
    return not (S[0] > 0 and S[1] > _RANK_TOL * S[0])


@dataclass(frozen=True)
class _Correspondences:
    """The foreground points with a defined code (input order) and their order by trust depth.

    X_mm (P, 3) observed points, codes (P,) hard 16-bit codes, trust (P,) trust depths k_p, input_idx
    (P,) their rows in the network arrays; order (P,) sorts them by trust depth (stable) and the
    ``*_sorted`` arrays are in that order. n_input: rows of the network arrays; n_foreground:
    foreground rows before the undefined codes were dropped; gt_ok (P,) true correspondences or None.
    """

    X_mm: NDArray[np.float64]
    codes: NDArray[np.int64]
    trust: NDArray[np.int64]
    input_idx: NDArray[np.int64]
    order: NDArray[np.int64]
    trust_sorted: NDArray[np.int64]
    X_sorted: NDArray[np.float64]
    codes_sorted: NDArray[np.int64]
    n_input: int
    n_foreground: int
    gt_ok: NDArray[np.bool_] | None

    @property
    def n_valid(self) -> int:
        return int(self.codes.size)


def _correspondences(
    xyz_m: ArrayLike,
    mask_prob: ArrayLike,
    code_prob: ArrayLike,
    tables: RegionTables,
    config: HierarchicalConfig,
    R_gt: ArrayLike | None,
    t_gt_mm: ArrayLike | None,
) -> _Correspondences | SolverResult:
    """Validated foreground correspondences, or the failure result when too few are left."""
    xyz, mask, code = validate_network_arrays(xyz_m, mask_prob, code_prob, "solve_hierarchical")
    if tables.n_bits != N_BITS:
        raise ValueError(f"solve_hierarchical: tables must be 16-bit; got n_bits={tables.n_bits}")
    n_input = xyz.shape[0]
    fg_idx = np.flatnonzero(mask > config.mask_threshold)
    if fg_idx.size <= _MIN_POINTS:
        return failure_result(n_input, "too few foreground points", n_foreground=int(fg_idx.size))
    X = 1000.0 * xyz[fg_idx].astype(np.float64)
    pc = code[fg_idx]
    codes = hard_codes_from_probs(pc)
    valid = ~np.isnan(tables.code_points_mm[codes, 0])
    X, pc, codes, fg_idx = X[valid], pc[valid], codes[valid], fg_idx[valid]
    if codes.size <= _MIN_POINTS:
        return failure_result(n_input, "too few points with a defined code", n_foreground=int(codes.size))
    gt_ok = None
    if R_gt is not None and t_gt_mm is not None:
        gt_ok = gt_inliers_from_codes(X, codes, tables.code_points_mm, R_gt, t_gt_mm, config.gt_tolerance_mm)
    k = trust_depth_from_probs(pc, min(config.initial_bit, N_BITS - 1), config.trust_band)
    # Sorting by trust depth makes every prefix-length group a contiguous slice at every level
    # (length = min(k + 1 + i, 16) is monotone in k); Kabsch and thresholds keep the input order.
    order = np.argsort(k, kind="stable")
    return _Correspondences(X, codes, k, fg_idx, order, k[order], X[order], codes[order], n_input, int(valid.size),
                            gt_ok)


def _level_pose(
    corr: _Correspondences, tables: RegionTables, fit: NDArray[np.bool_], level: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Kabsch of the ``fit`` points onto their region centres at ``level`` (prefix k_p + 1 + level bits)."""
    lengths_fit = np.minimum(corr.trust[fit] + 1 + level, N_BITS)
    heap_rows = (np.int64(1) << lengths_fit) + (corr.codes[fit] >> (N_BITS - lengths_fit))
    centers_fit = tables.centers_mm.take(heap_rows, axis=0)
    return kabsch_reference(centers_fit, corr.X_mm[fit])


def _level_distances(
    corr: _Correspondences, tables: RegionTables, R: NDArray[np.float64], t: NDArray[np.float64], level: int,
    exact: bool,
) -> tuple[NDArray[np.float64], int]:
    """(P,) distance of every point to its region at ``level`` under (R, t), input order, and the
    shortest prefix length of the level."""
    lengths_sorted = np.minimum(corr.trust_sorted + 1 + level, N_BITS)
    bounds = np.searchsorted(lengths_sorted, np.arange(N_BITS + 2))
    groups = [(b, int(bounds[b]), int(bounds[b + 1])) for b in range(N_BITS + 1) if bounds[b + 1] > bounds[b]]
    prefixes_sorted = corr.codes_sorted >> (N_BITS - lengths_sorted)
    d = np.empty(corr.n_valid)
    distance_fn = _region_min_distance if exact else _region_min_distance_fast
    d[corr.order] = distance_fn(R, t, corr.X_sorted, prefixes_sorted, groups, tables)
    return d, int(lengths_sorted[0])


@dataclass(frozen=True)
class _Pruned:
    """What the pruning levels leave: the survivors of every level, the last level's fit set and
    pose (R, t, singular values S), and the per-level statistics."""

    survivors: NDArray[np.bool_]
    fit: NDArray[np.bool_]
    R: NDArray[np.float64]
    t: NDArray[np.float64]
    S: NDArray[np.float64]
    levels: LevelStats


def _prune_levels(corr: _Correspondences, tables: RegionTables, config: HierarchicalConfig) -> _Pruned | SolverResult:
    """The pruning iterations (levels initial_bit .. 16; none for initial_bit 16), or the failure
    result when a level has no point left to fit."""
    n = config.initial_bit
    n_levels = 0 if n == N_BITS else N_BITS + 1 - n  # 16: one Kabsch on every point-to-point correspondence
    keep = np.ones(corr.n_valid, dtype=bool)
    survivors = np.ones(corr.n_valid, dtype=bool)
    stats = {key: np.zeros(n_levels, dtype=np.int64) for key in ("prefix_bits", "n_fit", "n_kept", "n_survivors")}
    thresholds = np.zeros(n_levels)
    precision = np.full(n_levels, np.nan)
    R, t, S = np.eye(3), np.zeros(3), np.zeros(3)
    fit = keep
    for i in range(n_levels):
        fit = survivors if (config.cumulative and i > 0) else keep
        if not fit.any():
            return failure_result(corr.n_input, f"every point pruned before level {i}", n_foreground=corr.n_valid)
        R, t, S = _level_pose(corr, tables, fit, i)
        d, prefix_bits = _level_distances(corr, tables, R, t, i, config.exact_distances)
        threshold = np.mean(d) if config.use_mean else percentile_linear(d, config.percentile)
        keep = d < threshold
        # Points trusted deeper than this level are exempt from its pruning.
        flags = keep | (corr.trust > n + i) if n + i < N_BITS else keep
        survivors = survivors & flags
        stats["prefix_bits"][i] = prefix_bits
        stats["n_fit"][i] = fit.sum()
        stats["n_kept"][i] = keep.sum()
        stats["n_survivors"][i] = survivors.sum()
        thresholds[i] = threshold
        if corr.gt_ok is not None:
            precision[i] = corr.gt_ok[fit].mean()
    levels = LevelStats(prefix_bits=stats["prefix_bits"], n_fit=stats["n_fit"], n_kept=stats["n_kept"],
                        n_survivors=stats["n_survivors"], threshold_mm=thresholds, precision_fit=precision)
    return _Pruned(survivors, fit, R, t, S, levels)


def _final_result(corr: _Correspondences, tables: RegionTables, pruned: _Pruned, start: float) -> SolverResult:
    """The pose on the intersection of every level's survivors (the last level's when too few
    survive), its failure checks, inlier mask and diagnostics."""
    final = pruned.survivors
    if final.sum() > _MIN_POINTS:
        # After the last level every prefix has 16 bits: the centres are the code points themselves.
        R, t, S = kabsch_reference(tables.code_points_mm[corr.codes[final]], corr.X_mm[final])
        used = final
    else:
        R, t, S = pruned.R, pruned.t, pruned.S
        used = pruned.fit  # the original keeps the last level's pose
    if not np.isfinite(t).all() or not np.isfinite(R).all():
        return failure_result(corr.n_input, "non-finite pose", n_foreground=corr.n_valid)
    if _is_degenerate(S):
        return failure_result(corr.n_input, "degenerate (collinear) correspondences", n_foreground=corr.n_valid)
    inlier_mask = np.zeros(corr.n_input, dtype=bool)
    inlier_mask[corr.input_idx[used]] = True
    diagnostics: dict[str, float | int | str] = {
        "n_foreground": corr.n_foreground,
        "n_valid": corr.n_valid,
        "n_final": int(used.sum()),
        "final_is_intersection": int(final.sum() > _MIN_POINTS),
        "time_s": time.perf_counter() - start,
    }
    if corr.gt_ok is not None:
        diagnostics["precision_input"] = float(corr.gt_ok.mean())
        diagnostics["precision_final"] = float(corr.gt_ok[used].mean())
    return SolverResult(R=R, t_mm=t, success=True, inlier_mask=inlier_mask, diagnostics=diagnostics,
                        levels=pruned.levels)


def solve_hierarchical_arrays(
    xyz_m: ArrayLike,
    mask_prob: ArrayLike,
    code_prob: ArrayLike,
    tables: RegionTables,
    config: HierarchicalConfig = HierarchicalConfig(),
    R_gt: ArrayLike | None = None,
    t_gt_mm: ArrayLike | None = None,
) -> SolverResult:
    """Hierarchical pruning on raw network outputs.

    Args:
        xyz_m: (N, 3) observed points, camera frame, metres.
        mask_prob: (N,) foreground probability.
        code_prob: (N, 16) bit probabilities, bit 0 = MSB.
        tables: region tables of the object's 16-bit encoding.
        config: solver settings.
        R_gt, t_gt_mm: optional GT pose for the per-level precision diagnostics.

    Returns:
        SolverResult with the pose (mm), the final inlier mask over the N inputs and ``levels``.
    """
    start = time.perf_counter()
    corr = _correspondences(xyz_m, mask_prob, code_prob, tables, config, R_gt, t_gt_mm)
    if isinstance(corr, SolverResult):
        return corr
    pruned = _prune_levels(corr, tables, config)
    if isinstance(pruned, SolverResult):
        return pruned
    return _final_result(corr, tables, pruned, start)


def solve_reference(
    xyz_m: ArrayLike,
    mask_prob: ArrayLike,
    code_prob: ArrayLike,
    code_points_mm: ArrayLike,
    region_bit: int = 10,
    percentile: float = 50.0,
    use_mean: bool = False,
    trust_band: float = 0.02,
    tables: RegionTables | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    """The original HiPose solver (``..._hierarchy_v7``, docs/method.md §4.3), exactly.

    Args:
        xyz_m: (N, 3) observed points in metres; mask_prob: (N,); code_prob: (N, 16), bit 0 = MSB.
        code_points_mm: (65536, 3) code-to-model-point table, NaN rows for empty codes.
        region_bit: n in [0, 15] as the original CLI allows.
        tables: pass prebuilt tables of ``code_points_mm`` to skip rebuilding them on every call.

    Returns:
        R (3, 3), t_mm (3,), success. On failure R = I and t = 0 (the original returns NaN there).
        Deviation in the success flag only: a degenerate (collinear) final fit also reports failure.
    """
    if not 0 <= region_bit <= N_BITS - 1:
        raise ValueError(f"solve_reference: region_bit must be in [0, 15] like the original; got {region_bit}")
    if tables is None:
        tables = build_region_tables(code_points_mm)
    config = HierarchicalConfig(
        initial_bit=region_bit, percentile=percentile, use_mean=use_mean, trust_band=trust_band, exact_distances=True
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        result = solve_hierarchical_arrays(xyz_m, mask_prob, code_prob, tables, replace(config, cumulative=False))
    return result.R, result.t_mm, result.success
