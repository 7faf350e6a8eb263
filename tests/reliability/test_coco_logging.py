"""``evaluate-coco`` says what the BOP toolkit drops or cannot score (class 6, COCO), table-driven on the COCO
oracle dataset: records on images without targets, records of an unknown ``category_id``, nothing left to
score (every score -1) and target images without any GT. One warning line per kind with the count and
the first record; the scores are the toolkit's."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from .conftest import CliResult

ORACLE = Path(__file__).resolve().parents[1] / "fixtures" / "oracle" / "coco"
RESULTS = ORACLE / "results" / "perturbed_demo-test.json"
TARGET_IMAGES = {(0, 0), (0, 1), (1, 0), (1, 1)}  # test_targets_bop19.json of the oracle dataset


@pytest.fixture()
def coco_root(tmp_path: Path) -> Path:
    root = tmp_path / "datasets"
    shutil.copytree(ORACLE / "datasets", root)
    return root


def _records() -> list[dict[str, Any]]:
    return json.loads(RESULTS.read_text())


def _on_targets() -> list[dict[str, Any]]:
    return [r for r in _records() if (r["scene_id"], r["image_id"]) in TARGET_IMAGES]


def _unknown_category() -> list[dict[str, Any]]:
    records = _on_targets()
    for r in records[3:8]:
        r["category_id"] = 99
    return records


def _off_targets_only() -> list[dict[str, Any]]:
    return [r for r in _records() if (r["scene_id"], r["image_id"]) not in TARGET_IMAGES]


def _all_ignored(root: Path) -> None:
    for scene in ("000000", "000001"):
        path = root / "demo" / "test" / scene / "scene_gt_info.json"
        data = json.loads(path.read_text())
        for infos in data.values():
            for info in infos:
                info["visib_fract"] = 0.01  # every GT ignored (visib_fract < 0.1)
        path.write_text(json.dumps(data))


def _nothing(root: Path) -> None:
    pass


# (case, results records, dataset edit, fragments of the one warning line, whether every score is -1)
CASES: list[tuple[str, Callable[[], list[dict[str, Any]]], Callable[[Path], None], tuple[str, ...], bool]] = [
    ("off_target_records", _records, _nothing,
     ("18 record(s) on images without targets are ignored", "first: record 15 (scene 0, image 2"), False),
    ("unknown_category", _unknown_category, _nothing,
     ("5 record(s) of a category_id that is no object of demo", "first: record 3 (scene 0, image 0, category_id 99"),
     False),
    ("nothing_left_to_score", _off_targets_only, _nothing,
     ("no record is left to score (18 record(s), none on a target image", "every score is -1"), True),
    ("no_gt_to_score", _on_targets, _all_ignored,
     ("the target images have no GT annotation to score against", "every AP and AR is -1"), True),
]


@pytest.mark.parametrize(("case", "records", "edit", "fragments", "minus_one"), CASES, ids=[c[0] for c in CASES])
def test_coco_warns_once(case: str, records: Callable[[], list[dict[str, Any]]], edit: Callable[[Path], None],
                         fragments: tuple[str, ...], minus_one: bool, coco_root: Path, tmp_path: Path,
                         cli: Callable[..., CliResult]) -> None:
    edit(coco_root)
    results = tmp_path / "perturbed_demo-test.json"
    results.write_text(json.dumps(records()))
    result = cli("evaluate-coco", results, "--datasets-root", coco_root, "--gt", "compute", "--out", tmp_path / "out")
    assert result.rc == 0, result.err
    lines = [ln for ln in result.err.splitlines() if fragments[0] in ln]
    assert len(lines) == 1 and all(f in lines[0] for f in fragments), result.err
    assert lines[0].startswith("hipose-bop evaluate-coco: warning: ")
    scores = json.loads((tmp_path / "out" / "scores_bop22_coco_bbox.json").read_text())
    aps = {k: v for k, v in scores.items() if k != "average_time_per_image"}
    assert (set(aps.values()) == {-1.0}) == minus_one, scores
