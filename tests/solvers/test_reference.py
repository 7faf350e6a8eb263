"""solve_reference vs an independent loop implementation of docs/method.md §4.3, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from solvers_slow_reference import _region_dicts, slow_solve
from solvers_synthetic import random_case

from hipose_bop.solvers import kabsch_reference, solve_reference


@pytest.fixture(scope="module")
def dict16(code_points):
    return {c: code_points[c] for c in range(65536)}


@pytest.fixture(scope="module")
def slow_dicts(dict16):
    cache: dict[int, dict] = {}

    def get(n: int) -> dict:
        for b in range(n + 1, 17):
            if b not in cache:
                cache[b] = _region_dicts(dict16, b)
        return {b: cache[b] for b in range(n + 1, 17)}

    return get


CASES = [
    # (seed, n points, region_bit, percentile, use_mean, trust_band, outlier_rate)
    (0, 2730, 10, 50.0, False, 0.02, 0.3),
    (1, 600, 10, 50.0, False, 0.02, 0.5),
    (2, 400, 12, 50.0, False, 0.05, 0.2),
    (3, 300, 10, 50.0, True, 0.02, 0.3),
    (4, 300, 14, 30.0, False, 0.08, 0.4),
    (5, 250, 15, 50.0, False, 0.02, 0.1),
]


@pytest.mark.parametrize("seed, n, region_bit, pct, use_mean, band, outliers", CASES)
def test_bit_exact_against_slow_loop(
    seed, n, region_bit, pct, use_mean, band, outliers, code_points, tables, slow_dicts
):
    rng = np.random.default_rng(seed)
    xyz, mask, prob, _, _ = random_case(rng, code_points, n=n, outlier_rate=outliers, near_half_rate=0.1)
    R, t, ok = solve_reference(xyz, mask, prob, code_points, region_bit, pct, use_mean, band, tables=tables)
    R_s, t_s, ok_s = slow_solve(xyz, mask, prob, code_points, region_bit, pct, use_mean, band, slow_dicts(region_bit))
    assert ok and ok_s
    assert np.array_equal(R, R_s), np.abs(R - R_s).max()
    assert np.array_equal(t, t_s), np.abs(t - t_s).max()


def test_bit_exact_float32_inputs(code_points, tables, slow_dicts):
    rng = np.random.default_rng(7)
    xyz, mask, prob, _, _ = random_case(rng, code_points, n=500, dtype=np.float32, near_half_rate=0.1)
    R, t, ok = solve_reference(xyz, mask, prob, code_points, tables=tables)
    R_s, t_s, ok_s = slow_solve(xyz, mask, prob, code_points, dicts=slow_dicts(10))
    assert ok and ok_s and np.array_equal(R, R_s) and np.array_equal(t, t_s)


def test_builds_tables_itself_when_not_given(code_points, tables):
    rng = np.random.default_rng(8)
    xyz, mask, prob, _, _ = random_case(rng, code_points, n=300)
    a = solve_reference(xyz, mask, prob, code_points, tables=tables)
    b = solve_reference(xyz, mask, prob, code_points)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]


def test_accuracy_on_moderate_noise(code_points, tables):
    rng = np.random.default_rng(9)
    xyz, mask, prob, R_gt, t_gt = random_case(rng, code_points, outlier_rate=0.3, max_flip=0.2)
    R, t, ok = solve_reference(xyz, mask, prob, code_points, tables=tables)
    assert ok
    angle = np.degrees(np.arccos(np.clip((np.trace(R @ R_gt.T) - 1) / 2, -1, 1)))
    assert angle < 2.0 and np.linalg.norm(t - t_gt) < 5.0


def test_kabsch_reference_noiseless_and_reflection():
    rng = np.random.default_rng(10)
    A = rng.normal(size=(50, 3)) * 30
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R_true = Q * np.sign(np.linalg.det(Q))
    t_true = np.array([1.0, 2.0, 3.0])
    R, t, _ = kabsch_reference(A, A @ R_true.T + t_true)
    np.testing.assert_allclose(R, R_true, atol=1e-12)
    np.testing.assert_allclose(t, t_true, atol=1e-9)
    # a mirrored target: the best proper rotation, never a reflection
    R_m, _, _ = kabsch_reference(A, A * np.array([1.0, 1.0, -1.0]))
    assert np.linalg.det(R_m) == pytest.approx(1.0)


def test_failure_too_few_points(code_points, tables):
    rng = np.random.default_rng(11)
    xyz, mask, prob, _, _ = random_case(rng, code_points, n=50, outlier_rate=0.0)
    mask = np.zeros_like(mask)
    mask[:4] = 0.9  # exactly 4 foreground points: the original fails for <= 4
    R, t, ok = solve_reference(xyz, mask, prob, code_points, tables=tables)
    assert not ok and np.array_equal(R, np.eye(3)) and np.array_equal(t, np.zeros(3))


def test_failure_all_codes_nan(code_points, tables):
    empty = int(np.flatnonzero(np.isnan(code_points[:, 0]))[0])
    bits = ((empty >> np.arange(15, -1, -1)) & 1).astype(float)
    prob = np.tile(np.where(bits > 0, 0.9, 0.1), (30, 1))
    xyz = np.random.default_rng(12).normal(size=(30, 3))
    R, t, ok = solve_reference(xyz, np.full(30, 0.9), prob, code_points, tables=tables)
    assert not ok and np.isfinite(R).all() and np.isfinite(t).all()


def test_failure_collinear(code_points, tables):
    rng = np.random.default_rng(13)
    xyz, mask, prob, _, _ = random_case(rng, code_points, n=200, outlier_rate=0.0)
    xyz = np.outer(np.linspace(0.5, 1.0, 200), [0.1, 0.2, 1.0])  # every observed point on one line
    R, t, ok = solve_reference(xyz, np.full(200, 0.9), prob, code_points, tables=tables)
    assert not ok and np.array_equal(R, np.eye(3))


def test_failure_everything_pruned(code_points, tables):
    # identical observed points and codes: every distance equals the median, so `d < median` keeps nobody
    valid = int(np.flatnonzero(~np.isnan(code_points[:, 0]))[0])
    bits = ((valid >> np.arange(15, -1, -1)) & 1).astype(float)
    prob = np.tile(np.where(bits > 0, 0.9, 0.1), (40, 1))
    xyz = np.tile([0.01, 0.02, 0.8], (40, 1))
    R, t, ok = solve_reference(xyz, np.full(40, 0.9), prob, code_points, tables=tables)
    assert not ok and np.array_equal(t, np.zeros(3))


@pytest.mark.parametrize("region_bit", [-1, 16])
def test_bad_region_bit(region_bit, code_points, tables):
    rng = np.random.default_rng(14)
    xyz, mask, prob, _, _ = random_case(rng, code_points, n=20)
    with pytest.raises(ValueError, match="region_bit"):
        solve_reference(xyz, mask, prob, code_points, region_bit=region_bit, tables=tables)


def test_bad_shapes(code_points, tables):
    with pytest.raises(ValueError, match="code_prob"):
        solve_reference(np.zeros((5, 3)), np.zeros(5), np.zeros((16, 5)), code_points, tables=tables)
    with pytest.raises(ValueError, match="mask_prob"):
        solve_reference(np.zeros((5, 3)), np.zeros((1, 5)), np.zeros((5, 16)), code_points, tables=tables)
    with pytest.raises(ValueError, match="probabilities"):
        solve_reference(np.zeros((5, 3)), np.full(5, 2.0), np.zeros((5, 16)), code_points, tables=tables)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(20, 32))
def test_bit_exact_many_random_cases(seed, code_points, tables, slow_dicts):
    rng = np.random.default_rng(seed)
    region_bit = int(rng.integers(9, 16))
    pct = float(rng.choice([50.0, 40.0, 62.5]))
    use_mean = bool(rng.random() < 0.3)
    band = float(rng.choice([0.02, 0.04, 0.08]))
    xyz, mask, prob, _, _ = random_case(
        rng, code_points, n=int(rng.integers(100, 2731)), outlier_rate=float(rng.uniform(0, 0.6)), near_half_rate=0.1
    )
    R, t, ok = solve_reference(xyz, mask, prob, code_points, region_bit, pct, use_mean, band, tables=tables)
    R_s, t_s, ok_s = slow_solve(xyz, mask, prob, code_points, region_bit, pct, use_mean, band, slow_dicts(region_bit))
    assert ok == ok_s
    if ok:
        assert np.array_equal(R, R_s) and np.array_equal(t, t_s)


def test_percentile_linear_matches_numpy_bit_for_bit():
    from hipose_bop.solvers.hierarchical import percentile_linear

    rng = np.random.default_rng(15)
    for _ in range(3000):
        n = int(rng.integers(1, 80))
        values = rng.normal(size=n) * float(rng.choice([1e-3, 1.0, 1e3]))
        if rng.random() < 0.3:
            values = np.round(values, 1)  # ties
        pct = float(rng.choice([50.0, 30.0, 62.5, 0.0, 100.0, 99.9, rng.uniform(0, 100)]))
        assert percentile_linear(values, pct) == np.percentile(values, pct)
    assert np.isnan(percentile_linear(np.array([1.0, np.nan, 2.0]), 50.0))


def test_chunked_distances_are_identical(monkeypatch, code_points, tables):
    import hipose_bop.solvers.hierarchical as hierarchical

    xyz, mask, prob, _, _ = random_case(np.random.default_rng(16), code_points, n=700)
    whole = solve_reference(xyz, mask, prob, code_points, region_bit=8, tables=tables)
    monkeypatch.setattr(hierarchical, "_CHUNK_ELEMENTS", 1000)  # forces many small chunks
    chunked = solve_reference(xyz, mask, prob, code_points, region_bit=8, tables=tables)
    assert np.array_equal(whole[0], chunked[0]) and np.array_equal(whole[1], chunked[1])


@pytest.mark.slow
def test_bit_exact_coarse_initial_bit(code_points, tables, slow_dicts):
    xyz, mask, prob, _, _ = random_case(np.random.default_rng(17), code_points, n=80, near_half_rate=0.1)
    R, t, ok = solve_reference(xyz, mask, prob, code_points, region_bit=5, tables=tables)
    R_s, t_s, ok_s = slow_solve(xyz, mask, prob, code_points, n=5, dicts=slow_dicts(5))
    assert ok and ok_s and np.array_equal(R, R_s) and np.array_equal(t, t_s)
