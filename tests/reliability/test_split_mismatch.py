"""A split or an image set that does not match the results (failure class 3), table-driven on the
committed oracle demo dataset: ``evaluate`` (both tasks) and ``solver-study`` refuse with one line
naming the results, the split and the targets instead of scoring 0; estimates or predictions only
partly outside the targets are warned about with their count, also when the evaluation is cached."""

from __future__ import annotations

import json
import shutil
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from hipose_bop.results import load_bop19_csv, save_bop19_csv_atomic

from .conftest import TEST_DATA, CliResult, changed, snapshot

ORACLE = TEST_DATA / "oracle" / "bop19" / "inputs"


@pytest.fixture()
def root(tmp_path: Path) -> Path:
    """A copy of the oracle demo dataset plus a ``train_pbr`` split with the same scene and image ids
    and other content (the test scenes swapped), as a real dataset's PBR split has."""
    out = tmp_path / "root"
    shutil.copytree(ORACLE / "datasets", out)
    demo = out / "demo"
    for src, dst in (("000000", "000001"), ("000001", "000000")):
        shutil.copytree(demo / "test" / src, demo / "train_pbr" / dst)
    return out


@pytest.fixture()
def gt_csv(tmp_path: Path) -> Path:
    """The oracle's GT submission (32 estimates on the 4 test images; AR 1)."""
    path = tmp_path / "csv" / "gt_demo-test.csv"
    path.parent.mkdir()
    shutil.copy(ORACLE / "results" / "gt_demo-test.csv", path)
    return path


def _shifted(gt_csv: Path, d_im: int) -> Path:
    """The GT submission with every image id moved by ``d_im``: no estimate on a target image."""
    rows = [type(e)(e.scene_id, e.im_id + d_im, e.obj_id, e.score, e.R, e.t_mm, e.time_s)
            for e in load_bop19_csv(gt_csv)]
    return save_bop19_csv_atomic(gt_csv.parent / "shifted_demo-test.csv", rows)


def _predictions(root: Path, tmp_path: Path, split: str | None, boxes: str = "gt") -> Path:
    """A `predict`-style folder: predictions/000000_000000.npz with one bare record (a box, no GT) per
    GT instance of test image (0, 0) and, when ``split`` is given, predictions/inputs.json naming it.
    boxes: "gt" (each record's box is its instance's visible box), "one_off" (the last one is moved
    off every instance) or "all_off"."""
    from hipose_bop.data import BopDataset
    from hipose_bop.solvers import Prediction, save_predictions

    ds = BopDataset(root, "demo")
    rng = np.random.default_rng(0)
    records = []
    pairs = list(zip(ds.gt("test", 0, 0), ds.gt_info("test", 0, 0)))[:3]
    for k, (gt, info) in enumerate(pairs):
        box = np.asarray(info.bbox_visib, dtype=np.float64)
        if boxes == "all_off" or (boxes == "one_off" and k == len(pairs) - 1):
            box = np.array([300.0, 230.0, 4.0, 4.0])
        records.append(Prediction(rng.normal(size=(8, 3)).astype(np.float32), np.full(8, 0.9, np.float32),
                                  np.full((8, 16), 0.5, np.float32), obj_id=gt.obj_id, scene_id=0, im_id=0,
                                  box_xywh=box))
    folder = tmp_path / "pred" / "predictions"
    save_predictions(folder / "000000_000000.npz", records)
    if split is not None:
        (folder / "inputs.json").write_text(json.dumps({"dataset": str((root / "demo").resolve()), "split": split}))
    return folder.parent


@dataclass(frozen=True)
class Case:
    """args(root, gt_csv, tmp_path) -> the command line; the one error line must hold every fragment
    (a callable fragment is called with (root, gt_csv, tmp_path) first)."""

    name: str
    args: Callable[[Path, Path, Path], list[str | Path]]
    fragments: tuple[str | Callable[[Path, Path, Path], str], ...]


def _evaluate(task: str, *extra: str, csv: Callable[[Path], Path] | None = None) -> Callable[..., list]:
    def build(root: Path, gt_csv: Path, tmp_path: Path) -> list[str | Path]:
        return ["evaluate", csv(gt_csv) if csv else gt_csv, "--task", task, "--datasets-root", root,
                "--workers", "1", "--quiet", "--out", tmp_path / "ev", *extra]

    return build


def _study(split: str, recorded: str | None) -> Callable[..., list]:
    def build(root: Path, gt_csv: Path, tmp_path: Path) -> list[str | Path]:
        return ["solver-study", "--predictions", _predictions(root, tmp_path, recorded), "--datasets-root", root,
                "--dataset", "demo", "--split", split, "--out", tmp_path / "study", "--variants", "A0",
                "--n-boot", "10"]

    return build


def _csv(_root: Path, gt_csv: Path, _tmp: Path) -> str:
    return str(gt_csv)


def _shifted_csv(_root: Path, gt_csv: Path, _tmp: Path) -> str:
    return str(gt_csv.parent / "shifted_demo-test.csv")


