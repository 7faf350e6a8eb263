"""Input pipeline: crop/intrinsics maths (known answers), sampling, targets, the real LM-O frame."""

from __future__ import annotations

from functools import partial
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from hipose_bop.data import BopDataset
from hipose_bop.encoding.labels import codes_to_bits
from hipose_bop.geometry import project_points, transform_points
from hipose_bop.model.inputs import (
    N_POINTS,
    EmptyCropError,
    K_to_crop_K,
    box_to_square_box,
    crop_inputs_to_network_dict,
    crop_square_resize,
    depth_mm_to_xyz_m,
    frame_to_crop_inputs,
    pad_box_xywh,
    rgb_to_network_tensor,
    sample_point_indices,
)

LMO_K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
YOLOX_BOX_CAN = [375.75, 226.625, 60.0, 89.875]  # scene 2, image 3, obj 5 (tests/fixtures/detections)


def test_box_maths_known_answers() -> None:
    assert N_POINTS == 2730
    # Detection boxes are int()-truncated on load, then padded x1.5 and squared (docs/method.md §9.2).
    assert pad_box_xywh([375, 226, 60, 89]) == (360, 204, 90, 133)
    assert box_to_square_box((360, 204, 90, 133)) == (338, 204, 133, 133)
    # int() truncates toward zero: at x1 < 0 the square is side-1 wide (parity).
    assert box_to_square_box([-10, 5, 7, 20]) == (-16, 5, 19, 20)
    with pytest.raises(ValueError, match="positive width"):
        pad_box_xywh([0, 0, 0, 10])
    with pytest.raises(ValueError, match="4 finite numbers"):
        box_to_square_box([1, 2, 3])


def test_crop_intrinsics_known_answer() -> None:
    Kc = K_to_crop_K(LMO_K, (338, 204, 133, 133), 256)
    s = 256 / 133
    assert Kc[0, 0] == pytest.approx(572.4114 * s)
    assert Kc[1, 1] == pytest.approx(573.57043 * s)
    assert Kc[0, 2] == pytest.approx(127.5 + s * (325.2611 - 338 - 66.5))
    assert Kc[1, 2] == pytest.approx(127.5 + s * (242.04899 - 204 - 66.5))
    assert Kc[2, 2] == 1.0
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        K_to_crop_K(np.eye(4), (0, 0, 10, 10))


def test_crop_square_resize_zero_canvas_and_dtypes() -> None:
    image = np.arange(16, dtype=np.float32).reshape(4, 4) + 1
    out = crop_square_resize(image, (-2, -2, 4, 4), 4, nearest=True)
    assert out.dtype == np.float32 and out.shape == (4, 4)
    np.testing.assert_array_equal(out[:2, :], 0)
    np.testing.assert_array_equal(out[2:, 2:], image[:2, :2])
    codes = np.full((4, 4), 70000, dtype=np.int64)  # > uint16: must survive nearest resizing
    assert np.all(crop_square_resize(codes, (0, 0, 4, 4), 8, nearest=True) == 70000)
    mask = crop_square_resize(np.ones((4, 4), bool), (2, 2, 4, 4), 4, nearest=True)
    assert mask.dtype == bool and mask.sum() == 4
    rgb = crop_square_resize(np.full((4, 4, 3), 200, np.uint8), (0, 0, 4, 4), 8)
    assert rgb.shape == (8, 8, 3) and rgb.dtype == np.uint8 and np.all(rgb == 200)
    with pytest.raises(ValueError, match="shape"):
        crop_square_resize(np.zeros((2, 2, 2, 2)), (0, 0, 2, 2))


