"""Exact nearest-neighbour distances to a fixed 3D point set, fast enough for ADD-S (ADI) on one core.

ADD-S asks, for every one of N ground-truth-posed model points, for the distance to the nearest of the
same N points in the estimated pose. With the model fixed, the search structure is built once per model
in the model frame (queries are moved there by R_e^T, see ``pose_error.adi``). scipy's cKDTree answers
30k such queries in 25-50 ms near the surface and 100-900 ms for gross pose errors (far queries have
many almost equidistant points); the structure here answers them in ~2 ms with the same values. It is
hand-written (numba) because no library offers a per-model, precomputed, exact "which points can be the
nearest one to a query in this cell" table with a compiled scan; the KD-trees of scipy, scikit-learn
and open3d all descend a tree per query.

Structure (a discrete Voronoi grid). Space is cut into cubic cells. Each cell C keeps a candidate list:
a subset of the points that provably contains the nearest point of every query q in C. A query looks up
its cell and scans that list (squared float64 distances, min, sqrt). There are up to four tiers, tried
in order: fine cells (side ``cell``, about twice the point spacing) within ``band`` of the model, then
coarser cells within ``far_bands`` (default 0.5, 2 and 8 bounding-box diagonals: gross pose errors).
Queries outside every tier are answered by an exact cKDTree query.

Why the lists are exact (every statement is over the cell box enlarged by a tiny ``pad``, so that a
query rounded into a neighbouring cell is still inside the box its list was built for):

- Upper bound. For any point x, every q in C has NN(q) <= maxdist(x, C) (the farthest box corner
  distance), so U(C) = min over x of maxdist(x, C) bounds the nearest distance of every query in C.
- Ball filter. A point x with mindist(x, C) > U(C) + eps is farther than U(C) from every q in C, so
  it is never the nearest point of a query in C and is dropped.
- Dominance filter. x_j is dropped when another point x_k is closer to every q in C:
  |q - x_k|^2 - |q - x_j|^2 = |c - x_k|^2 - |c - x_j|^2 + 2 u.(x_j - x_k) for q = c + u, whose
  maximum over the box (|u_i| <= a) is |c - x_k|^2 - |c - x_j|^2 + 2 a sum_i |x_j - x_k|_i. It is
  dropped only when this maximum is <= -eps (eps far above the float64 rounding of the terms), so the
  nearest distance over the kept points equals the one over all points. Dominance is transitive, so
  dropping x_k as well (by another dominator or by the ball filter) loses nothing.
- Hierarchy. The lists are built coarse to fine (each cell split in 8). A child box lies inside its
  parent box, so the parent's list is a valid superset for the child and both filters are applied to
  it; every level stays exact by induction from the coarsest level, which starts from all points.

Distances are computed as sqrt((q_x - x_x)^2 + (q_y - x_y)^2 + (q_z - x_z)^2) in float64 (fastmath
off), the expression cKDTree evaluates, so the per-query values agree with a full cKDTree query to
float64 rounding. Shapes: points (N, 3) and queries (M, 3), float64 mm (other float dtypes are
converted); duplicated points are merged (same distances). Kernels are compiled with ``cache=True``: the
first call in a fresh environment compiles them (~7 s, once); later processes load the cache (~0.2 s).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from hipose_bop._numba_cache import njit  # numba.njit, with a user cache when the package is read-only

__all__ = ["NearestGrid"]

_BRUTE_MAX = 64  # models with at most this many distinct points are scanned in full
_N_DOMINATORS = 4  # points per cell tried as dominators (the ones nearest the cell centre)
_MAX_CELLS = 1 << 23  # fine dense cell map limit (32 MB of int32); the cell grows until it fits
_MAX_BAND_CELLS = 1_500_000  # estimated fine cells within the band (lists of ~5-15 int32 each)
_FAR_BANDS = (0.5, 2.0, 8.0)  # default far tiers' bands, in bounding-box diagonals
_FAR_RATIO = 32.0  # a far tier's cell is at least its band / 32 ...
_FAR_CELLS = 1 << 17  # ... and large enough for its box (band around the model) to hold at most 2^17 cells
_MAX_BYTES = 96_000_000  # far tiers are dropped (largest first) while the grid exceeds this


# ------------------------------------------------------------------------------------------- build


@njit(cache=True)
def _grow(arr, need):  # pragma: no cover - numba
    out = np.empty(max(need, 2 * arr.shape[0]), dtype=arr.dtype)
    out[: arr.shape[0]] = arr
    return out


@njit(cache=True)
def _refine(pts, ijk, offs, cands, par_near2, origin, size, dims, band2, pad, eps,
            n_dom):  # pragma: no cover - numba
    """Split every cell (K, 3) of the previous level into its children of side ``size`` (indices
    inside ``dims``) and filter the parent's candidate list for each child; children farther than the
    band (band2, squared) are dropped, parents farther (par_near2) are skipped. Returns the children's
    (K', 3) indices, their CSR lists (offs (K'+1,), cands) and their squared distances to the points."""
    n_par = ijk.shape[0]
    max_list = 0
    for p in range(n_par):
        max_list = max(max_list, offs[p + 1] - offs[p])
    loc = np.empty((max_list, 3))  # the parent's candidates, gathered once for its 8 children
    mind = np.empty(max_list)
    d2c = np.empty(max_list)
    keep = np.empty(max_list, dtype=np.int64)
    dom = np.empty(n_dom, dtype=np.int64)
    dom_d = np.empty(n_dom)
    out_ijk = np.empty((8 * n_par, 3), dtype=np.int64)  # at most 8 children per parent
    out_near2 = np.empty(8 * n_par)
    out_offs = np.empty(8 * n_par + 1, dtype=np.int64)
    out_c = np.empty(max(16, 4 * cands.shape[0]), dtype=np.int32)
    n_out = 0
    pos = 0
    out_offs[0] = 0
    a = 0.5 * size + pad
    for p in range(n_par):
        if par_near2[p] > band2:
            continue  # a child box lies inside its parent: it is at least as far from the points
        start = offs[p]
        n = offs[p + 1] - start
        for t in range(n):
            j = cands[start + t]
            loc[t, 0] = pts[j, 0]
            loc[t, 1] = pts[j, 1]
            loc[t, 2] = pts[j, 2]
        for child in range(8):
            ci = 2 * ijk[p, 0] + (child >> 2)
            cj = 2 * ijk[p, 1] + ((child >> 1) & 1)
            ck = 2 * ijk[p, 2] + (child & 1)
            if ci >= dims[0] or cj >= dims[1] or ck >= dims[2]:
                continue
            cx = origin[0] + (ci + 0.5) * size
            cy = origin[1] + (cj + 0.5) * size
            cz = origin[2] + (ck + 0.5) * size
            u2 = np.inf
            m2 = np.inf
            for t in range(n):
                dx = abs(loc[t, 0] - cx)
                dy = abs(loc[t, 1] - cy)
                dz = abs(loc[t, 2] - cz)
                far = (dx + a) * (dx + a) + (dy + a) * (dy + a) + (dz + a) * (dz + a)
                ex = max(dx - a, 0.0)
                ey = max(dy - a, 0.0)
                ez = max(dz - a, 0.0)
                near = ex * ex + ey * ey + ez * ez
                mind[t] = near
                d2c[t] = dx * dx + dy * dy + dz * dz
                u2 = min(u2, far)
                m2 = min(m2, near)
            if m2 > band2:
                continue  # no query in this cell is within the band of the points
            thr = u2 + eps
            n_keep = 0
            n_d = 0
            for t in range(n):
                if mind[t] <= thr:
                    keep[n_keep] = t
                    n_keep += 1
                    # the n_dom kept points nearest the centre are the dominators (insertion sort)
                    if n_d < n_dom or d2c[t] < dom_d[n_d - 1]:
                        r = min(n_d, n_dom - 1)
                        while r > 0 and dom_d[r - 1] > d2c[t]:
                            dom[r] = dom[r - 1]
                            dom_d[r] = dom_d[r - 1]
                            r -= 1
                        dom[r] = t
                        dom_d[r] = d2c[t]
                        n_d = min(n_d + 1, n_dom)
            if pos + n_keep > out_c.shape[0]:
                out_c = _grow(out_c, pos + n_keep)
            for s in range(n_keep):
                t = keep[s]
                dominated = False
                for r in range(n_d):
                    k = dom[r]
                    if k == t:
                        continue
                    w = abs(loc[t, 0] - loc[k, 0]) + abs(loc[t, 1] - loc[k, 1]) + abs(loc[t, 2] - loc[k, 2])
                    if d2c[k] - d2c[t] + 2.0 * a * w <= -eps:
                        dominated = True
                        break
                if not dominated:
                    out_c[pos] = cands[start + t]
                    pos += 1
            out_ijk[n_out, 0] = ci
            out_ijk[n_out, 1] = cj
            out_ijk[n_out, 2] = ck
            out_near2[n_out] = m2
            n_out += 1
            out_offs[n_out] = pos
    return out_ijk[:n_out].copy(), out_offs[: n_out + 1].copy(), out_c[:pos].copy(), out_near2[:n_out].copy()


@njit(cache=True)
def _dense_map(ijk, dims, first_slot):  # pragma: no cover - numba
    cmap = np.full(dims[0] * dims[1] * dims[2], -1, dtype=np.int32)
    for s in range(ijk.shape[0]):
        cmap[(ijk[s, 0] * dims[1] + ijk[s, 1]) * dims[2] + ijk[s, 2]] = first_slot + s
    return cmap


# ------------------------------------------------------------------------------------------- query


@njit(cache=True, inline="always")
def _move(model, i, R_g, t_g, R_e, t_e):  # pragma: no cover - numba
    """R_e^T ((R_g x + t_g) - t_e) for x = model[i]: the GT-posed point in the estimate's model frame."""
    x0 = model[i, 0]
    x1 = model[i, 1]
    x2 = model[i, 2]
    g0 = x0 * R_g[0, 0] + x1 * R_g[0, 1] + x2 * R_g[0, 2] + t_g[0] - t_e[0]
    g1 = x0 * R_g[1, 0] + x1 * R_g[1, 1] + x2 * R_g[1, 2] + t_g[1] - t_e[1]
    g2 = x0 * R_g[2, 0] + x1 * R_g[2, 1] + x2 * R_g[2, 2] + t_g[2] - t_e[2]
    return (g0 * R_e[0, 0] + g1 * R_e[1, 0] + g2 * R_e[2, 0],
            g0 * R_e[0, 1] + g1 * R_e[1, 1] + g2 * R_e[2, 1],
            g0 * R_e[0, 2] + g1 * R_e[1, 2] + g2 * R_e[2, 2])


