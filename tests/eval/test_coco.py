"""BOP'22 COCO evaluation against the BOP toolkit's eval_bop22_coco.py (fixtures in tests/fixtures/oracle/coco)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from hipose_bop.cli import main
from hipose_bop.data.gt_coco import GtCocoOptions, write_gt_coco
from hipose_bop.detections import DetectionFormatError, coco_records_to_detections
from hipose_bop.eval import coco as coco_eval
from hipose_bop.eval.coco import (
    RES_TYPES,
    CocoConfig,
    compare_detections,
    comparison_markdown,
    evaluate_coco,
    evaluate_coco_detections,
    write_coco_scores,
)

ORACLE = Path(__file__).resolve().parents[1] / "fixtures" / "oracle" / "coco"
RESULTS = ORACLE / "results" / "perturbed_demo-test.json"
REAL_DETECTIONS = Path(__file__).resolve().parents[1] / "fixtures" / "detections"
CASES = [("bbox", "amodal", "scores_bop22_coco_bbox.json"), ("segm", "amodal", "scores_bop22_coco_segm.json"),
         ("bbox", "modal", "scores_bop22_coco_bbox_modal.json")]


@pytest.fixture()
def dataset_root(tmp_path: Path) -> Path:
    shutil.copytree(ORACLE / "datasets", tmp_path / "datasets")
    return tmp_path / "datasets"


def _records() -> list[dict[str, Any]]:
    return json.loads(RESULTS.read_text())


def _write(path: Path, records: list[dict[str, Any]]) -> Path:
    path.write_text(json.dumps(records))
    return path


@pytest.mark.parametrize("gt_source", ["compute", "file"])
@pytest.mark.parametrize(("ann_type", "bbox_type", "expected_name"), CASES)
def test_scores_equal_the_toolkit(tmp_path: Path, dataset_root: Path, ann_type: str, bbox_type: str,
                                  expected_name: str, gt_source: str) -> None:
    if gt_source == "file":  # the toolkit's own scene_gt_coco files, read as eval_bop22_coco.py reads them
        for scene in ("000000", "000001"):
            for name in ("scene_gt_coco.json", "scene_gt_coco_modal.json"):
                shutil.copy2(ORACLE / "expected" / "test" / scene / name, dataset_root / "demo" / "test" / scene / name)
    config = CocoConfig(ann_type=ann_type, bbox_type=bbox_type)
    scores = evaluate_coco(RESULTS, dataset_root, config=config, gt_source=gt_source)
    expected = json.loads((ORACLE / "expected" / expected_name).read_text())
    assert sorted(scores.scores) == sorted(expected)
    for key, value in expected.items():
        assert scores.scores[key] == pytest.approx(value, abs=1e-6), key
    path = write_coco_scores(scores, tmp_path / "out")
    assert path.name == expected_name
    assert json.loads(path.read_text()) == pytest.approx(expected, abs=1e-6)
    per_object = json.loads((tmp_path / "out" / (path.stem + "_per_object.json")).read_text())
    assert set(per_object) == {"1", "2", "3", "4", "5", "6"}


def test_times_as_the_toolkit_keys_them(dataset_root: Path) -> None:
    # Some records without time: -1, as the toolkit.
    notime = ORACLE / "results" / "perturbed-notime_demo-test.json"
    expected = json.loads((ORACLE / "expected" / notime.stem.split(".")[0] / "scores_bop22_coco_bbox.json").read_text())
    scores = evaluate_coco(notime, dataset_root, config=CocoConfig(ann_type="bbox"), gt_source="compute")
    assert scores.scores == pytest.approx(expected, abs=1e-6) and expected["average_time_per_image"] == -1.0
    # The fixture's records of the non-target image 1/2 collide with scene 1's shifted image 0 in the toolkit's
    # time check, which then stops early: the toolkit's mean is not the plain per-image mean.
    per_image = {(r["scene_id"], r["image_id"]): r["time"] for r in _records()}
    plain = float(np.mean(list(per_image.values())))
    toolkit = json.loads((ORACLE / "expected" / "scores_bop22_coco_bbox.json").read_text())["average_time_per_image"]
    assert abs(plain - toolkit) > 1e-3


def test_fixture_needs_the_forks_ignore_rule(dataset_root: Path) -> None:
    # Upstream COCOeval (ignore := iscrowd) scores this fixture differently: the fork's rule is exercised.
    ours = evaluate_coco(RESULTS, dataset_root, config=CocoConfig(ann_type="bbox"), gt_source="compute")
    original = coco_eval.BopCOCOeval
    try:
        coco_eval.BopCOCOeval = COCOeval  # type: ignore[assignment]
        upstream = evaluate_coco(RESULTS, dataset_root, config=CocoConfig(ann_type="bbox"), gt_source="compute")
    finally:
        coco_eval.BopCOCOeval = original  # type: ignore[assignment]
    # (far beyond the 1e-6 the oracle comparison allows)
    assert max(abs(ours.scores[k] - upstream.scores[k]) for k in RES_TYPES) > 1e-4


def test_per_object_equals_a_single_category_run(dataset_root: Path) -> None:
    scores = evaluate_coco(RESULTS, dataset_root, config=CocoConfig(ann_type="segm"), gt_source="compute")
    assert scores.per_object[4] == {name: -1.0 for name in RES_TYPES}  # no GT of object 4 in the targets
    # Rebuild the merged GT as eval_bop22_coco.py does, then run COCOeval on one category.
    write_gt_coco(dataset_root, "demo", "test", GtCocoOptions())
    for obj_id in (1, 5):
        single = coco_eval.CocoConfig(ann_type="segm")
        restricted = [r for r in _records() if r["category_id"] == obj_id]
        path = _write(dataset_root.parent / "one_demo-test.json", restricted)
        one = evaluate_coco(path, dataset_root, config=single, gt_source="file")
        assert one.per_object[obj_id]["AP"] == pytest.approx(scores.per_object[obj_id]["AP"], abs=1e-12)
        assert one.per_object[obj_id]["AR100"] == pytest.approx(scores.per_object[obj_id]["AR100"], abs=1e-12)


def test_bop_ignore_subclass_keeps_ignore_flags() -> None:
    gt = COCO()
    gt.dataset = {
        "images": [{"id": 1, "width": 100, "height": 100}],
        "categories": [{"id": 1}],
        "annotations": [
            {"id": 1, "image_id": 1, "category_id": 1, "bbox": [0, 0, 40, 40], "area": 1600, "iscrowd": 0,
             "ignore": True},
            {"id": 2, "image_id": 1, "category_id": 1, "bbox": [50, 50, 40, 40], "area": 1600, "iscrowd": 0},
        ],
    }
    gt.createIndex()
    dt = gt.loadRes([{"image_id": 1, "category_id": 1, "bbox": [50, 50, 40, 40], "score": 0.8},
                     {"image_id": 1, "category_id": 1, "bbox": [1, 1, 40, 40], "score": 0.3}])

    def ap(cls: Any) -> float:
        e = cls(gt, dt, "bbox")
        e.evaluate()
        e.accumulate()
        e.summarize()
        return float(e.stats[0])

    # Kept ignore: GT 1 does not count and the detection matched to it is no FP -> AP 1 at IoU >= 0.9.
    # Upstream (ignore := iscrowd = 0) counts GT 1, which the second detection only meets at IoU ~0.9.
    assert ap(coco_eval.BopCOCOeval) == pytest.approx(1.0)
    assert ap(COCOeval) < 0.99


def _refused(tmp_path: Path, dataset_root: Path, records: list[dict[str, Any]], ann_type: str, *words: str) -> None:
    path = _write(tmp_path / "bad_demo-test.json", records)
    with pytest.raises(DetectionFormatError) as info:
        evaluate_coco(path, dataset_root, config=CocoConfig(ann_type=ann_type), gt_source="compute")
    message = str(info.value)
    assert "\n" not in message and "bad_demo-test.json" in message
    for word in words:
        assert word in message, message


def test_bad_results_are_refused_with_the_record(tmp_path: Path, dataset_root: Path) -> None:
    records = _records()
    _refused(tmp_path, dataset_root, [], "bbox", "no detection records")
    missing = [dict(r) for r in records[:5]]
    del missing[3]["score"]
    _refused(tmp_path, dataset_root, missing, "bbox", "record 3", "'score'")

    not_in_split = [dict(r) for r in records[:5]]
    not_in_split[2]["image_id"] = 77
    _refused(tmp_path, dataset_root, not_in_split, "bbox", "record 2", "image 77", "not in split")
    other_scene = [dict(r) for r in records[:5]]
    other_scene[4]["scene_id"] = 9
    _refused(tmp_path, dataset_root, other_scene, "bbox", "record 4", "scene 9")

    times = [dict(r) for r in records[:5]]
    times[1]["time"] = times[0]["time"] + 0.5
    _refused(tmp_path, dataset_root, times, "bbox", "record 1", "time")

    bad_size = [dict(r) for r in records[:3]]
    bad_size[1]["segmentation"] = {"counts": [100], "size": [10, 10]}  # a valid RLE, not of the image size
    _refused(tmp_path, dataset_root, bad_size, "segm", "record 1", "size")
    bad_counts = [dict(r) for r in records[:3]]
    bad_counts[2]["segmentation"] = {"counts": [5, 7], "size": [480, 640]}
    _refused(tmp_path, dataset_root, bad_counts, "segm", "record 2", "sum")
    no_segm = [dict(r) for r in records[:3]]
    del no_segm[0]["segmentation"]
    _refused(tmp_path, dataset_root, no_segm, "segm", "record 0", "segmentation")


def test_times_within_a_millisecond_pass_and_no_time_gives_minus_one(dataset_root: Path) -> None:
    records = [dict(r) for r in _records()]
    records[1]["time"] = records[0]["time"] + 0.0005
    dets = coco_records_to_detections(records, "close_demo-test.json")
    scores = evaluate_coco_detections(dets, dataset_root, "demo", "test", CocoConfig(), "compute")
    assert scores.scores["average_time_per_image"] > 0
    for r in records:
        r.pop("time")
    dets = coco_records_to_detections(records, "notime_demo-test.json")
    scores = evaluate_coco_detections(dets, dataset_root, "demo", "test", CocoConfig(), "compute")
    assert scores.scores["average_time_per_image"] == -1.0


def test_no_result_on_a_target_image_scores_minus_one(dataset_root: Path) -> None:
    # Image 0/2 is in the split but not in the targets: its records are dropped, nothing is left.
    records = [r for r in _records() if (r["scene_id"], r["image_id"]) == (0, 2)]
    assert records
    dets = coco_records_to_detections(records, "off_demo-test.json")
    scores = evaluate_coco_detections(dets, dataset_root, "demo", "test", CocoConfig(), "compute")
    assert set(scores.scores.values()) == {-1.0}


def _gt_box_records(dataset_root: Path, jitter: float, seed: int) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    write_gt_coco(dataset_root, "demo", "test", GtCocoOptions(use_all_gt=True))
    records = []
    for scene in (0, 1):
        coco = json.loads((dataset_root / "demo" / "test" / f"{scene:06d}" / "scene_gt_coco.json").read_text())
        for ann in coco["annotations"]:
            box = np.asarray(ann["bbox"], dtype=float)
            box += rng.normal(0, jitter, 4) * np.r_[box[2:], box[2:]]
            records.append({"scene_id": scene, "image_id": ann["image_id"], "category_id": ann["category_id"],
                            "bbox": box.tolist(), "score": float(rng.uniform(0.5, 1.0)), "time": 0.1})
    for path in (dataset_root / "demo" / "test").glob("*/scene_gt_coco.json"):
        path.unlink()  # the evaluation rebuilds the targets-only GT itself
    return records


def test_compare_detections_on_demo(tmp_path: Path, dataset_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    exact = _write(tmp_path / "gtboxes_demo-test.json", _gt_box_records(dataset_root, 0.0, 0))
    noisy = _write(tmp_path / "noisy_demo-test.json", _gt_box_records(dataset_root, 0.1, 1))
    table = compare_detections([exact, noisy, RESULTS], dataset_root, gt_source="compute")
    rows = {row["name"]: row for row in table["detectors"]}
    assert rows["gtboxes_demo-test"]["scores"]["AP"] == pytest.approx(1.0)
    assert all(v == pytest.approx(1.0) for v in rows["gtboxes_demo-test"]["per_object"].values() if v >= 0)
    assert 0 < rows["noisy_demo-test"]["scores"]["AP"] < 1
    expected = json.loads((ORACLE / "expected" / "scores_bop22_coco_bbox.json").read_text())
    assert rows["perturbed_demo-test"]["scores"]["AP"] == pytest.approx(expected["AP"], abs=1e-6)
    assert table["obj_ids"] == [1, 2, 3, 5, 6]
    text = comparison_markdown(table)
    assert text.count("\n| ") == 4 and "| gtboxes_demo-test | 100.0 |" in text

    out = tmp_path / "table.json"
    assert main(["compare-detections", str(exact), str(noisy), "--datasets-root", str(dataset_root),
                 "--names", "gt,noisy", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| gt | 100.0 |" in printed and json.loads(out.read_text())["detectors"][1]["name"] == "noisy"


def test_compare_detections_reads_the_dict_format(tmp_path: Path, dataset_root: Path) -> None:
    records = _gt_box_records(dataset_root, 0.0, 0)
    as_dict: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        as_dict.setdefault(f"{r['scene_id']}/{r['image_id']}", []).append(
            {"bbox_est": r["bbox"], "obj_id": r["category_id"], "score": r["score"], "time": r["time"]})
    path = tmp_path / "fcos_boxes.json"
    path.write_text(json.dumps(as_dict))
    table = compare_detections([path], dataset_root, dataset="demo", gt_source="compute")
    assert table["detectors"][0]["scores"]["AP"] == pytest.approx(1.0)


def test_real_detection_files_on_a_dataset_they_do_not_cover(dataset_root: Path) -> None:
    # The real YOLOX (LM-O, dict format) and BOP'23 default (YCB-V, COCO list) files load through the
    # one loader; against the demo split their images are refused with the detection named.
    for name in ("yolox_x_640_lmo_pbr_lmo_bop_test.json", "bop23_default_sample_ycbv.json"):
        with pytest.raises(DetectionFormatError, match=r"(record|detection) 0 \(scene \d+, image \d+\): image not"):
            compare_detections([REAL_DETECTIONS / name], dataset_root, dataset="demo", gt_source="compute")


def test_cli_evaluate_coco(tmp_path: Path, dataset_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    results = tmp_path / RESULTS.name
    shutil.copy2(RESULTS, results)
    assert main(["evaluate-coco", str(results), "--datasets-root", str(dataset_root), "--ann-type", "segm"]) == 0
    written = tmp_path / "perturbed_demo-test" / "scores_bop22_coco_segm.json"
    expected = json.loads((ORACLE / "expected" / "scores_bop22_coco_segm.json").read_text())
    assert json.loads(written.read_text()) == pytest.approx(expected, abs=1e-6)
    assert "obj   1: AP" in capsys.readouterr().out
    bad = _write(tmp_path / "bad_demo-test.json", [{"scene_id": 0}])
    assert main(["evaluate-coco", str(bad), "--datasets-root", str(dataset_root)]) == 2
    err = capsys.readouterr().err
    assert "record 0" in err and "Traceback" not in err
