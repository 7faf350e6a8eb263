"""Dataset files are checked before they are scored (class 1 of "no silent wrong answer"), table-driven:
a missing ``depth_scale`` where depth is read, a depth image that is not 16-bit, a colour image that is
not 8-bit, images, depth and masks of another size than the camera's (the registry's size for a known
dataset, ``camera.json``'s for another), a ``camera.json`` that disagrees with the images, a ``cam_model``
of another size, a GT-info count that is not a number. Each case runs the command that would score or
derive from the broken file: exit 2 with one line naming the file (``validate-dataset``: exit 1 with a
problem line naming it), no traceback, nothing written."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from hipose_bop.data import BopDataset, BopFormatError

from .conftest import CliResult, changed, snapshot

LMO_SCENE = "lmo/test/000002"
DEMO_SCENE = "demo/test/000000"


def _edit_json(rel: str, edit: Callable[[dict], None]) -> Callable[[Path], None]:
    def apply(root: Path) -> None:
        path = root / rel
        data = json.loads(path.read_text())
        edit(data)
        path.write_text(json.dumps(data))

    return apply


def _drop_depth_scale(rel: str) -> Callable[[Path], None]:
    def edit(data: dict) -> None:
        for record in data.values():
            record.pop("depth_scale", None)

    return _edit_json(rel, edit)


def _write_image(rel: str, make: Callable[[tuple[int, ...]], np.ndarray]) -> Callable[[Path], None]:
    """Replace an image by ``make(shape of the old one)``, written by imageio with the file's suffix."""

    def apply(root: Path) -> None:
        import imageio.v2 as imageio

        path = root / rel
        old = imageio.imread(path)
        imageio.imwrite(path, make(old.shape))

    return apply


def _depth_8bit(shape: tuple[int, ...]) -> np.ndarray:
    return np.full(shape[:2], 90, np.uint8)  # 90 x depth_scale: plausible, silently 8-bit


def _rgb_16bit(shape: tuple[int, ...]) -> np.ndarray:
    return np.full(shape[:2], 40000, np.uint16)  # a 16-bit gray PNG: cast to uint8 it would wrap around


