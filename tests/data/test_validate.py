"""The general BOP validator (hipose_bop.data.validate): any BOP folder, real or generated."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import cv2
import pytest

from hipose_bop.cli import main
from hipose_bop.data import BopDataset
from hipose_bop.data.validate import dataset_location, split_names, validate_bop_dataset
from hipose_bop.synth import DemoConfig, generate_demo_dataset

SCENE = "test/000000"


@pytest.fixture(scope="module")
def small_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A generated BOP dataset: one test scene of 2 images, objects 1 and 5, no train split."""
    root = tmp_path_factory.mktemp("validate")
    generate_demo_dataset(root, DemoConfig.preset("tiny", n_train_scenes=0, obj_ids=(1, 5), n_distractors=(0, 1),
                                                  seed=3), progress=False)
    return root


@pytest.fixture()
def copy(small_root: Path, tmp_path: Path) -> Path:
    """A copy of the small dataset to break (returns the dataset folder)."""
    shutil.copytree(small_root / "demo", tmp_path / "demo")
    return tmp_path / "demo"


def _edit_json(path: Path, edit: Callable[[object], object]) -> None:
    path.write_text(json.dumps(edit(json.loads(path.read_text()))))


def _crop_png(path: Path) -> None:
    cv2.imwrite(str(path), cv2.imread(str(path))[:-2])  # two rows short


def test_valid_dataset_has_no_problems(small_root: Path) -> None:
    assert validate_bop_dataset(small_root, "demo") == []
    assert validate_bop_dataset(small_root / "demo", "ignored") == []  # the dataset folder itself
    assert dataset_location(small_root / "demo", "x") == (small_root, "demo")
    assert split_names(BopDataset(small_root, "demo")) == ["test"]


def test_real_lmo_frame_reports_exactly_what_the_subset_lacks(lmo_frame_root: Path) -> None:
    # The fixture keeps one LM-O frame, no scene_gt_info.json, no masks, and the model of object 5 only.
    problems = validate_bop_dataset(lmo_frame_root, "lmo")
    assert problems[0] == f"{lmo_frame_root / 'lmo/test/000002/scene_gt_info.json'}: JSON file not found"
    assert problems[1:] == [f"test/000002/000003 gt {k}: obj_id {o} has no model"
                            for k, o in ((0, 1), (2, 6), (3, 8), (4, 9), (5, 10), (6, 11), (7, 12))]


@pytest.mark.parametrize(("breaker", "fragment"), [
    (lambda d: (d / SCENE / "mask" / "000001_000000.png").unlink(), "mask/000001_000000.png"),
    (lambda d: _edit_json(d / SCENE / "scene_gt_info.json", lambda g: {k: v for k, v in g.items() if k != "1"}),
     "scene_gt_info.json: lists other image ids than scene_camera.json (first differences [1])"),
    (lambda d: _edit_json(d / SCENE / "scene_gt.json", lambda g: {**g, "0": g["0"][1:]}),
     "test/000000/000000: 1 GT instances but 2 GT-info records"),
    (lambda d: _edit_json(d / SCENE / "scene_gt.json",
                          lambda g: {**g, "1": [{**g["1"][0], "obj_id": 7}] + g["1"][1:]}),
     "test/000000/000001 gt 0: obj_id 7 has no model"),
    (lambda d: _crop_png(d / SCENE / "rgb" / "000000.png"),
     "test/000000/000000: rgb (478, 640, 3) / depth (480, 640) do not match camera (480, 640)"),
    (lambda d: _edit_json(d / SCENE / "scene_gt_info.json",
                          lambda g: {**g, "0": [{**g["0"][0], "px_count_visib": g["0"][0]["px_count_visib"] + 1}]
                                     + g["0"][1:]}),
     "test/000000/000000 gt 0: mask_visib disagrees with px_count_visib / mask"),
    (lambda d: _edit_json(d / "test_targets_bop19.json", lambda t: t + [{**t[0], "im_id": 9}]),
     "test_targets_bop19.json: target scene 0 image 9 obj 1: no such image in test/"),
    (lambda d: _edit_json(d / "test_targets_bop19.json", lambda t: [{**t[0], "inst_count": 5}] + t[1:]),
     "inst_count 5 > 1 GT instances"),
    (lambda d: (d / "models" / "obj_000005.ply").unlink(), "obj 5 (models)"),
    (lambda d: _edit_json(d / "models" / "models_info.json", lambda m: {"1": m["1"]}),
     "models/ and models_eval/ list different objects: [1] vs [1, 5]"),
    (lambda d: shutil.rmtree(d / "test"), "no split folder with numbered scene folders"),
])
def test_each_breakage_is_one_named_problem(copy: Path, breaker: Callable[[Path], object], fragment: str) -> None:
    breaker(copy)
    problems = validate_bop_dataset(copy.parent, "demo")
    assert problems and all("\n" not in p for p in problems), problems
    assert any(fragment in p for p in problems), problems


def test_code_label_folders_are_not_splits(copy: Path) -> None:
    labels = copy / "test_GT" / "000000"  # the training code labels (encoding.cache_code_labels)
    labels.mkdir(parents=True)
    shutil.copy(copy / SCENE / "mask" / "000000_000000.png", labels / "000000_000000.png")
    assert split_names(BopDataset(copy.parent, "demo")) == ["test"]
    assert validate_bop_dataset(copy.parent, "demo") == []


def test_missing_dataset_and_split(tmp_path: Path, small_root: Path) -> None:
    assert validate_bop_dataset(tmp_path / "nowhere", "demo")[0].startswith("cannot open the dataset")
    assert validate_bop_dataset(small_root, "demo", splits=["train_pbr"]) == [
        f"split train_pbr: folder {small_root / 'demo' / 'train_pbr'} not found"]


def test_cli_validates_any_bop_folder(lmo_frame_root: Path, small_root: Path, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    real = tmp_path / "real"
    shutil.copytree(lmo_frame_root, real)
    assert main(["validate-dataset", "--datasets-root", str(real), "--dataset", "lmo", "--quiet"]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out[-1] == "8 problem(s)"
    assert out[0] == f"problem: {real / 'lmo/test/000002/scene_gt_info.json'}: JSON file not found"
    # --recompute re-renders as the demo generator does: refused for a dataset it did not generate.
    assert main(["validate-dataset", "--datasets-root", str(real), "--dataset", "lmo", "--recompute"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "--recompute" in err[0] and str(real / "lmo") in err[0], err
    assert main(["validate-dataset", "--datasets-root", str(small_root), "--dataset", "demo", "--quiet"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "OK"


def test_the_reader_layer_loads_no_generator_or_renderer() -> None:
    # data/ is the BOP reader: importing it (and its validator) must not pull in the synthetic
    # generator, the renderer (torchvision, pyrender, OpenGL) or trimesh.
    import subprocess
    import sys

    code = ("import sys, hipose_bop.data, hipose_bop.data.validate\n"
            "heavy = [m for m in sys.modules if m.split('.')[0] in ('trimesh', 'pyrender', 'torch', 'pybullet_data')"
            " or m.startswith(('hipose_bop.synth', 'hipose_bop.render'))]\n"
            "print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out
