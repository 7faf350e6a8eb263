"""Exact nearest-neighbour distances against a fixed model point set (for ADI / ADD-S).

Why not only scipy's cKDTree: an ADI call queries all N model points against the same N points,
and a tree query costs about 1 us per point (30 ms for 30k vertices). Here a uniform voxel grid is
built once per model and, when numba is installed, a compiled ring search answers each query starting
from an upper bound that is always attained (the distance to the query's own model vertex), stopping
as soon as the unsearched cells are provably farther than the best point found. The result is exact;
without numba the cKDTree path is used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

try:  # optional accelerator; the cKDTree fallback gives the same values
    import numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - depends on the environment
    numba = None
    HAVE_NUMBA = False

__all__ = ["HAVE_NUMBA", "GridIndex", "grid_nearest_distances"]


@dataclass
class GridIndex:
    """Points (N, 3) mm bucketed in a dense grid: cells of ``cell_mm`` from ``origin``; the points of
    cell c are ``pts_sorted[cell_start[c]:cell_start[c + 1]]`` (cell c = (ix * ny + iy) * nz + iz)."""

    origin: NDArray[np.float64]
    cell_mm: float
    dims: NDArray[np.int64]
    cell_start: NDArray[np.int64]
    pts_sorted: NDArray[np.float64]

    @classmethod
    def build(cls, pts: NDArray[np.float64], cell_mm: float | None = None, max_cells: int = 4_000_000) -> GridIndex:
        pts = np.ascontiguousarray(pts, dtype=np.float64)
        lo = pts.min(axis=0)
        extent = np.maximum(pts.max(axis=0) - lo, 1e-9)
        # About two point spacings per cell keeps a few points per occupied surface cell.
        if cell_mm is None:
            spacing = np.median(cKDTree(pts).query(pts, k=2)[0][:, 1]) if len(pts) > 1 else 1.0
            cell_mm = float(spacing) * 2.0
        cell = max(float(cell_mm), 1e-6)
        while np.prod(np.floor(extent / cell) + 1) > max_cells:
            cell *= 1.25
        dims = (np.floor(extent / cell) + 1).astype(np.int64)
        ijk = np.minimum(np.floor((pts - lo) / cell).astype(np.int64), dims - 1)
        flat = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        order = np.argsort(flat, kind="stable")
        counts = np.bincount(flat, minlength=int(np.prod(dims)))
        start = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
        return cls(lo, cell, dims, start, pts[order])


if HAVE_NUMBA:

    @numba.njit(cache=True, nogil=True)
    def _grid_query(q, ub, origin, h, dims, cell_start, pts, out):  # pragma: no cover - compiled
        nx, ny, nz = dims[0], dims[1], dims[2]
        for i in range(q.shape[0]):
            qx, qy, qz = q[i, 0], q[i, 1], q[i, 2]
            best2 = ub[i] * ub[i]
            cx = int(np.floor((qx - origin[0]) / h))
            cy = int(np.floor((qy - origin[1]) / h))
            cz = int(np.floor((qz - origin[2]) / h))
            r = 0
            while True:
                for ix in range(cx - r, cx + r + 1):
                    if ix < 0 or ix >= nx:
                        continue
                    x0 = origin[0] + ix * h
                    ddx = max(0.0, max(x0 - qx, qx - (x0 + h)))
                    edge_x = ix == cx - r or ix == cx + r
                    for iy in range(cy - r, cy + r + 1):
                        if iy < 0 or iy >= ny:
                            continue
                        y0 = origin[1] + iy * h
                        ddy = max(0.0, max(y0 - qy, qy - (y0 + h)))
                        if ddx * ddx + ddy * ddy >= best2:
                            continue
                        edge = edge_x or iy == cy - r or iy == cy + r
                        step = 1 if edge else max(2 * r, 1)
                        for iz in range(cz - r, cz + r + 1, step):
                            if iz < 0 or iz >= nz:
                                continue
                            z0 = origin[2] + iz * h
                            ddz = max(0.0, max(z0 - qz, qz - (z0 + h)))
                            # Skip cells whose box is already farther than the best point.
                            if ddx * ddx + ddy * ddy + ddz * ddz >= best2:
                                continue
                            c = (ix * ny + iy) * nz + iz
                            for j in range(cell_start[c], cell_start[c + 1]):
                                dx = pts[j, 0] - qx
                                dy = pts[j, 1] - qy
                                dz = pts[j, 2] - qz
                                d2 = dx * dx + dy * dy + dz * dz
                                if d2 < best2:
                                    best2 = d2
                # Distance from q to the nearest cell not searched yet (inf on sides without cells).
                g = np.inf
                if cx - r > 0:
                    g = min(g, qx - (origin[0] + (cx - r) * h))
                if cx + r + 1 < nx:
                    g = min(g, origin[0] + (cx + r + 1) * h - qx)
                if cy - r > 0:
                    g = min(g, qy - (origin[1] + (cy - r) * h))
                if cy + r + 1 < ny:
                    g = min(g, origin[1] + (cy + r + 1) * h - qy)
                if cz - r > 0:
                    g = min(g, qz - (origin[2] + (cz - r) * h))
                if cz + r + 1 < nz:
                    g = min(g, origin[2] + (cz + r + 1) * h - qz)
                if g * g >= best2:  # also ends the search once every cell was visited (g = inf)
                    break
                r += 1
            out[i] = np.sqrt(best2)


def grid_nearest_distances(
    grid: GridIndex, queries: NDArray[np.float64], upper_bounds: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Exact distance (M,) from each query (M, 3) to its nearest grid point (needs numba).

    upper_bounds (M,): per query, the distance to some grid point (attained, so the search may start
    from it; an overestimate that no point attains would be returned as is).
    """
    if not HAVE_NUMBA:
        raise RuntimeError("grid_nearest_distances needs numba; use cKDTree instead")
    out = np.empty(len(queries))
    _grid_query(np.ascontiguousarray(queries, dtype=np.float64), np.ascontiguousarray(upper_bounds, dtype=np.float64),
                grid.origin, grid.cell_mm, grid.dims, grid.cell_start, grid.pts_sorted, out)
    return out
