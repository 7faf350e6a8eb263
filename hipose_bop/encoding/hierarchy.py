"""Balanced hierarchical 2-means: vertices (V, 3) in mm -> d-bit surface codes (V,).

Follows ZebraPose ``Generate_Mesh_with_GT_Color.cpp`` (docs/method.md §2.2): at every level each group
is split by a 2-means (k-means++ init with 3 trials per centre, ``attempts`` restarts, at most
``max_iter`` rounds, stop when every centre moves less than ``eps_mm``; OpenCV's loop structure),
points are re-assigned to the nearer final centre (ties -> class 0, as ``std::min_element``), and
the larger class is trimmed to ``floor(N/2)`` keeping its points farthest from the other centre
(key = squared distance truncated to int, ties by position, both descending). The surplus is
appended to the other class. Code = path, level 1 = most significant bit.

Exact parity with the original is impossible (OpenCV's RNG); this is the same algorithm with a
seeded numpy RNG. All groups of a level are processed at once with segment operations
(``np.bincount`` / ``np.lexsort`` over group ids), so there is no Python loop over groups or points.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from tqdm.auto import tqdm

__all__ = ["vertices_to_codes", "segment_kmeans2"]


def _segment_sum(values: NDArray[np.float64], seg: NDArray[np.int64], n_seg: int) -> NDArray[np.float64]:
    """Sum of values (N,) or (N, C) per segment id -> (n_seg,) or (n_seg, C)."""
    if values.ndim == 1:
        # weighted bincount returns float64 (numpy's stubs type it as intp)
        return np.bincount(seg, weights=values, minlength=n_seg).astype(np.float64, copy=False)
    return np.stack([np.bincount(seg, weights=values[:, c], minlength=n_seg) for c in range(values.shape[1])], 1)


def _sq_dist(points: NDArray[np.float64], centres: NDArray[np.float64]) -> NDArray[np.float64]:
    """Squared distances between points (N, 3) and per-point centres (N, 3) -> (N,)."""
    diff = points - centres
    return np.einsum("ij,ij->i", diff, diff)


def _kmeanspp_centres(
    points: NDArray[np.float64],
    seg: NDArray[np.int64],
    starts: NDArray[np.int64],
    sizes: NDArray[np.int64],
    rng: np.random.Generator,
    trials: int = 3,
) -> NDArray[np.float64]:
    """OpenCV ``generateCentersPP`` for K = 2 in every segment at once -> centres (G, 2, 3).

    Segments must be contiguous and non-empty. The second centre is the best (lowest potential)
    of ``trials`` candidates drawn with probability proportional to the squared distance.
    """
    n_groups = sizes.shape[0]
    first = starts + np.minimum((rng.random(n_groups) * sizes).astype(np.int64), sizes - 1)
    dist = _sq_dist(points, points[first][seg])
    total = _segment_sum(dist, seg, n_groups)
    cum = np.cumsum(dist)
    cum_before = cum[starts] - dist[starts]
    ends = starts + sizes - 1
    best_sum = np.full(n_groups, np.inf)
    best = first.copy()
    for _ in range(trials):  # 3 trials, vectorised over groups
        target = cum_before + rng.random(n_groups) * total
        cand = np.clip(np.searchsorted(cum, target, side="left"), starts, ends)
        pot = _segment_sum(np.minimum(_sq_dist(points, points[cand][seg]), dist), seg, n_groups)
        better = pot < best_sum
        best_sum = np.where(better, pot, best_sum)
        best = np.where(better, cand, best)
    return np.stack([points[first], points[best]], axis=1)


def segment_kmeans2(
    points: ArrayLike,
    seg: ArrayLike,
    n_groups: int,
    rng: np.random.Generator,
    attempts: int = 3,
    max_iter: int = 10,
    eps_mm: float = 1.0,
) -> NDArray[np.float64]:
    """2-means in every segment of ``points`` (N, 3) at once; returns centres (n_groups, 2, 3).

    ``seg`` (N,) are non-decreasing group ids in [0, n_groups) (groups contiguous); empty groups
    get NaN centres. Mirrors cv::kmeans(K=2, EPS+COUNT(max_iter, eps_mm), attempts, PP_CENTERS):
    the attempt with the lowest compactness wins per group.
    """
    points = np.asarray(points, dtype=np.float64)
    seg = np.asarray(seg, dtype=np.int64)
    if points.ndim != 2 or points.shape[1] != 3 or seg.shape != (points.shape[0],):
        raise ValueError(f"segment_kmeans2: points must be (N, 3) and seg (N,); got {points.shape}, {seg.shape}")
    sizes_all = np.bincount(seg, minlength=n_groups)
    # Work on non-empty groups only (renumbered densely), so every segment has a start point.
    present = np.flatnonzero(sizes_all)
    dense = np.full(n_groups, -1, dtype=np.int64)
    dense[present] = np.arange(present.size)
    dseg = dense[seg]
    sizes = sizes_all[present]
    starts = np.cumsum(sizes) - sizes
    n_dense = present.size
    eps2 = max(eps_mm, 0.0) ** 2  # OpenCV squares the epsilon and compares squared shifts
    best_centres = np.zeros((n_dense, 2, 3))
    best_compact = np.full(n_dense, np.inf)
    for _ in range(attempts):
        centres = _kmeanspp_centres(points, dseg, starts, sizes, rng)
        active = np.ones(n_dense, dtype=bool)
        labels = _nearest_labels(points, dseg, centres)
        assigned_with = centres  # centres of each group's last assignment (for its compactness)
        n_updates = max(max_iter, 2) - 1  # OpenCV: the loop breaks when ++iter == max(maxCount, 2)
        for update in range(1, n_updates + 1):
            new = _centres_from_labels(points, dseg, labels, centres, n_dense)
            shift = np.max(np.sum((new - centres) ** 2, axis=2), axis=1)
            centres = np.where(active[:, None, None], new, centres)
            active &= shift > eps2
            if update == n_updates or not active.any():
                break
            labels = np.where(active[dseg], _nearest_labels(points, dseg, centres), labels)
            assigned_with = np.where(active[:, None, None], centres, assigned_with)
        # Compactness of the last assignment, computed once per attempt instead of every round.
        compact = _segment_sum(_sq_dist(points, assigned_with[dseg, labels]), dseg, n_dense)
        better = compact < best_compact
        best_compact = np.where(better, compact, best_compact)
        best_centres = np.where(better[:, None, None], centres, best_centres)
    out = np.full((n_groups, 2, 3), np.nan)
    out[present] = best_centres
    return out


def _nearest_labels(
    points: NDArray[np.float64], dseg: NDArray[np.int64], centres: NDArray[np.float64]
) -> NDArray[np.int64]:
    """Nearest-centre labels (N,), ties -> 0. Uses d1 < d0 <=> p.(c1 - c0) > (|c1|^2 - |c0|^2) / 2:
    one dot product per point instead of two distances (this is the hot loop)."""
    c0, c1 = centres[:, 0], centres[:, 1]
    w = c1 - c0
    b = 0.5 * (np.einsum("ij,ij->i", c1, c1) - np.einsum("ij,ij->i", c0, c0))
    return (np.einsum("ij,ij->i", points, w[dseg]) > b[dseg]).astype(np.int64)


def _centres_from_labels(
    points: NDArray[np.float64],
    dseg: NDArray[np.int64],
    labels: NDArray[np.int64],
    old: NDArray[np.float64],
    n_dense: int,
) -> NDArray[np.float64]:
    """Cluster means (G, 2, 3); an empty cluster takes the point of the other cluster farthest
    from that cluster's old centre (OpenCV's empty-cluster rule for K = 2)."""
    key = dseg * 2 + labels
    counts = np.bincount(key, minlength=2 * n_dense).reshape(n_dense, 2)
    sums = _segment_sum(points, key, 2 * n_dense).reshape(n_dense, 2, 3)
    empty = counts == 0
    if empty.any():
        groups = np.flatnonzero(empty.any(axis=1) & (counts.sum(axis=1) > 1))
        if groups.size:
            dist = _sq_dist(points, old[dseg, labels])
            in_group = np.isin(dseg, groups)
            idx = np.flatnonzero(in_group)
            # farthest point per affected group: sort by (group, -dist), first of each group
            order = idx[np.lexsort((-dist[idx], dseg[idx]))]
            firsts = order[np.r_[True, dseg[order][1:] != dseg[order][:-1]]]
            g = dseg[firsts]
            src = labels[firsts]
            sums[g, src] -= points[firsts]
            counts[g, src] -= 1
            sums[g, 1 - src] += points[firsts]
            counts[g, 1 - src] += 1
            labels[firsts] = 1 - src
    with np.errstate(invalid="ignore", divide="ignore"):
        means = sums / counts[..., None]
    return np.where(counts[..., None] > 0, means, old)


def vertices_to_codes(
    vertices_mm: ArrayLike,
    n_bits: int = 16,
    seed: int = 0,
    attempts: int = 3,
    max_iter: int = 10,
    eps_mm: float = 1.0,
    progress: bool = False,
) -> NDArray[np.int64]:
    """Balanced hierarchical 2-means codes (V,) int64 in [0, 2**n_bits) for vertices (V, 3) mm.

    Every level halves every group exactly (floor/ceil), so with V >= 2**n_bits each leaf code
    gets at least one vertex. Deterministic for a given seed.
    """
    xyz = np.asarray(vertices_mm)
    if xyz.ndim != 2 or xyz.shape[1] != 3 or xyz.shape[0] < 1:
        raise ValueError(f"vertices_to_codes: vertices_mm must be (V, 3) with V >= 1; got {xyz.shape}")
    if not np.all(np.isfinite(xyz)):
        raise ValueError("vertices_to_codes: vertices_mm contains non-finite values")
    if not 1 <= int(n_bits) <= 30:
        raise ValueError(f"vertices_to_codes: n_bits must be in [1, 30]; got {n_bits}")
    # The original clusters PCL float32 positions; round to float32 for the same distances.
    points_all = xyz.astype(np.float32).astype(np.float64)
    n = points_all.shape[0]
    rng = np.random.default_rng(seed)
    order = np.arange(n, dtype=np.int64)  # vertex index at each position; groups contiguous
    seg = np.zeros(n, dtype=np.int64)
    codes = np.zeros(n, dtype=np.int64)
    for level in tqdm(range(1, n_bits + 1), desc="encode levels", disable=not progress, leave=False):
        n_groups = 1 << (level - 1)
        points = points_all[order]
        centres = segment_kmeans2(points, seg, n_groups, rng, attempts, max_iter, eps_mm)
        cls, seg, order = _balanced_split(points, seg, order, centres, n_groups)
        codes[order] = codes[order] * 2 + cls
    return codes


def _balanced_split(
    points: NDArray[np.float64],
    seg: NDArray[np.int64],
    order: NDArray[np.int64],
    centres: NDArray[np.float64],
    n_groups: int,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Assign + balance every group (docs/method.md §2.2); returns (class per new position, new group
    ids, new order), the children laid out as group*2 + class in the original's list order."""
    n = points.shape[0]
    sizes = np.bincount(seg, minlength=n_groups)
    starts = np.cumsum(sizes) - sizes
    pos = np.arange(n) - starts[seg]
    # An empty-free group always has finite centres; single points have d0 == d1 -> class 0.
    d0 = _sq_dist(points, centres[seg, 0])
    d1 = _sq_dist(points, centres[seg, 1])
    cls = (d1 < d0).astype(np.int64)
    key = seg * 2 + cls
    class_sizes = np.bincount(key, minlength=2 * n_groups).reshape(n_groups, 2)
    half = sizes // 2
    over = class_sizes > half[:, None]  # at most one class per group
    # Distance to the *other* centre, truncated to int as the pair<int, int> sort key does.
    d_other = np.where(cls == 0, d1, d0).astype(np.int64)
    rank_order = np.lexsort((-pos, -d_other, key))  # per (group, class): key desc, position desc
    key_sorted = key[rank_order]
    class_starts = np.cumsum(class_sizes.ravel()) - class_sizes.ravel()
    rank = np.empty(n, dtype=np.int64)
    rank[rank_order] = np.arange(n) - class_starts[key_sorted]
    trimmed = over[seg, cls]
    moved = trimmed & (rank >= half[seg])
    final = np.where(moved, 1 - cls, cls)
    # Within a child: stayers first (in sorted order if their class was trimmed, else in list
    # order), then the moved surplus in the trimmed class's sorted order.
    sub = np.where(trimmed, rank, pos)
    new_seg_unsorted = seg * 2 + final
    new_order_idx = np.lexsort((sub, moved.astype(np.int64), new_seg_unsorted))
    return final[new_order_idx], new_seg_unsorted[new_order_idx], order[new_order_idx]
