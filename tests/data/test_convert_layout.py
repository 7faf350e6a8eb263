"""The layout converters against the BOP toolkit's own converters, and their atomic, repeatable output.

``tests/fixtures/layout_oracle/expected.json`` holds the digests of what the toolkit's
``convert_scenewise_to_imagewise.py`` and ``convert_imagewise_to_webdataset.py`` wrote for two generated
splits (``scripts/oracle/run_bop_toolkit_convert.py``); the tests regenerate the splits, convert them
with ours and compare, difference by difference.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import sys
import tarfile
from collections import Counter
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from hipose_bop.cli import main
from hipose_bop.cli.convert import TARGETS
from hipose_bop.data import convert_layout
from hipose_bop.data.convert_layout import (
    CONVERSIONS,
    DEFAULT_OUTPUT_SUFFIX,
    convert_imagewise_to_webdataset,
    convert_scenewise_to_imagewise,
    convert_split,
    default_output_dir,
    toolkit_json_text,
)
from hipose_bop.data.io import BopFormatError
from hipose_bop.data.stores import detect_layout, open_split_store

REPO = Path(__file__).resolve().parents[2]
EXPECTED = json.loads((REPO / "tests" / "fixtures" / "layout_oracle" / "expected.json").read_text())


def oracle_script() -> ModuleType:
    name = "run_bop_toolkit_convert"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / "oracle" / f"{name}.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def _digests(folder: Path) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The oracle's two scene-wise splits, regenerated, with our imagewise conversion of each."""
    root = tmp_path_factory.mktemp("oracle_inputs")
    out = {}
    for variant in EXPECTED["inputs"]:
        split = root / variant / "split"
        oracle_script().make_scenewise_split(split, variant)
        assert _digests(split) == EXPECTED["inputs"][variant], (
            f"{variant}: the generator no longer writes the oracle's inputs (imageio/pillow changed?); rerun "
            "scripts/oracle/run_bop_toolkit_convert.py")
        convert_scenewise_to_imagewise(split, root / variant / "split_imwise", progress=False)
        out[variant] = split
    return out


def _first_pixel_masks(name: str) -> bool:
    # Scene 1 image 0 instance 0 of the mixed split covers the top-left pixel (see make_scenewise_split).
    return name in ("000001_000000.mask.json", "000001_000000.mask_visib.json")


@pytest.mark.parametrize("variant", ["mixed", "pbr"])
def test_imagewise_matches_the_toolkit_byte_for_byte(generated: dict[str, Path], variant: str) -> None:
    ours_dir = generated[variant].parent / "split_imwise"
    ours, theirs = _digests(ours_dir), EXPECTED["imagewise"][variant]
    assert sorted(ours) == sorted(theirs)  # same file names: KEY.camera.json ... KEY.gray.tif, KEY.rgb.png|jpg
    differing = sorted(name for name in theirs if ours[name] != theirs[name])
    assert differing == sorted(n for n in theirs if _first_pixel_masks(n) and variant == "mixed")
    for name in differing:  # the only difference: COCO's leading 0 run, which the toolkit drops
        ours_rle = json.loads((ours_dir / name).read_text())
        assert ours_rle["0"]["counts"][0] == 0 and ours_rle["0"]["counts"][1] > 0
        text = (ours_dir / name).read_text().replace('{"counts": [0, ', '{"counts": [', 1)
        assert hashlib.sha256(text.encode()).hexdigest() == theirs[name]


def test_the_toolkits_readers_read_our_outputs_like_the_scenewise_source() -> None:
    """Recorded by the oracle: the toolkit's bop_imagewise / bop_webdataset readers on our outputs give the
    rgb, depth, masks, GT and GT info its bop_scenewise reader gives on the source; on its own imagewise
    output, the mask covering the top-left pixel decodes inverted (its RLE lacks the leading 0 run)."""
    reads = EXPECTED["toolkit_reads"]
    assert {name: r["mismatches"] for name, r in reads.items() if name.startswith("ours")} == {
        "ours imagewise mixed": [], "ours imagewise pbr": [], "ours webdataset mixed maxcount3": [],
        "ours webdataset pbr maxcount3": []}
    assert reads["toolkit imagewise mixed"]["mismatches"] == ["000001_000000 mask[0]", "000001_000000 mask_visib[0]"]
    assert all(r["images"] == 4 for r in reads.values())


