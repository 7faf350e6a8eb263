"""Reference ray caster: slow, independent check of the renderers (no projection matrix, no edge functions)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["raycast_first_hits"]


def raycast_first_hits(
    verts_cam_mm: NDArray, faces: NDArray, dirs: NDArray
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
    """Moller-Trumbore in float64 from the camera centre along rays ``dirs`` (N, 3) with z = 1.

    verts_cam_mm: (V, 3) camera-frame vertices (mm, all Z > 0); faces: (F, 3) indices. Returns per ray
    the face id and depth Z (mm) of the nearest hit ((-1, 0) on a miss) and the number of faces hit.
    Loops over rays (meant for a few hundred), vectorised over the triangles whose projected 2D box
    contains the ray."""
    tri = np.asarray(verts_cam_mm, dtype=np.float64)[np.asarray(faces)]  # (F, 3, 3)
    dirs = np.asarray(dirs, dtype=np.float64)
    if tri.ndim != 3 or dirs.ndim != 2 or dirs.shape[1] != 3:
        raise ValueError(f"raycast_first_hits: need (V, 3) vertices, (F, 3) faces, (N, 3) dirs; got {dirs.shape}")
    uv = tri[..., :2] / tri[..., 2:3]  # normalised image coordinates of the corners
    lo, hi = uv.min(1), uv.max(1)
    ids = np.full(len(dirs), -1, np.int64)
    depth = np.zeros(len(dirs))
    hits = np.zeros(len(dirs), np.int64)
    for k, d in enumerate(dirs):
        cand = np.nonzero(np.all((lo <= d[:2]) & (d[:2] <= hi), axis=1))[0]
        if cand.size == 0:
            continue
        v0, e1, e2 = tri[cand, 0], tri[cand, 1] - tri[cand, 0], tri[cand, 2] - tri[cand, 0]
        p = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, p)
        inv = 1.0 / np.where(np.abs(det) > 1e-12, det, np.nan)
        s = -v0
        b1 = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        b2 = (q @ d) * inv
        dist = np.einsum("ij,ij->i", e2, q) * inv
        ok = (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1) & (dist > 0)
        if ok.any():
            best = np.argmin(np.where(ok, dist, np.inf))
            ids[k], depth[k], hits[k] = cand[best], dist[best], ok.sum()
    return ids, depth, hits
