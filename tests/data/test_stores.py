"""The split stores: the scene-wise, imagewise and webdataset layouts of the same data read the same.

A small split (2 scenes x 2 images, 64x48: rgb PNG in scene 1 and JPEG in scene 2, gray TIFF, 16-bit
depth, masks, a second sensor stream, an image without GT) is generated with the oracle script's
``make_scenewise_split``, converted with our converters, and every store method is compared; the
webdataset the BOP toolkit itself wrote (``tests/fixtures/layout_oracle/toolkit_webdataset``) is read
against the scene-wise split it came from.
"""

from __future__ import annotations

import hashlib
import importlib.util
import io
import json
import pickle
import sys
import tarfile
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any, cast

import numpy as np
import pytest
from pycocotools import mask as mask_utils

from hipose_bop.data.convert_layout import convert_imagewise_to_webdataset, convert_scenewise_to_imagewise
from hipose_bop.data.io import BopFormatError
from hipose_bop.data.stores import (
    ImagewiseStore,
    ScenewiseStore,
    SplitStore,
    WebdatasetStore,
    detect_layout,
    mask_to_rle,
    open_split_store,
    rle_to_mask,
)

REPO = Path(__file__).resolve().parents[2]
ORACLE = REPO / "tests" / "fixtures" / "layout_oracle"

JSON_STEMS = ("scene_camera", "scene_gt", "scene_gt_info", "scene_camera_photoneo", "scene_gt_photoneo",
              "scene_gt_info_photoneo", "scene_gt_xyz")
IMAGE_FOLDERS = (("rgb", (".png", ".jpg", ".jpeg")), ("gray", (".png", ".tif", ".jpg")), ("depth", (".png", ".tif")),
                 ("rgb_photoneo", (".png",)), ("depth_photoneo", (".png",)))
MASK_FOLDERS = ("mask", "mask_visib", "mask_visib_photoneo", "mask_xyz")


def oracle_script() -> ModuleType:
    """scripts/oracle/run_bop_toolkit_convert.py, loaded by path (scripts/ is not a package)."""
    name = "run_bop_toolkit_convert"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / "oracle" / f"{name}.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