def _our_members(folder: Path) -> dict[str, dict[str, Any]]:
    rows = {}
    for shard in sorted(folder.glob("shard-*.tar")):
        with tarfile.open(shard) as tar:
            for m in tar.getmembers():
                handle = tar.extractfile(m)
                assert handle is not None
                digest = hashlib.sha256(handle.read()).hexdigest()
                rows[m.name] = {"shard": shard.name, "size": m.size, "sha256": digest, "mode": m.mode, "uid": m.uid,
                                "gid": m.gid, "uname": m.uname, "gname": m.gname}
    return rows


@pytest.mark.parametrize("run", ["pbr_maxcount1000", "pbr_maxcount3"])
def test_webdataset_matches_the_toolkit(generated: dict[str, Path], tmp_path: Path, run: str) -> None:
    record = EXPECTED["webdataset"][run]
    web = tmp_path / "split_web"
    result = convert_imagewise_to_webdataset(generated[record["variant"]].parent / "split_imwise", web,
                                             record["maxcount"], progress=False)
    assert sorted(p.name for p in web.iterdir()) == record["files"]  # key_to_shard.json, shard-000000.tar ...
    assert result.shards == len(record["shards"]) and result.images == 4
    ours = _our_members(web)
    theirs = {m["name"]: m for shard in record["shards"].values() for m in shard["members"]}
    for name, member in theirs.items():
        for field in ("size", "sha256", "mode", "uid", "gid", "uname", "gname"):
            assert ours[name][field] == member[field], (name, field)
    # What the toolkit leaves out: gray.tif (its converter packs gray.tiff only).
    assert sorted(set(ours) - set(theirs)) == sorted(f"{k}.gray.tif" for k in record["key_to_shard"])
    # Shard sizes agree; which keys go where depends on the toolkit's set order, ours on sorted keys.
    assert Counter(record["key_to_shard"].values()) == Counter(json.loads((web / "key_to_shard.json").read_text())
                                                                .values())
    assert [s["keys"] for s in record["shards"].values()] == [
        len({m.split(".")[0] for m, row in ours.items() if row["shard"] == s}) for s in record["shards"]]
    # Within a key, members in name order (webdataset.TarWriter sorts the sample's fields).
    for shard in record["shards"].values():
        names = [m["name"] for m in shard["members"]]
        for key in {n.split(".")[0] for n in names}:
            assert [n for n in names if n.startswith(key)] == sorted(n for n in names if n.startswith(key))
    text = (web / "key_to_shard.json").read_text()
    assert "\n" not in text and record["key_to_shard_is_one_line"]
    if record["maxcount"] >= 4:
        assert json.loads(text) == record["key_to_shard"]
    # Ours close every shard (the toolkit's last one lacks the end-of-archive blocks); PAX headers none.
    assert any(not s["ends_with_two_zero_blocks"] for s in record["shards"].values())
    for shard in web.glob("*.tar"):
        assert shard.read_bytes().endswith(b"\0" * 1024) and shard.stat().st_size % 10240 == 0


def test_a_mixed_png_jpeg_split_converts_where_the_toolkit_fails(generated: dict[str, Path], tmp_path: Path) -> None:
    record = EXPECTED["webdataset"]["mixed_maxcount1000"]
    assert record["returncode"] != 0 and "FileNotFoundError" in record["error"] and ".rgb." in record["error"]
    web = tmp_path / "web"
    convert_imagewise_to_webdataset(generated["mixed"].parent / "split_imwise", web, progress=False)
    store = open_split_store(web)
    assert store.find_image(1, 0, "rgb", (".png", ".jpg")).where.endswith("000001_000000.rgb.png")
    assert store.find_image(2, 2, "rgb", (".png", ".jpg")).where.endswith("000002_000002.rgb.jpg")


def test_our_shards_read_with_the_webdataset_library(generated: dict[str, Path], tmp_path: Path) -> None:
    wds = pytest.importorskip("webdataset")
    web = tmp_path / "web"
    convert_imagewise_to_webdataset(generated["pbr"].parent / "split_imwise", web, 3, progress=False)
    samples = list(wds.WebDataset(sorted(str(p) for p in web.glob("*.tar")), shardshuffle=False))
    imwise = generated["pbr"].parent / "split_imwise"
    assert sorted(s["__key__"] for s in samples) == sorted({p.name.split(".")[0] for p in imwise.iterdir()})
    for sample in samples:
        for field, data in sample.items():
            if not field.startswith("__"):
                assert data == (imwise / f"{sample['__key__']}.{field}").read_bytes()


