"""Hierarchical solver variants: equality with the reference, diagnostics, sweeps, outliers."""

from __future__ import annotations

import numpy as np
import pytest
from solvers_synthetic import random_case

from hipose_bop.geometry import rotation_angle_deg
from hipose_bop.solvers import (
    HierarchicalConfig,
    Prediction,
    SolverObject,
    get_variant,
    kabsch_reference,
    solve,
    solve_hierarchical,
    solve_kabsch,
    solve_reference,
)


@pytest.fixture(scope="module")
def case(code_points):
    return random_case(np.random.default_rng(100), code_points)


def test_hipose_variants_equal_reference(case, code_points, tables):
    xyz, mask, prob, _, _ = case
    R_ref, t_ref, ok = solve_reference(xyz, mask, prob, code_points, tables=tables)
    obj = SolverObject(5, tables)
    for name in ("hipose_reference", "hipose", "A2"):
        result = solve(name, (xyz, mask, prob), obj)
        assert result.success == ok
        assert np.array_equal(result.R, R_ref) and np.array_equal(result.t_mm, t_ref)


def test_diagnostics_per_level(case, tables):
    xyz, mask, prob, R_gt, t_gt = case
    pred = Prediction(xyz, mask, prob, obj_id=1, R_gt=R_gt, t_gt_mm=t_gt)
    result = solve_hierarchical(pred, tables)
    levels = result.levels
    assert levels is not None and levels.n_fit.shape == (7,)
    fg = int(result.diagnostics["n_valid"])
    assert levels.n_fit[0] == fg  # level 0 fits every valid foreground point
    assert np.all(levels.n_fit[1:] == levels.n_kept[:-1])  # non-cumulative: fit set = last keep
    assert np.all(np.abs(levels.n_kept - fg / 2) <= 1)  # median split
    assert np.all(np.diff(levels.n_survivors) <= 0)
    np.testing.assert_array_equal(levels.prefix_bits, [11, 12, 13, 14, 15, 16, 16])
    assert 0.0 < levels.precision_fit[0] < levels.precision_fit[-1] <= 1.0
    assert result.diagnostics["precision_final"] >= levels.precision_fit[0]
    assert result.inlier_mask.sum() == result.diagnostics["n_final"]
    assert not result.inlier_mask[mask <= 0.5].any()
    # without GT the precisions are NaN but the pose is the same
    plain = solve_hierarchical((xyz, mask, prob), tables)
    assert np.isnan(plain.levels.precision_fit).all()
    assert np.array_equal(plain.R, result.R)


def test_gt_precision_is_a_known_fraction(code_points, tables):
    # 30 % random-code outliers, no flips, no noise: the first-level precision counts the inliers
    rng = np.random.default_rng(101)
    xyz, mask, prob, R_gt, t_gt = random_case(
        rng, code_points, outlier_rate=0.3, max_flip=0.0, noise_mm=0.0, near_half_rate=0.0, fg_rate=1.0
    )
    result = solve_hierarchical(Prediction(xyz, mask, prob, 1, R_gt=R_gt, t_gt_mm=t_gt), tables)
    assert result.levels.precision_fit[0] == pytest.approx(0.7, abs=0.03)
    assert result.diagnostics["precision_final"] == pytest.approx(1.0)


@pytest.mark.parametrize("bit", range(5, 17))
def test_initial_bit_sweep(bit, case, tables):
    xyz, mask, prob, R_gt, t_gt = case
    result = solve(f"bit{bit}", (xyz, mask, prob), SolverObject(1, tables))
    assert result.success
    assert result.levels.n_fit.shape == ((17 - bit) if bit < 16 else 0,)
    if bit < 16:
        assert rotation_angle_deg(result.R, R_gt) < 3.0


def test_bit16_is_one_kabsch_on_all_points(case, tables, code_points):
    xyz, mask, prob, _, _ = case
    result = solve("bit16", (xyz, mask, prob), SolverObject(1, tables))
    fg = mask > 0.5
    codes = (prob[fg] > 0.5).astype(np.int64) @ (1 << np.arange(15, -1, -1))
    ok = ~np.isnan(code_points[codes, 0])
    R, t, _ = kabsch_reference(code_points[codes[ok]], 1000.0 * xyz[fg][ok])
    assert np.array_equal(result.R, R) and np.array_equal(result.t_mm, t)