@njit(cache=True, inline="always")
def _slot(qx, qy, qz, origins, inv_h, dims, bases, cmap):  # pragma: no cover - numba
    """List slot of the query's cell in the first tier that has one, or -1 (then: fallback)."""
    for k in range(origins.shape[0]):
        fx = (qx - origins[k, 0]) * inv_h[k]
        fy = (qy - origins[k, 1]) * inv_h[k]
        fz = (qz - origins[k, 2]) * inv_h[k]
        # Written so that NaN fails the test (NaN queries go to the fallback).
        if fx >= 0.0 and fy >= 0.0 and fz >= 0.0 and fx < dims[k, 0] and fy < dims[k, 1] and fz < dims[k, 2]:
            s = cmap[bases[k] + (int(fx) * dims[k, 1] + int(fy)) * dims[k, 2] + int(fz)]
            if s >= 0:
                return s
    return -1


@njit(cache=True, inline="always")
def _scan(qx, qy, qz, slot, pts, offs, cands):  # pragma: no cover - numba
    """Nearest distance over the candidate list of ``slot``."""
    best = np.inf
    for t in range(offs[slot], offs[slot + 1]):
        j = cands[t]
        dx = qx - pts[j, 0]
        dy = qy - pts[j, 1]
        dz = qz - pts[j, 2]
        d = dx * dx + dy * dy + dz * dz
        if d < best:
            best = d
    return np.sqrt(best)


