"""``visualize`` (class 9 of "no silent wrong answer"): a re-run that fails part-way (a full disk at
the error numbers or at ``index.html``, an interrupt, a bug) leaves the previous gallery untouched and
complete, and a first run that fails leaves no gallery; an output folder that holds anything but a
gallery is refused, not replaced; an estimate whose object has no GT in the image is drawn as wrong
and counted, its errors n/a.

The dataset is the real LM-O frame with a second model (obj 1, a copy of the can) whose GT is taken
out of the image, and a results CSV: the can at its GT pose and obj 1 120 mm to its right."""

from __future__ import annotations

import errno
import io
import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import numpy as np
import pytest

from hipose_bop.results import PoseEstimate, load_bop19_csv, save_bop19_csv_atomic

from .conftest import TEST_DATA, CliResult, changed, snapshot

SHIFT_MM = 120.0


@pytest.fixture(scope="module")
def frame(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """(datasets root, results CSV, evaluation cache folder with the CSV's error tables)."""
    from hipose_bop.eval.bop19 import compute_error_tables

    base = tmp_path_factory.mktemp("vis_faults")
    root = base / "datasets"
    shutil.copytree(TEST_DATA / "lmo_real_frame", root)
    lmo = root / "lmo"
    for path in [lmo, *lmo.rglob("*")]:
        path.chmod(path.stat().st_mode | 0o200)
    scene_gt = lmo / "test" / "000002" / "scene_gt.json"
    gt = json.loads(scene_gt.read_text())
    gt["3"] = [g for g in gt["3"] if g["obj_id"] != 1]  # obj 1 is not in the image
    scene_gt.write_text(json.dumps(gt))
    info_path = lmo / "models_eval" / "models_info.json"
    info = json.loads(info_path.read_text())
    info["1"] = info["5"]
    info_path.write_text(json.dumps(info))
    shutil.copy(lmo / "models_eval" / "obj_000005.ply", lmo / "models_eval" / "obj_000001.ply")

    can = next(e for e in load_bop19_csv(TEST_DATA / "lmo_test_gt_bop19.csv") if (e.scene_id, e.im_id, e.obj_id)
               == (2, 3, 5))
    ghost = PoseEstimate(2, 3, 1, 0.5, can.R, can.t_mm + np.array([SHIFT_MM, 0.0, 0.0]), can.time_s)
    results = save_bop19_csv_atomic(base / "ghost_lmo-test.csv", [can, ghost])
    cache = base / "cache"
    compute_error_tables(results, root, n_workers=1, cache_dir=cache, progress=False)
    return root, results, cache


def _args(frame: tuple[Path, Path, Path], out: Path, *extra: str) -> list[Any]:
    root, results, cache = frame
    return ["visualize", results, "--datasets-root", root, "--out", out, "--cache-dir", cache, "--quiet", *extra]


@pytest.fixture(scope="module")
def first_gallery(frame: tuple[Path, Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A complete gallery of the CSV (the run a failed re-run must leave as it was)."""
    from hipose_bop.cli import main

    out = tmp_path_factory.mktemp("first") / "gallery"
    assert main([str(a) for a in _args(frame, out)]) == 0
    return out


# ------------------------------------------------------------------------------------ a re-run fails part-way


class _FullRaw(io.FileIO):
    def write(self, data: Any) -> int:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _nth_atomic_write_fails(monkeypatch: pytest.MonkeyPatch, n: int, error: BaseException | None) -> None:
    """The n-th file opened by an atomic writer (1: the picture, 2: its error numbers, 3: index.html)
    is on a full disk (``error`` None) or raises ``error`` when it is opened."""
    real = os.fdopen
    calls = [0]

    def fdopen(fd: int, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        calls[0] += 1
        if calls[0] != n:
            return real(fd, mode, *args, **kwargs)
        if error is not None:
            os.close(fd)
            raise error
        buffered = io.BufferedWriter(_FullRaw(fd, "w"))
        return buffered if "b" in mode else io.TextIOWrapper(buffered, encoding=kwargs.get("encoding"))

    monkeypatch.setattr(os, "fdopen", fdopen)


# name -> (n-th atomic write that fails, the error raised there (None: a full disk), exit code)
RERUN_FAULTS: dict[str, tuple[int, BaseException | None, int]] = {
    "full disk at the error numbers": (2, None, 2),
    "full disk at index.html": (3, None, 2),
    "interrupted at index.html": (3, KeyboardInterrupt("SIGINT"), 130),
    "a bug at index.html": (3, ZeroDivisionError("a bug"), 1),
}


@pytest.mark.parametrize("fault", sorted(RERUN_FAULTS))
def test_a_failed_rerun_leaves_the_previous_gallery(fault: str, frame: tuple[Path, Path, Path], first_gallery: Path,
                                                    tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                    cli: Callable[..., CliResult]) -> None:
    n, error, rc = RERUN_FAULTS[fault]
    out = tmp_path / "gallery"
    shutil.copytree(first_gallery, out)
    before = snapshot(tmp_path)
    _nth_atomic_write_fails(monkeypatch, n, error)
    # A different heat-map range: every file of the re-run differs from the first run's.
    result = cli(*_args(frame, out, "--depth-range-mm", "5"))
    monkeypatch.undo()
    assert result.rc == rc, (fault, result.err)
    assert changed(before, snapshot(tmp_path)) == [], fault  # the old gallery, whole; no stage left beside it
    if rc == 2:
        assert str(out) in result.err and ".tmp" not in result.err, result.err


def test_a_failed_first_run_leaves_no_gallery(frame: tuple[Path, Path, Path], tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch, cli: Callable[..., CliResult]) -> None:
    out = tmp_path / "gallery"
    _nth_atomic_write_fails(monkeypatch, 3, None)
    result = cli(*_args(frame, out))
    monkeypatch.undo()
    assert result.rc == 2, result.err
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("case", ["a foreign file", "a file as --out"])
def test_an_output_folder_that_is_no_gallery_is_refused(case: str, frame: tuple[Path, Path, Path], tmp_path: Path,
                                                        cli: Callable[..., CliResult]) -> None:
    """A whole-folder swap must never take the user's other files with it."""
    out = tmp_path / "out"
    if case == "a foreign file":
        out.mkdir()
        (out / "notes.txt").write_text("mine")
        (out / "index.html").write_text("<html></html>")
    else:
        out.write_text("a file")
    before = snapshot(tmp_path)
    result = cli(*_args(frame, out))
    assert result.rc == 2 and str(out) in result.err, result.err
    assert changed(before, snapshot(tmp_path)) == []


def test_a_rerun_replaces_the_gallery_whole(frame: tuple[Path, Path, Path], first_gallery: Path, tmp_path: Path,
                                            cli: Callable[..., CliResult]) -> None:
    """A successful re-run with fewer rows: no picture of the previous run stays behind."""
    out = tmp_path / "gallery"
    shutil.copytree(first_gallery, out)
    (out / "images" / "000002_000099.png").write_bytes(b"an old run's picture")
    result = cli(*_args(frame, out, "--obj-id", "5"))
    assert result.rc == 0, result.err
    assert sorted(p.name for p in (out / "images").iterdir()) == ["000002_000003.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gallery"]


# ------------------------------------------------------------------------------------ estimates without GT


def test_an_estimate_without_gt_is_drawn_as_wrong_and_counted(frame: tuple[Path, Path, Path], first_gallery: Path,
                                                              capsys: pytest.CaptureFixture) -> None:
    from hipose_bop.visualize import COLORS

    numbers = json.loads((first_gallery / "errors" / "000002_000003.json").read_text())
    by_obj = {e["obj_id"]: e for e in numbers["estimates"]}
    assert sorted(by_obj) == [1, 5]
    assert by_obj[5]["status"] == "both" and by_obj[5]["gt_id"] == 0
    ghost = by_obj[1]
    assert ghost["status"] == "none" and ghost["gt_id"] is None
    assert ghost["error"] is None and ghost["mssd_rel"] is None and ghost["mspd_norm_px"] is None  # n/a
    page = (first_gallery / "index.html").read_text()
    assert "obj 1 (score 0.500): no GT of this object in the image" in page

    picture = imageio.imread(first_gallery / "images" / "000002_000003.png")
    width = picture.shape[1] // 3
    est_panel = picture[:, width:2 * width]
    red = np.all(est_panel == np.asarray(COLORS["none"], np.uint8), axis=2)
    green = np.all(est_panel == np.asarray(COLORS["both"], np.uint8), axis=2)
    assert red.sum() > 100 and green.sum() > 100
    assert np.nonzero(red)[1].mean() > np.nonzero(green)[1].mean() + 20  # drawn to the right of the can


def test_the_cli_counts_the_estimate_without_gt(frame: tuple[Path, Path, Path], tmp_path: Path,
                                                cli: Callable[..., CliResult]) -> None:
    result = cli(*_args(frame, tmp_path / "only1", "--obj-id", "1"))
    assert result.rc == 0, result.err
    assert "1 images, 1 estimates" in result.out
    numbers = json.loads((tmp_path / "only1" / "errors" / "000002_000003.json").read_text())
    assert [(e["obj_id"], e["status"]) for e in numbers["estimates"]] == [(1, "none")]
