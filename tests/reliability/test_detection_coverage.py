"""Detections that do not cover the targets (failure class 5).

``run`` / ``predict`` read their detection file through ``load_run_detections``: target images the
file does not cover, detections of objects the dataset does not have and of images the split does not
have are reported in ONE warning with the counts and the first of each; a box under 1 px wide or high
(nothing to crop once int()-truncated, as the original does) is dropped by the reader with one warning
that counts them and names the file and the first record, so the network never sees it; NaN or
infinite options (``--min-score``) are refused when parsed."""

from __future__ import annotations

import json
import math
import shutil
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from .conftest import CliResult

BOX = [10.0, 12.0, 30.0, 28.0]


def _dict_rec(obj_id: int = 1, box: list[float] = BOX, score: float = 0.9) -> dict[str, Any]:
    return {"bbox_est": box, "obj_id": obj_id, "score": score, "time": 0.1}


def _coco_rec(scene: int, im: int, obj_id: int = 1, box: list[float] = BOX) -> dict[str, Any]:
    return {"scene_id": scene, "image_id": im, "category_id": obj_id, "bbox": box, "score": 0.9, "time": 0.1}


@pytest.fixture()
def frame_root(lmo_root: Path) -> Path:
    """The real LM-O frame (split "test", scene 2) with a second image 4 (a copy of image 3) and the
    targets: object 5 in images 3 and 4. LM-O has objects 1, 5, 6, 8, 9, 10, 11, 12."""
    scene = lmo_root / "lmo" / "test" / "000002"
    for name in ("scene_camera.json", "scene_gt.json"):
        data = json.loads((scene / name).read_text())
        data["4"] = data["3"]
        (scene / name).write_text(json.dumps(data))
    for folder in ("rgb", "depth"):
        shutil.copy(scene / folder / "000003.png", scene / folder / "000004.png")
    targets = [{"scene_id": 2, "im_id": im, "obj_id": 5, "inst_count": 1} for im in (3, 4)]
    (lmo_root / "lmo" / "test_targets_bop19.json").write_text(json.dumps(targets))
    return lmo_root


# (case id, file content, fragments of the ONE coverage warning)
COVERAGE_CASES: list[tuple[str, Any, list[str]]] = [
    ("dict_target_image_missing", {"2/3": [_dict_rec(5)]},
     ["1 of 2 target image(s) have no entry in the file", "first: scene 2 image 4"]),
    ("coco_target_image_missing", [_coco_rec(2, 4, 5)],
     ["1 of 2 target image(s) have no entry in the file", "first: scene 2 image 3"]),
    ("unknown_object", {"2/3": [_dict_rec(99), _dict_rec(2)], "2/4": [_dict_rec(5)]},
     ["2 detection(s) of object(s) the dataset does not have", "first: scene 2 image 3 object 99"]),
    ("unknown_scene", {"2/3": [_dict_rec(5)], "2/4": [_dict_rec(5)], "7/3": [_dict_rec(5)]},
     ["1 detection(s) of image(s) that split 'test' does not have", "first: scene 7 image 3"]),
    ("unknown_image", [_coco_rec(2, 3, 5), _coco_rec(2, 4, 5), _coco_rec(2, 5, 5)],
     ["1 detection(s) of image(s) that split 'test' does not have", "first: scene 2 image 5"]),
    ("all_at_once", {"2/3": [_dict_rec(99)], "3/3": [_dict_rec(5)]},
     ["1 of 2 target image(s)", "1 detection(s) of object(s)", "1 detection(s) of image(s)"]),
]


def _load(root: Path, path: Path, **options: Any) -> tuple[Any, list[str]]:
    from hipose_bop.data import BopDataset
    from hipose_bop.pipeline import load_run_detections

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        dets = load_run_detections(BopDataset(root, "lmo"), "test", str(path), **options)
    return dets, [str(w.message) for w in caught]


@pytest.mark.parametrize(("case", "content", "fragments"), COVERAGE_CASES, ids=[c[0] for c in COVERAGE_CASES])
def test_coverage_is_one_warning_with_counts(case: str, content: Any, fragments: list[str], tmp_path: Path,
                                             frame_root: Path) -> None:
    path = tmp_path / "dets.json"
    path.write_text(json.dumps(content))
    _, messages = _load(frame_root, path, min_score=0.5)
    coverage = [m for m in messages if "do not cover" in m]
    assert len(coverage) == 1, messages
    assert str(path) in coverage[0] and all(f in coverage[0] for f in fragments), coverage[0]
    assert len(messages) == 1, messages  # nothing else is warned about


def test_a_file_that_covers_the_targets_gives_no_warning(tmp_path: Path, frame_root: Path) -> None:
    path = tmp_path / "dets.json"
    path.write_text(json.dumps({"2/3": [_dict_rec(1)], "2/4": []}))  # an LM-O object, not a target
    dets, messages = _load(frame_root, path, min_score=0.5)
    assert messages == [] and len(dets) == 0