def test_named_ablations_change_the_settings():
    assert get_variant("B0").hierarchical.trust_band == 0.08
    assert get_variant("B1").hierarchical.trust_band == 0.06
    assert get_variant("B2").hierarchical.trust_band == 0.04
    assert get_variant("C0").hierarchical.use_mean
    assert get_variant("hipose_cumulative").hierarchical.cumulative
    assert get_variant("hipose+icp").icp.method == "point_to_point"
    with pytest.raises(ValueError, match="unknown solver variant"):
        get_variant("bit4")
    with pytest.raises(ValueError, match="initial_bit"):
        HierarchicalConfig(initial_bit=17)


@pytest.mark.parametrize("name", ["B0", "B1", "B2", "C0", "hipose_cumulative"])
def test_ablation_variants_solve(name, case, tables):
    xyz, mask, prob, R_gt, t_gt = case
    result = solve(name, (xyz, mask, prob), SolverObject(1, tables))
    assert result.success and rotation_angle_deg(result.R, R_gt) < 3.0


def test_pruning_beats_plain_kabsch_with_outliers(code_points, tables):
    rot_h, rot_k, tr_h, tr_k = [], [], [], []
    for seed in range(5):
        rng = np.random.default_rng(200 + seed)
        xyz, mask, prob, R_gt, t_gt = random_case(rng, code_points, n=1500, outlier_rate=0.45, max_flip=0.3)
        h = solve_hierarchical((xyz, mask, prob), tables)
        k = solve_kabsch(xyz, mask, prob, tables)
        rot_h.append(rotation_angle_deg(h.R, R_gt))
        rot_k.append(rotation_angle_deg(k.R, R_gt))
        tr_h.append(np.linalg.norm(h.t_mm - t_gt))
        tr_k.append(np.linalg.norm(k.t_mm - t_gt))
    assert np.median(rot_h) < 0.5 * np.median(rot_k)
    assert np.median(tr_h) < 0.5 * np.median(tr_k)


def test_batch_of_predictions_matches_single_solves(code_points, tables):
    preds = [
        Prediction(*random_case(np.random.default_rng(300 + i), code_points, n=400)[:3], obj_id=1) for i in range(3)
    ]
    batch = [solve("hipose", p, SolverObject(1, tables)) for p in preds]
    for p, r in zip(preds, batch):
        single = solve_hierarchical((p.xyz_m, p.mask_prob, p.code_prob), tables)
        assert np.array_equal(single.R, r.R)


def test_dtype_float32_close_to_float64(code_points, tables):
    rng = np.random.default_rng(400)
    xyz, mask, prob, R_gt, _ = random_case(rng, code_points, near_half_rate=0.0)
    r64 = solve_hierarchical((xyz, mask, prob), tables)
    r32 = solve_hierarchical((xyz.astype(np.float32), mask.astype(np.float32), prob.astype(np.float32)), tables)
    assert r32.R.dtype == np.float64 and r32.t_mm.dtype == np.float64
    assert rotation_angle_deg(r32.R, r64.R) < 0.05


def test_bad_input_type(tables):
    with pytest.raises(ValueError, match="Prediction or a tuple"):
        solve_hierarchical([1, 2, 3], tables)
    with pytest.raises(ValueError, match="16-bit"):
        from hipose_bop.encoding.regions import build_region_tables

        solve_hierarchical((np.zeros((5, 3)), np.zeros(5), np.zeros((5, 16))), build_region_tables(np.zeros((8, 3)), 3))


def test_fast_distances_give_the_reference_pose(code_points, tables):
    for seed in range(5):
        xyz, mask, prob, _, _ = random_case(np.random.default_rng(700 + seed), code_points)
        exact = solve("hipose", (xyz, mask, prob), SolverObject(1, tables))
        fast = solve("hipose_fast", (xyz, mask, prob), SolverObject(1, tables))
        # same maths, last-bit rounding differs: a point exactly at a threshold could flip, so compare poses
        assert rotation_angle_deg(fast.R, exact.R) < 1e-3 and np.abs(fast.t_mm - exact.t_mm).max() < 1e-3