# Queries go in blocks: first every cell lookup of the block, then the scans. The lookups are
# independent, so their memory latencies overlap instead of stalling each scan.
_BLOCK = 64


@njit(cache=True)
def _slots_of(queries, origins, inv_h, dims, bases, cmap):  # pragma: no cover - numba
    """List slot of each query (M,) int64, -1 where no tier has its cell."""
    out = np.empty(queries.shape[0], dtype=np.int64)
    for i in range(queries.shape[0]):
        out[i] = _slot(queries[i, 0], queries[i, 1], queries[i, 2], origins, inv_h, dims, bases, cmap)
    return out


@njit(cache=True)
def _query_grid(queries, pts, origins, inv_h, dims, bases, cmap, offs, cands, out):  # pragma: no cover - numba
    """out[i] = nearest distance of queries[i], or -1.0 (fallback); returns the fallback count."""
    n = queries.shape[0]
    slots = np.empty(_BLOCK, dtype=np.int64)
    n_fb = 0
    for i0 in range(0, n, _BLOCK):
        m = min(_BLOCK, n - i0)
        for b in range(m):
            i = i0 + b
            slots[b] = _slot(queries[i, 0], queries[i, 1], queries[i, 2], origins, inv_h, dims, bases, cmap)
        for b in range(m):
            i = i0 + b
            if slots[b] < 0:
                out[i] = -1.0
                n_fb += 1
            else:
                out[i] = _scan(queries[i, 0], queries[i, 1], queries[i, 2], slots[b], pts, offs, cands)
    return n_fb


