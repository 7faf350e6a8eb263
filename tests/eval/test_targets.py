"""Target lists: ``hipose-bop targets --task bop19|bop24`` and the BOP24 targets reader (the BOP19
list is checked against the toolkit's enumerate_test_targets.py in test_oracle_bop.py)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from hipose_bop.cli import main
from hipose_bop.data import BopDataset
from hipose_bop.data.io import BopFormatError
from hipose_bop.eval.targets import enumerate_targets_bop19, enumerate_targets_bop24, load_targets_bop24

DEMO = Path(__file__).resolve().parents[1] / "fixtures" / "oracle" / "bop19" / "inputs" / "datasets" / "demo"


def test_bop24_targets_are_the_images_of_the_bop19_targets(tmp_path: Path) -> None:
    ds = BopDataset(DEMO.parent, "demo")
    t19 = enumerate_targets_bop19(ds, "test")
    t24 = enumerate_targets_bop24(ds, "test")
    images = list(dict.fromkeys((r["scene_id"], r["im_id"]) for r in t19))
    assert [(r["scene_id"], r["im_id"]) for r in t24] == images and len(images) == 4
    assert all(list(r) == ["im_id", "scene_id"] for r in t24)
    # A stricter visibility leaves fewer instances.
    strict = enumerate_targets_bop19(ds, "test", min_visib_fract=0.9)
    assert sum(r["inst_count"] for r in strict) < sum(r["inst_count"] for r in t19)

    root = tmp_path / "root"
    shutil.copytree(DEMO, root / "demo")
    (root / "demo" / "test_targets_bop24.json").unlink()
    assert main(["targets", "--task", "bop24", "--datasets-root", str(root), "--dataset", "demo"]) == 0
    assert json.loads((root / "demo" / "test_targets_bop24.json").read_text()) == t24
    assert load_targets_bop24(root / "demo" / "test_targets_bop24.json") == images
    # A BOP19 file works as BOP24 targets too (the toolkit reads only scene_id and im_id).
    assert load_targets_bop24(DEMO / "test_targets_bop19.json") == images


def test_bad_targets_files_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "test_targets_bop24.json"
    with pytest.raises(BopFormatError, match="not found"):
        load_targets_bop24(path)
    path.write_text('{"scene_id": 1}')
    with pytest.raises(BopFormatError, match="expected a list"):
        load_targets_bop24(path)
    path.write_text('[{"scene_id": 1, "im_id": 2}, {"scene_id": "1", "im_id": 3}]')
    with pytest.raises(BopFormatError, match="target 1"):
        load_targets_bop24(path)


def test_targets_need_gt_info(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    root = tmp_path / "root"
    shutil.copytree(DEMO, root / "demo")
    (root / "demo" / "test" / "000001" / "scene_gt_info.json").unlink()
    assert main(["targets", "--datasets-root", str(root), "--dataset", "demo"]) == 2
    assert "scene_gt_info.json" in capsys.readouterr().err