def _half(shape: tuple[int, ...]) -> np.ndarray:
    return np.zeros((shape[0] // 2, shape[1] // 2, *shape[2:]), np.uint8)


def _camera_json_width(width: int) -> Callable[[Path], None]:
    def edit(data: dict) -> None:
        data["width"] = width

    return _edit_json("demo/camera.json", edit)


def _cam_model(width: int) -> Callable[[Path], None]:
    def edit(data: dict) -> None:
        data["3"]["cam_model"] = {"image_width": width, "image_height": 480, "projection_model_type": "PinholePlane",
                                  "projection_params": [572.4114, 573.57043, 325.2611, 242.04899]}
        del data["3"]["cam_K"]

    return _edit_json(f"{LMO_SCENE}/scene_camera.json", edit)


def _gt_info_text(root: Path) -> None:
    def edit(data: dict) -> None:
        data["0"][0]["px_count_visib"] = "many"

    _edit_json(f"{DEMO_SCENE}/scene_gt_info.json", edit)(root)


def _bop24_inputs(root: Path, cli: Callable[..., CliResult], tmp: Path) -> Path:
    """test_targets_bop24.json and a GT results CSV of the demo dataset, made before it is broken."""
    assert cli("targets", "--task", "bop24", "--datasets-root", root, "--dataset", "demo").rc == 0
    out = tmp / "csv"
    assert cli("results-from-gt", "--datasets-root", root, "--dataset", "demo", "--out", out, "--quiet").rc == 0
    (csv,) = out.glob("*.csv")
    return csv


# command name -> (argv builder(root, tmp, csv), exit code of a refusal)
COMMANDS: dict[str, tuple[Callable[[Path, Path, Path | None], list[object]], int]] = {
    "evaluate_bop19": (lambda root, tmp, csv: ["evaluate", csv, "--datasets-root", root, "--workers", "1",
                                               "--quiet", "--out", tmp / "out"], 2),
    "evaluate_bop24": (lambda root, tmp, csv: ["evaluate", csv, "--task", "bop24", "--datasets-root", root,
                                               "--workers", "1", "--quiet", "--out", tmp / "out"], 2),
    "validate": (lambda root, tmp, csv: ["validate-dataset", "--datasets-root", root, "--dataset", "demo",
                                         "--quiet"], 1),
    "gt_info": (lambda root, tmp, csv: ["gt-info", "--datasets-root", root, "--dataset", "demo", "--split", "test",
                                        "--quiet"], 2),
    "gt_coco": (lambda root, tmp, csv: ["gt-coco", "--datasets-root", root, "--dataset", "demo", "--split", "test"],
                2),
}

# (case id, dataset, breaker, command, file the message must name, fragment it must hold)
CASES: list[tuple[str, str, Callable[[Path], None], str, str, str]] = [
    ("no_depth_scale_vsd", "lmo", _drop_depth_scale(f"{LMO_SCENE}/scene_camera.json"), "evaluate_bop19",
     f"{LMO_SCENE}/scene_camera.json", "depth_scale"),
    ("no_depth_scale_validate", "demo", _drop_depth_scale(f"{DEMO_SCENE}/scene_camera.json"), "validate",
     f"{DEMO_SCENE}/scene_camera.json", "depth_scale"),
    ("no_depth_scale_gt_info", "demo", _drop_depth_scale(f"{DEMO_SCENE}/scene_camera.json"), "gt_info",
     f"{DEMO_SCENE}/scene_camera.json", "depth_scale"),
    ("depth_8bit_vsd", "lmo", _write_image(f"{LMO_SCENE}/depth/000003.png", _depth_8bit), "evaluate_bop19",
     f"{LMO_SCENE}/depth/000003.png", "uint16"),
    ("depth_8bit_validate", "demo", _write_image(f"{DEMO_SCENE}/depth/000001.png", _depth_8bit), "validate",
     f"{DEMO_SCENE}/depth/000001.png", "uint16"),
    ("depth_8bit_gt_info", "demo", _write_image(f"{DEMO_SCENE}/depth/000001.png", _depth_8bit), "gt_info",
     f"{DEMO_SCENE}/depth/000001.png", "uint16"),
    ("rgb_16bit_validate", "demo", _write_image(f"{DEMO_SCENE}/rgb/000001.png", _rgb_16bit), "validate",
     f"{DEMO_SCENE}/rgb/000001.png", "uint8"),
    ("rgb_half_size_registry", "lmo", _write_image(f"{LMO_SCENE}/rgb/000003.png", _half), "evaluate_bop19",
     f"{LMO_SCENE}/rgb/000003.png", "expected the camera's 640x480"),
    ("rgb_half_size_validate", "demo", _write_image(f"{DEMO_SCENE}/rgb/000001.png", _half), "validate",
     f"{DEMO_SCENE}/rgb/000001.png", "expected the camera's 640x480"),
    ("camera_json_wider_bop24", "demo", _camera_json_width(1280), "evaluate_bop24",
     f"{DEMO_SCENE}/rgb/000000.png", "demo/camera.json"),
    ("camera_json_wider_gt_coco", "demo", _camera_json_width(1280), "gt_coco",
     f"{DEMO_SCENE}/rgb/000000.png", "expected the camera's 1280x480"),
    ("mask_visib_half_gt_coco", "demo", _write_image(f"{DEMO_SCENE}/mask_visib/000001_000000.png", _half),
     "gt_coco", f"{DEMO_SCENE}/mask_visib/000001_000000.png", "expected the camera's 640x480"),
    ("mask_visib_half_validate", "demo", _write_image(f"{DEMO_SCENE}/mask_visib/000001_000000.png", _half),
     "validate", f"{DEMO_SCENE}/mask_visib/000001_000000.png", "expected the camera's 640x480"),
    ("cam_model_wider_than_registry", "lmo", _cam_model(1280), "evaluate_bop19",
     f"{LMO_SCENE}/scene_camera.json", "expected the camera's 640x480"),
    ("gt_info_count_text", "demo", _gt_info_text, "validate", f"{DEMO_SCENE}/scene_gt_info.json",
     "px_count_visib"),
]


@pytest.mark.parametrize(("case", "dataset", "breaker", "command", "rel", "fragment"), CASES,
                         ids=[c[0] for c in CASES])
def test_dataset_file_checked(case: str, dataset: str, breaker: Callable[[Path], None], command: str, rel: str,
                              fragment: str, tmp_path: Path, request: pytest.FixtureRequest,
                              cli: Callable[..., CliResult]) -> None:
    root: Path = request.getfixturevalue("lmo_root" if dataset == "lmo" else "demo_root")
    csv: Path | None = request.getfixturevalue("gt_csv") if dataset == "lmo" else None
    if command == "evaluate_bop24":
        csv = _bop24_inputs(root, cli, tmp_path)
    breaker(root)
    build, rc = COMMANDS[command]
    before = snapshot(tmp_path)
    result = cli(*build(root, tmp_path, csv))
    assert result.rc == rc, (result.rc, result.out, result.err)
    assert "Traceback" not in result.err, result.err
    where = result.out if command == "validate" else result.err
    lines = [ln for ln in where.splitlines() if str(root / rel) in ln]
    assert lines and fragment in lines[0], where
    if command != "validate":
        assert len([ln for ln in result.err.splitlines() if ln.strip()]) == 1, result.err
    assert changed(before, snapshot(tmp_path)) == []


def test_no_depth_scale_is_fine_where_no_depth_is_read(demo_root: Path, tmp_path: Path,
                                                       cli: Callable[..., CliResult]) -> None:
    # BOP24 scores MSSD and MSPD only: the toolkit reads no depth, so it needs no depth_scale (HOT3D has none).
    csv = _bop24_inputs(demo_root, cli, tmp_path)
    _drop_depth_scale(f"{DEMO_SCENE}/scene_camera.json")(demo_root)
    result = cli("evaluate", csv, "--task", "bop24", "--datasets-root", demo_root, "--workers", "1", "--quiet",
                 "--out", tmp_path / "out")
    assert result.rc == 0, result.err
    ds = BopDataset(demo_root, "demo")
    assert ds.camera("test", 0, 0).depth_scale is None
    with pytest.raises(BopFormatError, match=r"scene_camera\.json: image 0 is missing key 'depth_scale'"):
        ds.depth_mm("test", 0, 0)


def test_image_size_is_checked_once_per_scene(demo_root: Path) -> None:
    ds = BopDataset(demo_root, "demo")
    assert ds.image_size("test", 0) == (640, 480)
    # The cross-file check ran once for the scene: a later change is seen by the next reader, not this one.
    rgb = demo_root / DEMO_SCENE / "rgb" / "000000.png"
    _write_image(str(rgb.relative_to(demo_root)), _half)(demo_root)
    assert ds.image_size("test", 0) == (640, 480)
    with pytest.raises(BopFormatError, match=r"rgb/000000\.png: image is 320x240; expected the camera's 640x480"):
        BopDataset(demo_root, "demo").image_size("test", 0)


def test_validated_demo_still_passes(demo_root_ro: Path, tmp_path: Path, cli: Callable[..., CliResult]) -> None:
    root = tmp_path / "copy"
    shutil.copytree(demo_root_ro, root)
    result = cli("validate-dataset", "--datasets-root", root, "--dataset", "demo", "--quiet")
    assert result.rc == 0, result.out + result.err
