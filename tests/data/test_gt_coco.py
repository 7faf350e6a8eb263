"""scene_gt_coco.json against the BOP toolkit's own calc_gt_coco.py output (tests/fixtures/oracle/coco)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pycocotools import mask as mask_utils

from hipose_bop.cli import main
from hipose_bop.data import BopDataset
from hipose_bop.data.gt_coco import GtCocoOptions, bbox_from_binary_mask, binary_mask_to_rle, write_gt_coco

ORACLE = Path(__file__).resolve().parents[1] / "fixtures" / "oracle" / "coco"


def _without_dates(coco: dict[str, Any]) -> dict[str, Any]:
    coco = json.loads(json.dumps(coco))
    coco["info"].pop("date_created")
    coco["info"].pop("year")
    for image in coco["images"]:
        image.pop("date_captured")
    return coco


@pytest.fixture()
def dataset_root(tmp_path: Path) -> Path:
    shutil.copytree(ORACLE / "datasets", tmp_path / "datasets")
    return tmp_path / "datasets"


@pytest.mark.parametrize("bbox_type", ["amodal", "modal"])
def test_gt_coco_equals_the_toolkit(dataset_root: Path, bbox_type: str) -> None:
    paths = write_gt_coco(dataset_root, "demo", "test", GtCocoOptions(bbox_type=bbox_type))
    name = "scene_gt_coco.json" if bbox_type == "amodal" else "scene_gt_coco_modal.json"
    assert [p.name for p in paths] == [name, name]
    for path in paths:
        ours = json.loads(path.read_text())
        expected = json.loads((ORACLE / "expected" / "test" / path.parent.name / name).read_text())
        assert _without_dates(ours) == _without_dates(expected)
        # Same text layout as inout.save_json: one top-level key per line, sorted.
        assert path.read_text().splitlines()[1].startswith('"annotations": [')


def test_fixture_exercises_every_rule() -> None:
    scene0 = json.loads((ORACLE / "expected" / "test" / "000000" / "scene_gt_coco.json").read_text())
    scene1 = json.loads((ORACLE / "expected" / "test" / "000001" / "scene_gt_coco.json").read_text())
    assert [im["id"] for im in scene0["images"]] == [0, 1]  # image 2 is not a target
    assert sum(a["ignore"] for a in scene0["annotations"] + scene1["annotations"]) == 3
    ids = [a["id"] for a in scene1["annotations"]]
    assert ids == list(range(1, len(ids) + 1))  # the skipped (empty) instance does not use up an id
    assert [im["id"] for im in scene1["images"]] == [0, 1]  # image 2 is not a target either
    scene_gt = json.loads((ORACLE / "datasets/demo/test/000001/scene_gt.json").read_text())
    assert len(ids) == len(scene_gt["0"]) + len(scene_gt["1"]) - 1
    modal = json.loads((ORACLE / "expected" / "test" / "000000" / "scene_gt_coco_modal.json").read_text())
    assert sum(a["bbox"] != b["bbox"] for a, b in zip(scene0["annotations"], modal["annotations"])) == 2


def test_rle_and_box_match_pycocotools() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        mask = rng.random((23, 17)) < rng.uniform(0.05, 0.9)
        rle = binary_mask_to_rle(mask)
        assert sum(rle["counts"]) == mask.size and rle["size"] == [23, 17]
        decoded = mask_utils.decode(mask_utils.frPyObjects(rle, 23, 17)).astype(bool)
        np.testing.assert_array_equal(decoded, mask)
        x, y, w, h = bbox_from_binary_mask(mask)
        np.testing.assert_allclose(mask_utils.toBbox(mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))),
                                   [x, y, w, h])
    full = np.ones((4, 3), dtype=bool)
    assert binary_mask_to_rle(full)["counts"] == [0, 12]


def test_all_gt_keeps_every_image(dataset_root: Path) -> None:
    paths = write_gt_coco(dataset_root, "demo", "test", GtCocoOptions(use_all_gt=True))
    ds = BopDataset(dataset_root, "demo")
    for path, scene_id in zip(paths, ds.scene_ids("test")):
        assert [im["id"] for im in json.loads(path.read_text())["images"]] == ds.image_ids("test", scene_id)


def test_cli_gt_coco(dataset_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["gt-coco", "--datasets-root", str(dataset_root), "--dataset", "demo", "--split", "test"]) == 0
    assert "scene_gt_coco.json" in capsys.readouterr().out
    assert main(["gt-coco", "--datasets-root", str(dataset_root), "--dataset", "demo", "--targets", "nope.json"]) == 2
    assert "nope.json" in capsys.readouterr().err
