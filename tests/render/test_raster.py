"""CpuDepthRenderer against known answers (exact coverage, ray-plane depth), float64 ray casting and the GL
Renderer (docs/bop_rules.md §5.2 conventions: pixel centres at +0.5, camera Z in mm, top-left tie rule)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from matplotlib.path import Path as PolyPath
from scipy.spatial import ConvexHull

from hipose_bop.geometry import axis_angle_to_matrix, project_points, transform_points
from hipose_bop.render import CpuDepthRenderer, NearPlaneError, Renderer
from hipose_bop.render import raster as raster_module
from hipose_bop.render.reference import raycast_first_hits

W, H = 640, 480
K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
K_SKEW = np.array([[572.4114, 15.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
K_PIX = np.diag([4.0, 4.0, 1.0])  # with Z = 4 mm: u = 4 X / 4 = X exactly (powers of two)
BOX_EXTENTS_MM = (120.0, 80.0, 50.0)
BOX_POSES = [  # (axis-angle rad, t_mm), as in test_renderer.py
    (np.array([0.3, -0.5, 0.2]), np.array([15.0, -20.0, 600.0])),
    (np.array([-0.9, 0.2, 0.6]), np.array([-60.0, 40.0, 1000.0])),
    (np.array([0.1, 0.95, -0.4]), np.array([80.0, 70.0, 1500.0])),
]
CAN_POSES = [
    (np.array([1.9, 0.4, -0.3]), np.array([0.0, 0.0, 700.0])),
    (np.array([-0.6, 1.2, 0.8]), np.array([40.0, -30.0, 550.0])),
    (np.array([0.2, -2.4, 0.5]), np.array([-70.0, 50.0, 1100.0])),
    (np.array([2.8, 0.1, 0.3]), np.array([10.0, 20.0, 1500.0])),
]
BOX, TORUS, CAN, DUCK = 1, 2, 5, 3


def _duck_mm() -> trimesh.Trimesh:
    import pybullet_data

    mesh = trimesh.load(Path(pybullet_data.getDataPath()) / "duck.obj", force="mesh", process=False)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    return trimesh.Trimesh((v - v.mean(0)) * (120.0 / np.ptp(v, axis=0).max()), mesh.faces, process=False)


def _meshes(lmo_can_mesh) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    box = trimesh.creation.box(BOX_EXTENTS_MM)
    torus = trimesh.creation.torus(major_radius=50.0, minor_radius=15.0)  # concave: self-occludes
    duck = _duck_mm()
    return {BOX: (box.vertices, box.faces), TORUS: (torus.vertices, torus.faces),
            CAN: (lmo_can_mesh.vertices_mm, lmo_can_mesh.faces), DUCK: (duck.vertices, duck.faces)}


@pytest.fixture(scope="module")
def meshes(lmo_can_mesh) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    return _meshes(lmo_can_mesh)


@pytest.fixture(scope="module")
def cpu(meshes) -> CpuDepthRenderer:
    r = CpuDepthRenderer(W, H)
    for obj_id, (v, f) in meshes.items():
        r.add_object(obj_id, v, f)
    return r


@pytest.fixture(scope="module")
def gl(meshes) -> Renderer:
    """The GL renderer (EGL; llvmpipe on CPU machines), with the same meshes, for the agreement tests."""
    r = Renderer(W, H)
    for obj_id, (v, f) in meshes.items():
        r.add_object(obj_id, v, f)
    yield r
    r.close()


def _pixel_centres(width: int, height: int) -> np.ndarray:
    jj, ii = np.mgrid[0:height, 0:width]
    return np.stack([ii.ravel() + 0.5, jj.ravel() + 0.5], axis=1)


def _box_silhouette(R: np.ndarray, t: np.ndarray, K: np.ndarray) -> np.ndarray:
    corners = trimesh.creation.box(BOX_EXTENTS_MM).vertices
    uv = project_points(transform_points(corners, R, t), K)
    hull = uv[ConvexHull(uv).vertices]
    return PolyPath(hull).contains_points(_pixel_centres(W, H)).reshape(H, W)


def _box_ray_depth(R: np.ndarray, t: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Exact depth by ray-slab intersection with the box's 6 planes (0 where the ray misses)."""
    half = np.asarray(BOX_EXTENTS_MM) / 2
    rays_c = np.concatenate([_pixel_centres(W, H), np.ones((H * W, 1))], 1) @ np.linalg.inv(K).T  # z = 1
    o_m, d_m = -R.T @ t, rays_c @ R
    with np.errstate(divide="ignore", invalid="ignore"):
        s1, s2 = (-half - o_m) / d_m, (half - o_m) / d_m
    s_in, s_out = np.minimum(s1, s2).max(1), np.maximum(s1, s2).min(1)
    return np.where(s_in <= s_out, s_in, 0.0).reshape(H, W)


