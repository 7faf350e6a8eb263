"""geometry: smoke, bad input, known answers, batches, dtypes."""

from __future__ import annotations

import numpy as np
import pytest

from hipose_bop.geometry import (
    axis_angle_to_matrix,
    kabsch,
    matrix_to_rt,
    project_points,
    random_rotations,
    rotation_angle_deg,
    rt_to_matrix,
    transform_points,
)


def test_axis_angle_known_answer_and_batch() -> None:
    R = axis_angle_to_matrix([0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    batch = axis_angle_to_matrix(np.zeros((4, 2, 3)))
    assert batch.shape == (4, 2, 3, 3)
    np.testing.assert_allclose(batch, np.broadcast_to(np.eye(3), batch.shape))


def test_rotation_angle_matches_axis_angle() -> None:
    angles = np.array([0.0, 0.3, 1.0, np.pi])
    R = axis_angle_to_matrix(np.stack([np.zeros(4), angles, np.zeros(4)], 1))
    np.testing.assert_allclose(rotation_angle_deg(R, np.eye(3)), np.degrees(angles), atol=1e-6)


def test_random_rotations_are_rotations_and_seeded() -> None:
    R = random_rotations(50, seed=3)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    np.testing.assert_array_equal(R, random_rotations(50, seed=3))


def test_transform_project_and_homogeneous_round_trip() -> None:
    R = random_rotations(1, 0)[0]
    t = np.array([10.0, -5.0, 800.0])
    pts = np.random.default_rng(0).normal(size=(7, 3)) * 30
    T = rt_to_matrix(R, t)
    R2, t2 = matrix_to_rt(T)
    np.testing.assert_allclose(transform_points(pts, R2, t2), pts @ R.T + t)
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    uv = project_points(np.array([[0.0, 0.0, 1000.0], [100.0, 50.0, 1000.0]]), K)
    np.testing.assert_allclose(uv, [[320, 240], [370, 265]])
    with pytest.raises(ValueError, match="z > 0"):
        project_points(np.array([[0.0, 0.0, -1.0]]), K)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        transform_points(np.zeros((3, 2)), R, t)


def test_kabsch_exact_on_noiseless_data_and_float32_input() -> None:
    rng = np.random.default_rng(1)
    src = rng.normal(size=(100, 3)) * 50
    R = random_rotations(1, 1)[0]
    t = np.array([1.0, 2.0, 900.0])
    dst = src @ R.T + t
    fit = kabsch(src.astype(np.float32), dst.astype(np.float32))
    assert fit.success
    np.testing.assert_allclose(fit.R, R, atol=1e-5)
    fit64 = kabsch(src, dst)
    np.testing.assert_allclose(fit64.R, R, atol=1e-10)
    np.testing.assert_allclose(fit64.t, t, atol=1e-8)


def test_kabsch_corrects_reflections() -> None:
    rng = np.random.default_rng(2)
    src = rng.normal(size=(30, 3))
    dst = src * np.array([1.0, 1.0, -1.0])  # a mirror: the best proper rotation is not the mirror
    fit = kabsch(src, dst)
    assert fit.success and np.linalg.det(fit.R) == pytest.approx(1.0)


def test_kabsch_weights_ignore_zero_weight_outliers() -> None:
    rng = np.random.default_rng(3)
    src = rng.normal(size=(40, 3))
    R = random_rotations(1, 4)[0]
    dst = src @ R.T
    dst[:10] += 100.0
    w = np.ones(40)
    w[:10] = 0.0
    np.testing.assert_allclose(kabsch(src, dst, w).R, R, atol=1e-10)


def test_kabsch_explicit_failures_never_nan() -> None:
    few = kabsch(np.zeros((2, 3)), np.zeros((2, 3)))
    line = np.outer(np.arange(10.0), [1.0, 2.0, 3.0])
    collinear = kabsch(line, line + 1.0)
    nan_pts = kabsch(np.full((10, 3), np.nan), np.zeros((10, 3)))
    for fit in (few, collinear, nan_pts):
        assert not fit.success and np.all(np.isfinite(fit.R)) and np.all(np.isfinite(fit.t))
    with pytest.raises(ValueError, match="src and dst"):
        kabsch(np.zeros((5, 3)), np.zeros((4, 3)))