@pytest.fixture(scope="module")
def layouts(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("layouts")
    oracle_script().make_scenewise_split(root / "test", "mixed", multisensor=True, empty_image=True)
    convert_scenewise_to_imagewise(root / "test", root / "test_imwise", progress=False)
    convert_imagewise_to_webdataset(root / "test_imwise", root / "test_web", 3, progress=False)
    return {"scenewise": root / "test", "imagewise": root / "test_imwise", "webdataset": root / "test_web"}


def _snapshot(store: SplitStore) -> dict[str, Any]:
    """Everything a reader can ask of a store, as plain values (arrays kept with their dtype)."""
    out: dict[str, Any] = {"scene_ids": store.scene_ids()}
    for scene_id in store.scene_ids():
        scene: dict[str, Any] = {}
        for stem in JSON_STEMS:
            has = store.has_json(scene_id, stem)
            scene[f"has_json {stem}"] = has
            if has:
                records = store.scene_json(scene_id, stem)
                scene[f"json {stem}"] = (list(records), records)
                scene[f"image_ids {stem}"] = store.image_ids(scene_id, stem)
        image_ids = store.image_ids(scene_id)
        for folder, exts in IMAGE_FOLDERS:
            scene[f"has_folder {folder}"] = store.has_folder(scene_id, folder)
            if not store.has_folder(scene_id, folder):
                continue
            for im_id in image_ids:
                ref = store.find_image(scene_id, im_id, folder, exts)
                image = store.read_image(ref)
                scene[f"{folder} {im_id}"] = (image.dtype.str, image.shape, image.tobytes())
                if folder.startswith("depth"):
                    depth = store.read_depth(ref, 0.1)
                    scene[f"{folder} mm {im_id}"] = (depth.dtype.str, depth.tobytes())
        for folder in MASK_FOLDERS:
            scene[f"has_masks {folder}"] = store.has_masks(scene_id, folder)
            if not store.has_masks(scene_id, folder):
                continue
            gt = store.scene_json(scene_id, "scene_gt")
            for im_id in image_ids:
                for gt_idx in range(len(gt[im_id])):
                    mask = store.mask(scene_id, im_id, gt_idx, folder)
                    scene[f"{folder} {im_id}/{gt_idx}"] = (mask.dtype.str, mask.shape, mask.tobytes())
        out[f"scene {scene_id}"] = scene
    return out


def test_the_three_layouts_read_the_same(layouts: dict[str, Path]) -> None:
    snapshots = {layout: _snapshot(open_split_store(path)) for layout, path in layouts.items()}
    reference = snapshots["scenewise"]
    assert reference["scene_ids"] == [1, 2]
    scene1 = reference["scene 1"]
    assert scene1["has_folder rgb"] and scene1["has_masks mask_visib_photoneo"] and not scene1["has_masks mask_xyz"]
    assert scene1["rgb 0"][:2] == ("|u1", (48, 64, 3)) and scene1["gray 0"][:2] == ("|u1", (48, 64))
    assert scene1["depth 0"][:2] == ("<u2", (48, 64)) and scene1["depth mm 0"][0] == "<f4"
    for layout in ("imagewise", "webdataset"):
        snap = snapshots[layout]
        assert snap.keys() == reference.keys(), layout
        for scene in reference:
            if scene == "scene_ids":
                assert snap[scene] == reference[scene]
                continue
            assert snap[scene].keys() == reference[scene].keys(), (layout, scene)
            for what, value in reference[scene].items():
                assert snap[scene][what] == value, (layout, scene, what)  # JSON: 0 == 0.0 (the toolkit's floats)


def test_json_records_keep_the_toolkit_floats(layouts: dict[str, Path]) -> None:
    scenewise = open_split_store(layouts["scenewise"]).scene_json(2, "scene_camera")
    for layout in ("imagewise", "webdataset"):
        records = open_split_store(layouts[layout]).scene_json(2, "scene_camera")
        assert list(records) == [2, 10] == list(scenewise)  # numeric order, not text order
        assert scenewise[2]["cam_K"][1] == 0 and isinstance(scenewise[2]["cam_K"][1], int)
        assert isinstance(records[2]["cam_K"][1], float) and isinstance(records[2]["depth_scale"], int)


@pytest.mark.parametrize("layout, store_type", [("scenewise", ScenewiseStore), ("imagewise", ImagewiseStore),
                                                ("webdataset", WebdatasetStore)])
def test_layout_detection(layouts: dict[str, Path], layout: str, store_type: type) -> None:
    assert detect_layout(layouts[layout]) == layout
    store = open_split_store(layouts[layout])
    assert isinstance(store, store_type) and isinstance(store, SplitStore)
    assert store.layout == layout and store.location == layouts[layout]


def _make(tmp: Path, names: dict[str, str]) -> Path:
    for name, kind in names.items():
        path = tmp / name
        if kind == "dir":
            path.mkdir(parents=True)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text("{}")
    return tmp


@pytest.mark.parametrize("names, message", [
    ({}, "cannot tell the split layout: no scene folder"),
    ({"README.md": "file", "models": "dir"}, "cannot tell the split layout: no scene folder"),
    ({"000001": "dir", "shard-000000.tar": "file"}, r"several layouts \(scenewise, webdataset\)"),
    ({"000001_000000.camera.json": "file", "000002": "dir"}, r"several layouts \(scenewise, imagewise\)"),
])
def test_undecidable_layouts_name_the_folder(tmp_path: Path, names: dict[str, str], message: str) -> None:
    split = _make(tmp_path / "split", names) if names else tmp_path / "split"
    split.mkdir(exist_ok=True)
    with pytest.raises(BopFormatError, match=message) as info:
        open_split_store(split)
    assert str(info.value).startswith(f"{split}: ")


def test_detection_edge_cases(tmp_path: Path) -> None:
    with pytest.raises(BopFormatError, match=f"{tmp_path / 'absent'}: split folder not found"):
        open_split_store(tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    store = open_split_store(tmp_path / "empty", default_layout="scenewise")  # an empty split reads as empty
    assert store.layout == "scenewise" and store.scene_ids() == []
    _make(tmp_path / "multi", {"000001_000000.camera_photoneo.json": "file"})
    assert detect_layout(tmp_path / "multi") == "imagewise"


def _error(call: Callable[[], Any]) -> str:
    with pytest.raises(BopFormatError) as info:
        call()
    return str(info.value)


@pytest.mark.parametrize("layout", ["scenewise", "imagewise", "webdataset"])
def test_absent_files_are_named(layouts: dict[str, Path], layout: str) -> None:
    store = open_split_store(layouts[layout])
    where = {"scenewise": f"{layouts[layout]}/000001/", "imagewise": f"{layouts[layout]}/",
             "webdataset": f"{layouts[layout]}/shard-00000"}[layout]
    message = _error(lambda: store.find_image(1, 3, "depth_xyz", (".png", ".tif")))
    assert message.startswith(where) and message.endswith("{.png,.tif}: image file not found"), message
    assert "000003" in message
    message = _error(lambda: store.find_image(1, 99, "rgb", (".png",)))
    assert message.startswith(where) and "000099" in message and message.endswith("image file not found")
    message = _error(lambda: store.scene_json(1, "scene_gt_xyz"))
    assert message.startswith(where) and "gt_xyz" in message and message.endswith("JSON file not found"), message
    message = _error(lambda: store.mask(1, 0, 7, "mask_visib"))
    expected = "image file not found" if layout == "scenewise" else "no mask for GT instance 7 (key '7')"
    assert message.startswith(where) and expected in message and "000000" in message, message
    message = _error(lambda: store.mask(2, 10, 0, "mask_visib"))  # the image without GT
    assert ("image file not found" if layout == "scenewise" else "no mask for GT instance 0") in message


def test_json_source_names_what_the_errors_name(layouts: dict[str, Path]) -> None:
    sources = {layout: open_split_store(path).json_source(2, "scene_gt_info") for layout, path in layouts.items()}
    assert sources["scenewise"] == str(layouts["scenewise"] / "000002" / "scene_gt_info.json")
    assert sources["imagewise"] == f"{layouts['imagewise']}/000002_*.gt_info.json"
    # Scene 2 spans both shards (3 images per shard); scene 1 lies in the first.
    assert sources["webdataset"] == f"{layouts['webdataset']}/shard-*.tar:000002_*.gt_info.json"
    web = open_split_store(layouts["webdataset"])
    assert web.json_source(1, "scene_gt") == f"{layouts['webdataset']}/shard-000000.tar:000001_*.gt.json"


# ------------------------------------------------------------------------------------ bad input


def _tar(path: Path, members: dict[str, bytes], terminate: bool = True) -> None:
    with tarfile.open(path, "w", format=tarfile.PAX_FORMAT) as tar:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    if not terminate:  # as the toolkit's last shard: the last member's data block, no end-of-archive blocks
        with tarfile.open(path) as tar:
            last = tar.getmembers()[-1]
        path.write_bytes(path.read_bytes()[: -(-(last.offset_data + last.size) // 512) * 512])


def _camera() -> bytes:
    return json.dumps({"cam_K": [1.0, 0, 2, 0, 1, 2, 0, 0, 1], "depth_scale": 1.0}).encode()


RLE = {"counts": [2, 3, 1], "size": [2, 3]}
BAD_INPUTS: list[tuple[str, dict[str, bytes], Callable[[SplitStore], Any], str]] = [
    ("json syntax", {"000001_000000.camera.json": b'{"cam_K": [1,'},
     lambda s: s.scene_json(1, "scene_camera"), r"000001_000000\.camera\.json:1:14: not valid JSON"),
    ("json not utf-8", {"000001_000000.camera.json": b'{"a": "\xff"}'},
     lambda s: s.scene_json(1, "scene_camera"), r"000001_000000\.camera\.json: byte 7 is not UTF-8"),
    ("rle sum", {"000001_000000.camera.json": _camera(), "000001_000000.mask.json": b'{"0": {"counts": [2, 3], '
                                                                                      b'"size": [2, 3]}}'},
     lambda s: s.mask(1, 0, 0, "mask"), r"000001_000000\.mask\.json: key '0/counts' sums to 5 pixels; expected H\*W"),
    ("rle size", {"000001_000000.camera.json": _camera(), "000001_000000.mask.json": b'{"0": {"counts": [6], '
                                                                                      b'"size": [6]}}'},
     lambda s: s.mask(1, 0, 0, "mask"), r"key '0/size' must be \[H, W\]"),
    ("rle not an object", {"000001_000000.camera.json": _camera(), "000001_000000.mask.json": b'{"0": [1, 2]}'},
     lambda s: s.mask(1, 0, 0, "mask"), r"key '0' is not an RLE mask; expected \{\"counts\""),
    ("mask file a list", {"000001_000000.camera.json": _camera(), "000001_000000.mask.json": b"[]"},
     lambda s: s.mask(1, 0, 0, "mask"), r"000001_000000\.mask\.json: expected an object keyed by GT instance index"),
    ("image bytes", {"000001_000000.camera.json": _camera(), "000001_000000.rgb.png": b"\x89PNG not really"},
     lambda s: s.read_image(s.find_image(1, 0, "rgb", (".png",))), r"000001_000000\.rgb\.png: cannot read image"),
    ("depth channels", {"000001_000000.camera.json": _camera()},
     lambda s: s.read_depth(s.find_image(1, 0, "rgb", (".png",)), 1.0), r"depth image must be single-channel"),
]


@pytest.mark.parametrize("layout", ["imagewise", "webdataset"])
@pytest.mark.parametrize("case", BAD_INPUTS, ids=[c[0] for c in BAD_INPUTS])
def test_bad_input_names_file_and_key(tmp_path: Path, layout: str,
                                      case: tuple[str, dict[str, bytes], Callable[[SplitStore], Any], str]) -> None:
    _, files, call, pattern = case
    if case[0] == "depth channels":  # an RGB image read as depth
        buffer = io.BytesIO()
        import imageio.v2 as imageio

        imageio.imwrite(buffer, np.zeros((2, 3, 3), np.uint8), format="png")
        files = {**files, "000001_000000.rgb.png": buffer.getvalue()}
    split = tmp_path / "split"
    split.mkdir()
    if layout == "imagewise":
        for name, data in files.items():
            (split / name).write_bytes(data)
        prefix = f"{split}/"
    else:
        _tar(split / "shard-000000.tar", files)
        prefix = f"{split / 'shard-000000.tar'}:"
    message = _error(lambda: call(open_split_store(split)))
    assert message.startswith(prefix), message
    assert __import__("re").search(pattern, message), message


def test_broken_shards_are_named(tmp_path: Path) -> None:
    split = tmp_path / "web"
    split.mkdir()
    _tar(split / "shard-000000.tar", {"000001_000000.camera.json": _camera(), "000001_000000.rgb.png": b"x" * 3000})
    (split / "shard-000001.tar").write_bytes(b"not a tar at all" * 40)
    assert _error(lambda: open_split_store(split).scene_ids()).startswith(f"{split / 'shard-000001.tar'}: cannot read "
                                                                            "the tar shard")
    (split / "shard-000001.tar").unlink()
    store = open_split_store(split)
    ref = store.find_image(1, 0, "rgb", (".png",))
    (split / "shard-000000.tar").write_bytes((split / "shard-000000.tar").read_bytes()[:ref.offset + 100])
    assert _error(lambda: store.read_image(ref)) == (f"{ref.where}: truncated shard (member of 3000 bytes, "
                                                       "100 left)")
    _tar(split / "shard-000000.tar", {"000001_000000.camera.json": _camera()})
    _tar(split / "shard-000001.tar", {"000001_000000.camera.json": _camera()})
    message = _error(lambda: open_split_store(split).scene_ids())
    assert message.startswith(f"{split / 'shard-000001.tar'}:000001_000000.camera.json: member also in"), message


def test_unterminated_shards_and_unknown_members_read(tmp_path: Path) -> None:
    split = tmp_path / "web"
    split.mkdir()
    _tar(split / "shard-000000.tar", {"000003_000007.camera.json": _camera(), "README": b"hello",
                                      "000003_000007.gt.json": b"[]"}, terminate=False)
    (split / "key_to_shard.json").write_text('{"000003_000007": 0}')
    store = open_split_store(split)
    assert store.scene_ids() == [3] and store.image_ids(3) == [7] and store.scene_json(3, "scene_gt") == {7: []}


# ------------------------------------------------------------------------------------ the toolkit's own shards


def test_the_toolkits_webdataset_reads_like_its_scenewise_source(tmp_path: Path) -> None:
    """Shards the BOP toolkit wrote (PAX headers with float mtimes, an unterminated last shard, keys in
    set order) against the scene-wise split they were converted from."""
    oracle_script().make_scenewise_split(tmp_path / "train_pbr", "pbr")
    expected = json.loads((ORACLE / "expected.json").read_text())
    digests = {p.relative_to(tmp_path / "train_pbr").as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
               for p in sorted((tmp_path / "train_pbr").rglob("*")) if p.is_file()}
    assert digests == expected["inputs"]["pbr"], "the generator no longer writes the oracle's inputs: rerun the oracle"
    toolkit = open_split_store(ORACLE / "toolkit_webdataset")
    assert toolkit.layout == "webdataset"
    ours, theirs = _snapshot(open_split_store(tmp_path / "train_pbr")), _snapshot(toolkit)
    assert theirs.keys() == ours.keys()
    for scene in ours:
        if scene == "scene_ids":
            assert theirs[scene] == ours[scene] == [1, 2]
            continue
        # The toolkit packs no gray.tif (it looks for gray.tiff only): that folder is missing there.
        def no_gray(snapshot: dict[str, Any]) -> dict[str, Any]:
            return {k: v for k, v in snapshot.items() if "gray" not in k.split()[:2]}

        assert no_gray(ours[scene]) == no_gray(theirs[scene])
        assert ours[scene]["has_folder gray"] and not theirs[scene]["has_folder gray"]


# ------------------------------------------------------------------------------------ RLE, digests, pickling


MASKS = {
    "empty": np.zeros((4, 5), bool),
    "full": np.ones((4, 5), bool),
    "first pixel": np.eye(4, 5, dtype=bool),
    "last pixel": np.eye(4, 5, dtype=bool)[::-1, ::-1],
    "checker": (np.add.outer(np.arange(4), np.arange(5)) % 2).astype(bool),
    "column": np.pad(np.ones((4, 1), bool), ((0, 0), (2, 2))),
    "no pixel": np.zeros((0, 3), bool),
}


@pytest.mark.parametrize("name", list(MASKS))
def test_rle_round_trip_and_coco_agreement(name: str) -> None:
    mask = MASKS[name]
    rle = mask_to_rle(mask.astype(np.uint8) * 255)  # masks come as 0/255 PNGs
    assert rle["size"] == list(mask.shape) and all(isinstance(c, int) for c in rle["counts"])
    decoded = rle_to_mask(json.loads(json.dumps(rle)), "<rle>", "0")
    assert decoded.dtype == np.bool_ and decoded.shape == mask.shape and np.array_equal(decoded, mask)
    assert decoded.flags.c_contiguous
    if mask.size:
        coco = mask_utils.frPyObjects(cast(Any, rle), mask.shape[0], mask.shape[1])  # it reads uncompressed RLE
        assert np.array_equal(mask_utils.decode(coco).astype(bool), mask)
        compressed = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
        counts = compressed["counts"]
        text = {"counts": counts.decode() if isinstance(counts, bytes) else counts, "size": compressed["size"]}
        assert np.array_equal(rle_to_mask(text, "<rle>", "0"), mask)


def test_rle_of_a_first_pixel_mask_starts_with_zero() -> None:
    assert mask_to_rle(MASKS["first pixel"])["counts"][:2] == [0, 1]
    assert mask_to_rle(MASKS["empty"]) == {"counts": [20], "size": [4, 5]}
    assert mask_to_rle(MASKS["full"]) == {"counts": [0, 20], "size": [4, 5]}


def test_scene_digests(layouts: dict[str, Path]) -> None:
    parts = ("scene_gt", "scene_gt_info", "scene_camera", "depth", "mask_visib", "scene_gt_coco", "depth_xyz")
    digests = {}
    for layout, path in layouts.items():
        h = hashlib.sha256()
        open_split_store(path).digest_scene(h, 1, parts)
        digests[layout] = h.hexdigest()
    assert digests["imagewise"] == digests["webdataset"] != digests["scenewise"]
    # Scene-wise JSON stems feed what the BOP19 cache key always fed: name, NUL, content (or <absent>).
    h, scene = hashlib.sha256(), layouts["scenewise"] / "000001"
    for name in ("scene_gt.json", "scene_gt_info.json", "scene_camera.json"):
        h.update(name.encode() + b"\0" + (scene / name).read_bytes())
    expected = h.copy()
    open_split_store(layouts["scenewise"]).digest_scene(h2 := hashlib.sha256(), 1, parts[:3])
    assert h2.hexdigest() == expected.hexdigest()
    # Content, not mtime: touching a file keeps the digest, changing a byte changes it.
    web = layouts["webdataset"]

    def digest(store: SplitStore) -> str:
        h = hashlib.sha256()
        store.digest_scene(h, 1, parts)
        return h.hexdigest()

    before = digest(open_split_store(web))
    (web / "shard-000000.tar").touch()
    assert digest(open_split_store(web)) == before


def test_stores_pickle_without_their_caches(layouts: dict[str, Path]) -> None:
    for path in layouts.values():
        store = open_split_store(path)
        before = store.scene_json(1, "scene_gt")
        ref = store.find_image(2, 2, "rgb", (".png", ".jpg"))
        copy = pickle.loads(pickle.dumps(store))
        assert copy.scene_json(1, "scene_gt") == before
        assert np.array_equal(copy.read_image(ref), store.read_image(ref))
