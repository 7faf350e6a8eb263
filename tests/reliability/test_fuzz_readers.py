"""Hypothesis properties of the dataset readers: any ``scene_camera.json`` / ``scene_gt.json`` /
``scene_gt_info.json`` content and any depth, colour or mask image, read through :class:`BopDataset`,
either reads or raises :class:`BopFormatError` whose message starts with the file it names; never another
exception. A tiny generic dataset (64x48, ``camera.json``) is rewritten per example; sized to seconds."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hipose_bop.data import BopDataset, BopFormatError, save_json_atomic
from hipose_bop.data.io import save_depth_png_atomic, save_png_atomic

W, H = 64, 48
SCENE = ("test", 0)
_SETTINGS = settings(max_examples=40, deadline=None, database=None, derandomize=True)

_SCALARS = (st.none() | st.booleans() | st.integers(-3, 70000) | st.floats(allow_nan=True, allow_infinity=True)
            | st.text(max_size=4))
_VALUES = st.recursive(_SCALARS, lambda inner: st.lists(inner, max_size=4)
                       | st.dictionaries(st.text(max_size=4), inner, max_size=3), max_leaves=10)


def _numbers(n: int) -> st.SearchStrategy[Any]:
    good = st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=n, max_size=n)
    return good | st.lists(_SCALARS, min_size=n - 1, max_size=n + 1) | _VALUES


def _maybe(record: st.SearchStrategy[dict[str, Any]]) -> st.SearchStrategy[Any]:
    """A record with some keys dropped, or any JSON value instead of it."""
    def drop(rec: dict[str, Any], keys: list[str]) -> dict[str, Any]:
        return {k: v for k, v in rec.items() if k not in keys}

    return st.builds(drop, record, st.lists(st.sampled_from(["cam_K", "depth_scale", "obj_id", "cam_R_m2c",
                                                             "cam_t_m2c", "px_count_visib", "visib_fract",
                                                             "bbox_obj"]), max_size=2)) | _VALUES


_CAMERA = _maybe(st.fixed_dictionaries({
    "cam_K": st.just([500.0, 0.0, 32.0, 0.0, 500.0, 24.0, 0.0, 0.0, 1.0]) | _numbers(9),
    "depth_scale": st.just(0.1) | _SCALARS,
}, optional={"cam_model": st.fixed_dictionaries({
    "image_width": st.just(W) | _SCALARS, "image_height": st.just(H) | _SCALARS,
    "projection_model_type": st.sampled_from(["PinholePlane", "CameraModelType.FISHEYE624", "nope"]),
    "projection_params": _numbers(4)}) | _VALUES}))
_GT = _maybe(st.fixed_dictionaries({
    "obj_id": st.just(1) | _SCALARS, "cam_R_m2c": st.just([1, 0, 0, 0, 1, 0, 0, 0, 1]) | _numbers(9),
    "cam_t_m2c": st.just([0, 0, 500]) | _numbers(3)}))
_GT_INFO = _maybe(st.fixed_dictionaries({
    "bbox_obj": st.just([1, 2, 3, 4]) | _numbers(4), "bbox_visib": st.just([1, 2, 3, 3]) | _numbers(4),
    "px_count_all": st.just(12) | _SCALARS, "px_count_valid": st.just(11) | _SCALARS,
    "px_count_visib": st.just(9) | _SCALARS, "visib_fract": st.just(0.75) | _SCALARS}))


_VALID = "<the file is left valid>"


def _scene_file(record: st.SearchStrategy[Any], listed: bool) -> st.SearchStrategy[Any]:
    value = st.lists(record, max_size=2) | _VALUES if listed else record
    keyed = st.dictionaries(st.sampled_from(["0", "1", "x", "-1", ""]), value, max_size=3)
    return st.just(_VALID) | keyed | _VALUES


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A valid generic dataset: one object, one test image (64x48) with one GT instance."""
    root = tmp_path_factory.mktemp("fuzz")
    path = root / "tiny"
    save_json_atomic(path / "models_eval" / "models_info.json", {"1": {
        "diameter": 10.0, "min_x": -1, "min_y": -1, "min_z": -1, "size_x": 2, "size_y": 2, "size_z": 2}})
    save_json_atomic(path / "camera.json", {"fx": 500.0, "fy": 500.0, "cx": 32.0, "cy": 24.0, "width": W,
                                            "height": H, "depth_scale": 0.1})
    return root