# ------------------------------------------------------------------------------------ repeatable and atomic


def _tree(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("to", ["imagewise", "webdataset"])
def test_converting_twice_gives_the_same_bytes_and_no_leftovers(generated: dict[str, Path], tmp_path: Path,
                                                                to: str) -> None:
    dst = tmp_path / "out" / f"split_{to}"
    first = convert_split(generated["mixed"], dst, to, max_images_per_shard=3, progress=False)
    before = _tree(dst)
    second = convert_split(generated["mixed"], dst, to, max_images_per_shard=3, progress=False)
    assert first == second and _tree(dst) == before
    assert sorted(p.name for p in dst.parent.iterdir()) == [dst.name]  # no stage, aside or temporary folder
    assert detect_layout(dst) == to


class _Interrupt(KeyboardInterrupt):
    pass


def _interrupt_after(n: int) -> Any:
    calls = {"n": 0}

    def hook(*args: Any, **kwargs: Any) -> None:
        calls["n"] += 1
        if calls["n"] > n:
            raise _Interrupt()

    return hook


# (target, what to break, after how many calls)
INTERRUPTIONS = [
    ("imagewise", "copyfile", 3),
    ("imagewise", "mask_to_rle", 5),
    ("webdataset", "addfile", 10),
    ("webdataset", "copyfile", 2),  # scene-wise -> webdataset, broken in its imagewise step
]


@pytest.mark.parametrize("existing", [False, True])
@pytest.mark.parametrize("to, target, after", INTERRUPTIONS)
def test_an_interrupted_conversion_leaves_nothing_half_written(generated: dict[str, Path], tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch, to: str, target: str,
                                                              after: int, existing: bool) -> None:
    dst = tmp_path / "out" / "converted"
    dst.parent.mkdir()
    if existing:
        dst.mkdir()
        (dst / "old.txt").write_text("the previous conversion")
    hook = _interrupt_after(after)
    if target == "copyfile":
        real_copy = convert_layout.shutil.copyfile
        monkeypatch.setattr(convert_layout.shutil, "copyfile", lambda *a, **k: (hook(), real_copy(*a, **k))[1])
    elif target == "mask_to_rle":
        real_rle = convert_layout.mask_to_rle
        monkeypatch.setattr(convert_layout, "mask_to_rle", lambda m: (hook(), real_rle(m))[1])
    else:
        real_add = tarfile.TarFile.addfile
        monkeypatch.setattr(tarfile.TarFile, "addfile", lambda self, *a, **k: (hook(), real_add(self, *a, **k))[1])
    with pytest.raises(_Interrupt):
        convert_split(generated["mixed"], dst, to, progress=False)
    assert sorted(p.name for p in dst.parent.iterdir()) == (["converted"] if existing else [])
    if existing:
        assert _tree(dst) == {"old.txt": b"the previous conversion"}


# ------------------------------------------------------------------------------------ dispatch and options


def _split_copy(generated: dict[str, Path], tmp_path: Path) -> Path:
    src = tmp_path / "ds" / "test"
    oracle_script().make_scenewise_split(src, "pbr")
    return src


@pytest.mark.parametrize("source, to, error", [
    ("scenewise", "imagewise", None),
    ("scenewise", "webdataset", None),
    ("imagewise", "webdataset", None),
    ("imagewise", "imagewise", "cannot convert a imagewise split to imagewise (supported: scenewise -> imagewise"),
    ("webdataset", "imagewise", "cannot convert a webdataset split to imagewise"),
    ("scenewise", "coco", "target layout must be one of imagewise, webdataset; got 'coco'"),
])
def test_convert_split_dispatch(generated: dict[str, Path], tmp_path: Path, source: str, to: str,
                                error: str | None) -> None:
    src = {"scenewise": generated["pbr"], "imagewise": generated["pbr"].parent / "split_imwise"}.get(source)
    if src is None:
        src = tmp_path / "web"
        convert_imagewise_to_webdataset(generated["pbr"].parent / "split_imwise", src, progress=False)
    dst = tmp_path / "dst"
    if error is None:
        result = convert_split(src, dst, to, progress=False)
        assert result.layout == to == detect_layout(dst) and result.images == 4
        assert open_split_store(dst).scene_json(2, "scene_gt") == open_split_store(src).scene_json(2, "scene_gt")
    else:
        with pytest.raises(ValueError, match=error.replace("(", r"\(")):
            convert_split(src, dst, to, progress=False)
        assert not dst.exists()


def test_output_must_lie_outside_the_source(generated: dict[str, Path]) -> None:
    src = generated["pbr"]
    for dst in (src, src / "imwise", src.parent):
        with pytest.raises(ValueError, match="must lie outside the source split"):
            convert_split(src, dst, "imagewise", progress=False)
    assert _digests(src) == EXPECTED["inputs"]["pbr"]


@pytest.mark.parametrize("split, to, expected", [
    ("train_pbr", "imagewise", "train_pbr_imwise"),
    ("train_pbr", "webdataset", "train_pbr_web"),
    ("train_pbr_imwise", "webdataset", "train_pbr_web"),
    ("test", "webdataset", "test_web"),
])
def test_default_output_dirs_follow_the_toolkit(split: str, to: str, expected: str) -> None:
    assert default_output_dir(Path("/d/ycbv") / split, to) == Path("/d/ycbv") / expected


def test_the_cli_offers_the_converters_targets() -> None:
    assert set(TARGETS) == {target for _, target in CONVERSIONS} == set(DEFAULT_OUTPUT_SUFFIX)


def test_shuffle_and_shard_size_limits(generated: dict[str, Path], tmp_path: Path) -> None:
    imwise = generated["pbr"].parent / "split_imwise"
    convert_imagewise_to_webdataset(imwise, tmp_path / "a", 2, shuffle=True, seed=0, progress=False)
    keys = sorted({p.name.split(".")[0] for p in imwise.iterdir()})
    np.random.RandomState(0).shuffle(keys)
    with tarfile.open(tmp_path / "a" / "shard-000000.tar") as tar:
        first = list(dict.fromkeys(n.split(".")[0] for n in tar.getnames()))
    assert first == keys[:2]
    result = convert_imagewise_to_webdataset(imwise, tmp_path / "b", 1000, max_shard_bytes=1, progress=False)
    assert result.shards == 4  # a new shard once the current one holds max_shard_bytes of member data
    assert sorted(json.loads((tmp_path / "b" / "key_to_shard.json").read_text()).values()) == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="max_images_per_shard must be a positive integer"):
        convert_imagewise_to_webdataset(imwise, tmp_path / "c", 0, progress=False)


