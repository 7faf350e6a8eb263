"""The table of detection file formats: what derives from it, and how a new format is added."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hipose_bop.cli import build_parser
from hipose_bop.detections import (
    DETECTION_FORMATS,
    FORMATS,
    GT_ORACLE,
    Detection,
    DetectionFormat,
    DetectionFormatError,
    DetectionSet,
    ParseOptions,
    TopLevelItems,
    detect_format,
    format_aliases,
    load_detections,
)


def test_a_new_detection_format_is_one_table_entry(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A made-up format "rows": a JSON list of [scene_id, im_id, obj_id, score, x, y, w, h] rows."""

    def parse_rows(items: TopLevelItems, path: str, options: ParseOptions) -> DetectionSet:
        detections = [Detection(scene_id=row[0], im_id=row[1], obj_id=row[2], score=row[3],
                                bbox_xywh=np.asarray(row[4:8], dtype=np.float64), time_s=math.nan)
                      for _index, row in items]
        return DetectionSet(detections, {d.image_key: math.nan for d in detections}, "rows", path)

    rows = DetectionFormat("rows", top_level="list", expected="a list of [scene, image, obj, score, x, y, w, h]",
                           parse=parse_rows, aliases=("my_detector",))
    monkeypatch.setitem(DETECTION_FORMATS, "rows", rows)  # in the package: one more entry of the table

    path = tmp_path / "rows.json"
    path.write_text("[[1, 2, 5, 0.9, 10, 20, 30, 40], [1, 3, 5, 0.8, 0, 0, 8, 8]]")
    dets = load_detections(path, format="My_Detector")  # any alias, any case
    assert dets.format == "rows" and dets.image_keys == [(1, 2), (1, 3)]
    assert dets.for_image(1, 2)[0].bbox_xywh.tolist() == [10, 20, 30, 40]
    assert format_aliases()["my_detector"] == "rows"
    # "auto" reads a list with the first list format of the table, COCO
    with pytest.raises(DetectionFormatError, match="record 0: expected a dict, got list"):
        load_detections(path)
    # a top level of the wrong kind is refused with the entry's own words
    (tmp_path / "dict.json").write_text("{}")
    with pytest.raises(DetectionFormatError, match=r"top level: expected a list of \[scene, .*, got dict"):
        load_detections(tmp_path / "dict.json", format="rows")


def test_names_aliases_and_detection_derive_from_the_table() -> None:
    assert FORMATS == ("dict", "coco", "gt_oracle")
    assert format_aliases() == {
        "auto": "auto", "dict": "dict", "hipose": "dict", "fcos": "dict", "gdrnet": "dict", "yolox": "dict",
        "coco": "coco", "bop22": "coco", "bop23": "coco", "bop_coco": "coco",
    }
    assert [fmt.top_level for fmt in DETECTION_FORMATS.values()] == ["dict", "list"]
    assert detect_format({}) == "dict" and detect_format([]) == "coco"
    with pytest.raises(DetectionFormatError, match="cannot tell the detection format of a top-level str"):
        detect_format("x")
    with pytest.raises(ValueError, match="top_level must be one of"):
        DetectionFormat("yaml", "mapping", "a mapping", DETECTION_FORMATS["dict"].parse)


def test_gt_oracle_is_a_format_name_but_no_file_format(tmp_path: Path) -> None:
    assert GT_ORACLE in FORMATS and GT_ORACLE not in DETECTION_FORMATS
    path = tmp_path / "d.json"
    path.write_text("[]")
    with pytest.raises(ValueError, match="unknown detection format 'gt_oracle'"):
        load_detections(path, format=GT_ORACLE)


def test_scalar_top_level_messages(tmp_path: Path) -> None:
    path = tmp_path / "s.json"
    path.write_text(' "text"')
    with pytest.raises(DetectionFormatError, match="top level: expected a dict keyed 'scene_id/im_id', got str"):
        load_detections(path, format="dict")
    with pytest.raises(DetectionFormatError, match="top level: expected a list of COCO-style records, got str"):
        load_detections(path, format="coco")
    with pytest.raises(DetectionFormatError, match="cannot tell the detection format of a top-level str"):
        load_detections(path)


def test_cli_format_help_names_every_table_format(capsys: pytest.CaptureFixture[str]) -> None:
    """The CLI spells the names (importing the table at startup would load numpy); they must agree."""
    with pytest.raises(SystemExit):
        build_parser().parse_args(["detections", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "--format FORMAT auto (default), dict or coco" in help_text
    assert all(name in help_text for name in DETECTION_FORMATS)