def _targets(name: str) -> Callable[[Path, Path, Path], str]:
    return lambda root, _csv, _tmp: str(root / "demo" / name)


CASES = [
    # `--split train_pbr` on a test submission: the PBR split has the same ids, so every estimate
    # "falls on" a target image; only the file name tells the splits apart.
    Case("split_train_pbr_bop19", _evaluate("bop19", "--split", "train_pbr"),
         (_csv, "split 'test'", "'train_pbr'")),
    Case("split_train_pbr_bop24", _evaluate("bop24", "--split", "train_pbr"),
         (_csv, "split 'test'", "'train_pbr'")),
    # No estimate on a target image (another image set, another dataset's ids): AR / mAP 0 before.
    Case("no_target_image_bop19", _evaluate("bop19", csv=lambda c: _shifted(c, 10)),
         (_shifted_csv, _targets("test_targets_bop19.json"), "split 'test'", "32 estimates on 4 images",
          "4 target images")),
    Case("no_target_image_bop24", _evaluate("bop24", csv=lambda c: _shifted(c, 10)),
         (_shifted_csv, _targets("test_targets_bop24.json"), "split 'test'", "32 estimates on 4 images",
          "4 target images")),
    # solver-study on predictions that `predict` made on another split.
    Case("study_split_train_pbr", _study("train_pbr", recorded="test"),
         (lambda _r, _c, tmp: str(tmp / "pred" / "predictions" / "inputs.json"), "split 'test'", "'train_pbr'")),
]


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_mismatched_split_or_image_set_is_refused(case: Case, root: Path, gt_csv: Path, tmp_path: Path,
                                                  cli: Callable[..., CliResult]) -> None:
    args = case.args(root, gt_csv, tmp_path)
    before = snapshot(tmp_path)
    result = cli(*args)
    assert result.rc == 2, (result.rc, result.out[-400:], result.err)
    lines = [ln for ln in result.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "error:" in lines[0] and "Traceback" not in result.err, result.err
    for fragment in case.fragments:
        text = fragment(root, gt_csv, tmp_path) if callable(fragment) else fragment
        assert text in lines[0], (text, lines[0])
    assert changed(before, snapshot(tmp_path)) == [], "a refused command wrote something"


def test_split_of_the_same_name_still_evaluates(root: Path, gt_csv: Path, tmp_path: Path,
                                                cli: Callable[..., CliResult]) -> None:
    """`--split` naming the file's own split (or one of its types) is no mismatch."""
    rows = [e for e in load_bop19_csv(gt_csv) if (e.scene_id, e.im_id) == (0, 0)]
    csv = save_bop19_csv_atomic(tmp_path / "one_demo-test.csv", rows)
    result = cli("evaluate", csv, "--task", "bop24", "--datasets-root", root, "--workers", "1", "--quiet",
                 "--out", tmp_path / "ev", "--split", "test")
    assert result.rc == 0, result.err
    assert "warning" not in result.err, result.err


@pytest.mark.parametrize("task", ["bop19", "bop24"])
def test_partly_untargeted_estimates_are_warned_also_from_the_cache(task: str, root: Path, gt_csv: Path,
                                                                    tmp_path: Path,
                                                                    cli: Callable[..., CliResult]) -> None:
    rows = [e for e in load_bop19_csv(gt_csv) if (e.scene_id, e.im_id) == (0, 0)]
    off = [type(e)(e.scene_id, 7, e.obj_id, e.score, e.R, e.t_mm, e.time_s) for e in rows[:2]]
    csv = save_bop19_csv_atomic(tmp_path / "part_demo-test.csv", rows + off)
    args = ("evaluate", csv, "--task", task, "--datasets-root", root, "--workers", "1", "--quiet",
            "--out", tmp_path / "ev")
    for run in ("computed", "cached"):
        result = cli(*args)
        assert result.rc == 0, result.err
        lines = [ln for ln in result.err.splitlines() if "warning:" in ln]
        assert len(lines) == 1, (run, result.err)
        assert str(csv) in lines[0] and "2 estimate(s)" in lines[0] and "image without targets" in lines[0], lines
    assert len(list((tmp_path / "ev" / "cache").glob("errors_*"))) == 1  # the second run was a cache hit


def test_partly_unmatched_predictions_are_warned(root: Path, tmp_path: Path) -> None:
    from hipose_bop.data import BopDataset
    from hipose_bop.solvers.study import load_study_predictions

    folder = _predictions(root, tmp_path, "test", boxes="one_off")
    ds = BopDataset(root, "demo")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        kept = load_study_predictions(folder, ds, "test")
    assert len(kept) == 2 and all(p.has_gt for p in kept)
    messages = [str(w.message) for w in caught]
    assert len(messages) == 1 and str(folder) in messages[0] and "1 of 3 predictions" in messages[0], messages
    assert "split 'test'" in messages[0]
    off = _predictions(root, tmp_path / "off", None, boxes="all_off")
    with pytest.raises(ValueError, match=r"none of the 3 predictions \(on 1 image\(s\)\) matches"):
        load_study_predictions(off, ds, "test")