def test_scene_ids_and_missing_scenes(generated: dict[str, Path], tmp_path: Path) -> None:
    result = convert_scenewise_to_imagewise(generated["pbr"], tmp_path / "one", scene_ids=[2], progress=False)
    assert result.images == 2 and open_split_store(tmp_path / "one").scene_ids() == [2]
    with pytest.raises(BopFormatError, match=r"no scene folder for scene id\(s\) \[7\]; it has \[1, 2\]"):
        convert_scenewise_to_imagewise(generated["pbr"], tmp_path / "two", scene_ids=[7], progress=False)
    result = convert_split(generated["pbr"], tmp_path / "web", "webdataset", scene_ids=[1], progress=False)
    assert result.images == 2 and open_split_store(tmp_path / "web").scene_ids() == [1]
    with pytest.raises(ValueError, match="scene ids select scenes of a scene-wise split; this split is imagewise"):
        convert_split(tmp_path / "one", tmp_path / "web2", "webdataset", scene_ids=[2], progress=False)


# ------------------------------------------------------------------------------------ JSON and bad input


@pytest.mark.parametrize("content, text", [
    ({}, "{\n}"),
    ([], "[\n]"),
    ({"b": [1, 0.0], "a": {"z": 1, "y": None}}, '{\n  "a": {"y": null, "z": 1},\n  "b": [1, 0.0]\n}'),
    ({10: 1, 2: 2}, '{\n  "2": 2,\n  "10": 1\n}'),  # int keys in numeric order
    ([{"b": 1, "a": 2}, 3], '[\n  {"a": 2, "b": 1},\n  3\n]'),
    (5, "5"),
])
def test_toolkit_json_text(content: Any, text: str) -> None:
    assert toolkit_json_text(content, "<f>") == text


def test_toolkit_json_text_refuses_non_finite_numbers() -> None:
    with pytest.raises(BopFormatError, match=r"^<f>: key 3/cam_K\[1\]: non-finite number nan"):
        toolkit_json_text({"cam_K": [1.0, float("nan")]}, "<f>", "3")
    with pytest.raises(BopFormatError, match=r"^<f>: key 1: non-finite number inf"):
        toolkit_json_text([1.0, float("inf")], "<f>")


