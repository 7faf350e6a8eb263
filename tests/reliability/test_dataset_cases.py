"""Malformed dataset files (JSON, PNG, PLY), table-driven, through ``evaluate`` on the real LM-O frame:
exit 2, one line naming the file (and key), no traceback, nothing written. Plus ``validate-dataset``
on dataset parameters that break the BOP rules."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from .conftest import CliResult, changed, snapshot

SCENE = "lmo/test/000002"


def _edit_json(rel: str, edit: Callable[[object], object]) -> Callable[[Path], None]:
    def apply(root: Path) -> None:
        path = root / rel
        path.write_text(json.dumps(edit(json.loads(path.read_text()))))

    return apply


def _set_camera(key: str, value: object) -> Callable[[Path], None]:
    def edit(data: dict) -> dict:
        data["3"][key] = value
        return data

    return _edit_json(f"{SCENE}/scene_camera.json", edit)


def _write_bytes(rel: str, content: bytes) -> Callable[[Path], None]:
    def apply(root: Path) -> None:
        (root / rel).write_bytes(content)

    return apply


def _truncate(rel: str, keep: int) -> Callable[[Path], None]:
    def apply(root: Path) -> None:
        path = root / rel
        path.write_bytes(path.read_bytes()[:keep])

    return apply


def _replace_by_folder(rel: str) -> Callable[[Path], None]:
    def apply(root: Path) -> None:
        path = root / rel
        path.unlink()
        path.mkdir()

    return apply


def _small_depth(root: Path) -> None:
    import imageio.v2 as imageio

    imageio.imwrite(root / f"{SCENE}/depth/000003.png", np.full((240, 320), 900, np.uint16))


def _rgb_depth(root: Path) -> None:
    import imageio.v2 as imageio

    imageio.imwrite(root / f"{SCENE}/depth/000003.png", np.zeros((480, 640, 3), np.uint8))


def _gt_edit(key: str, value: object) -> Callable[[Path], None]:
    def edit(data: dict) -> dict:
        data["3"][1][key] = value  # instance 1 = the can (obj 5)
        return data

    return _edit_json(f"{SCENE}/scene_gt.json", edit)


def _info_edit(key: str, value: object) -> Callable[[Path], None]:
    def edit(data: dict) -> dict:
        data["5"][key] = value
        return data

    return _edit_json("lmo/models_eval/models_info.json", edit)


def _target_edit(key: str, value: object) -> Callable[[Path], None]:
    def edit(data: list) -> list:
        data[0][key] = value
        return data

    return _edit_json("lmo/test_targets_bop19.json", edit)


# (case id, how to break the dataset, file the message must name, fragment it must hold)
DATASET_CASES: list[tuple[str, Callable[[Path], None], str, str]] = [
    ("depth_scale_zero", _set_camera("depth_scale", 0), f"{SCENE}/scene_camera.json", "depth_scale"),
    ("depth_scale_negative", _set_camera("depth_scale", -1), f"{SCENE}/scene_camera.json", "depth_scale"),
    ("depth_scale_null", _set_camera("depth_scale", None), f"{SCENE}/scene_camera.json", "depth_scale"),
    ("depth_scale_text", _set_camera("depth_scale", "1"), f"{SCENE}/scene_camera.json", "depth_scale"),
    ("cam_K_zero_focal", _set_camera("cam_K", [0, 0, 325, 0, 573, 242, 0, 0, 1]), f"{SCENE}/scene_camera.json",
     "cam_K"),
    ("cam_K_eight", _set_camera("cam_K", [1, 0, 325, 0, 573, 242, 0, 0]), f"{SCENE}/scene_camera.json", "cam_K"),
    ("camera_not_utf8", _write_bytes(f"{SCENE}/scene_camera.json", b'{"3": {"cam_K": "\xff\xfe"}}'),
     f"{SCENE}/scene_camera.json", "UTF-8"),
    ("camera_truncated", _truncate(f"{SCENE}/scene_camera.json", 40), f"{SCENE}/scene_camera.json", "JSON"),
    ("camera_is_folder", _replace_by_folder(f"{SCENE}/scene_camera.json"), f"{SCENE}/scene_camera.json", "folder"),
    ("gt_R_eight", _gt_edit("cam_R_m2c", [1, 0, 0, 0, 1, 0, 0, 0]), f"{SCENE}/scene_gt.json", "cam_R_m2c"),
    ("gt_t_nan", _gt_edit("cam_t_m2c", [0, 0, float("nan")]), f"{SCENE}/scene_gt.json", "cam_t_m2c"),
    ("gt_obj_text", _gt_edit("obj_id", "5"), f"{SCENE}/scene_gt.json", "obj_id"),
    ("gt_not_utf8", _write_bytes(f"{SCENE}/scene_gt.json", b"\x80\x81"), f"{SCENE}/scene_gt.json", "UTF-8"),
    ("diameter_zero", _info_edit("diameter", 0), "lmo/models_eval/models_info.json", "diameter"),
    ("diameter_missing", _info_edit("diameter", None), "lmo/models_eval/models_info.json", "diameter"),
    ("inst_count_zero", _target_edit("inst_count", 0), "lmo/test_targets_bop19.json", "inst_count"),
    ("target_obj_text", _target_edit("obj_id", "5"), "lmo/test_targets_bop19.json", "obj_id"),
    ("targets_not_utf8", _write_bytes("lmo/test_targets_bop19.json", b"[\xc3\x28]"), "lmo/test_targets_bop19.json",
     "UTF-8"),
    ("depth_png_truncated", _truncate(f"{SCENE}/depth/000003.png", 100), f"{SCENE}/depth/000003.png", "image"),
    ("depth_png_garbage", _write_bytes(f"{SCENE}/depth/000003.png", b"not a png"), f"{SCENE}/depth/000003.png",
     "image"),
    ("depth_png_rgb", _rgb_depth, f"{SCENE}/depth/000003.png", "single-channel"),
    ("depth_png_wrong_size", _small_depth, f"{SCENE}/depth/000003.png", "expected the camera's 640x480"),
    ("ply_empty", _write_bytes("lmo/models_eval/obj_000005.ply", b""), "lmo/models_eval/obj_000005.ply", "mesh"),
    ("ply_garbage", _write_bytes("lmo/models_eval/obj_000005.ply", b"ply\nformat nonsense\n"),
     "lmo/models_eval/obj_000005.ply", "mesh"),
    ("ply_truncated", _truncate("lmo/models_eval/obj_000005.ply", 600), "lmo/models_eval/obj_000005.ply", "mesh"),
]


@pytest.mark.parametrize(("case", "breaker", "rel", "fragment"), DATASET_CASES, ids=[c[0] for c in DATASET_CASES])
def test_malformed_dataset_file_refused(case: str, breaker: Callable[[Path], None], rel: str, fragment: str,
                                        tmp_path: Path, lmo_root: Path, gt_csv: Path,
                                        cli: Callable[..., CliResult]) -> None:
    breaker(lmo_root)
    before = snapshot(tmp_path)
    result = cli("evaluate", gt_csv, "--datasets-root", lmo_root, "--workers", "1", "--quiet",
                 "--out", tmp_path / "out")
    assert result.rc == 2, result.err
    lines = [ln for ln in result.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in result.err, result.err
    assert str(lmo_root / rel) in lines[0] and fragment in lines[0], lines[0]
    assert changed(before, snapshot(tmp_path)) == []


@pytest.mark.parametrize(("depth_scale", "extra"), [(0, ["--recompute"]), (-0.1, []), (None, [])])
def test_validate_dataset_refuses_bad_depth_scale(depth_scale: float | None, extra: list[str], demo_root: Path,
                                                  cli: Callable[..., CliResult]) -> None:
    path = demo_root / "demo/test/000000/scene_camera.json"
    data = json.loads(path.read_text())
    data["1"]["depth_scale"] = depth_scale
    path.write_text(json.dumps(data))
    before = snapshot(demo_root)
    result = cli("validate-dataset", "--datasets-root", demo_root, "--dataset", "demo", "--quiet", *extra)
    assert result.rc == 1 and "OK" not in result.out.splitlines()[-1], result.out
    assert str(path) in result.out and "depth_scale" in result.out
    assert changed(before, snapshot(demo_root)) == []


def test_validate_dataset_names_the_missing_rgb_folder(demo_root: Path, cli: Callable[..., CliResult]) -> None:
    import shutil

    shutil.rmtree(demo_root / "demo/test/000000/rgb")
    result = cli("validate-dataset", "--datasets-root", demo_root, "--dataset", "demo", "--quiet")
    assert result.rc == 1
    assert "rgb/000000" in result.out and "gray" not in result.out, result.out
