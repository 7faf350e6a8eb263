"""Fuzz of the COCO results reader (``load_detections``, the reader of ``evaluate-coco`` and
``compare-detections``): whatever the bytes (plain, gzip, truncated gzip; JSON with huge numbers,
NaN, deep nesting, mutated COCO records), it reads or raises ``DetectionFormatError`` with one line
naming the file, never another exception. Sized to a few seconds."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from hipose_bop.detections import DetectionFormatError, load_detections

_NUMBERS = (st.integers(-3, 5) | st.integers(-(10**400), 10**400) | st.floats(allow_nan=True, allow_infinity=True)
            | st.booleans() | st.none())
_SCALARS = _NUMBERS | st.text(max_size=5)
_VALUES = st.recursive(_SCALARS, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=3), c,
                                                                                     max_size=3), max_leaves=8)
_RLE_CHARS = "0123456789:;<=>?@ABCDEFGHIJKLMNOPQRSTUVWXYZ[\\]^_`abcdefghijklmno!~"


@st.composite
def _record(draw: st.DrawFn) -> dict[str, Any]:
    record: dict[str, Any] = {"scene_id": draw(st.integers(0, 3)), "image_id": draw(st.integers(0, 3)),
                              "category_id": draw(st.integers(0, 3)), "score": draw(st.floats(0, 1)),
                              "bbox": draw(st.lists(st.floats(0, 50), min_size=4, max_size=4)), "time": 0.5}
    if draw(st.booleans()):
        record["segmentation"] = {"counts": draw(st.text(alphabet=_RLE_CHARS, max_size=8)
                                                 | st.lists(st.integers(-2, 20) | _NUMBERS, max_size=4)),
                                  "size": draw(st.lists(st.integers(0, 5) | _NUMBERS, min_size=0, max_size=3))}
    for key in draw(st.lists(st.sampled_from(sorted(record) + ["segmentation"]), max_size=2)):
        if draw(st.booleans()):
            record.pop(key, None)
        else:
            record[key] = draw(_VALUES)
    return record


def _text(data: Any) -> str:
    return json.dumps(data)  # NaN / Infinity are written as the JSON extensions json.loads reads


_DOCUMENTS = (st.lists(_record(), max_size=4).map(_text) | _VALUES.map(_text)
              | st.text(max_size=40) | st.sampled_from(['[{"scene_id": ' + "9" * 5000 + "}]", "[" * 50000,
                                                        '{"1/²": []}', '{"0/0": [], "0/00": []}', "[] []"]))


@st.composite
def _files(draw: st.DrawFn) -> tuple[str, bytes]:
    if draw(st.integers(0, 9)) == 0:
        return draw(st.sampled_from(["r.json", "r.json.gz"])), draw(st.binary(max_size=64))
    raw = draw(_DOCUMENTS).encode("utf-8", "surrogatepass")
    kind = draw(st.sampled_from(["plain", "plain", "gzip", "truncated_gzip", "gzip_plain_name"]))
    if kind == "plain":
        return "r.json", raw
    packed = gzip.compress(raw)
    if kind == "truncated_gzip":
        return "r.json.gz", packed[: draw(st.integers(0, len(packed) - 1))]
    return ("r.json.gz" if kind == "gzip" else "r.json"), packed


@pytest.mark.filterwarnings("ignore:.*box under 1 px:UserWarning")
@settings(max_examples=250, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                                 HealthCheck.too_slow])
@given(file=_files(), fmt=st.sampled_from(["coco", "auto"]))
@example(file=("r.json", b'[{"scene_id": 1, "image_id": 1, "category_id": 1, "bbox": [0, 0, 1, 1], "score": '
               + b"1" * 400 + b"}]"), fmt="coco")
@example(file=("r.json", b'[{"scene_id": ' + b"9" * 5000 + b"}]"), fmt="coco")
@example(file=("r.json", '{"1/²": []}'.encode()), fmt="auto")
def test_coco_reader_reads_or_raises_one_line(file: tuple[str, bytes], fmt: str, tmp_path: Path) -> None:
    name, content = file
    path = tmp_path / name
    path.write_bytes(content)
    try:
        dets = load_detections(path, format=fmt)
    except DetectionFormatError as error:
        message = str(error)
        assert str(path) in message and "\n" not in message, message
        return
    for det in dets:  # what reads is finite, with a non-negative box size
        assert np.all(np.isfinite(det.bbox_xywh)) and np.all(det.bbox_xywh[2:] >= 0) and math.isfinite(det.score)