def _raycast(verts_c: np.ndarray, faces: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(nearest hit depth, 0 on a miss; number of faces hit) of the independent reference ray caster."""
    _, depth, hits = raycast_first_hits(verts_c, faces, dirs)
    return depth, hits


def _raycast_depth(verts_c: np.ndarray, faces: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    return _raycast(verts_c, faces, dirs)[0]


def _rays(js: np.ndarray, is_: np.ndarray, K: np.ndarray) -> np.ndarray:
    return np.stack([is_ + 0.5, js + 0.5, np.ones(len(js))], 1) @ np.linalg.inv(K).T


# ------------------------------------------------------------------------------------------ smoke / API
def test_smoke_and_api(cpu: CpuDepthRenderer) -> None:
    R, t = axis_angle_to_matrix(CAN_POSES[0][0]), CAN_POSES[0][1]
    depth = cpu.render_depth(CAN, R, t, K)
    assert depth.dtype == np.float32 and depth.shape == (H, W)
    assert 5000 < (depth > 0).sum() < 20000
    assert depth[depth > 0].min() > 600 and depth.max() < 800  # a ~100 mm can at 700 mm
    assert cpu.has_object(CAN) and not cpu.has_object(99)
    assert cpu.object_ids == sorted([BOX, TORUS, CAN, DUCK])
    assert cpu.can_rasterize(CAN, R, t)
    # Inputs of any dtype / list form give the same image.
    again = cpu.render_depth(np.int32(CAN), R.astype(np.float32).astype(np.float64).tolist(), list(t), K.tolist())
    assert np.array_equal(again > 0, depth > 0)


def test_render_depth_roi_is_the_crop(cpu: CpuDepthRenderer) -> None:
    R, t = axis_angle_to_matrix(CAN_POSES[1][0]), CAN_POSES[1][1]
    full = cpu.render_depth(CAN, R, t, K)
    crop, (x0, y0) = cpu.render_depth_roi(CAN, R, t, K)
    assert crop.dtype == np.float32
    h, w = crop.shape
    assert np.array_equal(full[y0:y0 + h, x0:x0 + w], crop)
    outside = full.copy()
    outside[y0:y0 + h, x0:x0 + w] = 0
    assert not outside.any()
    # The window is the projected bbox: tight up to pixels the bbox holds but no triangle covers.
    rows, cols = np.nonzero(crop)
    assert rows.min() <= 1 and cols.min() <= 1 and rows.max() >= h - 2 and cols.max() >= w - 2
    # Wholly outside the image: an empty crop.
    crop, origin = cpu.render_depth_roi(CAN, R, np.array([5000.0, 0.0, 700.0]), K)
    assert crop.shape == (0, 0) and origin == (0, 0)
    assert not cpu.render_depth(CAN, R, np.array([5000.0, 0.0, 700.0]), K).any()


def test_add_replace_remove() -> None:
    r = CpuDepthRenderer(64, 48)
    tri = np.array([[-10.0, -10.0, 100.0], [10.0, -10.0, 100.0], [0.0, 10.0, 100.0], [0.0, 0.0, -500.0]])
    r.add_object(7, tri, [[0, 1, 2]])  # vertex 3 (behind the camera) is unused: it is dropped
    Ks = np.array([[100.0, 0.0, 32.0], [0.0, 100.0, 24.0], [0.0, 0.0, 1.0]])
    assert r.can_rasterize(7, np.eye(3), np.zeros(3))
    d1 = r.render_depth(7, np.eye(3), np.zeros(3), Ks)
    assert (d1 > 0).sum() > 50 and np.allclose(d1[d1 > 0], 100.0)
    r.add_object(7, tri * [1.0, 1.0, 2.0], [[0, 1, 2]])  # replaced
    assert np.allclose(r.render_depth(7, np.eye(3), np.zeros(3), Ks)[d1 > 0].max(), 200.0)
    np.testing.assert_array_equal(r.bbox_corners_mm(7).min(0), [-10.0, -10.0, -1000.0])
    r.remove_object(7)
    assert not r.has_object(7)
    with pytest.raises(KeyError):
        r.remove_object(7)
    with pytest.raises(KeyError):
        r.render_depth(7, np.eye(3), np.zeros(3), Ks)


def test_bad_inputs(cpu: CpuDepthRenderer) -> None:
    R, t = np.eye(3), np.array([0.0, 0.0, 700.0])
    with pytest.raises(ValueError, match="width and height"):
        CpuDepthRenderer(0, 10)
    with pytest.raises(ValueError, match="width and height"):
        CpuDepthRenderer(10.5, 10)
    with pytest.raises(ValueError, match="fallback"):
        CpuDepthRenderer(10, 10, fallback=object())
    r = CpuDepthRenderer(10, 10)
    with pytest.raises(ValueError, match="vertices_mm"):
        r.add_object(1, np.zeros((5, 2)), [[0, 1, 2]])
    with pytest.raises(ValueError, match="vertices_mm"):
        r.add_object(1, [[0, 0, 0], [1, 0, 0], [0, np.nan, 0]], [[0, 1, 2]])
    with pytest.raises(ValueError, match="faces"):
        r.add_object(1, np.eye(3), [[0.0, 1.0, 2.0]])
    with pytest.raises(ValueError, match="faces"):
        r.add_object(1, np.eye(3), np.zeros((0, 3), int))
    with pytest.raises(ValueError, match="face indices"):
        r.add_object(1, np.eye(3), [[0, 1, 3]])
    with pytest.raises(KeyError, match="not added"):
        cpu.render_depth(99, R, t, K)
    with pytest.raises(KeyError):
        cpu.can_rasterize(99, R, t)
    with pytest.raises(ValueError, match="K"):
        cpu.render_depth(BOX, R, t, np.eye(2))
    with pytest.raises(ValueError, match="K"):
        cpu.render_depth(BOX, R, t, [[500.0, 0, 320], [1.0, 500, 240], [0, 0, 1]])  # not upper triangular
    with pytest.raises(ValueError, match="K"):
        cpu.render_depth(BOX, R, t, [[-500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    with pytest.raises(ValueError, match="R"):
        cpu.render_depth(BOX, np.eye(4), t, K)
    with pytest.raises(ValueError, match="t_mm"):
        cpu.render_depth(BOX, R, [0.0, 700.0], K)
    with pytest.raises(ValueError, match="t_mm"):
        cpu.render_depth(BOX, R, [0.0, np.inf, 700.0], K)
    with pytest.raises(ValueError, match="im_size"):
        cpu.render_depth(BOX, R, t, K, im_size=(0, 480))
    with pytest.raises(ValueError, match="im_size"):
        cpu.render_depth_roi(BOX, R, t, K, im_size=(640, 480, 3))


# ------------------------------------------------------------------------------------------ known answers
def test_tie_rule_on_a_split_square() -> None:
    """Vertices on pixel centres (fx = fy = Z = 4: u = X exactly): the top-left rule, measured on llvmpipe."""
    r = CpuDepthRenderer(32, 32)
    square = np.array([[4.5, 4.5, 4.0], [12.5, 4.5, 4.0], [4.5, 12.5, 4.0], [12.5, 12.5, 4.0]])
    r.add_object(1, square, [[0, 1, 2]])  # upper-left half: its hypotenuse is a bottom-right edge
    r.add_object(2, square, [[3, 1, 2]])  # lower-right half: the same edge is top-left for it
    r.add_object(3, square, [[0, 1, 2], [3, 2, 1]])
    jj, ii = np.mgrid[0:32, 0:32]
    upper = (ii >= 4) & (jj >= 4) & (ii + jj < 16)  # top and left edges in, hypotenuse out
    lower = (ii < 12) & (jj < 12) & (ii + jj >= 16)  # hypotenuse in, bottom and right edges out
    m1, m2, m3 = (r.render_depth(k, np.eye(3), np.zeros(3), K_PIX) > 0 for k in (1, 2, 3))
    assert np.array_equal(m1, upper) and np.array_equal(m2, lower)
    assert not (m1 & m2).any()  # the shared diagonal is covered once...
    assert np.array_equal(m3, (ii >= 4) & (ii < 12) & (jj >= 4) & (jj < 12))  # ...and never missed
    # Winding does not matter (no culling).
    r.add_object(4, square, [[0, 2, 1]])
    assert np.array_equal(r.render_depth(4, np.eye(3), np.zeros(3), K_PIX) > 0, upper)


def _planar_grid(n: int, lo: float, hi: float, jitter: float, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """An n x n vertex grid on the square [lo, hi]^2 at Z = 4 (K_PIX: pixel coordinates), interior vertices
    jittered, each cell split along a random diagonal."""
    g = np.linspace(lo, hi, n)
    uu, vv = np.meshgrid(g, g)
    inner = np.zeros_like(uu, bool)
    inner[1:-1, 1:-1] = True
    uu = uu + np.where(inner, rng.uniform(-jitter, jitter, uu.shape), 0.0)
    vv = vv + np.where(inner, rng.uniform(-jitter, jitter, vv.shape), 0.0)
    verts = np.stack([uu.ravel(), vv.ravel(), np.full(n * n, 4.0)], 1)
    faces = []
    for j in range(n - 1):
        for i in range(n - 1):
            a, b, c, d = j * n + i, j * n + i + 1, (j + 1) * n + i, (j + 1) * n + i + 1
            faces += [[a, b, d], [a, d, c]] if rng.random() < 0.5 else [[a, b, c], [b, d, c]]
    return verts, np.array(faces)


@pytest.mark.parametrize("aligned", [True, False])
def test_shared_edges_cover_each_pixel_exactly_once(aligned: bool) -> None:
    """Render every face alone and count: inside the square each pixel is covered exactly once (no shared-
    edge gap, no double cover). Aligned: vertices and many edges pass exactly through pixel centres."""
    rng = np.random.default_rng(3)
    if aligned:  # vertices on pixel centres 3 px apart, diagonals through centres; fans of 6-8 faces meet at them
        verts, faces = _planar_grid(8, 4.5, 25.5, 0.0, rng)
        jj, ii = np.mgrid[0:32, 0:32]
        expected = (ii >= 4) & (ii < 25) & (jj >= 4) & (jj < 25)  # top-left rule on the outer border
    else:
        verts, faces = _planar_grid(8, 3.3, 27.7, 1.2, rng)
        jj, ii = np.mgrid[0:32, 0:32]
        expected = (ii + 0.5 > 3.3) & (ii + 0.5 < 27.7) & (jj + 0.5 > 3.3) & (jj + 0.5 < 27.7)
    r = CpuDepthRenderer(32, 32)
    count = np.zeros((32, 32), int)
    for k, face in enumerate(faces):
        r.add_object(k, verts, face[None])
        count += r.render_depth(k, np.eye(3), np.zeros(3), K_PIX) > 0
    r.add_object(-1, verts, faces)
    union = r.render_depth(-1, np.eye(3), np.zeros(3), K_PIX) > 0
    assert np.array_equal(union, expected)
    doubled, gaps = (count > 1).sum(), (expected & (count == 0)).sum()
    assert np.array_equal(count, expected.astype(int)), f"{doubled} doubled, {gaps} gaps"


def test_tilted_triangle_exact_coverage_and_ray_plane_depth() -> None:
    rng = np.random.default_rng(7)
    r = CpuDepthRenderer(W, H)
    for k in range(5):
        tri = np.array([[-60.0, -40.0, 0.0], [70.0, -20.0, 30.0], [0.0, 60.0, -40.0]]) + rng.normal(0, 5, (3, 3))
        R = axis_angle_to_matrix(rng.normal(0, 0.8, 3))
        t = np.array([rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(400, 900)])
        r.add_object(k, tri, [[0, 1, 2]])
        depth = r.render_depth(k, R, t, K_SKEW)
        p = transform_points(tri, R, t)
        uv = project_points(p, K_SKEW)
        # Independent inside test: signed barycentrics at the pixel centres, strict (no centre sits on an edge).
        c = _pixel_centres(W, H)
        T = np.array([uv[1] - uv[0], uv[2] - uv[0]]).T
        lam = np.linalg.solve(T, (c - uv[0]).T).T
        bary = np.column_stack([1 - lam.sum(1), lam])
        assert np.abs(bary).min() > 1e-9
        inside = (bary > 0).all(1).reshape(H, W)
        assert inside.sum() > 500
        assert np.array_equal(depth > 0, inside)
        # Ray-plane depth: the ray through (u, v) is K^-1 (u, v, 1), with z = 1, so its parameter is Z.
        n = np.cross(p[1] - p[0], p[2] - p[0])
        rays = np.concatenate([c, np.ones((len(c), 1))], 1) @ np.linalg.inv(K_SKEW).T
        exact = ((p[0] @ n) / (rays @ n)).reshape(H, W)
        err = np.abs(depth.astype(np.float64) - exact)[inside] / exact[inside]
        assert err.max() < 1e-7  # float32 storage only


@pytest.mark.parametrize("pose", BOX_POSES + [(np.array([0.5, 0.3, -0.2]), np.array([-511.0, -380.0, 900.0]))])
@pytest.mark.parametrize("Kc", [K, K_SKEW], ids=["K", "skew"])
def test_box_known_answer(cpu: CpuDepthRenderer, pose: tuple[np.ndarray, np.ndarray], Kc: np.ndarray) -> None:
    """The box's silhouette is the convex hull of its corners; its depth the ray-slab entry. The last pose
    puts the box across the image's top-left corner (partly outside)."""
    R, t = axis_angle_to_matrix(pose[0]), pose[1]
    depth = cpu.render_depth(BOX, R, t, Kc)
    silhouette = _box_silhouette(R, t, Kc)
    assert silhouette.sum() > 500
    assert np.array_equal(depth > 0, silhouette)
    exact = _box_ray_depth(R, t, Kc)
    err = np.abs(depth.astype(np.float64) - exact)[silhouette]
    assert err.max() < 2e-4, f"max depth error {err.max():.6f} mm"  # float32 rounding at <= 1.6 m


def test_partly_outside_the_image(cpu: CpuDepthRenderer) -> None:
    R, t = axis_angle_to_matrix(np.array([0.5, 0.3, -0.2])), np.array([-511.0, -380.0, 900.0])
    depth = cpu.render_depth(BOX, R, t, K)
    assert depth[0, 0] > 0 and depth[0].any() and depth[:, 0].any()
    crop, (x0, y0) = cpu.render_depth_roi(BOX, R, t, K)
    assert (x0, y0) == (0, 0) and np.array_equal(crop, depth[:crop.shape[0], :crop.shape[1]])
    # Same object, image clipped on the right/bottom by a smaller im_size: the same pixels where both exist.
    small = cpu.render_depth(BOX, R, t, K, im_size=(40, 30))
    assert small.shape == (30, 40) and np.array_equal(small, depth[:30, :40])


def test_im_size_override(cpu: CpuDepthRenderer, meshes) -> None:
    R, t = axis_angle_to_matrix(CAN_POSES[0][0]), CAN_POSES[0][1]
    big = CpuDepthRenderer(3 * W, 3 * H)
    big.add_object(CAN, *meshes[CAN])
    K3 = K.copy()
    K3[0, 2] += W
    K3[1, 2] += H  # the GT-info canvas: principal point shifted by (W, H)
    override = cpu.render_depth(CAN, R, t, K3, im_size=(3 * W, 3 * H))
    assert override.shape == (3 * H, 3 * W)
    assert np.array_equal(override, big.render_depth(CAN, R, t, K3))
    normal = cpu.render_depth(CAN, R, t, K)
    centre = override[H:2 * H, W:2 * W]
    # cx + W rounds differently from (u + cx) + W, so only centres within ~1e-13 px of an edge may differ.
    assert (centre > 0).sum() == pytest.approx((normal > 0).sum(), abs=2)
    common = (centre > 0) & (normal > 0)
    assert np.abs(centre[common] - normal[common]).max() < 1e-3
    assert not override[:H].any() and not override[2 * H:].any()


def test_self_occlusion_matches_ray_casting(cpu: CpuDepthRenderer, meshes) -> None:
    """Concave models (a torus seen nearly edge-on, the duck): the nearest of several surfaces wins, exactly."""
    rng = np.random.default_rng(11)
    for obj_id, aa, t, min_4_hits in [(TORUS, np.array([1.5, 0.2, 0.0]), np.array([10.0, -5.0, 500.0]), 0.2),
                                      (DUCK, np.array([0.4, 2.0, -0.5]), np.array([-20.0, 15.0, 600.0]), 0.01)]:
        R = axis_angle_to_matrix(aa)
        depth = cpu.render_depth(obj_id, R, t, K)
        verts_c = transform_points(meshes[obj_id][0], R, t)
        js, is_ = np.nonzero(depth > 0)
        pick = rng.choice(len(js), size=250, replace=False)
        ray, hits = _raycast(verts_c, meshes[obj_id][1], _rays(js[pick], is_[pick], K))
        assert (ray > 0).all()
        assert np.abs(ray - depth[js[pick], is_[pick]]).max() < 1e-4
        assert (hits >= 4).mean() > min_4_hits  # rays crossing the surface 4+ times: the nearest had to win
        # Misses agree too (the torus hole, pixels next to the silhouette).
        js0, is0 = np.nonzero(depth == 0)
        near = (js0 > js.min() - 3) & (js0 < js.max() + 3) & (is0 > is_.min() - 3) & (is0 < is_.max() + 3)
        pick0 = rng.choice(np.flatnonzero(near), size=150, replace=False)
        assert not _raycast_depth(verts_c, meshes[obj_id][1], _rays(js0[pick0], is0[pick0], K)).any()


def test_split_vertices_render_the_same(cpu: CpuDepthRenderer, meshes) -> None:
    """Every face with its own vertex copies (a textured model's seams): bitwise the same image."""
    v, f = meshes[TORUS]
    r = CpuDepthRenderer(W, H)
    r.add_object(0, np.asarray(v)[np.asarray(f)].reshape(-1, 3), np.arange(3 * len(f)).reshape(-1, 3))
    R, t = axis_angle_to_matrix(np.array([1.5, 0.2, 0.0])), np.array([10.0, -5.0, 500.0])
    assert np.array_equal(r.render_depth(0, R, t, K_SKEW), cpu.render_depth(TORUS, R, t, K_SKEW))


def test_compiled_kernel_equals_python_reference(cpu: CpuDepthRenderer) -> None:
    """The Numba kernel against its own source run as plain Python (same IEEE arithmetic: bitwise equal)."""
    R, t = axis_angle_to_matrix(np.array([1.5, 0.2, 0.0])), np.array([10.0, -5.0, 900.0])
    obj = cpu._objects[TORUS]
    x, y, z = cpu._camera_xyz(obj, np.vstack([np.column_stack([R, t]), [0, 0, 0, 1]]))
    u, v = (K[0, 0] * x + K[0, 1] * y) / z + K[0, 2], (K[1, 1] * y) / z + K[1, 2]
    x0, y0 = int(np.ceil(u.min() - 0.5)), int(np.ceil(v.min() - 0.5))
    w, h = int(np.floor(u.max() - 0.5)) - x0 + 1, int(np.floor(v.max() - 0.5)) - y0 + 1
    args = (u, v, 1.0 / z, obj.faces, x0, y0, w, h)
    with np.errstate(divide="ignore", invalid="ignore"):  # tested pixels outside a face may divide by 0
        reference = raster_module._rasterize_py(*args)
    assert (reference > 0).sum() > 500
    assert np.array_equal(raster_module._kernel()(*args), reference)
    crop, origin = cpu.render_depth_roi(TORUS, R, t, K)
    assert origin == (x0, y0) and np.array_equal(crop, reference)


# ------------------------------------------------------------------------------------------ near plane
def test_behind_the_camera(cpu: CpuDepthRenderer, gl: Renderer) -> None:
    R = np.eye(3)
    straddling = np.array([0.0, 0.0, 20.0])  # the box reaches 25 mm towards the camera: vertices at Z = -5
    assert not cpu.can_rasterize(BOX, R, straddling)
    with pytest.raises(NearPlaneError, match="camera plane"):
        cpu.render_depth(BOX, R, straddling, K)
    with pytest.raises(NearPlaneError):
        cpu.render_depth_roi(BOX, R, straddling, K)
    assert isinstance(NearPlaneError("x"), ValueError)
    # Just in front of the near limit it rasterises; at it, it refuses.
    assert cpu.can_rasterize(BOX, R, np.array([0.0, 0.0, 25.0 + 1.001]))
    assert not cpu.can_rasterize(BOX, R, np.array([0.0, 0.0, 25.0 + 1.0]))
    # Wholly behind the camera: nothing to draw, an empty image, as GL.
    behind = np.array([0.0, 0.0, -200.0])
    assert cpu.can_rasterize(BOX, R, behind)
    assert not cpu.render_depth(BOX, R, behind, K).any()
    assert not gl.render_depth(BOX, R, behind, K).any()
    # With the GL renderer as fallback the straddling pose is rendered (and clipped) by GL.
    both = CpuDepthRenderer(W, H, fallback=gl)
    both.add_object(BOX, trimesh.creation.box(BOX_EXTENTS_MM).vertices, trimesh.creation.box(BOX_EXTENTS_MM).faces)
    tilted = axis_angle_to_matrix(np.array([0.6, 0.4, 0.0]))
    expected = gl.render_depth(BOX, tilted, straddling, K)
    assert expected.any()
    assert np.array_equal(both.render_depth(BOX, tilted, straddling, K), expected)
    crop, (x0, y0) = both.render_depth_roi(BOX, tilted, straddling, K)
    assert np.array_equal(crop, expected[y0:y0 + crop.shape[0], x0:x0 + crop.shape[1]])
    assert crop.sum() == expected.sum()


# ------------------------------------------------------------------------------------------ vs GL
def _compare(cpu_depth: np.ndarray, gl_depth: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    differ = int(((cpu_depth > 0) != (gl_depth > 0)).sum())
    common = (cpu_depth > 0) & (gl_depth > 0)
    diff = np.abs(cpu_depth.astype(np.float64) - gl_depth)
    diff[~common] = 0.0
    return differ, diff, common


def _check_against_gl(cpu: CpuDepthRenderer, gl: Renderer, meshes, obj_id: int, R: np.ndarray, t: np.ndarray,
                      Kc: np.ndarray, max_differ: int) -> tuple[int, int, float, int]:
    """Silhouettes differ by at most ``max_differ`` pixels (GL snaps vertices to 1/256 px); depths agree to
    1e-3 mm on >= 99% of common pixels, and wherever they differ by more, float64 ray casting sides with the
    CPU (GL's float32 interpolation errs at grazing faces and may even pick a sliver of the wrong surface).
    Returns (differing silhouette px, object px, max |dz| mm, px with |dz| > 1e-3 mm)."""
    a, b = cpu.render_depth(obj_id, R, t, Kc), gl.render_depth(obj_id, R, t, Kc)
    differ, diff, common = _compare(a, b)
    stats = (differ, int((a > 0).sum()), float(diff.max()), int((diff > 1e-3).sum()))
    assert differ <= max_differ, f"obj {obj_id}: {stats}"
    assert (diff[common] <= 1e-3).mean() >= 0.99, f"obj {obj_id}: {stats}"
    js, is_ = np.nonzero(diff > 1e-3)
    ray = _raycast_depth(transform_points(meshes[obj_id][0], R, t), meshes[obj_id][1], _rays(js, is_, Kc))
    assert np.abs(ray - a[js, is_]).max(initial=0.0) < 1e-4, f"obj {obj_id}: {stats}"
    return stats


@pytest.mark.parametrize("Kc", [K, K_SKEW], ids=["K", "skew"])
def test_agrees_with_gl_on_the_lmo_can(cpu: CpuDepthRenderer, gl: Renderer, meshes, Kc: np.ndarray,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    report = []
    for aa, t in CAN_POSES:
        differ, n_px, max_dz, n_far = _check_against_gl(cpu, gl, meshes, CAN, axis_angle_to_matrix(aa), t, Kc, 4)
        report.append(f"{differ}/{n_px} px differ, max |dz| {max_dz:.4f} mm ({n_far} px > 1e-3)")
    with capsys.disabled():
        print("\ncan vs GL: " + "; ".join(report))


@pytest.mark.parametrize("Kc", [K, K_SKEW], ids=["K", "skew"])
def test_agrees_with_gl_on_box_torus_duck(cpu: CpuDepthRenderer, gl: Renderer, meshes, Kc: np.ndarray) -> None:
    rng = np.random.default_rng(5)
    total_differ, total_px = 0, 0
    for obj_id in (BOX, TORUS, DUCK):
        for _ in range(4):
            R = axis_angle_to_matrix(rng.normal(size=3))
            t = np.array([rng.uniform(-80, 80), rng.uniform(-60, 60), rng.uniform(400, 1500)])
            differ, n_px, max_dz, _ = _check_against_gl(cpu, gl, meshes, obj_id, R, t, Kc, 3)
            total_differ, total_px = total_differ + differ, total_px + n_px
            if obj_id == BOX:  # no grazing faces: GL's float32 depth is within 1e-3 mm everywhere
                assert max_dz < 1e-3
    assert total_differ <= 0.001 * total_px


def test_agrees_with_gl_on_the_gt_info_canvas(cpu: CpuDepthRenderer, gl: Renderer) -> None:
    R, t = axis_angle_to_matrix(CAN_POSES[2][0]), CAN_POSES[2][1]
    K3 = K.copy()
    K3[0, 2] += W
    K3[1, 2] += H
    a = cpu.render_depth(CAN, R, t, K3, im_size=(3 * W, 3 * H))
    b = gl.render_depth(CAN, R, t, K3, im_size=(3 * W, 3 * H))
    differ, diff, common = _compare(a, b)
    assert a.shape == b.shape == (3 * H, 3 * W)
    assert differ <= 4 and (diff[common] <= 1e-3).mean() >= 0.995


# ------------------------------------------------------------------------------------------ import cost
def test_importing_render_compiles_nothing() -> None:
    code = ("import sys, hipose_bop.render as r; r.CpuDepthRenderer(4, 4); "
            "assert 'numba' not in sys.modules, 'numba imported'; "
            "assert r.raster._KERNEL is None")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=120)
