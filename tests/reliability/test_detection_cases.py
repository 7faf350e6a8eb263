"""Malformed detection files, table-driven through ``hipose-bop detections`` (exit 2, one line naming
the file and the record), zero-size boxes warned, and hypothesis properties of the CSV and detection
parsers: any input either parses to valid records or raises ValueError naming the file."""

from __future__ import annotations

import gzip
import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hipose_bop.detections import load_detections, mask_to_rle
from hipose_bop.results import BOP19_HEADER, load_bop19_csv, validate_bop19_csv

from .conftest import CliResult, changed, snapshot


def _coco(**overrides: object) -> bytes:
    record = {"scene_id": 2, "image_id": 3, "category_id": 5, "bbox": [10, 20, 30, 40], "score": 0.9, "time": 0.1}
    record.update(overrides)
    return json.dumps([record]).encode()


GOOD_RLE = mask_to_rle(np.pad(np.ones((2, 2), bool), 1))  # 4x4 mask
# (case id, file name, bytes, fragment of the one-line message)
DETECTION_CASES: list[tuple[str, str, bytes, str]] = [
    ("rle_garbage_string", "d.json", _coco(segmentation={"counts": "garbage!!", "size": [4, 4]}),
     "record 0: segmentation 'counts' is not a valid compressed"),
    ("rle_short_string", "d.json", _coco(segmentation={"counts": "52", "size": [4, 4]}),
     "record 0: segmentation 'counts' runs must be >= 0 and sum to H * W = 16"),
    ("rle_empty_string", "d.json", _coco(segmentation={"counts": "", "size": [4, 4]}), "sum to H * W = 16"),
    ("rle_list_wrong_sum", "d.json", _coco(segmentation={"counts": [1, 2, 3], "size": [4, 4]}), "sum to H * W"),
    ("rle_list_negative", "d.json", _coco(segmentation={"counts": [-1, 17], "size": [4, 4]}), ">= 0"),
    ("rle_size_text", "d.json", _coco(segmentation={"counts": GOOD_RLE["counts"], "size": ["x", 640]}),
     "record 0: segmentation 'size' must be [H, W]"),
    ("rle_size_three", "d.json", _coco(segmentation={"counts": GOOD_RLE["counts"], "size": [4, 4, 1]}),
     "record 0: segmentation 'size'"),
    ("bbox_negative", "d.json", _coco(bbox=[0, 0, -1, 4]), "record 0: field 'bbox' has a negative width"),
    ("bbox_nan", "d.json", _coco(bbox=[0, 0, float("nan"), 4]), "record 0: field 'bbox' must be a finite number"),
    ("score_text", "d.json", _coco(score="0.9"), "record 0: field 'score'"),
    ("not_utf8", "d.json", b'[{"scene_id": 2, "x": "\xff"}]', "not UTF-8"),
    ("truncated_gz", "d.json.gz", gzip.compress(_coco())[:30], "truncated or corrupt gzip"),
    ("gz_not_gzip", "d.json.gz", _coco(), "not gzip"),
    ("gz_body_garbage", "d.json.gz", b"\x1f\x8b" + b"garbage" * 4, "gzip"),
    ("json_truncated", "d.json", _coco()[:25], "not valid JSON"),
    ("deep_nesting", "d.json", b"[" * 100000 + b"]" * 100000, "d.json"),
]


@pytest.mark.parametrize(("case", "name", "content", "fragment"), DETECTION_CASES,
                         ids=[c[0] for c in DETECTION_CASES])
