"""The dataset registry against the BOP toolkit's own ``dataset_params.py`` (and the VSD deltas and
BOP'24 caps of its evaluation scripts), dumped by ``scripts/oracle/dump_bop_toolkit_dataset_params.py``
into ``tests/fixtures/dataset_params/`` (see its PROVENANCE.md)."""

from __future__ import annotations

import ast
import gzip
import json
import posixpath
from functools import cache
from pathlib import Path
from typing import Any

import pytest

from hipose_bop.dataset_registry import REGISTRY, DatasetEntry, parse_split_folder

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "dataset_params" / "toolkit_dataset_params.json.gz"


@cache
def toolkit() -> dict[str, Any]:
    return json.loads(gzip.decompress(FIXTURE.read_bytes()))


def _splits(name: str) -> list[tuple[str, str | None, dict[str, Any]]]:
    out = []
    for key, rec in toolkit()["datasets"][name]["splits"].items():
        split, st = key.split("/")
        out.append((split, None if st == "None" else st, rec))
    return out


def test_the_registry_knows_every_toolkit_dataset() -> None:
    assert set(REGISTRY) == set(toolkit()["datasets"])


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_object_ids_symmetries_and_folders(name: str) -> None:
    entry, models = REGISTRY[name], toolkit()["datasets"][name]["models"]
    assert list(entry.obj_ids) == models["None"]["obj_ids"]
    assert list(entry.symmetric_obj_ids) == models["None"]["symmetric_obj_ids"]
    assert models["eval"]["model_tpath"].split("/")[0] == entry.dataset_folder
    cad = models["cad"]["model_tpath"].split("/")[1]
    assert (entry.full_model_type == "cad") == (cad == "models_cad" and name == "tless")


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_camera_file(name: str) -> None:
    entry, camera = REGISTRY[name], toolkit()["datasets"][name]["camera"]
    if "error" in camera:
        assert entry.camera_filename() is None, camera["error"]
    else:
        folder, filename = camera["cam_params_path"].split("/")
        assert (folder, filename) == (entry.dataset_folder, entry.camera_filename())


def _classic_expectations(entry: DatasetEntry, split: str, st: str | None, rec: dict[str, Any]) -> None:
    assert tuple(rec["im_size"]) == entry.classic_im_size(split, st)
    scene = (rec["scene_ids"] or [0])[0]
    files = rec["per_scene"][str(scene)]["files"] if rec.get("scene_ids") else None
    folder = posixpath.basename(rec["split_path"])
    if files is None:
        return
    assert files["scene_gt_tpath"] == f"{entry.dataset_folder}/{folder}/{{scene_id:06d}}/scene_gt.json"
    rgb_dir, rgb_file = files["rgb_tpath"].split("/")[-2:]
    assert (rgb_dir, rgb_file[len("{im_id:06d}"):]) == ("rgb", entry.image_ext("rgb", st))
    depth_ext = files["depth_tpath"].rsplit(".", 1)[1]
    assert "." + depth_ext == entry.image_ext("depth", st)
    if "gray" in entry.modalities:
        gray = rec["image_tpaths"]
        assert "gray_tpath" in gray


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_splits_scenes_sizes_streams_and_files(name: str) -> None:
    entry = REGISTRY[name]
    checked = 0
    for split, st, rec in _splits(name):
        if "error" in rec:
            if "TypeError" in rec["error"]:
                # xyzibd/itoddmv PBR: the toolkit means "classical BOP format without sensor names" and then
                # indexes a bool (dataset_params.py); we read them as the classic layout it describes.
                assert st == "pbr" and not entry.uses_sensors(st)
                continue
            with pytest.raises(KeyError):  # a split or split type the dataset does not have
                entry.split_scene_ids(split, st)
                if not entry.uses_sensors(st):
                    entry.classic_im_size(split, st)
            continue
        folder = posixpath.basename(rec["split_path"])
        assert folder == entry.split_folder(split, st or entry.default_split_type(split)), (split, st)
        assert parse_split_folder(folder) == (split, st or entry.default_split_type(split))
        scenes = rec.get("scene_ids")
        if "scene_ids" not in rec:  # ycbv val: the toolkit sets no scene ids (a KeyError on use)
            with pytest.raises(KeyError):
                entry.split_scene_ids(split, st)
            continue
        if "scene_ids" in rec:
            assert entry.split_scene_ids(split, st) == (None if scenes is None else tuple(scenes)), (split, st)
        assert list(entry.supported_error_types) == rec["supported_error_types"]
        if not entry.uses_sensors(st):
            assert rec["eval_sensor"] is None and rec["eval_modality"] is None
            _classic_expectations(entry, split, st, rec)
        else:
            for scene, per in rec["per_scene"].items():
                scene_id = int(scene)
                if "error" in per:  # HOT3D: a scene in no stream (the toolkit's ValueError)
                    with pytest.raises(KeyError):
                        entry.eval_stream(split, st, scene_id)
                    continue
                sensor, modality = per["eval_sensor"], per["eval_modality"]
                assert entry.eval_stream(split, st, scene_id) == (sensor, modality), (split, st, scene)
                assert entry.eval_im_size(split, st, scene_id) == tuple(per["im_size"])
                suffix = entry.annotation_suffix(split, st, scene_id)
                files = per["files"]
                base = f"{entry.dataset_folder}/{folder}/{{scene_id:06d}}"
                for stem in ("scene_gt", "scene_gt_info", "scene_camera", "scene_gt_coco"):
                    assert files[f"{stem}_tpath"] == f"{base}/{stem}{suffix}.json"
                assert files["mask_visib_tpath"] == f"{base}/mask_visib{suffix}/{{im_id:06d}}_{{gt_id:06d}}.png"
                image_folder = entry.image_folder(split, st, scene_id, modality)
                ext = entry.image_ext(modality, st, sensor)
                assert files["rgb_tpath"] == f"{base}/{image_folder}/{{im_id:06d}}{ext}"
                if entry.has_depth(split, st, scene_id):
                    depth_ext = entry.image_ext("depth", st, sensor)
                    assert files["depth_tpath"] == f"{base}/{entry.image_folder(split, st, scene_id, 'depth')}/" \
                                                   f"{{im_id:06d}}{depth_ext}"
                else:
                    assert files["depth_tpath"] is None
        checked += 1
    assert checked >= 2


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_vsd_delta_and_bop19_support(name: str) -> None:
    entry = REGISTRY[name]
    deltas = toolkit()["vsd_deltas"]
    assert deltas["eval_bop19_pose.py"] == deltas["eval_calc_errors.py"]
    expected = deltas["eval_bop19_pose.py"].get(name) if entry.supports("vsd") else None
    assert entry.vsd_delta_mm == expected
    assert (entry.bop19_refusal() is None) == (entry.supports("vsd") and name in deltas["eval_bop19_pose.py"])


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_bop24_estimate_cap(name: str) -> None:
    caps = toolkit()["bop24_caps"]
    for script in ("eval_bop24_pose.py", "eval_calc_errors.py"):
        expected = caps[f"{script}:default"]
        for test, body in caps.get(script, []):
            compare = ast.parse(test, mode="eval").body
            assert isinstance(compare, ast.Compare) and ast.unparse(compare.left) == "dataset"
            if ast.literal_eval(compare.comparators[0]) == name:
                expected = ast.literal_eval(ast.parse(body).body[0].value)  # type: ignore[attr-defined]
        assert REGISTRY[name].bop24_max_estimates_per_image == expected
