"""Renderer conventions checked against independent numpy / Open3D computations (docs/bop_rules.md §5.2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from matplotlib.path import Path as PolyPath
from scipy.spatial import ConvexHull

from hipose_bop.geometry import axis_angle_to_matrix, project_points, transform_points
from hipose_bop.render import DirectionalLight, Lighting, PointLight, Renderer
from hipose_bop.render.reference import raycast_first_hits

W, H = 640, 480
K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
BOX_EXTENTS_MM = (120.0, 80.0, 50.0)
BOX_POSES = [  # (axis-angle rad, t_mm): tilted boxes at 600-1500 mm as in the measurement of docs/bop_rules.md §5.2
    (np.array([0.3, -0.5, 0.2]), np.array([15.0, -20.0, 600.0])),
    (np.array([-0.9, 0.2, 0.6]), np.array([-60.0, 40.0, 1000.0])),
    (np.array([0.1, 0.95, -0.4]), np.array([80.0, 70.0, 1500.0])),
]


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    r = Renderer(W, H)
    box = trimesh.creation.box(BOX_EXTENTS_MM)
    r.add_object(1, box.vertices, box.faces, shading="flat")
    yield r
    r.close()


def _pixel_centres(width: int, height: int) -> np.ndarray:
    """(H*W, 2) OpenCV coordinates of pixel centres (i + 0.5, j + 0.5)."""
    jj, ii = np.mgrid[0:height, 0:width]
    return np.stack([ii.ravel() + 0.5, jj.ravel() + 0.5], axis=1)


def _box_silhouette(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Point-in-polygon at pixel centres: the projection of a box is the convex hull of its corners."""
    corners = trimesh.creation.box(BOX_EXTENTS_MM).vertices
    uv = project_points(transform_points(corners, R, t), K)
    hull = uv[ConvexHull(uv).vertices]
    return PolyPath(hull).contains_points(_pixel_centres(W, H)).reshape(H, W)


