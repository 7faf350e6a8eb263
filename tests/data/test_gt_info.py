"""GT-info and masks (bop_toolkit calc_gt_info.py / calc_gt_masks.py semantics)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from matplotlib.path import Path as PolyPath
from scipy.spatial import ConvexHull

from hipose_bop.data import BopDataset, GtInfo, GtInstance
from hipose_bop.data.gt_info import (
    calc_2d_bbox,
    compute_gt_info_for_image,
    compute_gt_info_for_split,
    depth_to_dist_mm,
    estimate_visib_mask_gt,
    mask_to_bbox,
)
from hipose_bop.data.io import save_depth_png_atomic, save_json_atomic
from hipose_bop.geometry import axis_angle_to_matrix, project_points, transform_points
from hipose_bop.render import Renderer

W, H = 160, 120
K = np.array([[150.0, 0.0, 80.3], [0.0, 151.0, 59.7], [0.0, 0.0, 1.0]])
BOX_A = (40.0, 30.0, 20.0)  # near, occluder
BOX_B = (60.0, 50.0, 30.0)  # far, partly hidden
GT_A = GtInstance(1, axis_angle_to_matrix(np.array([0.2, 0.3, 0.1])), np.array([-5.0, 0.0, 300.0]))
GT_B = GtInstance(2, axis_angle_to_matrix(np.array([-0.3, 0.1, 0.4])), np.array([15.0, 5.0, 420.0]))
GT_EDGE = GtInstance(2, np.eye(3), np.array([-200.0, -10.0, 400.0]))  # cut by the left border


@pytest.fixture(scope="module")
def meshes() -> dict[int, trimesh.Trimesh]:
    return {1: trimesh.creation.box(BOX_A), 2: trimesh.creation.box(BOX_B)}


class _MeshRecord:
    def __init__(self, mesh: trimesh.Trimesh) -> None:
        self.vertices_mm = np.asarray(mesh.vertices)
        self.faces = np.asarray(mesh.faces)


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    r = Renderer(W, H)
    yield r
    r.close()


@pytest.fixture(scope="module")
def scene_depth(renderer: Renderer, meshes) -> np.ndarray:
    """A 'sensor' depth of both boxes (z-buffered) with a hole of missing depth over box B."""
    for obj_id, mesh in meshes.items():
        if not renderer.has_object(obj_id):
            renderer.add_mesh(obj_id, _MeshRecord(mesh))
    out = renderer.render([(1, GT_A.R, GT_A.t_mm), (2, GT_B.R, GT_B.t_mm)], K, modes=("depth",))
    depth = np.round(out.depth_mm).astype(np.float32)  # as if stored as a uint16 PNG in mm
    depth[:, :40] = 0.0  # a hole, and it sits on part of the truncated box too
    depth[50:60, 85:95] = 0.0  # a hole on the visible part of box B
    return depth


def _silhouette_count(extents: tuple[float, float, float], gt: GtInstance, x_range, y_range) -> int:
    corners = trimesh.creation.box(extents).vertices
    uv = project_points(transform_points(corners, gt.R, gt.t_mm), K)
    jj, ii = np.mgrid[y_range[0] : y_range[1], x_range[0] : x_range[1]]
    centres = np.stack([ii.ravel() + 0.5, jj.ravel() + 0.5], 1)
    return int(PolyPath(uv[ConvexHull(uv).vertices]).contains_points(centres).sum())


# ----------------------------------------------------------------------------- pure functions
def test_estimate_visib_mask_gt_known_answer() -> None:
    gt = np.array([[0.0, 500.0, 500.0, 500.0, 500.0]])
    test = np.array([[400.0, 0.0, 485.0, 484.9, 520.0]])
    # px0 not rendered; px1 missing depth (visible in bop19); px2 diff exactly 15 (<= delta: visible);
    # px3 diff 15.1 (occluded); px4 object in front of the measurement (visible).
    assert estimate_visib_mask_gt(test, gt, 15.0).tolist() == [[False, True, True, False, True]]
    assert estimate_visib_mask_gt(test, gt, 15.0, "bop18").tolist() == [[False, False, True, False, True]]


def test_estimate_visib_mask_gt_float32_difference() -> None:
    # In float64 the difference is 15.000000000001 (> delta); bop_toolkit subtracts in float32 -> 15.0.
    gt = np.array([[1015.000000000001]])
    test = np.array([[1000.0]])
    assert estimate_visib_mask_gt(test, gt, 15.0)[0, 0]


def test_estimate_visib_mask_gt_bad_input() -> None:
    with pytest.raises(ValueError, match="both be"):
        estimate_visib_mask_gt(np.zeros((2, 3)), np.zeros((3, 2)), 15.0)
    with pytest.raises(ValueError, match="visib_mode"):
        estimate_visib_mask_gt(np.zeros((2, 2)), np.zeros((2, 2)), 15.0, "bop20")
    with pytest.raises(ValueError, match="delta_mm"):
        estimate_visib_mask_gt(np.zeros((2, 2)), np.zeros((2, 2)), -1.0)


def test_one_copy_of_the_visibility_rules_for_gt_info_and_vsd() -> None:
    """GT-info and VSD share hipose_bop.visibility; VSD evaluates the rule on flat pixels, which must give
    the image's values bit for bit."""
    from hipose_bop import visibility
    from hipose_bop.metrics import pose_error

    assert estimate_visib_mask_gt is visibility.estimate_visib_mask_gt is pose_error.estimate_visib_mask_gt
    assert depth_to_dist_mm is visibility.depth_to_dist_mm is pose_error.depth_im_to_dist_im
    rng = np.random.default_rng(3)
    Kd = np.array([[572.4, 0, 325.3], [0, 573.6, 242.0], [0, 0, 1]])
    test, gt = (np.where(rng.random((24, 32)) < 0.2, 0, rng.uniform(400, 900, (24, 32))).astype(np.float32)
                for _ in range(2))
    dist_test, dist_gt = depth_to_dist_mm(test, Kd), depth_to_dist_mm(gt, Kd)
    idx = np.arange(test.size)
    rays = visibility.pixel_rays(idx % 32, idx // 32, Kd)
    assert visibility.ray_dist_mm(*rays, test.reshape(-1)).tobytes() == dist_test.reshape(-1).tobytes()
    image = estimate_visib_mask_gt(dist_test, dist_gt, 15.0)
    assert np.array_equal(estimate_visib_mask_gt(dist_test.reshape(-1), dist_gt.reshape(-1), 15.0), image.reshape(-1))


def test_calc_2d_bbox_bop_convention() -> None:
    assert calc_2d_bbox(np.array([3, 7, 5]), np.array([2, 2, 9])) == (3, 2, 4, 7)  # w = 7 - 3, no +1
    assert calc_2d_bbox(np.array([-4, 2]), np.array([1, 1])) == (-4, 1, 6, 0)  # not clipped
    mask = np.zeros((5, 6), bool)
    mask[1:3, 2:5] = True
    assert mask_to_bbox(mask) == (2, 1, 2, 1)
    assert mask_to_bbox(mask, offset_xy=(3, 1)) == (-1, 0, 2, 1)
    assert mask_to_bbox(np.zeros((4, 4), bool)) == (-1, -1, -1, -1)
    with pytest.raises(ValueError, match="non-empty"):
        calc_2d_bbox(np.array([]), np.array([]))


def test_depth_to_dist_uses_integer_pixel_coordinates() -> None:
    depth = np.full((3, 4), 100.0, np.float32)
    depth[2, 3] = 0.0
    Kd = np.array([[50.0, 0, 1.0], [0, 40.0, 1.0], [0, 0, 1]])
    dist = depth_to_dist_mm(depth, Kd)
    assert dist.dtype == np.float64 and dist.shape == (3, 4)
    assert dist[1, 1] == pytest.approx(100.0)  # integer pixel (1, 1) = principal point
    assert dist[0, 3] == pytest.approx(100.0 * np.sqrt(1 + (2 / 50) ** 2 + (1 / 40) ** 2))
    assert dist[2, 3] == 0.0
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        depth_to_dist_mm(np.zeros(4), Kd)


# ----------------------------------------------------------------------------- synthetic scene
def test_two_boxes_known_occlusion(renderer: Renderer, meshes, scene_depth: np.ndarray) -> None:
    models = {k: _MeshRecord(m) for k, m in meshes.items()}
    res = compute_gt_info_for_image(renderer, models, [GT_A, GT_B], K, scene_depth, (W, H))
    a, b = res
    solo_a = renderer.render_depth(1, GT_A.R, GT_A.t_mm, K) > 0
    solo_b = renderer.render_depth(2, GT_B.R, GT_B.t_mm, K) > 0
    assert np.array_equal(a.mask, solo_a) and np.array_equal(b.mask, solo_b)
    # A occludes B by > 100 mm, far above delta: B is visible exactly where A is not, or where the
    # sensor has no depth (bop19 counts missing depth as visible).
    hole = scene_depth == 0
    assert (solo_b & solo_a & hole).any() and (solo_b & ~solo_a & hole).any()
    assert np.array_equal(b.mask_visib, solo_b & (~solo_a | hole))
    assert np.array_equal(a.mask_visib, solo_a)
    assert a.info.visib_fract == 1.0
    assert b.info.px_count_all == solo_b.sum() == _silhouette_count(BOX_B, GT_B, (0, W), (0, H))
    assert b.info.px_count_visib == (solo_b & (~solo_a | hole)).sum()
    assert b.info.visib_fract == pytest.approx(b.info.px_count_visib / b.info.px_count_all)
    assert 0.2 < b.info.visib_fract < 0.95
    assert b.info.px_count_valid == (solo_b & (scene_depth > 0)).sum()
    assert b.info.px_count_valid < b.info.px_count_all  # the hole covers part of B
    ys, xs = np.nonzero(solo_b)
    assert b.info.bbox_obj == (xs.min(), ys.min(), xs.max() - xs.min(), ys.max() - ys.min())
    assert b.mask.dtype == np.bool_ and b.mask.shape == (H, W)


def test_truncated_object_counts_pixels_outside_the_image(renderer: Renderer, meshes, scene_depth) -> None:
    models = {k: _MeshRecord(m) for k, m in meshes.items()}
    (edge,) = compute_gt_info_for_image(renderer, models, [GT_EDGE], K, scene_depth, (W, H))
    expected_all = _silhouette_count(BOX_B, GT_EDGE, (-W, 2 * W), (-H, 2 * H))
    assert edge.info.px_count_all == expected_all
    assert edge.mask.sum() < expected_all  # cropped
    assert edge.info.bbox_obj[0] < 0  # bbox_obj is not clipped
    assert edge.info.bbox_visib[0] == 0
    # Hole on the left: every in-image pixel without depth counts as visible (bop19).
    assert edge.info.px_count_visib >= (edge.mask & (scene_depth == 0)).sum()


def test_auto_canvas_equals_bop_large_canvas(renderer: Renderer, meshes, scene_depth) -> None:
    models = {k: _MeshRecord(m) for k, m in meshes.items()}
    gts = [GT_A, GT_B, GT_EDGE, GtInstance(1, np.eye(3), np.array([0.0, 110.0, 300.0]))]  # last: bottom edge
    auto = compute_gt_info_for_image(renderer, models, gts, K, scene_depth, (W, H))
    always = compute_gt_info_for_image(renderer, models, gts, K, scene_depth, (W, H), large_canvas="always")
    assert [r.info for r in auto] == [r.info for r in always]
    for a, b in zip(auto, always):
        assert np.array_equal(a.mask, b.mask) and np.array_equal(a.mask_visib, b.mask_visib)
    assert always[3].info.px_count_all > always[3].mask.sum()  # the guard case really is truncated
    with pytest.raises(ValueError, match="large_canvas"):
        compute_gt_info_for_image(renderer, models, gts, K, scene_depth, (W, H), large_canvas="never")


def test_skips_instances_without_model_and_invisible(renderer: Renderer, scene_depth: np.ndarray) -> None:
    missing = GtInstance(99, np.eye(3), np.array([0.0, 0.0, 300.0]))
    behind = GtInstance(1, np.eye(3), np.array([0.0, 0.0, -300.0]))
    res = compute_gt_info_for_image(renderer, None, [missing, behind], K, scene_depth, (W, H))
    assert res[0] is None
    assert res[1].info == GtInfo((-1, -1, -1, -1), (-1, -1, -1, -1), 0, 0, 0, 0.0)


def test_dtype_float64_depth_equals_float32(renderer: Renderer, meshes, scene_depth) -> None:
    r32 = compute_gt_info_for_image(renderer, None, [GT_A, GT_B], K, scene_depth, (W, H))
    r64 = compute_gt_info_for_image(renderer, None, [GT_A, GT_B], K.astype(np.float32),
                                    scene_depth.astype(np.float64), (W, H))
    assert [r.info for r in r32] == [r.info for r in r64]


def test_compute_gt_info_bad_input(renderer: Renderer, scene_depth: np.ndarray) -> None:
    with pytest.raises(ValueError, match="must be \\(H, W\\)"):
        compute_gt_info_for_image(renderer, None, [GT_A], K, scene_depth, (H, W))
    with pytest.raises(ValueError, match="K must"):
        compute_gt_info_for_image(renderer, None, [GT_A], np.eye(2), scene_depth, (W, H))
    with pytest.raises(ValueError, match="delta_mm"):
        compute_gt_info_for_image(renderer, None, [GT_A], K, scene_depth, (W, H), delta_mm=-5)


# ----------------------------------------------------------------------------- whole split on disk
def _write_synthetic_dataset(root: Path, meshes, depth: np.ndarray) -> BopDataset:
    ds_path = root / "synth"
    info = {}
    for obj_id, mesh in meshes.items():
        (ds_path / "models_eval").mkdir(parents=True, exist_ok=True)
        mesh.export(ds_path / "models_eval" / f"obj_{obj_id:06d}.ply")
        lo, hi = mesh.bounds
        info[obj_id] = {"diameter": float(np.linalg.norm(hi - lo)), "min_x": lo[0], "min_y": lo[1],
                        "min_z": lo[2], "size_x": hi[0] - lo[0], "size_y": hi[1] - lo[1], "size_z": hi[2] - lo[2]}
    save_json_atomic(ds_path / "models_eval" / "models_info.json", info)
    save_json_atomic(ds_path / "camera.json", {"cx": K[0, 2], "cy": K[1, 2], "fx": K[0, 0], "fy": K[1, 1],
                                                "width": W, "height": H, "depth_scale": 0.1})
    scene = ds_path / "test" / "000001"
    cams, gts = {}, {}
    for im_id, insts in ((0, [GT_A, GT_B]), (4, [GT_EDGE, GT_A])):
        cams[im_id] = {"cam_K": K.reshape(-1).tolist(), "depth_scale": 0.1}
        gts[im_id] = [{"obj_id": g.obj_id, "cam_R_m2c": g.R.reshape(-1).tolist(),
                       "cam_t_m2c": g.t_mm.tolist()} for g in insts]
        save_depth_png_atomic(scene / "depth" / f"{im_id:06d}.png", depth, depth_scale=0.1)
    save_json_atomic(scene / "scene_camera.json", cams)
    save_json_atomic(scene / "scene_gt.json", gts)
    return BopDataset(root, "synth")


def test_split_writes_bop_files(tmp_path: Path, meshes, scene_depth: np.ndarray, renderer: Renderer) -> None:
    ds = _write_synthetic_dataset(tmp_path, meshes, scene_depth)
    out = compute_gt_info_for_split(ds, "test", progress=False, renderer=renderer)
    assert sorted(out[1]) == [0, 4]
    json_path = ds.scene_path("test", 1) / "scene_gt_info.json"
    raw = json.loads(json_path.read_text())
    assert sorted(raw) == ["0", "4"] and len(raw["4"]) == 2
    assert set(raw["0"][0]) == {"bbox_obj", "bbox_visib", "px_count_all", "px_count_valid", "px_count_visib",
                                "visib_fract"}
    depth_back = ds.depth_mm("test", 1, 0)
    direct = compute_gt_info_for_image(renderer, None, ds.gt("test", 1, 0), ds.camera("test", 1, 0).K,
                                       depth_back, (W, H))
    assert ds.gt_info("test", 1, 0) == [r.info for r in direct]
    for r in direct:
        assert np.array_equal(ds.mask("test", 1, 0, r.gt_idx), r.mask)
        assert np.array_equal(ds.mask("test", 1, 0, r.gt_idx, visible=True), r.mask_visib)
    assert not list(json_path.parent.glob(".*.tmp"))  # atomic writes left no temp files


def test_split_missing_model_is_named(tmp_path: Path, meshes, scene_depth: np.ndarray) -> None:
    ds = _write_synthetic_dataset(tmp_path, meshes, scene_depth)
    (ds.path / "models_eval" / "obj_000002.ply").unlink()
    with pytest.raises(ValueError, match=r"no model for object ids \[2\]"):
        compute_gt_info_for_split(ds, "test", progress=False, write_masks=False)


# ----------------------------------------------------------------------------- real LM-O frame
def test_real_lmo_frame_can(lmo_frame_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ds = BopDataset(lmo_frame_root, "lmo")
    cam = ds.camera("test", 2, 3)
    depth = ds.depth_mm("test", 2, 3)
    gt = ds.gt("test", 2, 3)
    models = {o: ds.load_model(o) for o in {g.obj_id for g in gt} if ds.has_model(o)}
    assert list(models) == [5]
    r = Renderer(cam.width, cam.height)
    res = compute_gt_info_for_image(r, models, gt, cam.K, depth, (depth.shape[1], depth.shape[0]))
    res_bop = compute_gt_info_for_image(r, models, gt, cam.K, depth, (depth.shape[1], depth.shape[0]),
                                        large_canvas="always")
    r.close()
    assert [x and x.info for x in res] == [x and x.info for x in res_bop]
    assert [x is None for x in res] == [g.obj_id != 5 for g in gt]
    can = next(x for x in res if x is not None)
    with capsys.disabled():
        print(f"\n[real LM-O 2/3 can] gt_info {can.info.to_json()}")
    assert 0.5 < can.info.visib_fract < 1.0
    assert can.info.px_count_all == can.mask.sum()  # not truncated
    # ORIGIN.md: BOP box of the silhouette (integer sampling) is [376, 226, 60, 92].
    assert np.abs(np.array(can.info.bbox_obj) - [376, 226, 60, 92]).max() <= 2
    assert can.info.px_count_valid <= can.info.px_count_all