def _write_valid(root: Path) -> Path:
    scene = root / "tiny" / "test" / "000000"
    save_json_atomic(scene / "scene_camera.json",
                     {"0": {"cam_K": [500, 0, 32, 0, 500, 24, 0, 0, 1], "depth_scale": 0.1}})
    save_json_atomic(scene / "scene_gt.json",
                     {"0": [{"obj_id": 1, "cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 500]}]})
    save_json_atomic(scene / "scene_gt_info.json",
                     {"0": [{"bbox_obj": [1, 2, 3, 4], "bbox_visib": [1, 2, 3, 3], "px_count_all": 12,
                             "px_count_valid": 11, "px_count_visib": 9, "visib_fract": 0.75}]})
    save_depth_png_atomic(scene / "depth" / "000000.png", np.full((H, W), 500.0, np.float32), depth_scale=0.1)
    save_png_atomic(scene / "rgb" / "000000.png", np.zeros((H, W, 3), np.uint8))
    for folder in ("mask", "mask_visib"):
        save_png_atomic(scene / folder / "000000_000000.png", np.zeros((H, W), np.uint8))
    return scene


def _reads(ds: BopDataset) -> list[Callable[[], Any]]:
    split, scene = SCENE
    return [lambda: ds.image_ids(split, scene), lambda: ds.image_size(split, scene),
            lambda: ds.camera(split, scene, 0), lambda: ds.gt(split, scene, 0), lambda: ds.gt_info(split, scene, 0),
            lambda: ds.depth_mm(split, scene, 0), lambda: ds.rgb(split, scene, 0),
            lambda: ds.mask(split, scene, 0, 0), lambda: ds.mask(split, scene, 0, 0, visible=True)]


def _read_everything(root: Path) -> None:
    ds = BopDataset(root, "tiny")
    for read in _reads(ds):
        try:
            read()
        except BopFormatError as error:
            assert str(error).startswith(str(ds.path / "test" / "000000")), str(error)


@_SETTINGS
@given(camera=_scene_file(_CAMERA, listed=False), gt=_scene_file(_GT, listed=True),
       gt_info=_scene_file(_GT_INFO, listed=True))
def test_scene_json_reads_or_names_the_file(camera: Any, gt: Any, gt_info: Any, tiny: Path) -> None:
    scene = _write_valid(tiny)
    for name, content in (("scene_camera", camera), ("scene_gt", gt), ("scene_gt_info", gt_info)):
        if content != _VALID:
            (scene / f"{name}.json").write_text(json.dumps(content, allow_nan=True))
    _read_everything(tiny)


_DTYPES = [np.uint8, np.uint16, np.int32, np.float32, np.bool_]
_SHAPES = [(H, W), (H // 2, W // 2), (H, W, 3), (H, W, 4), (H, W, 2), (1, 1)]


@st.composite
def _image(draw: st.DrawFn) -> tuple[str, Any]:
    if draw(st.booleans()):
        return "bytes", draw(st.binary(max_size=64) | st.sampled_from([b"\x89PNG\r\n\x1a\n", b""]))
    dtype = draw(st.sampled_from(_DTYPES))
    shape = draw(st.sampled_from(_SHAPES))
    value = draw(st.integers(0, 65535))
    return "array", np.full(shape, value).astype(dtype)


def _write_image(path: Path, image: tuple[str, Any]) -> None:
    import imageio.v2 as imageio

    kind, content = image
    if kind == "array":
        try:
            imageio.imwrite(path, content)
            return
        except Exception:  # a dtype or shape PNG cannot hold: write a truncated header instead
            content = b"\x89PNG\r\n\x1a\n\x00\x00"
    path.write_bytes(content)


@_SETTINGS
@given(depth=_image(), rgb=_image(), mask=_image(), truncate=st.integers(0, 3))
def test_images_read_or_name_the_file(depth: tuple[str, Any], rgb: tuple[str, Any], mask: tuple[str, Any],
                                      truncate: int, tiny: Path) -> None:
    scene = _write_valid(tiny)
    targets = {"depth/000000.png": depth, "rgb/000000.png": rgb, "mask_visib/000000_000000.png": mask}
    for rel, image in targets.items():
        _write_image(scene / rel, image)
    if truncate:
        path = scene / list(targets)[truncate - 1]
        path.write_bytes(path.read_bytes()[: max(1, len(path.read_bytes()) // 2)])
    _read_everything(tiny)


def test_a_valid_image_reads(tiny: Path) -> None:
    _write_valid(tiny)
    ds = BopDataset(tiny, "tiny")
    assert math.isclose(float(ds.depth_mm("test", 0, 0)[0, 0]), 500.0)
    assert ds.rgb("test", 0, 0).shape == (H, W, 3) and ds.gt_info("test", 0, 0)[0].px_count_visib == 9