# (case id, box, file format) -- boxes with no pixel once int()-truncated
BAD_BOX_CASES: list[tuple[str, list[float], str]] = [
    ("zero_width_dict", [10.0, 12.0, 0.0, 28.0], "dict"),
    ("zero_height_coco", [10.0, 12.0, 30.0, 0.0], "coco"),
    ("subpixel_width_dict", [10.0, 12.0, 0.5, 28.0], "dict"),
    ("subpixel_height_coco", [10.0, 12.0, 30.0, 0.99], "coco"),
]


@pytest.mark.parametrize(("case", "box", "fmt"), BAD_BOX_CASES, ids=[c[0] for c in BAD_BOX_CASES])
def test_box_without_a_pixel_is_dropped_by_the_reader(case: str, box: list[float], fmt: str, tmp_path: Path,
                                                      frame_root: Path) -> None:
    path = tmp_path / "dets.json"
    if fmt == "dict":
        content: Any = {"2/3": [_dict_rec(5), _dict_rec(5, box), _dict_rec(5, box)], "2/4": [_dict_rec(5)]}
        first = "key '2/3' record 1"
    else:
        content = [_coco_rec(2, 3, 5), _coco_rec(2, 3, 5, box), _coco_rec(2, 4, 5, box), _coco_rec(2, 4, 5)]
        first = "record 1"
    path.write_text(json.dumps(content))
    dets, messages = _load(frame_root, path, min_score=0.5)
    assert sorted((d.im_id, d.obj_id) for d in dets) == [(3, 5), (4, 5)]
    assert len(messages) == 1, messages
    assert str(path) in messages[0] and "2 detection(s) with a box under 1 px" in messages[0], messages[0]
    assert f"dropped (first: {first}" in messages[0], messages[0]


def test_nan_min_score_refused_by_the_library(tmp_path: Path, frame_root: Path) -> None:
    path = tmp_path / "dets.json"
    path.write_text(json.dumps({"2/3": [_dict_rec(5)], "2/4": [_dict_rec(5)]}))
    with pytest.raises(ValueError, match="min_score must be a finite number"):
        _load(frame_root, path, min_score=math.nan)


# (case id, command line after the command, option named in the error)
NAN_OPTION_CASES: list[tuple[str, tuple[str, ...], str]] = [
    ("run_min_score_nan", ("run", "--min-score", "nan"), "--min-score"),
    ("predict_min_score_inf", ("predict", "--min-score", "inf"), "--min-score"),
    ("predict_min_score_minus_inf", ("predict", "--min-score=-inf"), "--min-score"),
    ("detections_min_score_nan", ("detections", "--min-score", "NaN"), "--min-score"),
]


@pytest.mark.parametrize(("case", "argv", "option"), NAN_OPTION_CASES, ids=[c[0] for c in NAN_OPTION_CASES])
def test_non_finite_options_refused_when_parsed(case: str, argv: tuple[str, ...], option: str, tmp_path: Path,
                                                capsys: pytest.CaptureFixture) -> None:
    from hipose_bop.cli import main

    dets = tmp_path / "dets.json"
    dets.write_text("{}")
    if argv[0] == "detections":
        args = [*argv, str(dets)]
    else:
        args = [*argv, "--datasets-root", str(tmp_path), "--dataset", "demo", "--checkpoints",
                str(tmp_path / "absent.pt"), "--out-dir", str(tmp_path / "out"), "--detections", str(dets)]
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    err = capsys.readouterr().err
    assert exit_info.value.code == 2, err
    assert f"argument {option}: expected a finite number" in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()


def test_predict_drops_the_bad_box_instead_of_aborting(tmp_path: Path, frame_root: Path,
                                                       cli: Callable[..., CliResult]) -> None:
    """The zero-width box that used to abort ``predict`` with a message naming neither file nor record."""
    from hipose_bop.pipeline.demo import SHIPPED_DEMO_NETWORK

    path = tmp_path / "dets.json"
    path.write_text(json.dumps({"2/3": [_dict_rec(5, [10.0, 12.0, 0.0, 28.0])], "2/4": []}))
    result = cli("predict", "--datasets-root", frame_root, "--dataset", "lmo", "--checkpoints",
                 SHIPPED_DEMO_NETWORK, "--out-dir", tmp_path / "out", "--detections", path, "--no-progress")
    assert result.rc == 0, result.err
    warned = [ln for ln in result.err.splitlines() if ": warning: " in ln]
    assert len(warned) == 1 and str(path) in warned[0] and "key '2/3' record 0" in warned[0], result.err
    assert "0 predictions for 2 images" in result.out