@pytest.mark.parametrize("file, content, message", [
    ("scene_camera.json", {"0": {"cam_K": [1, 2, 3], "depth_scale": 1}}, "key '0/cam_K' must be 9 numbers"),
    ("scene_camera.json", {"0": [1, 2]}, "key '0' must be a camera record"),
    ("scene_camera.json", {"0": {"cam_K": [1] * 9, "cam_model": {"projection_params": []}}},
     "image 0 has both 'cam_K' and 'cam_model'"),
    ("scene_camera.json", {"x": {"cam_K": [1] * 9}}, "key 'x' is not an image id"),
    ("scene_camera.json", [1, 2], "expected an object keyed by image id"),
    ("scene_gt.json", {"0": {"obj_id": 1}}, "key '0' must be a list of GT records"),
    ("scene_gt.json", {"0": [{"obj_id": 1, "cam_t_m2c": [1, 2]}]}, "key '0/0/cam_t_m2c' must be 3 numbers"),
    ("scene_gt_info.json", {"0": [{"visib_fract": float("nan")}]}, "key 0/0/visib_fract: non-finite number nan"),
])
def test_bad_scene_files_name_file_and_key(tmp_path: Path, file: str, content: Any, message: str) -> None:
    src = tmp_path / "split"
    oracle_script().make_scenewise_split(src, "pbr")
    path = src / "000001" / file
    path.write_text(json.dumps(content))
    with pytest.raises(BopFormatError) as info:
        convert_scenewise_to_imagewise(src, tmp_path / "out", progress=False)
    assert str(info.value).startswith(str(path)) and message in str(info.value), str(info.value)
    assert not (tmp_path / "out").exists()


def test_what_the_toolkit_cannot_convert_converts(tmp_path: Path) -> None:
    """An image without GT (the toolkit's np.stack of no mask fails), a second sensor stream, a scene
    without scene_gt_info.json and a COCO GT file (not per image: left out)."""
    src = tmp_path / "split"
    oracle_script().make_scenewise_split(src, "mixed", multisensor=True, empty_image=True)
    (src / "000001" / "scene_gt_info.json").unlink()
    (src / "000001" / "scene_gt_coco.json").write_text('{"images": [], "annotations": []}')
    convert_scenewise_to_imagewise(src, tmp_path / "out", progress=False)
    out = tmp_path / "out"
    assert (out / "000002_000010.mask_visib.json").read_text() == "{\n}"
    assert (out / "000002_000010.gt.json").read_text() == "[\n]"
    copied = (out / "000001_000003.rgb_photoneo.png").read_bytes()
    assert copied == (src / "000001" / "rgb_photoneo" / "000003.png").read_bytes()
    assert json.loads((out / "000001_000003.camera_photoneo.json").read_text())["depth_scale"] == 0.05
    assert (out / "000002_000002.mask_visib_photoneo.json").is_file()
    assert not list(out.glob("000001_*.gt_info.json")) and not list(out.glob("*coco*"))
    store = open_split_store(out)
    assert not store.has_json(1, "scene_gt_info") and store.has_json(2, "scene_gt_info")
    assert not store.has_json(1, "scene_gt_coco")


# ------------------------------------------------------------------------------------ the command


def test_convert_dataset_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "root"
    oracle_script().make_scenewise_split(root / "ds" / "train_pbr", "pbr")
    common = ["--datasets-root", str(root), "--dataset", "ds", "--quiet"]
    assert main(["convert-dataset", *common, "--split", "train_pbr", "--to", "imagewise"]) == 0
    assert "imagewise split written to" in capsys.readouterr().out
    assert detect_layout(root / "ds" / "train_pbr_imwise") == "imagewise"
    assert main(["convert-dataset", *common, "--split", "train_pbr_imwise", "--to", "webdataset",
                 "--maxcount", "3"]) == 0
    assert "2 shard(s)" in capsys.readouterr().out
    assert sorted(p.name for p in (root / "ds" / "train_pbr_web").iterdir()) == [
        "key_to_shard.json", "shard-000000.tar", "shard-000001.tar"]
    out = tmp_path / "elsewhere" / "web"
    assert main(["convert-dataset", *common, "--split", "train_pbr", "--to", "webdataset", "--out", str(out)]) == 0
    assert detect_layout(out) == "webdataset"
    capsys.readouterr()
    assert main(["convert-dataset", *common, "--split", "val", "--to", "imagewise"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"hipose-bop convert-dataset: error: {root / 'ds' / 'val'}: split folder not found"
