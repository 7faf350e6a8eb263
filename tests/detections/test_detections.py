"""Detection adapters: real files, COCO with/without masks, malformed files, filters, GT oracle, CLI."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import numpy as np
import pytest
from pycocotools import mask as mask_utils

from hipose_bop.cli import main as cli_main
from hipose_bop.detections import (
    Detection,
    DetectionFormatError,
    DetectionSet,
    clip_boxes_xywh,
    clip_detections,
    coco_records_to_detections,
    detection_to_mask,
    detections_to_dict_records,
    dict_records_to_detections,
    filter_by_score,
    filter_detections,
    filter_to_targets,
    gt_info_to_detections,
    jitter_boxes_xywh,
    load_detections,
    mask_to_rle,
    rle_to_mask,
    save_detections_coco_atomic,
    save_detections_dict_atomic,
    select_instances,
    summarize_detections,
    top_k_per_object,
    truncate_boxes_xywh,
)

DET_DIR = Path(__file__).resolve().parents[1] / "fixtures" / "detections"
YOLOX = DET_DIR / "yolox_x_640_lmo_pbr_lmo_bop_test.json"
BOP23 = DET_DIR / "bop23_default_sample_ycbv.json"


@pytest.fixture(scope="module")
def yolox() -> DetectionSet:
    return load_detections(YOLOX)


@pytest.fixture(scope="module")
def bop23() -> DetectionSet:
    return load_detections(BOP23)


def _write(path: Path, obj: object) -> Path:
    path.write_text(json.dumps(obj))
    return path


# ----------------------------------------------------------------------------- real files


def test_yolox_dict_file_known_answer(yolox: DetectionSet) -> None:
    assert yolox.format == "dict"
    assert len(yolox.image_times_s) == 200
    assert len(yolox) == 14776
    assert yolox.obj_ids == [1, 5, 6, 8, 9, 10, 11, 12]
    assert len(yolox.for_image(2, 3)) == 70
    best = yolox.for_image(2, 3, obj_id=5)[0]
    np.testing.assert_array_equal(best.bbox_xywh, [375.75, 226.625, 60.0, 89.875])
    assert round(best.score, 3) == 0.950
    assert best.bbox_xywh.dtype == np.float64
    # Time is per image, identical for every detection of the image.
    assert yolox.inconsistent_time_images == 0
    assert yolox.image_times_s[(2, 3)] == pytest.approx(0.16411649296060205)
    s = summarize_detections(yolox)
    assert s.score_min == pytest.approx(0.0010, abs=1e-4) and s.score_max == pytest.approx(0.979, abs=1e-3)
    assert s.boxes_with_negative_origin == 2605
    assert len(filter_by_score(yolox, 0.5)) == 1444  # docs/method.md §9.5


def test_bop23_coco_sample_known_answer(bop23: DetectionSet) -> None:
    assert bop23.format == "coco"
    assert len(bop23) == 300
    assert {d.scene_id for d in bop23} == {48}
    assert len(bop23.image_times_s) == 21
    assert len(bop23.obj_ids) == 20
    assert bop23.image_keys[-1] == (48, 1120)
    assert len(bop23.for_image(48, 1120)) == 6
    first = bop23.detections[0]
    np.testing.assert_array_equal(first.bbox_xywh, [205.25, 137.0, 129.5, 194.75])
    assert first.obj_id == 1 and first.segmentation_rle is None and detection_to_mask(first) is None


def test_coco_to_hipose_dict_conversion(bop23: DetectionSet) -> None:
    records = detections_to_dict_records(bop23)
    assert list(records)[0] == "48/1" and len(records) == 21 and len(records["48/1120"]) == 6
    first = records["48/1"][0]
    assert first == {"bbox_est": [205.25, 137.0, 129.5, 194.75], "obj_id": 1,
                     "score": 0.9653487205505371, "time": 0.15616297197993845}
    assert sum(len(v) for v in records.values()) == 300
    back = dict_records_to_detections(records, "converted")
    assert len(back) == 300 and back.image_keys == bop23.image_keys


def test_missing_image_raises_keyerror(yolox: DetectionSet) -> None:
    with pytest.raises(KeyError, match="2/99999"):
        yolox.for_image(2, 99999)


def test_gzip_and_format_override(tmp_path: Path, bop23: DetectionSet) -> None:
    gz = tmp_path / "dets.json"  # gzip recognised by content, not by extension
    gz.write_bytes(gzip.compress(BOP23.read_bytes()))
    dets = load_detections(gz, format="bop23")
    assert len(dets) == 300
    with pytest.raises(DetectionFormatError, match="expected a dict"):
        load_detections(BOP23, format="dict")
    with pytest.raises(ValueError, match="unknown detection format"):
        load_detections(BOP23, format="yaml")


# ----------------------------------------------------------------------------- COCO segmentation


def _coco_record(mask: np.ndarray | None, im_id: int = 1, rle_kind: str = "compressed") -> dict:
    record = {"scene_id": 1, "image_id": im_id, "category_id": 3, "bbox": [2.0, 1.0, 4.0, 3.0],
              "score": 0.9, "time": 0.1}
    if mask is not None:
        if rle_kind == "compressed":
            record["segmentation"] = mask_to_rle(mask)
        else:  # uncompressed, as bop_toolkit's binary_mask_to_rle writes it (column-major runs)
            flat = mask.ravel(order="F").astype(np.int8)
            change = np.flatnonzero(np.diff(np.concatenate([[0], flat, [1 - flat[-1]]])))
            runs = np.diff(np.concatenate([[0], change])).tolist()
            record["segmentation"] = {"counts": runs, "size": list(mask.shape)}
    return record


@pytest.mark.parametrize("rle_kind", ["compressed", "uncompressed"])
def test_coco_with_segmentation(tmp_path: Path, rle_kind: str) -> None:
    mask = np.zeros((8, 10), dtype=bool)
    mask[1:4, 2:6] = True
    mask[0, 0] = rle_kind == "uncompressed"  # first run of zeros is 0 when pixel (0, 0) is set
    path = _write(tmp_path / "segm.json", [_coco_record(mask, rle_kind=rle_kind), _coco_record(None, im_id=2)])
    dets = load_detections(path)
    assert summarize_detections(dets).with_segmentation == 1
    decoded = detection_to_mask(dets.detections[0])
    assert decoded is not None and decoded.dtype == np.bool_ and decoded.shape == (8, 10)
    np.testing.assert_array_equal(decoded, mask)
    eager = load_detections(path, decode_masks=True)
    np.testing.assert_array_equal(eager.detections[0].mask, mask)
    assert eager.detections[1].mask is None


def test_rle_roundtrip_matches_pycocotools() -> None:
    rng = np.random.default_rng(0)
    mask = rng.random((31, 17)) > 0.6
    rle = mask_to_rle(mask)
    assert isinstance(rle["counts"], str) and rle["size"] == [31, 17]
    np.testing.assert_array_equal(rle_to_mask(rle), mask)
    ref = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    assert mask_utils.area(ref) == mask.sum()


def test_coco_writer_roundtrip_with_masks(tmp_path: Path) -> None:
    mask = np.zeros((6, 7), dtype=bool)
    mask[2:5, 1:3] = True
    dets = coco_records_to_detections([_coco_record(mask)], "mem")
    out = tmp_path / "out.json.gz"
    save_detections_coco_atomic(out, dets)
    back = load_detections(out)
    np.testing.assert_array_equal(detection_to_mask(back.detections[0]), mask)
    assert back.image_times_s[(1, 1)] == pytest.approx(0.1)


# ----------------------------------------------------------------------------- malformed files


@pytest.mark.parametrize(
    ("content", "pattern"),
    [
        ({"2/3": [{"bbox_est": [1, 2, 3], "obj_id": 1, "score": 0.5, "time": 0.1}]},
         r"key '2/3' record 0: field 'bbox_est' must be a list"),
        ({"2/3": [{"bbox_est": [1, 2, 3, 4], "score": 0.5}]}, r"key '2/3' record 0: missing field 'obj_id'"),
        ({"2-3": []}, r"key '2-3'.*scene_id/im_id"),
        ({"2/3": {"bbox_est": [1, 2, 3, 4]}}, r"key '2/3': expected a list"),
        ({"2/3": [{"bbox_est": [1, 2, -3, 4], "obj_id": 1, "score": 0.5}]}, r"negative width"),
        ({"2/3": [{"bbox_est": [1, 2, 3, 4], "obj_id": 1.5, "score": 0.5}]}, r"'obj_id' must be an integer"),
        ([{"scene_id": 1, "image_id": 1, "category_id": 1, "bbox": [0, 0, 1, 1], "score": 0.1},
          {"scene_id": 1, "image_id": 1, "category_id": 1, "bbox": [0, 0, 1, 1], "score": "high"}],
         r"record 1: field 'score' must be a finite number"),
        ([{"scene_id": 1, "image_id": 1, "bbox": [0, 0, 1, 1], "score": 0.1}],
         r"record 0: missing field 'category_id'"),
        ([{"scene_id": 1, "image_id": 1, "category_id": 1, "bbox": [0, 0, 1, 1], "score": 0.1,
           "segmentation": [[0, 0, 1, 1, 2, 2]]}], r"record 0: field 'segmentation' must be an RLE dict"),
        ([{"scene_id": True, "image_id": 1, "category_id": 1, "bbox": [0, 0, 1, 1], "score": 0.1}],
         r"'scene_id' must be an integer"),
        (7, r"cannot tell the detection format"),
    ],
)
def test_malformed_files_name_the_record(tmp_path: Path, content: object, pattern: str) -> None:
    path = _write(tmp_path / "bad.json", content)
    with pytest.raises(DetectionFormatError, match=pattern) as info:
        load_detections(path)
    assert str(path) in str(info.value)


def test_not_json_and_missing_file(tmp_path: Path) -> None:
    bad = tmp_path / "x.json"
    bad.write_text("{not json")
    with pytest.raises(DetectionFormatError, match="not valid JSON"):
        load_detections(bad)
    with pytest.raises(FileNotFoundError):
        load_detections(tmp_path / "missing.json")


# ----------------------------------------------------------------------------- filters


def test_top_k_and_instances(yolox: DetectionSet) -> None:
    top1 = top_k_per_object(yolox, 1)
    pairs = [(d.scene_id, d.im_id, d.obj_id) for d in top1]
    assert len(pairs) == len(set(pairs))
    assert set(pairs) == {(d.scene_id, d.im_id, d.obj_id) for d in yolox}
    best = top1.for_image(2, 3, obj_id=5)
    assert len(best) == 1 and best[0].score == yolox.for_image(2, 3, obj_id=5)[0].score
    top3 = top_k_per_object(yolox, 3)
    assert len(top1) < len(top3) < len(yolox)
    assert len(select_instances(yolox, "one")) == len(top1)
    assert select_instances(yolox, "many") is yolox
    with pytest.raises(ValueError, match="'one' or 'many'"):
        select_instances(yolox, "some")
    with pytest.raises(ValueError, match="k must be"):
        top_k_per_object(yolox, 0)
    # Multi-instance at the HiPose test threshold: 62 pairs hold more than one box >= 0.5.
    assert len(filter_by_score(yolox, 0.5)) - len(top_k_per_object(filter_by_score(yolox, 0.5), 1)) == 62


def test_filter_to_targets(yolox: DetectionSet) -> None:
    targets = [{"im_id": 3, "inst_count": 1, "obj_id": 5, "scene_id": 2}]
    only = filter_to_targets(yolox, targets)
    assert {d.obj_id for d in only} == {5} and only.image_keys == [(2, 3)]
    assert len(only) == len(yolox.for_image(2, 3, obj_id=5))
    limited = filter_to_targets(yolox, [(2, 3, 5, 1)], limit_to_inst_count=True)
    assert len(limited) == 1 and limited.detections[0].score == pytest.approx(0.9502661228179932)
    with pytest.raises(ValueError, match="target 0"):
        filter_to_targets(yolox, [{"scene_id": 2}])


def test_filter_detections_combined(yolox: DetectionSet) -> None:
    hipose_test = filter_detections(yolox, min_score=0.5)
    assert len(hipose_test) == 1444 and min(d.score for d in hipose_test) >= 0.5
    targets = [{"im_id": 3, "inst_count": 1, "obj_id": 5, "scene_id": 2}]
    one = filter_detections(yolox, min_score=0.5, targets=targets, top_k=1, image_size=(640, 480))
    assert len(one) == 1 and one.image_keys == [(2, 3)]
    np.testing.assert_array_equal(one.detections[0].bbox_xywh, [375.75, 226.625, 60.0, 89.875])
    assert filter_detections(yolox) is yolox


def test_clip_boxes_known_answer_and_batch() -> None:
    boxes = np.array([[-10.0, -5.0, 30.0, 20.0], [630.0, 470.0, 20.0, 20.0], [700.0, 10.0, 5.0, 5.0]])
    clipped = clip_boxes_xywh(boxes, 640, 480)
    np.testing.assert_allclose(clipped, [[0, 0, 20, 15], [630, 470, 10, 10], [640, 10, 0, 5]])
    batched = clip_boxes_xywh(np.stack([boxes, boxes]), 640, 480)
    assert batched.shape == (2, 3, 4)
    np.testing.assert_allclose(batched[1], clipped)
    assert clip_boxes_xywh(boxes.astype(np.float32), 640, 480).dtype == np.float64
    with pytest.raises(ValueError, match=r"\(\.\.\., 4\)"):
        clip_boxes_xywh(np.zeros((2, 3)), 640, 480)


def test_truncate_boxes_like_hipose(yolox: DetectionSet) -> None:
    boxes = yolox.boxes_xywh()
    truncated = truncate_boxes_xywh(boxes)
    assert truncated.dtype == np.int64 and truncated.shape == boxes.shape
    expected = np.array([[int(v) for v in box] for box in boxes[:200]])  # HiPose: int() per coordinate
    np.testing.assert_array_equal(truncated[:200], expected)
    np.testing.assert_array_equal(truncate_boxes_xywh(np.array([[-0.5, 1.9, 2.0, -3.7]])), [[0, 1, 2, -3]])


def test_clip_detections_real_file(yolox: DetectionSet) -> None:
    clipped = clip_detections(yolox, 640, 480)
    boxes = clipped.boxes_xywh()
    assert np.all(boxes[:, :2] >= 0) and np.all(boxes[:, 0] + boxes[:, 2] <= 640 + 1e-9)
    assert np.all(boxes[:, 1] + boxes[:, 3] <= 480 + 1e-9) and np.all(boxes[:, 2:] > 0)
    assert summarize_detections(clipped).boxes_with_negative_origin == 0


# ----------------------------------------------------------------------------- GT oracle and writer


def _gt_info() -> dict:
    return {
        (2, 3): [(5, [376, 226, 60, 92], 0.9), (1, [-1, -1, -1, -1], 0.0), (8, [10, 20, 30, 40], 0.05)],
        (2, 8): [(5, [100, 100, 50, 50], 1.0)],
    }


def test_gt_oracle_exact_and_filters() -> None:
    dets = gt_info_to_detections(_gt_info())
    assert dets.format == "gt_oracle" and len(dets) == 3  # invisible instance dropped
    np.testing.assert_array_equal(dets.for_image(2, 3, obj_id=5)[0].bbox_xywh, [376, 226, 60, 92])
    assert len(gt_info_to_detections(_gt_info(), min_visib_fract=0.1)) == 2

    class Info:  # attribute access, like hipose_bop.data GtInfo
        bbox_visib = (1, 2, 3, 4)
        visib_fract = 0.5

    from_records = gt_info_to_detections({(1, 1): [(7, Info())]})
    np.testing.assert_array_equal(from_records.detections[0].bbox_xywh, [1, 2, 3, 4])
    with pytest.raises(ValueError, match="image 1/1 instance 0"):
        gt_info_to_detections({(1, 1): [(7,)]})


def test_gt_oracle_jitter_is_seeded() -> None:
    a = gt_info_to_detections(_gt_info(), jitter_seed=3).boxes_xywh()
    b = gt_info_to_detections(_gt_info(), jitter_seed=3).boxes_xywh()
    c = gt_info_to_detections(_gt_info(), jitter_seed=4).boxes_xywh()
    exact = gt_info_to_detections(_gt_info()).boxes_xywh()
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c) and not np.allclose(a, exact)
    # Bounded by the jitter fractions: centre within 10 % of the size, sides within 10 %.
    centre_shift = np.abs((a[:, :2] + a[:, 2:] / 2) - (exact[:, :2] + exact[:, 2:] / 2))
    assert np.all(centre_shift <= 0.1 * exact[:, 2:] + 1e-9)
    assert np.all(np.abs(a[:, 2:] / exact[:, 2:] - 1) <= 0.1 + 1e-9)


def test_jitter_batch_and_bad_input() -> None:
    boxes = np.tile([[10.0, 10.0, 20.0, 40.0]], (1000, 1))
    out = jitter_boxes_xywh(boxes, seed=0, shift_frac=0.2, scale_frac=0.0)
    assert out.shape == (1000, 4) and out.dtype == np.float64
    np.testing.assert_allclose(out[:, 2:], boxes[:, 2:])
    assert abs(np.mean(out[:, 0] - boxes[:, 0])) < 0.5  # zero-mean shift
    with pytest.raises(ValueError, match="scale_frac"):
        jitter_boxes_xywh(boxes, seed=0, scale_frac=1.5)


def test_dict_writer_roundtrip(tmp_path: Path, yolox: DetectionSet) -> None:
    subset = filter_by_score(yolox, 0.5)
    out = tmp_path / "sub" / "dets.json"
    save_detections_dict_atomic(out, subset)
    assert not list(out.parent.glob(".*tmp"))  # temp file renamed away
    back = load_detections(out)
    assert back.format == "dict" and len(back) == len(subset)
    assert back.image_keys == yolox.image_keys  # images left without detections stay covered
    for key in subset.image_keys:  # the writer groups per image in numeric key order
        got = np.array([d.bbox_xywh for d in back.by_image()[key]]).reshape(-1, 4)
        want = np.array([d.bbox_xywh for d in subset.by_image()[key]]).reshape(-1, 4)
        np.testing.assert_array_equal(got, want)
    assert back.image_times_s == pytest.approx(subset.image_times_s)
    text = out.read_text().splitlines()
    assert text[1].startswith('  "2/3": [')


def test_unknown_time_is_nan_and_written_as_minus_one(tmp_path: Path) -> None:
    det = Detection(1, 2, 3, np.array([0.0, 0.0, 1.0, 1.0]), 0.5, math.nan)
    dets = DetectionSet([det], {(1, 2): math.nan}, "dict")
    out = tmp_path / "d.json"
    save_detections_dict_atomic(out, dets)
    assert json.loads(out.read_text())["1/2"][0]["time"] == -1.0
    assert math.isnan(load_detections(out).image_times_s[(1, 2)])
    assert summarize_detections(load_detections(out)).time_s_min is None


# ----------------------------------------------------------------------------- CLI


def test_cli_summary_text_and_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["detections", str(YOLOX)]) == 0
    text = capsys.readouterr().out
    assert "format:      dict" in text and "14776" in text and "1, 5, 6, 8, 9, 10, 11, 12" in text
    assert cli_main(["detections", str(BOP23), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["format"] == "coco" and summary["detections"] == 300 and summary["images"] == 21


def test_cli_filters(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    targets = _write(tmp_path / "t.json", [{"im_id": 3, "inst_count": 1, "obj_id": 5, "scene_id": 2}])
    assert cli_main(["detections", str(YOLOX), "--json", "--min-score", "0.5", "--targets", str(targets)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["images"] == 1 and summary["obj_ids"] == [5] and summary["detections"] == 1


def test_cli_bad_file_exit_code(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = _write(tmp_path / "bad.json", [{"scene_id": 1}])
    assert cli_main(["detections", str(bad)]) == 2
    assert "record 0" in capsys.readouterr().err