@njit(cache=True)
def _query_rigid(model, R_g, t_g, R_e, t_e, pts, origins, inv_h, dims, bases, cmap, offs, cands,
                 out):  # pragma: no cover - numba
    """As :func:`_query_grid` for the queries :func:`_move` (model[i]), formed on the fly."""
    n = model.shape[0]
    slots = np.empty(_BLOCK, dtype=np.int64)
    qb = np.empty((_BLOCK, 3))
    n_fb = 0
    for i0 in range(0, n, _BLOCK):
        m = min(_BLOCK, n - i0)
        for b in range(m):
            qx, qy, qz = _move(model, i0 + b, R_g, t_g, R_e, t_e)
            qb[b, 0] = qx
            qb[b, 1] = qy
            qb[b, 2] = qz
            slots[b] = _slot(qx, qy, qz, origins, inv_h, dims, bases, cmap)
        for b in range(m):
            if slots[b] < 0:
                out[i0 + b] = -1.0
                n_fb += 1
            else:
                out[i0 + b] = _scan(qb[b, 0], qb[b, 1], qb[b, 2], slots[b], pts, offs, cands)
    return n_fb


@njit(cache=True)
def _moved(model, idx, R_g, t_g, R_e, t_e):  # pragma: no cover - numba
    """The queries of :func:`_query_rigid` for the rows idx (same arithmetic)."""
    q = np.empty((idx.shape[0], 3))
    for r in range(idx.shape[0]):
        q[r, 0], q[r, 1], q[r, 2] = _move(model, idx[r], R_g, t_g, R_e, t_e)
    return q


@njit(cache=True)
def _query_brute(queries, pts, out):  # pragma: no cover - numba
    for i in range(queries.shape[0]):
        best = np.inf
        for j in range(pts.shape[0]):
            dx = queries[i, 0] - pts[j, 0]
            dy = queries[i, 1] - pts[j, 1]
            dz = queries[i, 2] - pts[j, 2]
            d = dx * dx + dy * dy + dz * dz
            if d < best:
                best = d
        out[i] = np.sqrt(best)


# ------------------------------------------------------------------------------------------- API


def _points(name: str, value: ArrayLike) -> NDArray[np.float64]:
    arr = np.ascontiguousarray(np.asarray(value, dtype=np.float64))
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must be an (N, 3) array (mm); got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contain non-finite values")
    return arr


def _distance(name: str, value: float, positive: bool) -> float:
    value = float(value)
    if not (np.isfinite(value) and (value > 0 if positive else value >= 0)):
        raise ValueError(f"{name} must be a finite distance {'>' if positive else '>='} 0 (mm); got {value}")
    return value


def _cells_estimate(pts: NDArray[np.float64], lo: NDArray[np.float64], span: NDArray[np.float64], cell: float,
                    band: float) -> float:
    """Rough count of the cells within ``band`` of the points: twice (occupied cells) x (band
    thickness in cells), at most the whole grid (measured within 2x on surface models)."""
    ijk = np.floor((pts - lo) / cell).astype(np.int64)
    n = ijk.max(0) + 1
    occupied = len(np.unique((ijk[:, 0] * n[1] + ijk[:, 1]) * n[2] + ijk[:, 2]))
    return min(float(np.prod(np.floor(span / cell) + 2)), 2.0 * occupied * (2.0 * band / cell + 1.0))


def _fine_cell(uniq: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64], band: float,
               cell: float | None) -> float:
    """The fine cell side [mm]: the given one, else twice the median nearest-neighbour spacing; then
    enlarged until the dense map and the band's lists fit their memory bounds."""
    if cell is None:
        cell = 2.0 * float(np.median(np.asarray(cKDTree(uniq).query(uniq, k=2)[0])[:, 1]))
    cell = _distance("cell", cell, positive=True)
    span = hi - lo + 2 * band
    while (np.prod(np.floor(span / cell) + 2) > _MAX_CELLS
           or _cells_estimate(uniq, lo, span, cell, band) > _MAX_BAND_CELLS):
        cell *= 1.25  # memory bound: about 40 bytes per band cell, 4 per dense cell
    return cell


