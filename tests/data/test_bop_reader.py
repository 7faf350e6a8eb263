"""BOP reader: every file type on the real LM-O frame and on a hand-written dataset; malformed input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from hipose_bop.data import BopDataset, BopFormatError, get_dataset_params, save_json_atomic
from hipose_bop.data.io import load_depth_png, save_depth_png_atomic, save_png_atomic


def test_real_lmo_frame_reads_every_file(lmo_frame_root: Path) -> None:
    ds = BopDataset(lmo_frame_root, "lmo")
    assert ds.params.obj_ids == (1, 5, 6, 8, 9, 10, 11, 12)
    assert ds.scene_ids("test") == [2]
    assert ds.image_ids("test", 2) == [3]
    cam = ds.camera("test", 2, 3)
    assert cam.K[0, 0] == pytest.approx(572.4114) and cam.K[1, 2] == pytest.approx(242.04899)
    assert (cam.width, cam.height) == (640, 480) and cam.depth_scale == 1.0
    gt = ds.gt("test", 2, 3)
    assert [g.obj_id for g in gt] == [1, 5, 6, 8, 9, 10, 11, 12]
    can = gt[1]
    assert can.t_mm == pytest.approx([134.36598053, 45.77287271, 964.78389285])
    # Real GT rotations are slightly non-orthonormal: the reader must not "fix" them.
    assert abs(np.linalg.det(gt[3].R) - 1.0) > 1e-4
    depth = ds.depth_mm("test", 2, 3)
    assert depth.dtype == np.float32 and depth.shape == (480, 640) and depth.max() == 1804.0
    assert 0.04 < np.mean(depth == 0) < 0.07  # 5.2 % holes
    rgb = ds.rgb("test", 2, 3)
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    info = ds.models_info()[5]
    assert info.diameter_mm == pytest.approx(201.403586) and not info.is_symmetric
    mesh = ds.load_model(5)
    assert mesh.vertices_mm.shape == (22831, 3) and mesh.faces.shape == (45666, 3)
    assert mesh.normals is not None and mesh.colors is not None
    assert not ds.has_model(1)  # GT without a model is fine
    targets = ds.targets_bop19()
    assert len(targets) == 1 and (targets[0].scene_id, targets[0].im_id, targets[0].obj_id) == (2, 3, 5)


def _tiny_dataset(root: Path) -> BopDataset:
    path = root / "tiny"
    save_json_atomic(
        path / "models_eval" / "models_info.json",
        {"1": {"diameter": 10.0, "min_x": -1, "min_y": -1, "min_z": -1, "size_x": 2, "size_y": 2, "size_z": 2,
               "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]},
         "2": {"diameter": 5.0, "min_x": -1, "min_y": -1, "min_z": -1, "size_x": 2, "size_y": 2, "size_z": 2,
               "symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]}},
    )
    save_json_atomic(path / "camera.json", {"fx": 500.0, "fy": 501.0, "cx": 32.0, "cy": 24.0,
                                            "width": 64, "height": 48, "depth_scale": 0.1})
    scene = path / "train_pbr" / "000000"
    save_json_atomic(scene / "scene_camera.json",
                     {"0": {"cam_K": [500, 0, 32, 0, 501, 24, 0, 0, 1], "depth_scale": 0.1}})
    save_json_atomic(scene / "scene_gt.json",
                     {"0": [{"obj_id": 2, "cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 500]}]})
    save_json_atomic(scene / "scene_gt_info.json",
                     {"0": [{"bbox_obj": [1, 2, 3, 4], "bbox_visib": [1, 2, 3, 3], "px_count_all": 12,
                             "px_count_valid": 11, "px_count_visib": 9, "visib_fract": 0.75}]})
    depth = np.full((48, 64), 500.0, np.float32)
    save_depth_png_atomic(scene / "depth" / "000000.png", depth, depth_scale=0.1)
    rgb = np.zeros((48, 64, 3), np.uint8)
    rgb[..., 1] = 200
    save_png_atomic(scene / "rgb" / "000000.png", rgb)
    mask = np.zeros((48, 64), np.uint8)
    mask[2:6, 1:4] = 255
    save_png_atomic(scene / "mask_visib" / "000000_000000.png", mask)
    return BopDataset(root, "tiny")


def test_generic_dataset_and_every_record(tmp_path: Path) -> None:
    ds = _tiny_dataset(tmp_path)
    assert ds.params.obj_ids == (1, 2) and ds.params.symmetric_obj_ids == (1, 2)
    assert ds.params.im_size == (64, 48)
    cam = ds.dataset_camera()
    assert cam.K[1, 1] == 501.0 and cam.depth_scale == 0.1
    assert ds.depth_mm("train_pbr", 0, 0)[0, 0] == pytest.approx(500.0)
    info = ds.gt_info("train_pbr", 0, 0)[0]
    assert info.bbox_visib == (1, 2, 3, 3) and info.visib_fract == 0.75
    assert info.to_json()["px_count_all"] == 12
    models = ds.models_info()
    assert models[1].symmetries_continuous[0].axis.tolist() == [0, 0, 1]
    assert models[2].symmetries_discrete.shape == (1, 4, 4)
    assert models[2].to_json()["symmetries_discrete"][0][0] == -1.0
    assert ds.mask("train_pbr", 0, 0, 0, visible=True).sum() == 12
    assert ds.rgb("train_pbr", 0, 0)[0, 0, 1] == 200


def test_json_layout_matches_bop_toolkit(tmp_path: Path) -> None:
    path = tmp_path / "x.json"
    save_json_atomic(path, {"10": [1], "2": {"b": 1, "a": 2}})
    assert path.read_text() == '{\n"10": [1],\n"2": {"a": 2, "b": 1}\n}'
    assert not list(tmp_path.glob(".*tmp"))


def test_depth_png_round_trip(tmp_path: Path) -> None:
    depth = np.array([[0.0, 1.5], [655.3, 100.0]], np.float32)
    save_depth_png_atomic(tmp_path / "d.png", depth, depth_scale=0.1)
    back = load_depth_png(tmp_path / "d.png", 0.1)
    assert back.dtype == np.float32
    np.testing.assert_allclose(back, depth, atol=1e-4)
    with pytest.raises(ValueError, match="uint16"):
        save_depth_png_atomic(tmp_path / "e.png", np.array([[7000.0]]), depth_scale=0.1)


@pytest.mark.parametrize(
    ("filename", "content", "message"),
    [
        ("scene_gt.json", {"0": [{"obj_id": 2, "cam_R_m2c": [1, 0, 0], "cam_t_m2c": [0, 0, 1]}]}, "cam_R_m2c"),
        ("scene_gt.json", {"0": [{"cam_R_m2c": [1] * 9, "cam_t_m2c": [0, 0, 1]}]}, "obj_id"),
        ("scene_gt.json", {"5": []}, "image id 0"),
        ("scene_camera.json", {"0": {"depth_scale": 1.0}}, "cam_K"),
        ("scene_gt_info.json", {"0": [{"bbox_obj": [1, 2, 3, 4]}]}, "bbox_visib"),
    ],
)
def test_malformed_scene_files_name_file_and_key(tmp_path: Path, filename: str, content: dict, message: str) -> None:
    ds = _tiny_dataset(tmp_path)
    path = ds.scene_path("train_pbr", 0) / filename
    path.write_text(json.dumps(content))
    reader = {"scene_gt.json": ds.gt, "scene_camera.json": ds.camera, "scene_gt_info.json": ds.gt_info}[filename]
    with pytest.raises(BopFormatError, match=message) as info:
        reader("train_pbr", 0, 0)
    assert filename in str(info.value)


def test_missing_and_broken_files(tmp_path: Path) -> None:
    ds = _tiny_dataset(tmp_path)
    with pytest.raises(BopFormatError, match="dataset folder not found"):
        BopDataset(tmp_path, "nope")
    with pytest.raises(BopFormatError, match="split folder not found"):
        ds.scene_ids("test")
    with pytest.raises(BopFormatError, match="image file not found"):
        ds.rgb_path("train_pbr", 0, 7)
    with pytest.raises(BopFormatError, match="model file not found"):
        ds.load_model(1)
    (ds.path / "models_eval" / "models_info.json").write_text("{not json")
    with pytest.raises(BopFormatError, match="not valid JSON"):
        BopDataset(tmp_path, "tiny")
    shutil.rmtree(ds.path / "models_eval")
    with pytest.raises(BopFormatError, match="models_info.json"):
        BopDataset(tmp_path, "tiny")


def test_known_dataset_params() -> None:
    tless = get_dataset_params("tless")
    assert tless.test_split == "test_primesense" and tless.im_size == (720, 540)
    assert get_dataset_params("ycbv").symmetric_obj_ids == (1, 13, 14, 16, 18, 19, 20, 21)
    with pytest.raises(ValueError, match="unknown dataset"):
        get_dataset_params("nope")
