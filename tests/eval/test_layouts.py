"""Every evaluation reads the imagewise and webdataset layouts as it reads the scenewise one: the demo
oracle datasets, converted by ``convert_split``, score exactly the BOP toolkit's fixtures (the same ones
``test_oracle_bop.py`` and ``test_coco.py`` check on the scenewise originals)."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import pytest

from hipose_bop.data import BopDataset
from hipose_bop.data.convert_layout import convert_split
from hipose_bop.data.io import BopFormatError
from hipose_bop.eval import evaluate_bop19
from hipose_bop.eval.bop24 import evaluate_bop24
from hipose_bop.eval.coco import CocoConfig, evaluate_coco
from hipose_bop.eval.targets import enumerate_targets_bop19

ORACLE = Path(__file__).resolve().parents[1] / "fixtures" / "oracle"
LAYOUTS = ("imagewise", "webdataset")
TOL = 1e-6


def _converted(tmp: Path, source_root: Path, layout: str) -> Path:
    """A copy of ``source_root`` whose demo/test split is in ``layout`` (the scenewise folder removed)."""
    root = tmp / layout
    shutil.copytree(source_root, root)
    split = root / "demo" / "test"
    convert_split(split, root / "demo" / "test_converted", layout, progress=False)
    shutil.rmtree(split)
    (root / "demo" / "test_converted").rename(split)
    return root


@pytest.fixture(scope="module")
def pose_roots(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("layouts_pose")
    return {layout: _converted(tmp, ORACLE / "bop19" / "inputs" / "datasets", layout) for layout in LAYOUTS}


@pytest.fixture(scope="module")
def coco_roots(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("layouts_coco")
    return {layout: _converted(tmp, ORACLE / "coco" / "datasets", layout) for layout in LAYOUTS}


@pytest.mark.parametrize("layout", LAYOUTS)
def test_layout_is_detected(pose_roots: dict[str, Path], layout: str) -> None:
    assert BopDataset(pose_roots[layout], "demo").layout("test") == layout


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("name", ["gt_demo-test", "gtpert_demo-test"])
def test_bop19_and_bop24_scores_match_the_toolkit(pose_roots: dict[str, Path], layout: str, name: str) -> None:
    csv = ORACLE / "bop19" / "inputs" / "results" / f"{name}.csv"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the perturbed file has unknown-object rows on purpose
        ours19 = evaluate_bop19(csv, pose_roots[layout], n_workers=1, progress=False).bop_json()
        ours24 = evaluate_bop24(csv, pose_roots[layout], n_workers=1, progress=False).bop_json()
    for task, ours in (("bop19", ours19), ("bop24", ours24)):
        expected = json.loads((ORACLE / task / "expected" / name / f"scores_{task}.json").read_text())
        assert set(ours) == set(expected)
        for key, value in expected.items():
            assert ours[key] == pytest.approx(value, abs=TOL), (layout, task, key)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_targets_match_the_toolkit(pose_roots: dict[str, Path], layout: str) -> None:
    expected = json.loads((ORACLE / "targets" / "expected" / "test_targets_bop19.json").read_text())
    ours = enumerate_targets_bop19(BopDataset(pose_roots[layout], "demo"), "test")
    assert [dict(sorted(r.items())) for r in ours] == [dict(sorted(r.items())) for r in expected]


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize(("ann_type", "bbox_type", "expected_name"),
                         [("bbox", "amodal", "scores_bop22_coco_bbox.json"),
                          ("segm", "amodal", "scores_bop22_coco_segm.json"),
                          ("bbox", "modal", "scores_bop22_coco_bbox_modal.json")])
def test_coco_scores_match_the_toolkit(coco_roots: dict[str, Path], layout: str, ann_type: str, bbox_type: str,
                                       expected_name: str) -> None:
    """The GT COCO annotations are built from the RLE masks of the keyed layouts."""
    results = ORACLE / "coco" / "results" / "perturbed_demo-test.json"
    scores = evaluate_coco(results, coco_roots[layout], config=CocoConfig(ann_type=ann_type, bbox_type=bbox_type),
                           gt_source="auto")
    expected = json.loads((ORACLE / "coco" / "expected" / expected_name).read_text())
    for key, value in expected.items():
        assert scores.scores[key] == pytest.approx(value, abs=TOL), (layout, key)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_derived_files_are_not_written_into_keyed_layouts(pose_roots: dict[str, Path], layout: str) -> None:
    from hipose_bop.data.gt_coco import write_gt_coco
    from hipose_bop.data.gt_info import compute_gt_info_for_split

    ds = BopDataset(pose_roots[layout], "demo")
    with pytest.raises(BopFormatError, match=f"written only into scenewise splits; this split is {layout}"):
        compute_gt_info_for_split(ds, "test", progress=False)
    with pytest.raises(BopFormatError, match="written only into scenewise splits"):
        write_gt_coco(pose_roots[layout], "demo", "test")
