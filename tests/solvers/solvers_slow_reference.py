"""Independent, deliberately naive implementation of docs/method.md §4.3 (loops over points, dicts).

Written from the pseudocode only, without the package's tables or solver, to check that
``solve_reference`` is bit-exact. Never used outside the tests.
"""

from __future__ import annotations

import math

import numpy as np


def _kabsch(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    centroid_A = np.mean(A, axis=0)
    centroid_B = np.mean(B, axis=0)
    AA = A - centroid_A
    BB = B - centroid_B
    H = np.dot(AA.T, BB)
    U, S, Vt = np.linalg.svd(H)
    R = np.dot(Vt.T, U.T)
    if np.linalg.det(R) < 0:
        Vt[2, :] *= -1
        R = np.dot(Vt.T, U.T)
    t = centroid_B - np.dot(R, centroid_A)
    return R, t, S


def _region_dicts(dict16: dict[int, np.ndarray], b: int) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """center[p], region[p] for every prefix p of length b, as generate_new_corres_dict_and_region."""
    centers: dict[int, np.ndarray] = {}
    regions: dict[int, np.ndarray] = {}
    step = 1 << (16 - b)
    for p in range(1 << b):
        region = np.array([dict16[c] for c in range(p * step, (p + 1) * step)], dtype=np.float64)
        finite = [row for row in region if not math.isnan(row[0])]
        if finite:
            center = np.array([sum(r[a] for r in finite) / len(finite) for a in range(3)])
        else:
            center = np.array([math.nan] * 3)
        region = np.array([center if math.isnan(row[0]) else row for row in region])
        centers[p] = center
        regions[p] = region
    return centers, regions


def slow_solve(xyz_m, mask_prob, code_prob, code_points_mm, n=10, pct=50.0, mean=False, eps=0.02, dicts=None):
    """Returns (R, t, success) exactly as the pseudocode; NaN pose on the original's NaN paths."""
    dict16 = {c: np.asarray(code_points_mm[c], dtype=np.float64) for c in range(65536)}
    if dicts is None:
        dicts = {b: _region_dicts(dict16, b) for b in range(n + 1, 17)}
    S = [i for i in range(len(mask_prob)) if mask_prob[i] > 0.5]
    if len(S) <= 4:
        return np.eye(3), np.zeros(3), False
    X, C16, K = [], [], []
    for i in S:
        code = 0
        for j in range(16):
            if code_prob[i][j] > 0.5:
                code += 2 ** (15 - j)
        if math.isnan(dict16[code][0]):
            continue
        k = n
        for j in range(n, 16):
            if 0.5 - eps < code_prob[i][j] < 0.5 + eps:
                break
            k = j
        X.append(1000.0 * np.asarray(xyz_m[i], dtype=np.float64))
        C16.append(code)
        K.append(k)
    if len(X) <= 4:
        return np.eye(3), np.zeros(3), False
    X = np.array(X)
    n_pts = len(X)
    L = 17 - n
    C, G = [], []
    for i in range(L):
        Ci, Gi = [], []
        for p in range(n_pts):
            length = min(K[p] + 1 + i, 16)
            pre = C16[p] >> (16 - length)
            centers, regions = dicts[length]
            Ci.append(centers[pre])
            Gi.append(regions[pre])
        C.append(np.array(Ci))
        G.append(Gi)
    keep = [True] * n_pts
    F = []
    R = t = None
    for i in range(L):
        idx = [p for p in range(n_pts) if keep[p]]
        if not idx:
            return np.full((3, 3), np.nan), np.full(3, np.nan), False
        R, t, _ = _kabsch(C[i][idx], X[idx])
        m = max(2 ** (15 - n - i), 1)
        d = []
        for p in range(n_pts):
            region = list(G[i][p])
            while len(region) < m:  # the original pads with row 0
                region.append(region[0])
            best = math.inf
            for q in range(m):
                g = region[q]
                x = X[p]
                dx = R[0, 0] * g[0] + R[0, 1] * g[1] + R[0, 2] * g[2] + t[0] - x[0]
                dy = R[1, 0] * g[0] + R[1, 1] * g[1] + R[1, 2] * g[2] + t[1] - x[1]
                dz = R[2, 0] * g[0] + R[2, 1] * g[1] + R[2, 2] * g[2] + t[2] - x[2]
                dist = np.sqrt(dx * dx + dy * dy + dz * dz)
                best = min(best, dist)
            d.append(best)
        d = np.array(d)
        thr = np.mean(d) if mean else np.percentile(d, pct)
        keep = [bool(d[p] < thr) for p in range(n_pts)]
        if min(n + i, 16) != 16:
            f = [keep[p] or (K[p] > n + i) for p in range(n_pts)]
        else:
            f = list(keep)
        F.append(f)
    final = [p for p in range(n_pts) if all(F[i][p] for i in range(L))]
    S_ = None
    if len(final) > 4:
        R, t, S_ = _kabsch(C[L - 1][final], X[final])
    success = not any(math.isnan(v) for v in t)
    return R, t, success
