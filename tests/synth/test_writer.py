"""The generated demo dataset: layout, determinism, reading back, GT-info consistency, sensor noise."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from hipose_bop.data import BopDataset
from hipose_bop.data.io import load_image
from hipose_bop.synth import (
    DemoConfig,
    generate_demo_dataset,
    validate_demo_dataset,
    visib_to_targets,
)

# Small but complete: both splits, several instances, distractors.
TINY = DemoConfig.preset("tiny", seed=7, instances_per_object=(1, 2))


def _hashes(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def demo_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("demo_a")
    generate_demo_dataset(root, TINY, progress=False)
    return root


@pytest.fixture(scope="module")
def ds(demo_root) -> BopDataset:
    return BopDataset(demo_root, "demo")


def test_layout_and_files(demo_root):
    out = demo_root / "demo"
    for name in ("camera.json", "dataset_info.json", "README.md", "test_targets_bop19.json"):
        assert (out / name).is_file(), name
    for folder in ("models", "models_eval"):
        assert sorted(p.name for p in (out / folder).iterdir()) == ["models_info.json"] + [
            f"obj_{i:06d}.ply" for i in TINY.obj_ids]
    for split, ext in (("train_pbr", "jpg"), ("test", "png")):
        scene = out / split / "000000"
        for name in ("scene_camera.json", "scene_gt.json", "scene_gt_info.json"):
            assert (scene / name).is_file()
        assert sorted(p.name for p in (scene / "rgb").iterdir()) == [f"00000{i}.{ext}" for i in range(2)]
        assert sorted(p.name for p in (scene / "depth").iterdir()) == [f"00000{i}.png" for i in range(2)]
        n_gt = len(json.loads((scene / "scene_gt.json").read_text())["0"])
        assert len(list((scene / "mask").glob("000000_*.png"))) == n_gt
        assert len(list((scene / "mask_visib").glob("000000_*.png"))) == n_gt
    assert not list(out.rglob(".*.tmp"))  # atomic writes left nothing behind
    info = json.loads((out / "dataset_info.json").read_text())
    assert all(o["origin"] and o["licence"] for o in info["objects"])
    assert "CC BY-SA 4.0" in info["objects"][0]["licence"]


def test_json_layout_matches_bop(demo_root):
    text = (demo_root / "demo" / "test" / "000000" / "scene_gt.json").read_text()
    lines = text.splitlines()
    assert lines[0] == "{" and lines[1].startswith('"0": [{"cam_R_m2c"') and lines[-1] == "}"
    models_info = json.loads((demo_root / "demo" / "models_eval" / "models_info.json").read_text())
    assert set(models_info["5"]) >= {"diameter", "min_x", "size_z", "symmetries_discrete"}
    assert "symmetries_continuous" in models_info["6"] and "symmetries_discrete" not in models_info["1"]


def test_determinism_same_seed_identical_files(demo_root, tmp_path):
    generate_demo_dataset(tmp_path, TINY, progress=False)
    assert _hashes(tmp_path / "demo") == _hashes(demo_root / "demo")


def test_other_seed_differs_and_rebuild_replaces_whole(demo_root, tmp_path):
    shutil.copytree(demo_root / "demo", tmp_path / "demo")  # a previous build with a train split
    cfg = dataclasses.replace(TINY, seed=8, n_train_scenes=0)
    out = generate_demo_dataset(tmp_path, cfg, progress=False)
    assert out == tmp_path / "demo"
    a = (demo_root / "demo" / "test" / "000000" / "scene_gt.json").read_bytes()
    assert (out / "test" / "000000" / "scene_gt.json").read_bytes() != a
    assert not (out / "train_pbr").exists()  # nothing stale from the previous build
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo"]  # no .partial / .old left


def test_refuses_to_replace_a_foreign_folder(tmp_path):
    (tmp_path / "demo").mkdir()
    (tmp_path / "demo" / "precious.txt").write_text("keep me")
    with pytest.raises(ValueError, match="not a generated demo dataset"):
        generate_demo_dataset(tmp_path, TINY, progress=False)
    assert (tmp_path / "demo" / "precious.txt").read_text() == "keep me"


def test_reads_back_and_validates(demo_root, ds):
    assert validate_demo_dataset(demo_root) == []
    assert validate_demo_dataset(demo_root / "demo") == []  # the dataset folder itself also works
    assert ds.params.symmetric_obj_ids == (5, 6)
    assert ds.params.im_size == (640, 480)
    cam = ds.camera("test", 0, 0)
    np.testing.assert_allclose(cam.K, TINY.K_matrix)
    assert cam.depth_scale == pytest.approx(0.1)
    rgb = ds.rgb("train_pbr", 0, 1)
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    raw = load_image(ds.depth_path("test", 0, 0))
    assert raw.dtype == np.uint16
    for g in ds.gt("test", 0, 0):
        np.testing.assert_allclose(g.R @ g.R.T, np.eye(3), atol=1e-9)
        assert 300.0 < g.t_mm[2] < 1500.0


def test_gt_info_matches_independent_recomputation(demo_root, tmp_path):
    from hipose_bop.data.gt_info import compute_gt_info_for_split

    copy = tmp_path / "demo"
    shutil.copytree(demo_root / "demo", copy)
    before = _hashes(copy)
    ds_copy = BopDataset(tmp_path, "demo")
    for split in ("train_pbr", "test"):
        compute_gt_info_for_split(ds_copy, split, delta_mm=15.0, write_masks=True, progress=False)
    assert _hashes(copy) == before  # scene_gt_info.json and every mask byte-identical


def test_occlusion_and_visibility(ds):
    fracts = [i.visib_fract for s in ds.scene_ids("test") for im in ds.image_ids("test", s)
              for i in ds.gt_info("test", s, im)]
    fracts += [i.visib_fract for s in ds.scene_ids("train_pbr") for im in ds.image_ids("train_pbr", s)
               for i in ds.gt_info("train_pbr", s, im)]
    assert len(fracts) >= 4 * len(TINY.obj_ids)
    assert min(fracts) < 0.99  # some instance is occluded
    assert np.median(fracts) > 0.5  # ...but most are well visible


def test_depth_noise_and_holes(ds):
    from hipose_bop.render import Renderer

    zero_edge, zero_inner, diffs = [], [], []
    with Renderer(640, 480) as renderer:
        for obj_id in TINY.obj_ids:
            mesh = ds.load_model(obj_id)
            renderer.add_object(obj_id, mesh.vertices_mm, mesh.faces)
        for split in ("train_pbr", "test"):
            for im in ds.image_ids(split, 0):
                depth = ds.depth_mm(split, 0, im)
                K = ds.camera(split, 0, im).K
                for k, g in enumerate(ds.gt(split, 0, im)):
                    visible = ds.mask(split, 0, im, k, visible=True)
                    if visible.sum() < 500:
                        continue
                    clean = renderer.render_depth(g.obj_id, g.R, g.t_mm, K)
                    m = visible.astype(np.uint8)
                    inner = cv2.erode(m, np.ones((7, 7), np.uint8)).astype(bool)
                    edge = m.astype(bool) & ~cv2.erode(m, np.ones((3, 3), np.uint8)).astype(bool)
                    zero_edge.append((depth[edge] == 0).mean())
                    zero_inner.append((depth[inner] == 0).mean())
                    ok = inner & (depth > 0)
                    diffs.append(np.abs(depth[ok] - clean[ok]))
    diffs = np.concatenate(diffs)
    assert np.mean(zero_edge) > 3 * np.mean(zero_inner) > 0  # holes mostly on depth edges, some inside
    assert 0.2 < np.median(diffs) < 3.0  # noisy but on the GT surface (sigma about 1-2 mm at 0.6-1 m)
    assert np.quantile(diffs, 0.99) < 15.0


def test_targets_count_instances(ds):
    targets = ds.targets_bop19()
    assert targets and all(t.inst_count >= 1 for t in targets)
    keys = [(t.scene_id, t.im_id, t.obj_id) for t in targets]
    assert len(keys) == len(set(keys)) == len(sorted(keys))
    for t in targets:
        gts = ds.gt("test", t.scene_id, t.im_id)
        infos = ds.gt_info("test", t.scene_id, t.im_id)
        assert t.inst_count == sum(g.obj_id == t.obj_id and i.visib_fract >= 0.1 for g, i in zip(gts, infos))


def test_visib_to_targets_known_answer():
    visib = {(0, 1): [(2, 0.5), (2, 0.3), (3, 0.05)], (0, 0): [(1, 1.0)]}
    assert visib_to_targets(visib, 0.1) == [
        {"im_id": 0, "inst_count": 1, "obj_id": 1, "scene_id": 0},
        {"im_id": 1, "inst_count": 2, "obj_id": 2, "scene_id": 0},
    ]


def test_validate_reports_corruption(demo_root, tmp_path):
    copy = tmp_path / "demo"
    shutil.copytree(demo_root / "demo", copy)
    (copy / "test" / "000000" / "mask_visib" / "000001_000000.png").unlink()
    path = copy / "train_pbr" / "000000" / "scene_gt_info.json"
    path.write_text(path.read_text().replace('"px_count_visib": ', '"px_count_visib": 1', 1))
    targets = json.loads((copy / "test_targets_bop19.json").read_text())
    json.dump(targets[1:], (copy / "test_targets_bop19.json").open("w"))
    problems = validate_demo_dataset(tmp_path, recompute_gt_info=False)
    assert any("test/000000/000001" in p for p in problems)
    assert any("train_pbr/000000/000000 gt 0" in p for p in problems)
    assert any("test_targets_bop19.json" in p for p in problems)
    assert validate_demo_dataset(tmp_path / "nowhere")[0].startswith("cannot open the dataset")


@pytest.mark.slow
def test_default_preset_builds_fast_and_validates(tmp_path):
    start = time.perf_counter()
    generate_demo_dataset(tmp_path, DemoConfig.preset("default"), progress=False)
    elapsed = time.perf_counter() - start
    assert validate_demo_dataset(tmp_path) == []
    assert elapsed < 120.0, f"default preset took {elapsed:.1f} s"


def test_validate_recomputation_catches_a_wrong_pose(demo_root, tmp_path):
    copy = tmp_path / "demo"
    shutil.copytree(demo_root / "demo", copy)
    path = copy / "test" / "000000" / "scene_gt.json"
    gt = json.loads(path.read_text())
    gt["1"][0]["cam_t_m2c"][0] += 30.0  # move one instance 30 mm sideways
    from hipose_bop.data.io import save_json_atomic

    save_json_atomic(path, {int(k): v for k, v in gt.items()})
    problems = validate_demo_dataset(tmp_path)
    assert any(p.startswith("test/000000/000001 gt 0: stored GT info") for p in problems)
    assert any(p.startswith("test/000000/000001 gt 0: stored masks differ") for p in problems)
    assert not any("train_pbr" in p for p in problems)
