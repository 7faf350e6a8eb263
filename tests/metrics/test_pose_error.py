"""BOP pose errors: known answers, exactness of the pruned/hull forms against brute force, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from hipose_bop.geometry import axis_angle_to_matrix, random_rotations
from hipose_bop.metrics import (
    PointModel,
    add,
    adi,
    cus,
    depth_im_to_dist_im,
    get_symmetry_transformations,
    mspd,
    mssd,
    overlapping_sphere_projections,
    proj,
    re,
    te,
    vsd_from_depths,
)
from hipose_bop.metrics.symmetry import symmetries_to_arrays

K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])


def box_points(size: tuple[float, float, float] = (40.0, 60.0, 80.0), n: int = 6) -> np.ndarray:
    g = [np.linspace(-s / 2, s / 2, n) for s in size]
    return np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3)


def cylinder_points(radius: float = 30.0, height: float = 80.0, n_ang: int = 90, n_h: int = 9) -> np.ndarray:
    # Vertices at multiples of 4 deg: invariant under the discretised 1.142857 deg steps only approximately,
    # so the symmetry tests use rotations the point set has exactly.
    ang = np.arange(n_ang) * 2 * np.pi / n_ang
    z = np.linspace(-height / 2, height / 2, n_h)
    A, Z = np.meshgrid(ang, z)
    return np.stack([radius * np.cos(A).ravel(), radius * np.sin(A).ravel(), Z.ravel()], 1)


def brute_mssd(R_e, t_e, R_g, t_g, pts, syms):
    Rs, ts = symmetries_to_arrays(syms)
    pe = pts @ R_e.T + t_e
    return min(np.linalg.norm(pe - (pts @ (R_g @ R).T + (R_g @ t + t_g)), axis=1).max() for R, t in zip(Rs, ts))


def brute_mspd(R_e, t_e, R_g, t_g, K, pts, syms):
    def pr(R, t):
        u = pts @ (K @ R).T + K @ t
        return u[:, :2] / u[:, 2:]
    Rs, ts = symmetries_to_arrays(syms)
    pe = pr(R_e, t_e)
    return min(np.linalg.norm(pe - pr(R_g @ R, R_g @ t + t_g), axis=1).max() for R, t in zip(Rs, ts))


def test_box_shifted_by_known_offset() -> None:
    pts = box_points()
    R = axis_angle_to_matrix(np.array([0.2, -0.1, 0.3]))
    t_g = np.array([10.0, -5.0, 600.0])
    offset = np.array([3.0, 4.0, 12.0])  # |offset| = 13
    syms = get_symmetry_transformations({})
    assert add(R, t_g + offset, R, t_g, pts) == pytest.approx(13.0)
    assert mssd(R, t_g + offset, R, t_g, pts, syms) == pytest.approx(13.0)
    assert te(t_g + offset, t_g) == pytest.approx(13.0)
    assert re(R, R) == pytest.approx(0.0, abs=1e-6)
    assert adi(R, t_g, R, t_g, PointModel.from_points(pts)) == pytest.approx(0.0, abs=1e-9)
    # A shift along X by dx at depth z moves every point's u by fx dx / z: max at the nearest point.
    Rid = np.eye(3)
    pc = pts + t_g
    dx = 2.0
    expected = K[0, 0] * dx / pc[:, 2].min()
    assert mspd(Rid, t_g + [dx, 0, 0], Rid, t_g, K, pts, syms) == pytest.approx(expected, rel=1e-12)
    assert proj(Rid, t_g + [dx, 0, 0], Rid, t_g, K, pts) == pytest.approx(np.mean(K[0, 0] * dx / pc[:, 2]))


def test_re_known_angle_and_inv() -> None:
    R_g = axis_angle_to_matrix(np.array([0.0, 0.0, 0.3]))
    R_e = axis_angle_to_matrix(np.array([0.0, 0.0, 0.3 + np.deg2rad(7.0)]))
    assert re(R_e, R_g) == pytest.approx(7.0, abs=1e-9)
    assert re(np.diag([-1.0, -1.0, 1.0]), np.eye(3)) == pytest.approx(180.0)


def test_symmetric_object_rotated_by_its_symmetry_has_zero_mssd() -> None:
    pts = box_points()
    flip = np.diag([-1.0, -1.0, 1.0, 1.0])  # 180 deg about z: a symmetry of the centred box
    syms = get_symmetry_transformations({"symmetries_discrete": [flip.reshape(-1).tolist()]})
    R_g = axis_angle_to_matrix(np.array([0.4, 0.1, -0.2]))
    t_g = np.array([0.0, 20.0, 700.0])
    R_e = R_g @ flip[:3, :3]
    assert mssd(R_e, t_g, R_g, t_g, pts, syms) == pytest.approx(0.0, abs=1e-9)
    assert mspd(R_e, t_g, R_g, t_g, K, pts, syms) == pytest.approx(0.0, abs=1e-9)
    assert add(R_e, t_g, R_g, t_g, pts) > 10.0  # not symmetry-aware
    assert adi(R_e, t_g, R_g, t_g, PointModel.from_points(pts)) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pruned_mssd_mspd_equal_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pts = np.concatenate([cylinder_points(), rng.normal(size=(300, 3)) * [10, 10, 30]])
    info = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}],
            "symmetries_discrete": [[1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1]]}
    syms = get_symmetry_transformations(info)
    assert len(syms) == 630
    model = PointModel.from_points(pts)
    assert len(model.hull_idx) < len(pts)
    R_g = random_rotations(1, rng)[0]
    t_g = np.array([20.0, -10.0, 650.0])
    for _ in range(3):
        R_e = axis_angle_to_matrix(rng.normal(size=3) * 0.1) @ R_g
        t_e = t_g + rng.normal(size=3) * 5
        assert mssd(R_e, t_e, R_g, t_g, model, syms) == pytest.approx(brute_mssd(R_e, t_e, R_g, t_g, pts, syms),
                                                                     rel=1e-12)
        assert mspd(R_e, t_e, R_g, t_g, K, model, syms) == pytest.approx(
            brute_mspd(R_e, t_e, R_g, t_g, K, pts, syms), rel=1e-12)


def test_adi_equals_bop_construction() -> None:
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(2000, 3)) * [30, 40, 50]
    model = PointModel.from_points(pts)
    R_g = random_rotations(1, rng)[0]
    t_g = np.array([0.0, 0.0, 800.0])
    for scale in (0.02, 0.5):
        R_e = axis_angle_to_matrix(rng.normal(size=3) * scale) @ R_g
        t_e = t_g + rng.normal(size=3) * 20 * scale
        ref = cKDTree(pts @ R_e.T + t_e).query(pts @ R_g.T + t_g, k=1)[0].mean()
        assert adi(R_e, t_e, R_g, t_g, model) == pytest.approx(ref, rel=1e-10)
        assert adi(R_e, t_e, R_g, t_g, pts) == pytest.approx(ref, rel=1e-10)  # raw array path
        assert adi(R_e, t_e, R_g, t_g, model) <= add(R_e, t_e, R_g, t_g, pts)
    # Non-orthonormal estimate: falls back to bop_toolkit's tree on the estimated points.
    R_bad = R_g * 1.01
    ref = cKDTree(pts @ R_bad.T + t_g).query(pts @ R_g.T + t_g, k=1)[0].mean()
    assert adi(R_bad, t_g, R_g, t_g, model) == pytest.approx(ref, rel=1e-12)


def test_float32_inputs_match_float64() -> None:
    pts = box_points()
    R = axis_angle_to_matrix(np.array([0.1, 0.2, 0.3]))
    t = np.array([0.0, 0.0, 500.0])
    syms = get_symmetry_transformations({})
    a64 = mssd(R, t + 1, R, t, pts, syms)
    a32 = mssd(R.astype(np.float32), (t + 1).astype(np.float32), R, t, pts.astype(np.float32), syms)
    assert a32 == pytest.approx(a64, rel=1e-5)


def test_bad_inputs() -> None:
    pts = box_points()
    with pytest.raises(ValueError, match="R_e"):
        add(np.eye(2), np.zeros(3), np.eye(3), np.zeros(3), pts)
    with pytest.raises(ValueError, match="t_e"):
        add(np.eye(3), np.zeros(2), np.eye(3), np.zeros(3), pts)
    with pytest.raises(ValueError, match="model points"):
        PointModel.from_points(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        mssd(np.full((3, 3), np.nan), np.zeros(3), np.eye(3), np.zeros(3), pts, None)
    with pytest.raises(ValueError, match="cost_type"):
        vsd_from_depths(np.ones((4, 4)), np.ones((4, 4)), np.ones((4, 4)), K, 15, [0.1], True, 100, "bad")
    with pytest.raises(ValueError, match="depth_gt"):
        vsd_from_depths(np.ones((4, 4)), np.ones((4, 5)), np.ones((4, 4)), K, 15, [0.1], True, 100)


def test_degenerate_flat_model_still_exact() -> None:
    pts = np.stack(np.meshgrid(np.linspace(-10, 10, 5), np.linspace(-10, 10, 5), [0.0]), -1).reshape(-1, 3)
    model = PointModel.from_points(pts)
    assert len(model.hull_idx) == len(pts)
    R = axis_angle_to_matrix(np.array([0.0, 0.0, 0.1]))
    t = np.array([0.0, 0.0, 400.0])
    assert mssd(R, t, np.eye(3), t, model, None) == pytest.approx(brute_mssd(R, t, np.eye(3), t, pts, None))


# ------------------------------------------------------------------------------------------ VSD

KV = np.array([[5000.0, 0.0, 5.0], [0.0, 5000.0, 5.0], [0.0, 0.0, 1.0]])  # long focal: dist ~ depth


def plane(value: float, region: tuple[slice, slice], shape: tuple[int, int] = (10, 10)) -> np.ndarray:
    d = np.zeros(shape, np.float32)
    d[region] = value
    return d


def test_dist_image_uses_integer_pixels() -> None:
    depth = np.zeros((3, 4), np.float32)
    depth[2, 3] = 100.0
    Kd = np.array([[100.0, 0, 1.5], [0, 50.0, 0.5], [0, 0, 1]])
    d = depth_im_to_dist_im(depth, Kd)
    x, y = (3 - 1.5) / 100.0, (2 - 0.5) / 50.0
    assert d[2, 3] == pytest.approx(100.0 * np.sqrt(1 + x * x + y * y), rel=1e-15)
    assert d.dtype == np.float64 and np.count_nonzero(d) == 1


def test_vsd_identical_far_and_shifted() -> None:
    taus = np.arange(0.05, 0.51, 0.05)
    region = (slice(2, 8), slice(2, 8))
    gt = plane(1000.0, region)
    test = gt.copy()
    assert vsd_from_depths(gt, gt, test, KV, 15, taus, True, 100.0) == [0.0] * 10
    far = plane(1000.0, (slice(0, 1), slice(0, 1)))
    far_errs = vsd_from_depths(far, gt, test, KV, 15, taus, True, 100.0)
    assert far_errs == [1.0] * 10  # est pixel lands off the GT: union = 37, intersection 0
    empty = np.zeros_like(gt)
    assert vsd_from_depths(empty, empty, test, KV, 15, taus, True, 100.0) == [1.0] * 10
    # Estimate 12 mm behind the GT (within delta, so visible): |d| = 0.12 d on 36 px.
    est = plane(1012.0, region)
    errs = np.array(vsd_from_depths(est, gt, test, KV, 15, taus, True, 100.0))
    np.testing.assert_array_equal(errs, np.where(taus <= 0.12, 1.0, 0.0))


def test_vsd_occlusion_and_missing_depth() -> None:
    taus = [0.05, 0.3]
    region = (slice(2, 8), slice(2, 8))  # 36 px
    gt = plane(1000.0, region)
    est = plane(1000.0, (slice(2, 8), slice(3, 9)))  # shifted one column: 30 shared px
    test = gt.copy()
    test[:, 3:] = np.where(gt[:, 3:] > 0, 500.0, 0.0)  # occluder in front of columns 3.. of the GT
    test[0, 8] = 0.0
    # GT visible only in column 2 (6 px); est visible where test is missing or the GT is visible:
    # column 8 rows 2..7 has test = 0 (missing) -> visible (6 px); columns 3..7 occluded.
    errs = vsd_from_depths(est, gt, test, KV, 15, taus, True, 100.0)
    # V_g = col 2 (6 px); V_e = col 8 (6 px, missing depth); union 12, intersection 0 -> 1.
    assert errs == [1.0, 1.0]
    test2 = test.copy()
    test2[2:8, 2] = 0.0  # col 2 missing depth: GT visible there, est has no depth there -> still disjoint
    assert vsd_from_depths(est, gt, test2, KV, 15, taus, True, 100.0) == [1.0, 1.0]
    # Without the occluder: union 42, intersection 30 -> (0 + 12) / 42.
    clean = np.where((gt > 0) | (est > 0), 1000.0, 800.0).astype(np.float32)
    assert vsd_from_depths(est, gt, clean, KV, 15, taus, True, 100.0) == pytest.approx([12 / 42] * 2)
    # tlinear cost with a 10 mm offset: sum min(1, 0.1 / tau) over the intersection.
    est_off = plane(1010.0, region)
    e_lin = vsd_from_depths(est_off, gt, gt.copy(), KV, 15, [0.05, 0.2], True, 100.0, cost_type="tlinear")
    assert e_lin == pytest.approx([1.0, 0.5], rel=1e-6)


def test_vsd_float32_visibility_rule() -> None:
    # A difference of exactly delta counts as visible (<=), computed in float32.
    region = (slice(0, 1), slice(0, 1))
    gt = plane(1015.0, region, (1, 1))
    test = plane(1000.0, region, (1, 1))
    K1 = np.array([[1e6, 0, 0.0], [0, 1e6, 0.0], [0, 0, 1]])
    assert vsd_from_depths(gt, gt, test, K1, 15.0, [0.1], True, 100.0) == [0.0]
    assert vsd_from_depths(gt, gt, test, K1, 14.99, [0.1], True, 100.0) == [1.0]


def test_sphere_projection_shortcut() -> None:
    assert overlapping_sphere_projections(50, [0, 0, 500], [10, 0, 500])
    assert not overlapping_sphere_projections(50, [0, 0, 500], [500, 0, 500])
    assert not overlapping_sphere_projections(50, [0, 0, 0], [0, 0, 500])


class _PlaneRenderer:
    """Depth of an axis-aligned square of side 40 mm facing the camera (exact, analytic)."""

    def render_depth(self, obj_id, R, t_mm, K):
        h, w = 20, 20
        u = (np.arange(w) + 0.5 - K[0, 2]) / K[0, 0]
        v = (np.arange(h) + 0.5 - K[1, 2]) / K[1, 1]
        X = u[None, :] * t_mm[2] - t_mm[0]
        Y = v[:, None] * t_mm[2] - t_mm[1]
        inside = (np.abs(X) <= 20) & (np.abs(Y) <= 20)
        return np.where(inside, t_mm[2], 0.0).astype(np.float32)


def test_cus_with_duck_typed_renderer() -> None:
    Kc = np.array([[100.0, 0, 10.0], [0, 100.0, 10.0], [0, 0, 1]])
    r = _PlaneRenderer()
    t = np.array([0.0, 0.0, 400.0])
    assert cus(np.eye(3), t, np.eye(3), t, Kc, r, 1) == 0.0
    assert cus(np.eye(3), t + [1000, 0, 0], np.eye(3), t, Kc, r, 1) == 1.0
    shifted = cus(np.eye(3), t + [20.0, 0, 0], np.eye(3), t, Kc, r, 1)  # half a square: IoU 1/3
    assert shifted == pytest.approx(1 - 50 / 150, abs=0.05)


def test_vsd_with_the_real_renderer_on_the_lmo_frame(lmo_frame_root) -> None:
    """VSD through hipose_bop.render on the real can frame: GT vs itself 0, a far pose 1."""
    from hipose_bop.data import BopDataset
    from hipose_bop.metrics import vsd
    from hipose_bop.render import Renderer

    ds = BopDataset(lmo_frame_root, "lmo")
    mesh = ds.load_model(5)
    gt = ds.gt("test", 2, 3)[1]
    cam = ds.camera("test", 2, 3)
    depth = ds.depth_mm("test", 2, 3)
    r = Renderer(cam.width, cam.height)
    r.add_object(5, mesh.vertices_mm, mesh.faces)
    taus = np.arange(0.05, 0.51, 0.05)
    d = ds.models_info()[5].diameter_mm
    assert vsd(gt.R, gt.t_mm, gt.R, gt.t_mm, depth, cam.K, 15.0, taus, True, d, r, 5) == [0.0] * 10
    far = vsd(gt.R, gt.t_mm + [250.0, 0, 0], gt.R, gt.t_mm, depth, cam.K, 15.0, taus, True, d, r, 5)
    assert far == [1.0] * 10
    near = np.array(vsd(gt.R, gt.t_mm + [0, 0, 10.0], gt.R, gt.t_mm, depth, cam.K, 15.0, taus, True, d, r, 5))
    assert 0.0 < near[0] <= 1.0 and near[-1] < near[0]
    assert cus(gt.R, gt.t_mm, gt.R, gt.t_mm, cam.K, r, 5) == 0.0


@pytest.mark.parametrize("n_syms", [1, 3])
def test_mspd_compiled_pass_equals_the_pruned_numpy_levels(monkeypatch: pytest.MonkeyPatch, n_syms: int) -> None:
    """With few symmetries MSPD takes one compiled pass over every vertex; it gives the numpy levels'
    value (to float rounding), NaN included."""
    from scipy.spatial.transform import Rotation

    from hipose_bop.metrics import pose_error as pe

    rng = np.random.default_rng(7)
    model = pe.as_point_model(rng.normal(size=(2000, 3)) * 40.0)
    K = np.array([[600.0, 0.0, 320.0], [0.0, 610.0, 240.0], [0.0, 0.0, 1.0]])
    syms = [{"R": Rotation.from_rotvec([0.0, 0.0, 2 * np.pi * k / n_syms]).as_matrix(), "t": np.zeros((3, 1))}
            for k in range(n_syms)]
    for seed in range(10):
        R_e, R_g = Rotation.random(2, random_state=seed).as_matrix()
        t_e, t_g = np.array([0.0, 0.0, 700.0]) + rng.normal(size=(2, 3)) * 30.0
        fast = pe.mspd(R_e, t_e, R_g, t_g, K, model, syms)
        monkeypatch.setattr(pe, "_MSPD_DIRECT_MAX_SYMS", -1)
        slow = pe.mspd(R_e, t_e, R_g, t_g, K, model, syms)
        monkeypatch.setattr(pe, "_MSPD_DIRECT_MAX_SYMS", 4)
        assert fast == pytest.approx(slow, abs=1e-9)