def _tier_levels(cell: float, band: float, far: Sequence[float], lo: NDArray[np.float64],
                 hi: NDArray[np.float64]) -> list[tuple[int, float]]:
    """Tiers as (octree level, band [mm]), fine first: level l has cells of side cell * 2^l. A far
    band no wider than the previous tier's adds nothing and is skipped."""
    tiers = [(0, band)]
    for b in sorted(far):
        if b > tiers[-1][1]:
            side = max(b / _FAR_RATIO, float(np.prod(hi - lo + 2 * b) / _FAR_CELLS) ** (1 / 3))
            level = int(np.ceil(np.log2(max(side / cell, 1.0))))
            tiers.append((max(tiers[-1][0] + 1, level), b))
    return tiers


def _level_band(tiers: list[tuple[int, float]], level: int) -> float:
    """Band [mm] the lists of an octree level are built for: a tier level keeps its own band; a
    level between tiers only feeds the finer tier (above the coarsest tier: its band)."""
    tier_of = dict(tiers)
    if level in tier_of:
        return tier_of[level]
    finer = [b for lv, b in tiers if lv < level]
    return finer[-1] if level < tiers[-1][0] else tiers[-1][1]


@dataclass(frozen=True)
class _Lattice:
    """The fine cells every tier is aligned to: corner origin (3,) mm, cells per axis dims (3,),
    side cell [mm], the box enlargement pad [mm] and the squared-distance margin eps of the filters."""

    origin: NDArray[np.float64]
    dims: NDArray[np.int64]
    cell: float
    pad: float
    eps: float


def _lattice(lo: NDArray[np.float64], hi: NDArray[np.float64], cell: float, band_max: float) -> _Lattice:
    origin = lo - band_max - 0.5 * cell
    dims = (np.floor((hi - lo + 2 * band_max) / cell) + 2).astype(np.int64)
    scale = float(np.max(np.abs(origin)) + np.max(dims) * cell) + 1.0  # bounds every |coordinate|
    # pad covers the rounding of a query's cell index; eps is far above the ~1e-16 scale^2 rounding.
    return _Lattice(origin, dims, cell, 1e-9 * scale, 1e-12 * scale * scale)


_Lists = tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int32]]  # cells (K, 3), CSR offs, cands


