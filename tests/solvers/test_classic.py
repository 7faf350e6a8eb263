"""A0 Kabsch, A1 Open3D RANSAC, ICP post-step: exactness, repeatability, explicit failures."""

from __future__ import annotations

import numpy as np
import pytest
from solvers_synthetic import code_bits, random_case

from hipose_bop.geometry import random_rotations, rotation_angle_deg
from hipose_bop.solvers import (
    IcpConfig,
    RansacConfig,
    SolverObject,
    ransac_grid,
    refine_icp,
    solve,
    solve_kabsch,
    solve_ransac,
)
from hipose_bop.solvers.result import SolverResult


def _noiseless(code_points, n=300, seed=0):
    rng = np.random.default_rng(seed)
    codes = rng.choice(np.flatnonzero(~np.isnan(code_points[:, 0])), n, replace=False)
    R = random_rotations(1, rng)[0]
    t = np.array([10.0, 20.0, 700.0])
    xyz = (code_points[codes] @ R.T + t) / 1000.0
    prob = np.where(code_bits(codes), 0.95, 0.05)
    return xyz, np.full(n, 0.9), prob, R, t


def test_kabsch_exact_on_noiseless_data(code_points, tables):
    xyz, mask, prob, R, t = _noiseless(code_points)
    for weighted in (False, True):
        result = solve_kabsch(xyz, mask, prob, tables, weighted=weighted)
        assert result.success
        np.testing.assert_allclose(result.R, R, atol=1e-9)
        np.testing.assert_allclose(result.t_mm, t, atol=1e-6)
        assert result.inlier_mask.all()


def test_kabsch_handles_mirrored_targets(code_points, tables):
    xyz, mask, prob, _, _ = _noiseless(code_points)
    result = solve_kabsch(xyz * np.array([1.0, 1.0, -1.0]), mask, prob, tables)
    assert result.success and np.linalg.det(result.R) == pytest.approx(1.0)


def test_weighted_kabsch_downweights_unsure_outliers(code_points, tables):
    xyz, mask, prob, R, t = _noiseless(code_points, n=400, seed=1)
    rng = np.random.default_rng(2)
    bad = rng.random(400) < 0.3
    xyz = xyz.copy()
    xyz[bad] += rng.normal(scale=0.05, size=(int(bad.sum()), 3))  # 5 cm errors
    prob = prob.copy()
    prob[bad] = np.where(prob[bad] > 0.5, 0.51, 0.49)  # the network is unsure about them
    plain = solve_kabsch(xyz, mask, prob, tables)
    weighted = solve_kabsch(xyz, mask, prob, tables, weighted=True)
    assert rotation_angle_deg(weighted.R, R) < rotation_angle_deg(plain.R, R)


def test_ransac_repeatable_for_a_seed_and_robust(code_points, tables):
    rng = np.random.default_rng(3)
    xyz, mask, prob, R_gt, t_gt = random_case(rng, code_points, n=800, outlier_rate=0.4, max_flip=0.1)
    config = RansacConfig(sample_size=6, iterations=300, seed=7)
    first = solve_ransac(xyz, mask, prob, tables, config)
    second = solve_ransac(xyz, mask, prob, tables, config)
    assert first.success
    assert np.array_equal(first.R, second.R) and np.array_equal(first.t_mm, second.t_mm)
    assert rotation_angle_deg(first.R, R_gt) < 2.0 and np.linalg.norm(first.t_mm - t_gt) < 5.0
    plain = solve_kabsch(xyz, mask, prob, tables)
    assert np.linalg.norm(first.t_mm - t_gt) < np.linalg.norm(plain.t_mm - t_gt)


def test_ransac_grid_preset():
    grid = ransac_grid(seed=3)
    assert len(grid) == 18
    assert {(c.sample_size, c.iterations) for c in grid} == {
        (n, it) for n in (4, 6, 8, 10, 20, 30) for it in (500, 1000, 1500)
    }
    assert all(c.max_distance_mm == 20.0 and c.seed == 3 for c in grid)


def test_icp_refines_a_perturbed_pose(code_points, tables, encoding):
    vertices = encoding[0]
    rng = np.random.default_rng(4)
    R_gt = random_rotations(1, rng)[0]
    t_gt = np.array([0.0, 0.0, 800.0])
    xyz = (vertices[rng.choice(vertices.shape[0], 3000, replace=False)] @ R_gt.T + t_gt) / 1000.0
    # a small perturbation: 3 degrees about a random axis and 3 mm
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.radians(3.0)
    dR = np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K
    start = SolverResult(dR @ R_gt, t_gt + 3.0, True, np.zeros(3000, bool))
    for method in ("point_to_point", "point_to_plane"):
        refined = refine_icp(start, xyz, np.full(3000, 0.9), vertices, IcpConfig(method=method, iterations=50))
        assert refined.success
        # from 3 deg / 5.2 mm to well below (different point samples on both sides limit the fit)
        assert rotation_angle_deg(refined.R, R_gt) < 1.0, method
        assert np.linalg.norm(refined.t_mm - t_gt) < 1.5, method


def test_icp_keeps_failures_failed(tables, encoding):
    failed = SolverResult(np.eye(3), np.zeros(3), False, np.zeros(10, bool))
    out = refine_icp(failed, np.zeros((10, 3)), np.ones(10), encoding[0])
    assert out is failed
    with pytest.raises(ValueError, match="method"):
        IcpConfig(method="plane")


@pytest.mark.parametrize("name", ["A0", "A0w", "A1", "hipose", "C0", "hipose_cumulative", "hipose+icp"])
def test_every_solver_fails_explicitly_with_too_few_points(name, code_points, tables, encoding):
    xyz, mask, prob, _, _ = _noiseless(code_points, n=20)
    mask = np.zeros(20)
    mask[:3] = 0.9
    result = solve(name, (xyz, mask, prob), SolverObject(1, tables, icp_points_mm=encoding[0]))
    assert not result.success
    assert np.array_equal(result.R, np.eye(3)) and np.array_equal(result.t_mm, np.zeros(3))
    assert not result.inlier_mask.any() and "failure" in result.diagnostics


@pytest.mark.parametrize("name", ["A0", "A0w", "A1", "hipose", "bit12"])
def test_every_solver_fails_explicitly_on_collinear_points(name, code_points, tables):
    xyz, mask, prob, _, _ = _noiseless(code_points, n=100)
    xyz = np.outer(np.linspace(0.5, 1.0, 100), [0.1, 0.2, 1.0])
    result = solve(name, (xyz, mask, prob), SolverObject(1, tables))
    assert not result.success and np.isfinite(result.R).all() and np.array_equal(result.t_mm, np.zeros(3))


def test_dtype_float32_inputs(code_points, tables):
    xyz, mask, prob, R, t = _noiseless(code_points)
    result = solve_kabsch(xyz.astype(np.float32), mask.astype(np.float32), prob.astype(np.float32), tables)
    assert result.R.dtype == np.float64
    np.testing.assert_allclose(result.t_mm, t, atol=0.05)


def test_bad_input_shapes(tables):
    with pytest.raises(ValueError, match="xyz_m"):
        solve_kabsch(np.zeros((5, 2)), np.zeros(5), np.zeros((5, 16)), tables)
    with pytest.raises(ValueError, match="NaN"):
        solve_ransac(np.full((5, 3), np.nan), np.zeros(5), np.zeros((5, 16)), tables)