def _box_ray_depth(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Exact depth by ray-slab intersection with the box's 6 planes (0 where the ray misses)."""
    half = np.asarray(BOX_EXTENTS_MM) / 2
    rays_c = np.concatenate([_pixel_centres(W, H), np.ones((H * W, 1))], 1) @ np.linalg.inv(K).T  # z = 1
    o_m = -R.T @ t  # camera centre in the model frame
    d_m = rays_c @ R  # ray directions in the model frame (R^T d)
    with np.errstate(divide="ignore", invalid="ignore"):
        s1 = (-half - o_m) / d_m
        s2 = (half - o_m) / d_m
    s_in = np.minimum(s1, s2).max(1)
    s_out = np.maximum(s1, s2).min(1)
    hit = s_in <= s_out
    return np.where(hit, s_in, 0.0).reshape(H, W)  # rays have z = 1, so the parameter is the depth


@pytest.mark.parametrize("pose", BOX_POSES)
def test_box_silhouette_and_depth_known_answer(renderer: Renderer, pose: tuple[np.ndarray, np.ndarray]) -> None:
    R, t = axis_angle_to_matrix(pose[0]), pose[1]
    depth = renderer.render_depth(1, R, t, K)
    assert depth.dtype == np.float32 and depth.shape == (H, W)
    silhouette = _box_silhouette(R, t)
    assert (depth > 0).sum() == silhouette.sum()
    assert np.array_equal(depth > 0, silhouette)
    exact = _box_ray_depth(R, t)
    assert np.array_equal(exact > 0, silhouette)
    err = np.abs(depth.astype(np.float64) - exact)[silhouette]
    assert err.max() < 0.01, f"max depth error {err.max():.5f} mm"
    assert depth[~silhouette].max() == 0.0


def test_integer_sampling_would_differ(renderer: Renderer) -> None:
    """Guard that the +0.5 test above can fail: sampling at integer coordinates gives another mask."""
    R, t = axis_angle_to_matrix(BOX_POSES[0][0]), BOX_POSES[0][1]
    corners = trimesh.creation.box(BOX_EXTENTS_MM).vertices
    uv = project_points(transform_points(corners, R, t), K)
    integer_mask = PolyPath(uv[ConvexHull(uv).vertices]).contains_points(_pixel_centres(W, H) - 0.5)
    depth = renderer.render_depth(1, R, t, K)
    assert (integer_mask.reshape(H, W) != (depth > 0)).sum() > 20


def test_face_ids_match_raycasting(lmo_can_mesh) -> None:
    r = Renderer(W, H)
    r.add_object(5, lmo_can_mesh.vertices_mm, lmo_can_mesh.faces)
    R = axis_angle_to_matrix(np.array([1.9, 0.4, -0.3]))
    t = np.array([20.0, -10.0, 700.0])
    face_ids = r.render_face_ids(5, R, t, K)
    depth = r.render_depth(5, R, t, K)
    r.close()
    assert face_ids.dtype == np.int64 and face_ids.shape == (H, W)
    assert np.array_equal(face_ids >= 0, depth > 0)
    assert face_ids.max() < len(lmo_can_mesh.faces)

    rng = np.random.default_rng(0)
    js, is_ = np.nonzero(face_ids >= 0)
    pick = rng.choice(len(js), size=300, replace=False)
    js, is_ = js[pick], is_[pick]
    dirs = np.stack([is_ + 0.5, js + 0.5, np.ones(len(js))], 1) @ np.linalg.inv(K).T
    verts_c = transform_points(lmo_can_mesh.vertices_mm, R, t)
    ray_ids, ray_depth, _ = raycast_first_hits(verts_c, lmo_can_mesh.faces, dirs)
    agree = ray_ids == face_ids[js, is_]
    # A ray through a shared edge may pick either neighbour; it must still have the same depth.
    assert agree.mean() > 0.97, f"face-id agreement {agree.mean():.3f}"
    assert np.abs(ray_depth - depth[js, is_]).max() < 0.01


def test_multi_object_occlusion_and_instances(renderer: Renderer) -> None:
    R = np.eye(3)
    near, far = (0.0, 0.0, 700.0), (30.0, 10.0, 900.0)
    out = renderer.render([(1, R, far), (1, R, near)], K, modes=("depth", "instance", "face_ids"))
    d_near = renderer.render_depth(1, R, near, K)
    d_far = renderer.render_depth(1, R, far, K)
    assert out.instance is not None and out.instance.dtype == np.int32
    assert set(np.unique(out.instance)) == {-1, 0, 1}
    assert np.array_equal(out.instance == 1, d_near > 0)  # the near box is never hidden
    visible_far = (d_far > 0) & (d_near == 0)
    assert np.array_equal(out.instance == 0, visible_far)
    expected = np.where(d_near > 0, d_near, d_far)
    assert np.array_equal(out.depth_mm, expected)
    assert out.rgb is None


def test_rgb_modes_lights_and_background(renderer: Renderer) -> None:
    R, t = axis_angle_to_matrix(BOX_POSES[0][0]), BOX_POSES[0][1]
    dark = Lighting(ambient=(0.1, 0.1, 0.1), lights=())
    bright = Lighting(ambient=(0.2, 0.2, 0.2), lights=(DirectionalLight((0, 0, 1), intensity=0.8),
                                                         PointLight((0, -500, 0), color=(1, 0.5, 0.5))))
    out_dark = renderer.render([(1, R, t)], K, modes=("rgb", "depth"), lights=dark, background_rgb=(0, 0, 255))
    out_bright = renderer.render([(1, R, t)], K, modes=("rgb", "depth"), lights=bright)
    mask = out_dark.depth_mm > 0
    assert out_dark.rgb.dtype == np.uint8 and out_dark.rgb.shape == (H, W, 3)
    assert np.all(out_dark.rgb[~mask] == [0, 0, 255])
    assert np.all(out_bright.rgb[~mask] == 0)
    # Grey 0.7 * ambient 0.1 -> 18 everywhere on the object when no light is on.
    assert np.all(np.abs(out_dark.rgb[mask].astype(int) - 18) <= 1)
    assert out_bright.rgb[mask].mean() > 3 * out_dark.rgb[mask].mean()
    assert np.array_equal(out_dark.depth_mm, out_bright.depth_mm)  # lighting never changes geometry


def test_vertex_colors_and_texture() -> None:
    r = Renderer(64, 48)
    K_small = np.array([[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]])
    quad_v = np.array([[-100, -100, 0], [100, -100, 0], [100, 100, 0], [-100, 100, 0]], float)
    quad_f = np.array([[0, 1, 2], [0, 2, 3]])
    r.add_object(1, quad_v, quad_f, vertex_colors=np.full((4, 3), [255, 0, 0], np.uint8), shading="unlit")
    tex = np.zeros((2, 2, 3), np.uint8)
    tex[0] = [0, 255, 0]  # top image row -> v = 1 -> model +y (image bottom since camera Y is down)
    tex[1] = [0, 0, 255]
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    r.add_object(2, quad_v, quad_f, uv=uv, texture=tex, shading="unlit")
    rgb1 = r.render([(1, np.eye(3), (0, 0, 100))], K_small, modes=("rgb",)).rgb
    rgb2 = r.render([(2, np.eye(3), (0, 0, 100))], K_small, modes=("rgb",)).rgb
    r.close()
    assert np.all(rgb1 == [255, 0, 0])
    assert rgb2[2, 32, 2] > 200 and rgb2[2, 32, 1] < 60  # image top = model -y = v 0 = texture bottom row
    assert rgb2[45, 32, 1] > 200 and rgb2[45, 32, 2] < 60


def test_im_size_override_and_batch_consistency(renderer: Renderer) -> None:
    """A 3W x 3H canvas with the principal point shifted by (W, H) contains the W x H render."""
    R, t = axis_angle_to_matrix(BOX_POSES[1][0]), BOX_POSES[1][1]
    small = renderer.render_depth(1, R, t, K)
    K_big = K.copy()
    K_big[0, 2] += W
    K_big[1, 2] += H
    big = renderer.render_depth(1, R, t, K_big, im_size=(3 * W, 3 * H))
    assert big.shape == (3 * H, 3 * W)
    crop = big[H : 2 * H, W : 2 * W]
    assert np.array_equal(crop > 0, small > 0)
    assert np.abs(crop - small).max() < 0.005  # float32 interpolation under another clip matrix
    again = renderer.render_depth(1, R, t, K)
    assert np.array_equal(again, small)  # deterministic


def test_dtype_of_inputs_does_not_matter(renderer: Renderer) -> None:
    R, t = axis_angle_to_matrix(BOX_POSES[0][0]), BOX_POSES[0][1]
    d64 = renderer.render_depth(1, R, t, K)
    d32 = renderer.render_depth(1, R.astype(np.float32), t.astype(np.float32), K.astype(np.float32))
    assert np.abs(d64 - d32)[d64 > 0].max() < 0.05
    assert ((d64 > 0) != (d32 > 0)).sum() <= 2


def test_behind_camera_and_empty(renderer: Renderer) -> None:
    out = renderer.render([(1, np.eye(3), (0, 0, -500))], K, modes=("depth", "instance"))
    assert out.depth_mm.max() == 0 and out.instance.max() == -1
    out = renderer.render([], K, modes=("depth",))
    assert out.depth_mm.max() == 0


def test_bad_inputs(renderer: Renderer) -> None:
    with pytest.raises(ValueError, match="width and height"):
        Renderer(0, 10)
    with pytest.raises(ValueError, match="face indices"):
        renderer.add_object(9, np.zeros((3, 3)), np.array([[0, 1, 3]]))
    with pytest.raises(ValueError, match="vertices_mm"):
        renderer.add_object(9, np.zeros((3, 2)), np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="uv and texture"):
        renderer.add_object(9, np.eye(3), np.array([[0, 1, 2]]), uv=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="modes"):
        renderer.render([(1, np.eye(3), (0, 0, 500))], K, modes=("normals",))
    with pytest.raises(ValueError, match="K must"):
        renderer.render_depth(1, np.eye(3), (0, 0, 500), np.eye(4))
    with pytest.raises(ValueError, match="t_mm"):
        renderer.render_depth(1, np.eye(3), (0, 500), K)
    with pytest.raises(KeyError, match="not added"):
        renderer.render_depth(42, np.eye(3), (0, 0, 500), K)
    with pytest.raises(ValueError, match="at most"):
        Lighting(lights=tuple(DirectionalLight() for _ in range(9)))


def test_close_is_idempotent_and_blocks_use() -> None:
    r = Renderer(32, 32)
    r.add_object(1, np.eye(3), np.array([[0, 1, 2]]))
    r.close()
    r.close()
    with pytest.raises(RuntimeError, match="closed"):
        r.render_depth(1, np.eye(3), (0, 0, 10), K)
    r2 = Renderer(32, 32)  # the shared context survives one renderer's close
    r2.add_object(1, np.eye(3), np.array([[0, 1, 2]]))
    r2.close()


def test_add_trimesh_texture_and_face_colors() -> None:
    import pybullet_data

    duck = trimesh.load(f"{pybullet_data.getDataPath()}/duck.obj", force="mesh", process=False)
    duck.apply_translation(-duck.vertices.mean(0))
    box = trimesh.creation.box((50.0, 50.0, 50.0))
    box.visual.face_colors = [0, 200, 0, 255]
    r = Renderer(160, 120)
    r.add_trimesh(1, duck, scale_to_mm=60.0)
    r.add_trimesh(2, box, shading="unlit")
    K_small = np.array([[150.0, 0, 80], [0, 150.0, 60], [0, 0, 1]])
    R = axis_angle_to_matrix(np.array([np.pi / 2, 0.0, 0.0]))
    out = r.render([(1, R, (-30.0, 0.0, 400.0)), (2, np.eye(3), (60.0, 0.0, 400.0))], K_small,
                   modes=("rgb", "instance"), lights=Lighting(ambient=(1.0, 1.0, 1.0), lights=()))
    with pytest.raises(ValueError, match="trimesh.Trimesh"):
        r.add_trimesh(3, "not a mesh")
    r.close()
    duck_px = out.rgb[out.instance == 0].astype(int)
    assert len(duck_px) > 500
    # The duck texture is yellow: red and green well above blue (a grey fallback would have r = g = b).
    assert duck_px[:, 0].mean() > duck_px[:, 2].mean() + 60
    assert np.all(out.rgb[out.instance == 1] == [0, 200, 0])


@pytest.mark.parametrize("reversed_z", [True, False])
def test_occlusion_precision_with_plane_behind_camera(reversed_z: bool) -> None:
    """A ground plane reaching behind the camera drives near -> 0; a box lying 0.5 mm above it must
    still win the z-test. Only reversed-Z guarantees it; the classic z-buffer is checked for sanity."""
    r = Renderer(W, H, reversed_z=reversed_z)
    plane_v = np.array([[-3000, -3000, 0], [3000, -3000, 0], [3000, 3000, 0], [-3000, 3000, 0]], float)
    r.add_object(1, plane_v, np.array([[0, 1, 2], [0, 2, 3]]))
    thin = trimesh.creation.box((100.0, 100.0, 1.0))
    r.add_object(2, thin.vertices, thin.faces)
    # Camera 800 mm above the plane looking down at 45 deg: the plane passes behind the camera.
    R = axis_angle_to_matrix(np.array([np.pi - np.pi / 4, 0.0, 0.0]))
    t = np.array([0.0, 0.0, 800.0 * np.sqrt(2)])
    box_t = R @ np.array([0.0, 0.0, 1.0]) + t  # box centre 1 mm above the plane: its bottom at +0.5 mm
    out = r.render([(1, R, t), (2, R, box_t)], K, modes=("instance", "depth"))
    solo = r.render_depth(2, R, box_t, K) > 0
    r.close()
    assert solo.sum() > 1000
    hidden = (solo & (out.instance != 1)).sum()
    if reversed_z:
        assert hidden == 0
    else:
        assert hidden < solo.sum()  # classic z-buffer: may lose some pixels, must not lose the box


def test_forked_child_is_refused_and_spawned_child_renders(monkeypatch: pytest.MonkeyPatch) -> None:
    import multiprocessing as mp

    # The spawned child imports this module by name: make the repository root importable there
    # also when pytest runs as a script (it then does not put the root on sys.path).
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[2]))

    Renderer(32, 32).close()  # the parent's context exists before the fork
    with mp.get_context("fork").Pool(1) as pool:
        message = pool.apply(_child_error)
    assert "spawn" in message
    with mp.get_context("spawn").Pool(1) as pool:
        assert pool.apply(_child_render) > 0


def _child_error() -> str:
    try:
        Renderer(8, 8)
    except RuntimeError as error:
        return str(error)
    return ""


def _child_render() -> int:
    r = Renderer(64, 48)
    box = trimesh.creation.box((50.0, 50.0, 50.0))
    r.add_object(1, box.vertices, box.faces)
    depth = r.render_depth(1, np.eye(3), (0.0, 0.0, 300.0), np.array([[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]]))
    r.close()
    return int((depth > 0).sum())


def test_numpy2_shim_lets_pyrender_compute_bounds() -> None:
    import pyrender  # after hipose_bop.render (module import above), which applied the shim

    mesh = pyrender.Mesh.from_trimesh(trimesh.creation.box((2.0, 4.0, 6.0)))
    assert np.allclose(mesh.bounds, [[-1, -2, -3], [1, 2, 3]])  # uses np.infty inside pyrender