def _coarsest_lists(uniq: NDArray[np.float64], lat: _Lattice, top: int,
                    band: float) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int32], NDArray[np.float64]]:
    """Lists of the coarsest level ``top``: the children of virtual 2x2x2 parents that list every point
    (one parent at a time), with their squared distances to the points."""
    coarse = -(-lat.dims // (1 << top))
    parents = np.indices(tuple(int(n) for n in -(-coarse // 2))).reshape(3, -1).T.astype(np.int64)
    every = (np.array([0, len(uniq)], dtype=np.int64), np.arange(len(uniq), dtype=np.int32), np.zeros(1))
    size = lat.cell * (1 << top)
    b2 = band**2
    parts = [_refine(uniq, parents[p : p + 1], *every, lat.origin, size, coarse, b2, lat.pad, lat.eps, _N_DOMINATORS)
             for p in range(len(parents))]
    ijk = np.concatenate([part[0] for part in parts])
    offs = np.concatenate([[0], np.cumsum(np.concatenate([np.diff(part[1]) for part in parts]))])
    cands = np.concatenate([part[2] for part in parts])
    near2 = np.concatenate([part[3] for part in parts])
    return ijk, offs, cands, near2


def _octree_lists(uniq: NDArray[np.float64], lat: _Lattice, tiers: list[tuple[int, float]]) -> dict[int, _Lists]:
    """Candidate lists of every tier's level, built coarse to fine: the coarsest level has at most 8
    cells per axis (or is the coarsest tier's), each next level splits its parents' lists."""
    top = max(tiers[-1][0], int(np.ceil(np.log2(max(int(lat.dims.max()), 1) / 8.0))))
    tier_levels = {level for level, _ in tiers}
    ijk, offs, cands, near2 = _coarsest_lists(uniq, lat, top, _level_band(tiers, top))
    kept = {top: (ijk, offs, cands)} if top in tier_levels else {}
    for level in range(top - 1, -1, -1):
        ijk, offs, cands, near2 = _refine(uniq, ijk, offs, cands, near2, lat.origin, lat.cell * (1 << level),
                                          -(-lat.dims // (1 << level)), _level_band(tiers, level) ** 2, lat.pad,
                                          lat.eps, _N_DOMINATORS)
        if level in tier_levels:
            kept[level] = (ijk, offs, cands)
    return kept


_TierLists = tuple[int, float, NDArray[np.int64], NDArray[np.int64], NDArray[np.int32]]  # level, band, lists


def _within_budget(parts: list[_TierLists], model_bytes: int) -> list[_TierLists]:
    """The tiers kept under ``_MAX_BYTES`` (with the points and model rows, model_bytes each): far tiers
    are optional (the fallback is exact), so the largest are dropped first; the fine tier always stays."""
    parts = list(parts)
    sizes = [4 * (int(np.prod(ijk.max(0) - ijk.min(0) + 1)) + len(offs) + len(cands))
             for _, _, ijk, offs, cands in parts]
    while len(parts) > 1 and sum(sizes) + 2 * model_bytes > _MAX_BYTES:
        drop = 1 + int(np.argmax(sizes[1:]))
        del parts[drop], sizes[drop]
    return parts


@dataclass(frozen=True)
class _PackedTiers:
    """Every tier in the arrays :class:`NearestGrid` holds (see its docstring); cands index the
    distinct points in their input (np.unique) order."""

    cells: NDArray[np.float64]
    bands: NDArray[np.float64]
    origins: NDArray[np.float64]
    dims: NDArray[np.int64]
    bases: NDArray[np.int64]
    slots: NDArray[np.int64]
    cmap: NDArray[np.int32]
    offs: NDArray[np.int32]
    cands: NDArray[np.int32]

    def lookup_args(self) -> tuple:
        """The cell-lookup arguments of ``_slots_of`` / ``_slot`` after the queries."""
        return self.origins, 1.0 / self.cells, self.dims, self.bases, self.cmap


def _packed_tiers(parts: list[_TierLists], lat: _Lattice) -> _PackedTiers:
    """One dense map per tier over the bounding box of its cells; one CSR for every tier."""
    t_cells, t_bands, t_origins, t_dims, t_bases, t_slots, maps, all_offs, all_cands = ([] for _ in range(9))
    n_slots = n_cands = n_map = 0
    for level, b, ijk, offs, cands in parts:
        first, last = ijk.min(0), ijk.max(0) + 1
        size = lat.cell * (1 << level)
        t_cells.append(size)
        t_bands.append(b)
        t_origins.append(lat.origin + first * size)
        t_dims.append(last - first)
        t_bases.append(n_map)
        t_slots.append(n_slots)
        maps.append(_dense_map(ijk - first, last - first, n_slots))
        all_offs.append(offs[:-1] + n_cands)
        all_cands.append(cands)
        n_map += len(maps[-1])
        n_slots += len(ijk)
        n_cands += len(cands)
    if n_cands >= 2**31 - 1:
        raise ValueError("candidate lists exceed int32 indexing; pass a smaller band or far_bands")
    return _PackedTiers(np.array(t_cells), np.array(t_bands), np.array(t_origins), np.array(t_dims, dtype=np.int64),
                        np.array(t_bases, dtype=np.int64), np.array(t_slots + [n_slots]), np.concatenate(maps),
                        np.concatenate(all_offs + [[n_cands]]).astype(np.int32), np.concatenate(all_cands))


def _memory_order(uniq: NDArray[np.float64], arr: NDArray[np.float64], packed: _PackedTiers,
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int32]]:
    """The points and the model rows ordered by their cell's slot (the lists are in octree order,
    children after their parent), so that consecutive queries touch neighbouring memory; and the
    candidate lists renumbered to that point order."""
    perm = np.argsort(_slots_of(uniq, *packed.lookup_args()), kind="stable")
    rank = np.empty(len(perm), dtype=np.int32)
    rank[perm] = np.arange(len(perm), dtype=np.int32)
    model = arr[np.argsort(_slots_of(arr, *packed.lookup_args()), kind="stable")]
    return np.ascontiguousarray(uniq[perm]), np.ascontiguousarray(model), rank[packed.cands]


@dataclass
class NearestGrid:
    """Exact nearest-neighbour distances to a fixed point set (the distinct rows of the model points).

    pts (M, 3) float64 mm: the distinct points, in the grid's memory order; model (N, 3) float64 mm:
    the input points (duplicates kept) in the same order, the rows :meth:`rigid_distances` poses.
    Per tier t (none when the model is small enough to scan in full): tier_cells (T,) cell side mm,
    tier_bands (T,) mm, tier_origins (T, 3) mm, tier_dims (T, 3) cells, tier_bases (T,) offset of the
    tier's dense map in cmap. cmap: int32 cell -> list slot (-1: no list); offs (K+1,) int32 and cands
    (C,) int32: the CSR candidate lists (indices into pts); tier_slots (T+1,): each tier's slot range.
    build_s: seconds the build took.
    """

    pts: NDArray[np.float64]
    model: NDArray[np.float64]
    tier_cells: NDArray[np.float64]
    tier_bands: NDArray[np.float64]
    tier_origins: NDArray[np.float64]
    tier_dims: NDArray[np.int64]
    tier_bases: NDArray[np.int64]
    tier_slots: NDArray[np.int64]
    cmap: NDArray[np.int32]
    offs: NDArray[np.int32]
    cands: NDArray[np.int32]
    build_s: float = 0.0
    _tree: cKDTree | None = field(default=None, repr=False)

    @classmethod
    def build(cls, pts: ArrayLike, cell: float | None = None, band: float | None = None,
              far_bands: Sequence[float] | None = None, tree: cKDTree | None = None) -> NearestGrid:
        """Precompute the grid for model points (N, 3) mm (any float dtype; converted to float64).

        cell: fine cell side [mm]; default twice the median nearest-neighbour spacing, enlarged until
        the fine dense map has at most 2^23 cells and about 1.5M cells lie within the band (memory
        stays below ~100 MB). band: distance [mm] from the points covered by the fine cells; default
        10% of the bounding-box diagonal. far_bands: distances [mm] covered by coarser tiers (cell a
        power-of-two multiple of the fine one, at least band / 32 and such that the tier's box has at
        most 2^17 cells); default 0.5, 2 and 8 diagonals, () for none; the largest far tiers are left
        out while the grid would exceed 96 MB. Queries beyond every tier stay exact through the cKDTree
        fallback. tree: a cKDTree over the same points (duplicates allowed) for the fallback; built on
        first need otherwise.
        """
        t0 = time.perf_counter()
        arr = _points("model points", pts)
        if len(arr) == 0:
            raise ValueError("model points must be a non-empty (N, 3) array (mm); got shape (0, 3)")
        uniq = np.unique(arr, axis=0)
        lo, hi = uniq.min(0), uniq.max(0)
        diag = float(np.linalg.norm(hi - lo))
        band = _distance("band", 0.1 * diag if band is None else band, positive=False)
        far = [_distance("far_bands", b, positive=False)
               for b in ([f * diag for f in _FAR_BANDS] if far_bands is None else far_bands)]
        if len(uniq) <= _BRUTE_MAX:
            empty_f, empty_i = np.zeros(0), np.zeros(0, dtype=np.int64)
            return cls(uniq, arr, empty_f, empty_f.copy(), np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64),
                       empty_i, np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int32),
                       np.zeros(1, dtype=np.int32), np.zeros(0, dtype=np.int32), time.perf_counter() - t0, tree)
        cell = _fine_cell(uniq, lo, hi, band, cell)
        tiers = _tier_levels(cell, band, far, lo, hi)
        lat = _lattice(lo, hi, cell, tiers[-1][1])
        kept = _octree_lists(uniq, lat, tiers)
        parts = _within_budget([(level, b, *kept[level]) for level, b in tiers if len(kept[level][0])], arr.nbytes)
        packed = _packed_tiers(parts, lat)
        points, model, cands = _memory_order(uniq, arr, packed)
        return cls(points, model, packed.cells, packed.bands, packed.origins, packed.dims, packed.bases, packed.slots,
                   packed.cmap, packed.offs, cands, time.perf_counter() - t0, tree)

    # ---------------------------------------------------------------------------------- helpers

    @property
    def cell(self) -> float:
        """Fine cell side [mm] (0.0 when the model is scanned in full)."""
        return float(self.tier_cells[0]) if len(self.tier_cells) else 0.0

    @property
    def band(self) -> float:
        """Distance [mm] from the points covered by the fine cells."""
        return float(self.tier_bands[0]) if len(self.tier_bands) else 0.0

    @property
    def origin(self) -> NDArray[np.float64]:
        """Corner of the fine tier's first cell (3,) mm."""
        return self.tier_origins[0]

    @property
    def dims(self) -> NDArray[np.int64]:
        """Fine tier cells per axis (3,)."""
        return self.tier_dims[0]

    @property
    def nbytes(self) -> int:
        """Memory held by the grid, its points and model rows [bytes] (the fallback tree not included)."""
        return int(self.pts.nbytes + self.model.nbytes + self.cmap.nbytes + self.offs.nbytes + self.cands.nbytes)

    @property
    def n_cells(self) -> int:
        """Cells holding a candidate list, all tiers."""
        return len(self.offs) - 1

    def tiers(self) -> list[dict[str, float]]:
        """Per tier: cell and band [mm], cells with a list, mean list length, memory [MB]."""
        out = []
        for k in range(len(self.tier_cells)):
            lo, hi = self.tier_slots[k], self.tier_slots[k + 1]
            n_cands = int(self.offs[hi] - self.offs[lo])
            map_cells = int(np.prod(self.tier_dims[k]))
            out.append({"cell_mm": float(self.tier_cells[k]), "band_mm": float(self.tier_bands[k]),
                        "cells": int(hi - lo), "mean_list": n_cands / max(1, int(hi - lo)),
                        "mb": 4.0 * (map_cells + int(hi - lo) + n_cands) / 1e6})
        return out

    @property
    def tree(self) -> cKDTree:
        """cKDTree for the fallback (the one passed to build, else built here on first use)."""
        if self._tree is None:
            self._tree = cKDTree(self.pts)
        return self._tree

    def _grid_args(self) -> tuple:
        return (self.pts, self.tier_origins, 1.0 / self.tier_cells, self.tier_dims, self.tier_bases, self.cmap,
                self.offs, self.cands)

    def list_slots(self, queries: ArrayLike) -> NDArray[np.int64]:
        """Candidate-list slot of each query (M,) (-1: answered by the cKDTree fallback)."""
        q = _points("queries", queries)
        if self.cell == 0.0:
            return np.full(len(q), -1, dtype=np.int64)
        return _slots_of(q, *self._grid_args()[1:6])

    # ---------------------------------------------------------------------------------- queries

    def distances(self, queries: ArrayLike) -> NDArray[np.float64]:
        """Nearest-point distances (M,) [mm] of queries (M, 3) mm (any float dtype) to the points."""
        q = _points("queries", queries)
        out = np.empty(len(q))
        if self.cell == 0.0:
            _query_brute(q, self.pts, out)
        elif _query_grid(q, *self._grid_args(), out):
            idx = np.flatnonzero(out < 0)
            out[idx] = self.tree.query(q[idx], k=1)[0]
        return out

    def rigid_distances(self, R_g: ArrayLike, t_g: ArrayLike, R_e: ArrayLike, t_e: ArrayLike) -> NDArray[np.float64]:
        """Distances (N,) [mm] from the queries R_e^T ((R_g x + t_g) - t_e), x the rows of ``model``,
        to the nearest point. For a rotation R_e these are the ADD-S terms (GT-posed point to nearest
        estimate-posed point: rigid motions keep distances), formed without either posed cloud.
        R_g, R_e (3, 3); t_g, t_e (3,) mm. The order is that of ``model`` (not the input order)."""
        R_g, R_e = (np.ascontiguousarray(np.asarray(R, dtype=np.float64).reshape(3, 3)) for R in (R_g, R_e))
        t_g, t_e = (np.ascontiguousarray(np.asarray(t, dtype=np.float64).reshape(3)) for t in (t_g, t_e))
        P = self.model
        out = np.empty(len(P))
        if self.cell == 0.0:
            _query_brute(_moved(P, np.arange(len(P)), R_g, t_g, R_e, t_e), self.pts, out)
        elif _query_rigid(P, R_g, t_g, R_e, t_e, *self._grid_args(), out):
            idx = np.flatnonzero(out < 0)
            q = _moved(P, idx, R_g, t_g, R_e, t_e)
            # x_i is one of the points, so |q_i - x_i| bounds the search (a shorter tree descent).
            bound = float(np.sqrt(np.max(np.sum((q - P[idx]) ** 2, axis=1)))) * (1 + 1e-9) + 1e-9
            found = self.tree.query(q, k=1, distance_upper_bound=bound)[0]
            if not np.all(np.isfinite(found)):  # cannot happen for a finite pose; stay exact anyway
                found = self.tree.query(q, k=1)[0]
            out[idx] = found
        return out
