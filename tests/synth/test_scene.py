"""Scene sampling: textures, cameras, placement, lights, depth and RGB sensor noise."""

from __future__ import annotations

import numpy as np
import pytest

from hipose_bop.synth.config import DepthNoiseConfig
from hipose_bop.synth.scene import (
    depth_to_noisy_depth,
    footprints_to_positions,
    look_at_to_w2c,
    plane_to_mesh,
    rgb_to_noisy_rgb,
    rng_to_camera_w2c,
    rng_to_lights,
    rng_to_noise_texture,
)


def test_noise_texture_smoke_dtype_determinism():
    a = rng_to_noise_texture(np.random.default_rng(3), 64)
    b = rng_to_noise_texture(np.random.default_rng(3), 64)
    c = rng_to_noise_texture(np.random.default_rng(4), 64)
    assert a.shape == (64, 64, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.std() > 1.0  # textured, not flat
    with pytest.raises(ValueError, match="size_px"):
        rng_to_noise_texture(np.random.default_rng(0), 4)


def test_plane_mesh():
    v, f, uv = plane_to_mesh(1000.0)
    assert v.shape == (4, 3) and f.shape == (2, 3) and uv.shape == (4, 2)
    np.testing.assert_allclose(np.ptp(v, axis=0), [1000.0, 1000.0, 0.0])
    with pytest.raises(ValueError, match="size_mm"):
        plane_to_mesh(0.0)


def test_look_at_known_answer():
    R, t = look_at_to_w2c(np.array([1000.0, 0.0, 0.0]), np.zeros(3))
    np.testing.assert_allclose(R, [[0, 1, 0], [0, 0, -1], [-1, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(R @ np.zeros(3) + t, [0, 0, 1000.0])  # target on the optical axis
    np.testing.assert_allclose(R @ [0, 0, 1.0], [0, -1, 0], atol=1e-12)  # world up is image up (-y)
    with pytest.raises(ValueError, match="parallel"):
        look_at_to_w2c(np.array([0.0, 0.0, 1000.0]), np.zeros(3))
    with pytest.raises(ValueError, match="coincide"):
        look_at_to_w2c(np.zeros(3), np.zeros(3))


def test_random_cameras_on_hemisphere_batch():
    rng = np.random.default_rng(0)
    for _ in range(50):
        R, t = rng_to_camera_w2c(rng, (600.0, 1000.0), (30.0, 80.0), 50.0, 10.0)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        eye = -R.T @ t
        assert eye[2] > 0  # above the table
        centre_cam = R @ np.zeros(3) + t
        assert 500.0 < centre_cam[2] < 1100.0  # the table centre is in front, at about the distance
        assert np.degrees(np.arctan2(np.linalg.norm(centre_cam[:2]), centre_cam[2])) < 10.0


def _rect(w: float, h: float) -> np.ndarray:
    return np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])


def test_footprints_do_not_overlap():
    rng = np.random.default_rng(1)
    sizes = rng.uniform(30, 120, size=(8, 2))
    xy = footprints_to_positions(rng, [_rect(w, h) for w, h in sizes], 200.0, margin_mm=4.0)
    placed = np.flatnonzero(~np.isnan(xy[:, 0]))
    assert len(placed) >= 6
    assert np.all(np.linalg.norm(xy[placed], axis=1) <= 200.0 + 2.0)
    for a in placed:  # axis-aligned rectangles: overlap iff they overlap on both axes
        for b in placed[placed > a]:
            gap = np.abs(xy[a] - xy[b]) - (sizes[a] + sizes[b]) / 2
            assert gap.max() >= 4.0 - 2 * 2.0  # margin, up to the grid's cell rounding


def test_footprints_pack_tighter_than_circles_and_report_failures():
    rng = np.random.default_rng(2)
    # Two long thin blocks side by side fit in a disc their circumscribed circles could not share.
    xy = footprints_to_positions(rng, [_rect(150, 20), _rect(150, 20)], 40.0, margin_mm=2.0, max_tries=400)
    assert not np.isnan(xy).any()
    # Two big squares in a tiny area: the second gets NaN.
    xy = footprints_to_positions(rng, [_rect(200, 200), _rect(200, 200)], 10.0)
    assert np.isnan(xy).any(axis=1).sum() == 1
    with pytest.raises(ValueError, match=r"\(K, 2\) polygons"):
        footprints_to_positions(rng, [np.zeros((3, 3))], 10.0)


def test_lights():
    lights, ambient = rng_to_lights(np.random.default_rng(2), max_lights=3)
    assert 1 <= len(lights) <= 3 and lights[0].kind == "directional"
    assert lights[0].vector[2] < 0  # the key light shines downwards onto the table
    assert ambient.shape == (3,) and np.all(ambient > 0)


def _step_depth() -> np.ndarray:
    depth = np.full((120, 160), 1000.0, dtype=np.float32)
    depth[40:80, 50:110] = 700.0  # a box in front of a wall: two depth jumps of 300 mm
    depth[:, :10] = 0.0  # no surface
    return depth


def test_depth_noise_holes_and_noise_level():
    depth = _step_depth()
    cfg = DepthNoiseConfig(blob_hole_fraction=0.0, dropout_prob=0.0, edge_drop_prob=1.0)
    noisy = depth_to_noisy_depth(depth, np.random.default_rng(0), cfg)
    assert noisy.dtype == np.float32 and noisy.shape == depth.shape
    assert np.all(noisy[:, :10] == 0)  # no surface stays invalid
    assert np.all(noisy[40:80, 49:51] == 0) and np.all(noisy[39:41, 60:100] == 0)  # edges dropped
    flat = noisy[90:, 20:]
    sigma = cfg.sigma_base_mm + cfg.sigma_quad_mm * 1.0
    assert abs(flat.mean() - 1000.0) < 0.1 and flat.std() == pytest.approx(sigma, rel=0.1)
    # Random holes: blobs plus dropout remove about the requested fraction.
    cfg = DepthNoiseConfig(blob_hole_fraction=0.05, dropout_prob=0.01, edge_drop_prob=0.0)
    noisy = depth_to_noisy_depth(np.full((120, 160), 800.0, np.float32), np.random.default_rng(0), cfg)
    assert 0.04 < (noisy == 0).mean() < 0.09
    # Out of range is invalid.
    far = depth_to_noisy_depth(np.full((20, 20), 5000.0, np.float32), np.random.default_rng(0), DepthNoiseConfig())
    assert np.all(far == 0)


def test_depth_noise_bad_input():
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        depth_to_noisy_depth(np.zeros((2, 3, 4), np.float32), np.random.default_rng(0), DepthNoiseConfig())
    with pytest.raises(ValueError, match="edge_drop_prob"):
        DepthNoiseConfig(edge_drop_prob=1.5)


def test_rgb_noise():
    rgb = np.full((10, 12, 3), 128, np.uint8)
    out = rgb_to_noisy_rgb(rgb, np.random.default_rng(0), sigma=3.0)
    assert out.dtype == np.uint8 and out.shape == rgb.shape
    assert 2.0 < out.astype(float).std() < 4.0
    with pytest.raises(ValueError, match="uint8"):
        rgb_to_noisy_rgb(rgb.astype(np.float32), np.random.default_rng(0))
