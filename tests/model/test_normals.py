"""normalSpeed-equivalent normals: plane and sphere known answers, borders, dtypes, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from hipose_bop.model.normals import depth_mm_to_normals


def test_fronto_parallel_plane_faces_the_camera() -> None:
    n = depth_mm_to_normals(np.full((40, 40), 800.0), 500.0, 500.0)
    assert n.shape == (40, 40, 3) and n.dtype == np.float32
    np.testing.assert_allclose(n[6:33, 6:33], np.broadcast_to([0, 0, -1], (27, 27, 3)), atol=1e-6)
    # Borders outside [offset, H - offset - 2] stay 0 (before the median blur spreads nothing there).
    assert np.all(n[:4] == 0) and np.all(n[36:] == 0)


def test_tilted_plane_known_answer() -> None:
    # depth = 1000 + 2 u (mm): every neighbour differs by 2*dx (< 20 mm), so with the 8 neighbours
    # A00 = A11 = 150, A01 = 0, b0 = 300, b1 = 0 -> n ∝ (fx * 150 * 300, 0, -150^2 * d0).
    u = np.arange(40, dtype=np.float64)
    depth = np.broadcast_to(1000.0 + 2.0 * u, (40, 40)).copy()
    fx = fy = 400.0
    n = depth_mm_to_normals(depth, fx, fy, median_blur=False)
    y, x = 20, 17
    expected = np.array([fx * 150 * 300, 0.0, -(150**2) * depth[y, x]])
    np.testing.assert_allclose(n[y, x], expected / np.linalg.norm(expected), atol=1e-6)


def test_sphere_normals_are_radial() -> None:
    # Depth of a sphere (radius 100 mm, centre 600 mm away, 120 px wide): normals close to radial.
    f, size, c, r = 300.0, 200, np.array([0.0, 0.0, 600.0]), 100.0
    v, u = np.indices((size, size), dtype=np.float64)
    rays = np.stack([(u - size / 2) / f, (v - size / 2) / f, np.ones_like(u)], -1)
    a, b = (rays**2).sum(-1), -2 * rays @ c
    disc = b * b - 4 * a * (c @ c - r * r)
    s = np.where(disc > 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 0)
    depth = s * rays[..., 2]
    n = depth_mm_to_normals(depth, f, f)
    pts = rays * s[..., None]
    radial = (pts - c) / r
    inner = (np.linalg.norm(pts[..., :2], axis=-1) < 0.6 * r) & (disc > 0)
    cos = (n[inner] * radial[inner]).sum(-1)
    assert np.median(np.degrees(np.arccos(np.clip(cos, -1, 1)))) < 5.0
    assert np.all(n[~(disc > 0)] == 0)  # no depth, no normal


def test_integer_input_and_far_depth() -> None:
    depth = np.full((30, 30), 1500, np.uint16)
    np.testing.assert_array_equal(
        depth_mm_to_normals(depth, 300, 300), depth_mm_to_normals(depth.astype(np.float32), 300, 300)
    )
    assert np.all(depth_mm_to_normals(np.full((30, 30), 2500.0), 300, 300) == 0)  # >= max_depth_mm


def test_bad_input() -> None:
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        depth_mm_to_normals(np.zeros((10, 10, 3)), 1, 1)
    with pytest.raises(ValueError, match="too small"):
        depth_mm_to_normals(np.zeros((8, 8)), 1, 1)