def test_malformed_detection_file_refused(case: str, name: str, content: bytes, fragment: str, tmp_path: Path,
                                          cli: Callable[..., CliResult]) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    before = snapshot(tmp_path)
    result = cli("detections", path)
    assert result.rc == 2, (result.out, result.err)
    lines = [ln for ln in result.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in result.err and str(path) in lines[0], result.err
    assert fragment in lines[0], lines[0]
    assert changed(before, snapshot(tmp_path)) == []


def test_detection_folder_refused(tmp_path: Path, cli: Callable[..., CliResult]) -> None:
    result = cli("detections", tmp_path)
    assert result.rc == 2 and str(tmp_path) in result.err and "folder" in result.err


def test_valid_rle_and_zero_size_box_warning(tmp_path: Path, cli: Callable[..., CliResult]) -> None:
    path = tmp_path / "ok.json"
    path.write_bytes(_coco(segmentation=GOOD_RLE, bbox=[5, 5, 0, 3]))
    result = cli("detections", path)
    assert result.rc == 0, result.err
    assert "masks:       1" in result.out
    assert "warning:" in result.err and "zero width or height" in result.err and "record 0" in result.err


# ------------------------------------------------------------------------------------ properties

_CSV_TOKENS = st.sampled_from(["2", "3", "5", "-1", "1.0", "0", "inf", "nan", "x", "", " ", "1e400", "1 0 0",
                               "1 0 0 0 1 0 0 0 1", "0 0 0 0 0 0 0 0 0", "-1 0 0 0 1 0 0 0 1", "1 2 3", "\u00e9"])


@st.composite
def _csv_lines(draw: st.DrawFn) -> str:
    fields = draw(st.lists(_CSV_TOKENS, min_size=1, max_size=9))
    return ",".join(fields)


@settings(max_examples=150, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(lines=st.lists(_csv_lines(), max_size=6), header=st.booleans())
def test_csv_parser_property(lines: list[str], header: bool, tmp_path: Path) -> None:
    from hipose_bop.results import rotation_problem

    path = tmp_path / "p_lmo-test.csv"
    path.write_text("\n".join(([BOP19_HEADER] if header else []) + lines), encoding="utf-8")
    problems = validate_bop19_csv(path, check_name=False)
    try:
        estimates = load_bop19_csv(path)
    except ValueError as error:
        assert str(path) in str(error)
        assert problems, "load refused what validate accepted"
        return
    # what loads has no line-level error (load does not check the per-image time rule nor emptiness)
    assert all(p.line is None and p.field in ("content", "time") for p in problems if p.severity == "error")
    for est in estimates:  # whatever loads is a finite, rotation, finite-time estimate
        assert np.all(np.isfinite(est.R)) and np.all(np.isfinite(est.t_mm))
        assert math.isfinite(est.score) and math.isfinite(est.time_s)
        assert rotation_problem(est.R) is None


_JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-5, 700) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=6),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=4), children, max_size=4),
    max_leaves=12,
)


@st.composite
def _coco_records(draw: st.DrawFn) -> list[dict]:
    records = []
    for _ in range(draw(st.integers(0, 3))):
        record = {"scene_id": draw(st.integers(-1, 3) | _JSON_VALUES), "image_id": draw(st.integers(0, 3)),
                  "category_id": draw(st.integers(0, 3)), "score": draw(st.floats(0, 1) | _JSON_VALUES),
                  "bbox": draw(st.lists(st.floats(-5, 50) | _JSON_VALUES, min_size=3, max_size=5)),
                  "segmentation": draw(st.none() | st.fixed_dictionaries(
                      {"counts": st.text(alphabet="0123456789:;<=>?@ABCDEFGHIJKLMNOPQRSTUVWXYZ[]^_`abcdefghijklmno!",
                                         max_size=8) | st.lists(st.integers(-2, 20), max_size=5),
                       "size": st.lists(st.integers(0, 5) | _JSON_VALUES, min_size=1, max_size=3)}))}
        records.append(record)
    return records


@settings(max_examples=80, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=_coco_records() | _JSON_VALUES)
def test_detection_parser_property(data: object, tmp_path: Path) -> None:
    from pycocotools import mask as mask_utils

    from hipose_bop.detections import rle_to_mask

    path = tmp_path / "p.json"
    path.write_text(json.dumps(data))
    try:
        dets = load_detections(path)
    except ValueError as error:
        assert str(path) in str(error)
        return
    for det in dets.detections:
        assert np.all(np.isfinite(det.bbox_xywh)) and np.all(det.bbox_xywh[2:] >= 0)
        if det.segmentation_rle is not None:  # accepted RLEs decode, with the declared size
            mask = rle_to_mask(det.segmentation_rle)
            assert mask.shape == tuple(det.segmentation_rle["size"])
            if isinstance(det.segmentation_rle["counts"], str):
                rle = {"counts": det.segmentation_rle["counts"].encode(), "size": det.segmentation_rle["size"]}
                assert int(mask_utils.area(rle)) == int(mask.sum())
