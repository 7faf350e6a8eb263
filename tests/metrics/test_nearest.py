"""Exact nearest-neighbour grid (metrics.nearest): same distances as a full cKDTree query, bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from hipose_bop.geometry import axis_angle_to_matrix, random_rotations
from hipose_bop.metrics import PointModel, adi
from hipose_bop.metrics.batch import adi_batch
from hipose_bop.metrics.nearest import NearestGrid
from hipose_bop.metrics.pose_error import ADI_GRID_AFTER_CALLS

CAN = Path(__file__).resolve().parents[1] / "fixtures" / "lmo_real_frame" / "lmo" / "models_eval" / "obj_000005.ply"
RTOL = 1e-12


def sphere_points(n: int, radius: float, rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return radius * v / np.linalg.norm(v, axis=1, keepdims=True)


def assert_exact(grid: NearestGrid, pts: np.ndarray, queries: np.ndarray) -> float:
    """Distances equal cKDTree's; returns the fraction of queries answered from the grid's lists."""
    got = grid.distances(queries)
    ref = cKDTree(pts).query(queries, k=1)[0]
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=1e-12)
    return float(np.mean(grid.list_slots(queries) >= 0))


def bop_adi(R_e, t_e, R_g, t_g, pts) -> float:
    return float(cKDTree(pts @ R_e.T + t_e).query(pts @ R_g.T + t_g, k=1)[0].mean())


@pytest.fixture(scope="module")
def can_points() -> np.ndarray:
    can = trimesh.load(CAN, process=False)
    return np.concatenate([np.asarray(can.vertices, float), np.asarray(can.triangles_center, float)[:8000]])


@pytest.fixture(scope="module")
def can_grid(can_points: np.ndarray) -> NearestGrid:
    return NearestGrid.build(can_points)


def test_smoke() -> None:
    rng = np.random.default_rng(0)
    pts = sphere_points(3000, 50.0, rng)
    grid = NearestGrid.build(pts)
    assert grid.cell > 0 and grid.n_cells > 0 and grid.nbytes > 0
    assert grid.pts.shape == (3000, 3) and grid.model.shape == (3000, 3)
    out = grid.distances(pts[:10])
    assert out.shape == (10,) and out.dtype == np.float64
    np.testing.assert_array_equal(out, 0.0)
    assert grid.rigid_distances(np.eye(3), np.zeros(3), np.eye(3), np.zeros(3)).shape == (3000,)


@pytest.mark.parametrize("bad", [np.zeros((5, 2)), np.zeros((0, 3)), np.zeros(3), np.full((70, 3), np.nan)])
def test_bad_points(bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match=r"\(N, 3\)|non-finite"):
        NearestGrid.build(bad)


def test_bad_arguments_and_queries() -> None:
    pts = np.random.default_rng(1).normal(size=(500, 3)) * 20
    with pytest.raises(ValueError, match="band"):
        NearestGrid.build(pts, band=-1.0)
    with pytest.raises(ValueError, match="cell"):
        NearestGrid.build(pts, cell=0.0)
    with pytest.raises(ValueError, match="cell"):
        NearestGrid.build(pts, cell=float("nan"))
    grid = NearestGrid.build(pts)
    with pytest.raises(ValueError, match=r"queries must be an \(N, 3\)"):
        grid.distances(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        grid.distances(np.array([[0.0, np.inf, 0.0]]))
    assert grid.distances(np.zeros((0, 3))).shape == (0,)


@pytest.mark.parametrize("kind", ["uniform", "gaussian", "sphere", "clusters"])
def test_random_points_match_ckdtree(kind: str) -> None:
    rng = np.random.default_rng(["uniform", "gaussian", "sphere", "clusters"].index(kind))
    n = 4000
    if kind == "uniform":
        pts = rng.uniform(-40, 40, size=(n, 3))
    elif kind == "gaussian":
        pts = rng.normal(size=(n, 3)) * [10, 30, 60]
    elif kind == "sphere":
        pts = sphere_points(n, 60.0, rng)
    else:
        centres = rng.uniform(-80, 80, size=(6, 3))
        pts = centres[rng.integers(0, 6, n)] + rng.normal(size=(n, 3)) * 2
    grid = NearestGrid.build(pts)
    span = np.ptp(pts, axis=0).max()
    near = pts[rng.integers(0, n, 3000)] + rng.normal(size=(3000, 3)) * 0.05 * span  # mostly in the band
    far = rng.uniform(-40, 40, size=(1000, 3)) * span  # mostly beyond the far tiers: cKDTree fallback
    assert 0.5 < assert_exact(grid, pts, np.concatenate([near, far])) < 0.95  # both paths taken


def test_queries_outside_band_inside_grid() -> None:
    # A hollow sphere with a small band: the centre region lies in the grid but outside the band.
    rng = np.random.default_rng(2)
    pts = sphere_points(3000, 50.0, rng)
    grid = NearestGrid.build(pts, band=3.0, far_bands=())
    inner = rng.uniform(-20, 20, size=(500, 3))
    assert np.all(np.all((inner - grid.origin) / grid.cell < grid.dims, axis=1))
    assert assert_exact(grid, pts, inner) == 0.0
    assert assert_exact(grid, pts, 1.02 * pts[:500]) == 1.0
    assert_exact(grid, pts, np.array([[0.0, 0.0, 0.0], [1e6, -1e6, 3.0], [-1e300, 0.0, 1e300]]))


def test_queries_on_cell_boundaries() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-30, 30, size=(2000, 3))
    grid = NearestGrid.build(pts)
    ijk = rng.integers(0, grid.dims, size=(2000, 3))
    corners = grid.origin + ijk * grid.cell
    faces = corners + rng.uniform(0, grid.cell, size=(2000, 3)) * (rng.random((2000, 3)) < 0.5)
    ulps = np.nextafter(corners, corners + rng.choice([-1.0, 1.0], size=corners.shape))
    edges = grid.origin + grid.dims * grid.cell  # the far faces of the grid
    assert assert_exact(grid, pts, np.concatenate([corners, faces, ulps, edges[None], grid.origin[None]])) > 0.5


def test_points_on_a_lattice_with_ties() -> None:
    # Every query at a lattice-cell centre is equidistant from 8 points: ties must not be lost.
    g = np.arange(16) * 2.0
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    grid = NearestGrid.build(pts, cell=1.0)
    assert_exact(grid, pts, np.concatenate([pts + 1.0, pts + [1.0, 0.0, 0.0], pts * 0.5 + 0.25]))


def test_duplicated_points() -> None:
    rng = np.random.default_rng(4)
    base = sphere_points(1500, 40.0, rng)
    pts = np.concatenate([base, base[:700], base[:50]])
    grid = NearestGrid.build(pts)
    assert len(grid.pts) == 1500 and len(grid.model) == len(pts)
    assert_exact(grid, pts, base + rng.normal(size=base.shape))
    model = PointModel.from_points(pts)
    assert model.nearest is not None  # adi through the grid, not the early-call tree
    R_g, t_g = axis_angle_to_matrix(np.array([0.3, 0.1, -0.2])), np.array([5.0, 0.0, 500.0])
    R_e, t_e = axis_angle_to_matrix(np.array([0.0, 0.05, 0.02])) @ R_g, t_g + [2.0, 1.0, -3.0]
    # The mean runs over every input row, duplicates included (bop_toolkit semantics).
    assert adi(R_e, t_e, R_g, t_g, model) == pytest.approx(bop_adi(R_e, t_e, R_g, t_g, pts), rel=RTOL)


@pytest.mark.parametrize("n", [1, 2, 3, 64, 65, 66, 200])
def test_tiny_models(n: int) -> None:
    rng = np.random.default_rng(n)
    pts = rng.normal(size=(n, 3)) * 10
    grid = NearestGrid.build(pts)
    assert (grid.cell == 0.0) == (n <= 64)  # small models are scanned in full
    assert_exact(grid, pts, rng.normal(size=(300, 3)) * 15)
    model = PointModel.from_points(pts)
    assert model.nearest is not None  # adi through the grid, not the early-call tree
    R_g, t_g = random_rotations(1, rng)[0], np.array([0.0, 0.0, 400.0])
    R_e, t_e = axis_angle_to_matrix(rng.normal(size=3) * 0.2) @ R_g, t_g + rng.normal(size=3)
    assert adi(R_e, t_e, R_g, t_g, model) == pytest.approx(bop_adi(R_e, t_e, R_g, t_g, pts), rel=RTOL, abs=1e-12)


def test_identical_points() -> None:
    pts = np.tile([[1.0, 2.0, 3.0]], (5000, 1))
    grid = NearestGrid.build(pts)
    assert len(grid.pts) == 1
    q = np.random.default_rng(5).normal(size=(100, 3))
    np.testing.assert_allclose(grid.distances(q), np.linalg.norm(q - [1.0, 2.0, 3.0], axis=1), rtol=RTOL)


@pytest.mark.parametrize("shape", ["plane", "line", "two_points_far_apart"])
def test_flat_and_degenerate_models(shape: str) -> None:
    rng = np.random.default_rng(6)
    if shape == "plane":
        pts = np.c_[rng.uniform(-50, 50, size=(3000, 2)), np.zeros(3000)]
    elif shape == "line":
        pts = np.outer(np.linspace(-60, 60, 2000), [1.0, 2.0, -0.5])
    else:
        pts = np.concatenate([rng.normal(size=(100, 3)) * 0.01, 1000 + rng.normal(size=(100, 3)) * 0.01])
    grid = NearestGrid.build(pts)
    span = float(np.ptp(pts, axis=0).max())
    q = np.concatenate([pts[::7] + rng.normal(size=(len(pts[::7]), 3)) * 0.03 * span,
                        rng.uniform(-1, 1, size=(500, 3)) * span])
    assert_exact(grid, pts, q)


def test_float32_input() -> None:
    rng = np.random.default_rng(7)
    pts = sphere_points(3000, 30.0, rng).astype(np.float32)
    q = (pts[:1000] * 1.05).astype(np.float32)
    grid32, grid64 = NearestGrid.build(pts), NearestGrid.build(pts.astype(np.float64))
    np.testing.assert_array_equal(grid32.distances(q), grid64.distances(q.astype(np.float64)))
    assert_exact(grid32, pts.astype(np.float64), q.astype(np.float64))


def test_explicit_cell_and_band_stay_exact() -> None:
    # Large cells (long lists), tiny cells, no band at all (every query falls back).
    rng = np.random.default_rng(8)
    pts = sphere_points(2500, 45.0, rng) * [1.0, 0.6, 1.4]
    q = np.concatenate([pts + rng.normal(size=pts.shape) * 3, rng.uniform(-80, 80, size=(500, 3))])
    for cell, band, far in [(20.0, 30.0, None), (0.7, 4.0, None), (3.0, 0.0, ()), (2.0, 5.0, (6.0, 7.0, 300.0))]:
        assert_exact(NearestGrid.build(pts, cell=cell, band=band, far_bands=far), pts, q)


def test_real_model_matches_ckdtree(can_points: np.ndarray, can_grid: NearestGrid) -> None:
    rng = np.random.default_rng(9)
    assert can_grid.nbytes < 100e6
    q = np.concatenate([can_points + rng.normal(size=can_points.shape) * 4.0,
                        rng.uniform(-300, 300, size=(2000, 3)), rng.uniform(-3000, 3000, size=(500, 3)),
                        can_points[:3000]])
    assert 0.95 < assert_exact(can_grid, can_points, q) < 1.0


@pytest.mark.parametrize("deg", [0.0, 0.2, 1.0, 5.0, 20.0, 90.0, 180.0])
def test_real_model_adi_matches_bop_construction(can_points: np.ndarray, can_grid: NearestGrid, deg: float) -> None:
    model = PointModel.from_points(can_points)
    model._nearest = can_grid  # the module's grid, built once
    R_g, t_g = axis_angle_to_matrix(np.array([0.4, -0.3, 0.2])), np.array([15.0, -10.0, 700.0])
    R_e = axis_angle_to_matrix(np.array([1.0, 1.0, 1.0]) / np.sqrt(3) * np.deg2rad(deg)) @ R_g
    for offset in ([3.0, -2.0, 6.0], [0.0, 0.0, 0.0], [80.0, 0.0, -40.0], [0.0, 300.0, 1500.0]):
        t_e = t_g + offset
        ref = cKDTree(can_points @ R_e.T + t_e).query(can_points @ R_g.T + t_g, k=1)[0]
        got = can_grid.rigid_distances(R_g, t_g, R_e, t_e)
        np.testing.assert_allclose(np.sort(got), np.sort(ref), rtol=1e-12, atol=1e-12)
        assert adi(R_e, t_e, R_g, t_g, model) == pytest.approx(float(ref.mean()), rel=RTOL)


def test_batch_uses_the_grid() -> None:
    rng = np.random.default_rng(10)
    pts = sphere_points(5000, 40.0, rng) * [1.0, 1.5, 0.7]
    model = PointModel.from_points(pts)
    B = ADI_GRID_AFTER_CALLS + 4  # the first calls use the bounded tree, the later ones the grid
    R_g = random_rotations(B, rng)
    t_g = rng.normal(size=(B, 3)) * 20 + [0, 0, 700]
    R_e = np.stack([axis_angle_to_matrix(rng.normal(size=3) * s) @ R for s, R in zip(np.geomspace(1e-3, 2, B), R_g)])
    t_e = t_g + rng.normal(size=(B, 3)) * 5
    ref = np.array([bop_adi(R_e[i], t_e[i], R_g[i], t_g[i], pts) for i in range(B)])
    np.testing.assert_allclose(adi_batch(R_e, t_e, R_g, t_g, model), ref, rtol=RTOL)
    assert model._nearest is not None  # built once, reused by every later estimate


def test_first_calls_use_the_tree_with_the_same_values() -> None:
    rng = np.random.default_rng(11)
    pts = sphere_points(3000, 40.0, rng) * [1.0, 1.5, 0.7]
    R_g, t_g = axis_angle_to_matrix(np.array([0.4, -0.3, 0.2])), np.array([15.0, -10.0, 700.0])
    R_e = axis_angle_to_matrix(np.array([0.0, 0.1, 0.0])) @ R_g
    t_e = t_g + [3.0, -2.0, 6.0]
    early = PointModel.from_points(pts)
    value_tree = adi(R_e, t_e, R_g, t_g, early)
    assert early._nearest is None
    late = PointModel.from_points(pts)
    assert late.nearest is not None  # built up front
    assert adi(R_e, t_e, R_g, t_g, late) == pytest.approx(value_tree, rel=1e-14)
    assert value_tree == pytest.approx(bop_adi(R_e, t_e, R_g, t_g, pts), rel=1e-14)


def test_memory_budget_drops_far_tiers(monkeypatch: pytest.MonkeyPatch) -> None:
    import hipose_bop.metrics.nearest as nearest

    rng = np.random.default_rng(11)
    pts = sphere_points(3000, 40.0, rng)
    full = NearestGrid.build(pts)
    assert len(full.tiers()) == 4  # fine + the three default far tiers
    monkeypatch.setattr(nearest, "_MAX_BYTES", full.nbytes - 1)
    small = NearestGrid.build(pts)
    assert 1 <= len(small.tiers()) < 4 and small.nbytes < full.nbytes
    assert small.tiers()[0] == full.tiers()[0]  # the fine tier is never dropped
    q = np.concatenate([pts * 1.5, pts * 4, pts * 20, pts * 200])
    assert_exact(small, pts, q)
    assert_exact(full, pts, q)


@pytest.mark.parametrize("B", [3, 64])
def test_batch_with_raw_points(B: int) -> None:
    # Small raw-array batches keep bop_toolkit's tree per estimate; large ones build the grid once.
    rng = np.random.default_rng(12)
    pts = sphere_points(800, 30.0, rng)
    R_g = random_rotations(B, rng)
    t_g = rng.normal(size=(B, 3)) * 20 + [0, 0, 600]
    R_e = np.stack([axis_angle_to_matrix(rng.normal(size=3) * 0.3) @ R for R in R_g])
    t_e = t_g + rng.normal(size=(B, 3)) * 10
    ref = np.array([bop_adi(R_e[i], t_e[i], R_g[i], t_g[i], pts) for i in range(B)])
    np.testing.assert_allclose(adi_batch(R_e, t_e, R_g, t_g, pts), ref, rtol=RTOL)
