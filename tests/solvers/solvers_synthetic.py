"""Small synthetic encodings and predictions for the solver tests (no dependency on the encoder).

The encoding: points on an ellipsoid surface, split 16 times into balanced halves along the
longest bounding-box axis of each group (a KD-tree stand-in for the balanced k-means); the
code point of a leaf is the mean of its points; a few leaves are emptied to get NaN codes.
"""

from __future__ import annotations

import numpy as np

from hipose_bop.geometry import random_rotations


def ellipsoid_points(n: int, rng: np.random.Generator, axes_mm=(40.0, 60.0, 80.0)) -> np.ndarray:
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True) * np.asarray(axes_mm)


def kd_codes(points: np.ndarray, n_bits: int = 16) -> np.ndarray:
    """Balanced binary codes (N,) of points (N, 3), bit 0 = first split."""
    group = np.zeros(points.shape[0], dtype=np.int64)
    for _ in range(n_bits):
        n_groups = int(group.max()) + 1
        lo = np.full((n_groups, 3), np.inf)
        hi = np.full((n_groups, 3), -np.inf)
        np.minimum.at(lo, group, points)
        np.maximum.at(hi, group, points)
        axis = np.argmax(hi - lo, axis=1)[group]
        key = points[np.arange(points.shape[0]), axis]
        order = np.lexsort((key, group))
        g = group[order]
        start = np.searchsorted(g, g, side="left")
        count = np.bincount(g)[g]
        rank = np.arange(order.size) - start
        group[order] = 2 * g + (rank >= count // 2)
    return group


def synthetic_encoding(seed: int = 0, n_vertices: int = 70000, n_empty: int = 200):
    """vertices (V, 3), vertex codes (V,), code points (65536, 3) with NaN rows."""
    rng = np.random.default_rng(seed)
    vertices = ellipsoid_points(n_vertices, rng)
    codes = kd_codes(vertices)
    sums = np.stack([np.bincount(codes, weights=vertices[:, i], minlength=65536) for i in range(3)], 1)
    counts = np.bincount(codes, minlength=65536)
    with np.errstate(invalid="ignore", divide="ignore"):
        code_points = sums / counts[:, None]
    empty = rng.choice(65536, n_empty, replace=False)
    code_points[empty] = np.nan
    return vertices, codes, code_points


def code_bits(codes: np.ndarray) -> np.ndarray:
    return ((codes[:, None] >> np.arange(15, -1, -1)) & 1).astype(bool)


def random_case(
    rng: np.random.Generator,
    code_points: np.ndarray,
    n: int = 2730,
    outlier_rate: float = 0.3,
    fg_rate: float = 0.8,
    near_half_rate: float = 0.05,
    max_flip: float = 0.3,
    noise_mm: float = 2.0,
    dtype=np.float64,
):
    """Observed points of random valid codes under a random pose, with outliers, fine-bit flips,
    near-0.5 bits and some points with NaN codes. Returns xyz_m, mask, code_prob, R, t_mm."""
    valid_codes = np.flatnonzero(~np.isnan(code_points[:, 0]))
    codes = rng.choice(valid_codes, n)
    R = random_rotations(1, rng)[0]
    t = np.array([30.0, -40.0, 900.0]) + rng.normal(scale=20.0, size=3)
    X = (code_points[codes] @ R.T + t + rng.normal(scale=noise_mm, size=(n, 3))) / 1000.0
    bits = code_bits(codes)
    outlier = rng.random(n) < outlier_rate
    bits[outlier] = rng.random((int(outlier.sum()), 16)) < 0.5  # random codes, some NaN
    flips = rng.random((n, 16)) < np.linspace(0.0, max_flip, 16)
    bits ^= flips
    conf = 0.5 + 0.5 * rng.random((n, 16))
    near = rng.random((n, 16)) < near_half_rate
    conf[near] = 0.5 + rng.uniform(-0.03, 0.03, int(near.sum()))
    code_prob = np.where(bits, conf, 1.0 - conf)
    mask = np.where(rng.random(n) < fg_rate, 0.5 + 0.5 * rng.random(n), 0.5 * rng.random(n))
    return X.astype(dtype), mask.astype(dtype), code_prob.astype(dtype), R, t