def test_depth_to_xyz_known_answer() -> None:
    K = np.array([[100.0, 0, 2.0], [0, 50.0, 1.0], [0, 0, 1]])
    depth = np.zeros((3, 5), np.float32)
    depth[2, 4] = 1000.0  # u = 4, v = 2, Z = 1 m
    xyz = depth_mm_to_xyz_m(depth, K)
    assert xyz.dtype == np.float32 and xyz.shape == (3, 5, 3)
    np.testing.assert_allclose(xyz[2, 4], [(4 - 2) / 100, (2 - 1) / 50, 1.0], rtol=1e-6)
    assert np.all(xyz[0, 0] == 0)
    # float64 input gives the same result.
    np.testing.assert_array_equal(depth_mm_to_xyz_m(depth.astype(np.float64), K), xyz)


def test_sampling_determinism_wrap_and_empty() -> None:
    valid = np.zeros(10_000, bool)
    valid[::3] = True
    a = sample_point_indices(valid, 500, np.random.default_rng(4))
    b = sample_point_indices(valid, 500, np.random.default_rng(4))
    c = sample_point_indices(valid, 500, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.dtype == np.int64 and len(np.unique(a)) == 500 and np.all(valid[a])
    few = np.zeros(100, bool)
    few[[3, 50, 97]] = True
    wrapped = sample_point_indices(few, 10, np.random.default_rng(0))
    assert sorted(np.unique(wrapped).tolist()) == [3, 50, 97] and len(wrapped) == 10
    with pytest.raises(EmptyCropError):
        sample_point_indices(np.zeros(50, bool), 10, np.random.default_rng(0))


def test_code_bits_msb_first() -> None:
    # The pipeline's code_gt (n_bits, N) float32 is encoding.codes_to_bits (N, n_bits) transposed.
    bits = codes_to_bits(np.array([0x8001, 0, 0xFFFF]), 16).T.astype(np.float32)
    assert bits.shape == (16, 3) and bits.dtype == np.float32
    assert bits[0, 0] == 1 and bits[15, 0] == 1 and bits[1:15, 0].sum() == 0
    assert bits[:, 1].sum() == 0 and bits[:, 2].sum() == 16
    assert codes_to_bits(np.array([-1])).sum() == 0  # RGBA-label background = original code 0


def test_rgb_tensor_normalisation() -> None:
    t = rgb_to_network_tensor(np.full((4, 4, 3), 255, np.uint8))
    assert t.shape == (3, 4, 4) and t.dtype == torch.float32
    assert float(t[0, 0, 0]) == pytest.approx((1 - 0.485) / 0.229, rel=1e-5)


def _lmo_frame(root: Path) -> tuple:
    ds = BopDataset(root, "lmo")
    rgb, depth = ds.rgb("test", 2, 3), ds.depth_mm("test", 2, 3)
    K = ds.camera("test", 2, 3).K
    gt = next(g for g in ds.gt("test", 2, 3) if g.obj_id == 5)
    return ds, rgb, depth, K, gt


def test_real_lmo_frame_points_land_on_the_can(lmo_frame_root: Path) -> None:
    ds, rgb, depth, K, gt = _lmo_frame(lmo_frame_root)
    mesh = ds.load_model(5)
    # GT silhouette of the can: convex hull of the projected model (the can is convex).
    uv = project_points(transform_points(mesh.vertices_mm, gt.R, gt.t_mm), K)
    silhouette = np.zeros(depth.shape, np.uint8)
    cv2.fillConvexPoly(silhouette, cv2.convexHull(uv.astype(np.int32)), 1)
    inputs = frame_to_crop_inputs(rgb, depth, K, YOLOX_BOX_CAN, np.random.default_rng(0), mask_visib=silhouette)
    assert inputs.cld_rgb_nrm.shape == (9, 2730) and inputs.cld_rgb_nrm.dtype == np.float32
    assert inputs.square_box == (338, 204, 133, 133)  # int()-truncated, padded, squared (see above)
    inside = inputs.mask_gt > 0
    assert inside.sum() > 200
    pts_model = (inputs.xyz_m[inside] * 1000.0 - gt.t_mm) @ gt.R  # R^T (x_c - t)
    dist, _ = cKDTree(mesh.vertices_mm).query(pts_model)
    assert np.median(dist) < 10.0
    # Colour channels are raw BGR 0-255 (parity): channel 3 of the cloud = B of the RGB image.
    sq = inputs.square_box
    crop_rgb = crop_square_resize(rgb, sq, 256)
    np.testing.assert_array_equal(inputs.cld_rgb_nrm[3], crop_rgb.reshape(-1, 3)[inputs.choose, 2])
    rgb_order = frame_to_crop_inputs(rgb, depth, K, YOLOX_BOX_CAN, np.random.default_rng(0), color_order="rgb")
    np.testing.assert_array_equal(rgb_order.cld_rgb_nrm[3], crop_rgb.reshape(-1, 3)[rgb_order.choose, 0])
    # Normals at the points are unit (median-blurred, so not exactly) or 0.
    norms = np.linalg.norm(inputs.cld_rgb_nrm[6:], axis=0)
    assert np.median(norms) == pytest.approx(1.0, abs=0.05)


def test_frame_inputs_bad_input_and_determinism(lmo_frame_root: Path) -> None:
    _, rgb, depth, K, _ = _lmo_frame(lmo_frame_root)
    a = frame_to_crop_inputs(rgb, depth, K, YOLOX_BOX_CAN, np.random.default_rng(1))
    b = frame_to_crop_inputs(rgb, depth, K, YOLOX_BOX_CAN, np.random.default_rng(1))
    np.testing.assert_array_equal(a.cld_rgb_nrm, b.cld_rgb_nrm)
    with pytest.raises(ValueError, match="uint8"):
        frame_to_crop_inputs(rgb.astype(np.float32), depth, K, YOLOX_BOX_CAN, np.random.default_rng(0))
    with pytest.raises(ValueError, match="depth_mm must have shape"):
        frame_to_crop_inputs(rgb, depth[:10], K, YOLOX_BOX_CAN, np.random.default_rng(0))
    with pytest.raises(ValueError, match="color_order"):
        frame_to_crop_inputs(rgb, depth, K, YOLOX_BOX_CAN, np.random.default_rng(0), color_order="hsv")  # type: ignore[arg-type]
    with pytest.raises(EmptyCropError):
        frame_to_crop_inputs(rgb, np.zeros_like(depth), K, YOLOX_BOX_CAN, np.random.default_rng(0))


def test_network_dict_batches_with_index_builder(lmo_frame_root: Path) -> None:
    from hipose_bop.model.presets import NetworkConfig
    from hipose_bop.model.randla import build_point_indices, point_index_shapes

    _, rgb, depth, K, _ = _lmo_frame(lmo_frame_root)
    cfg = NetworkConfig.preset("demo")
    builder = partial(build_point_indices, config=cfg)
    code = np.full(depth.shape, 0xABCD, np.int64)
    samples = [
        crop_inputs_to_network_dict(
            frame_to_crop_inputs(
                rgb, depth, K, YOLOX_BOX_CAN, np.random.default_rng(s), mask_visib=depth > 0, code_image=code
            ),
            builder,
        )
        for s in range(2)
    ]
    batch = {k: torch.stack([s[k] for s in samples]) for k in samples[0]}
    assert batch["rgb"].shape == (2, 3, 256, 256)
    assert batch["cld_rgb_nrm"].shape == (2, 9, 2730) and batch["choose"].shape == (2, 1, 2730)
    assert batch["code_gt"].shape == (2, 16, 2730) and batch["mask_gt"].shape == (2, 1, 2730)
    for key, shape in point_index_shapes(cfg).items():
        assert tuple(batch[key].shape) == (2, *shape), key
    # cld_xyz0 is the sampled cloud itself.
    torch.testing.assert_close(batch["cld_xyz0"][0], batch["cld_rgb_nrm"][0, :3].T)
    expected_bits = torch.tensor(codes_to_bits(np.array([0xABCD]))[0], dtype=torch.float32)
    assert torch.all(batch["code_gt"][:, :, 0] == expected_bits)
