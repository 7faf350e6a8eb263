"""The error stage's workers (hipose_bop.eval.workers): per-image measurements in this process, the rule
that decides whether spawning pays off. The spawned pool gives the in-process rows (test_bop24.py) and
survives signals (tests/reliability/test_signals.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hipose_bop.eval import Bop19Config, workers
from hipose_bop.eval.error_tables import error_columns
from hipose_bop.eval.workers import EstimateGroup, ImageJob, WorkerSetup, auto_workers, iter_image_errors
from hipose_bop.geometry import axis_angle_to_matrix
from hipose_bop.results import PoseEstimate, load_bop19_csv


@pytest.fixture(scope="module")
def frame_job(test_data_dir: Path) -> ImageJob:
    """The LM-O frame (scene 2, image 3), object 5: its GT pose and a perturbed one."""
    gt = next(e for e in load_bop19_csv(test_data_dir / "lmo_test_gt_bop19.csv")
              if (e.scene_id, e.im_id, e.obj_id) == (2, 3, 5))
    R = axis_angle_to_matrix(np.array([0.0, 0.0, np.deg2rad(8.0)])) @ gt.R
    ests = [gt, PoseEstimate(2, 3, 5, 0.8, R, gt.t_mm + np.array([12.0, -6.0, 25.0]), gt.time_s)]
    return ImageJob(2, 3, [EstimateGroup(5, [0, 1], [float(e.score) for e in ests], np.stack([e.R for e in ests]),
                                         np.stack([e.t_mm for e in ests]))])


def _setup(root: Path, measurements: tuple[str, ...] = ("vsd", "mssd", "mspd")) -> WorkerSetup:
    return WorkerSetup(str(root), "lmo", "test", Bop19Config(), 15.0, None, None, measurements=measurements)


def test_in_process_workers_do_not_share_state(frame_job: ImageJob, lmo_frame_root: Path) -> None:
    """Each in-process iteration has its own worker object: two interleaved iterations with different
    setups (with and without VSD) give the rows each gives alone, and no pool-worker state is left."""
    jobs = [frame_job, frame_job]  # the one image twice
    counts = {(2, 3): {5: 1}}
    setups = [_setup(lmo_frame_root), _setup(lmo_frame_root, ("mssd", "mspd"))]
    alone = [list(iter_image_errors(jobs, s, counts, 1)) for s in setups]
    with_vsd, without_vsd = (iter_image_errors(jobs, s, counts, 1) for s in setups)
    interleaved: list[list] = [[], []]
    for a, b in zip(with_vsd, without_vsd):
        interleaved[0].append(a)
        interleaved[1].append(b)
    assert repr(interleaved) == repr(alone)  # repr: NaN != NaN, but its repr is the same
    assert np.isfinite(alone[0][0][0][0]["vsd_0"]) and np.isnan(alone[1][0][0][0]["vsd_0"])
    assert workers._POOL_WORKER is None


def test_rows_hold_every_column_and_only_the_asked_measurements(frame_job: ImageJob, lmo_frame_root: Path) -> None:
    """One row per estimate and GT of its object, with every error-table column; a measurement not asked
    for is NaN and costs nothing (MSSD and MSPD alone render nothing)."""
    columns = error_columns(Bop19Config().vsd_taus)
    worker = workers.ImageWorker(_setup(lmo_frame_root, ("mssd", "mspd")), {(2, 3): {5: 1}})
    rows, gt_rows = worker.image_errors(frame_job)
    assert len(rows) == 2 and all(set(row) == set(columns) for row in rows)
    assert all(np.isnan(row[f"vsd_{k}"]) for row in rows for k in range(10))
    assert rows[0]["mssd_mm"] == pytest.approx(0.0, abs=1e-6) and rows[1]["mssd_mm"] > 10.0
    assert worker.cpu_renderer is None and worker.renderer is None
    assert [g["obj_id"] for g in gt_rows] == [g.obj_id for g in worker.ds.gt("test", 2, 3)]


def test_no_workers_spawned_for_small_submissions(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(workers.os, "cpu_count", lambda: 8)
    assert auto_workers(None, 40, 200, with_vsd=True) == 1  # ~1 s of work: cheaper than one spawn
    assert auto_workers(None, 40, 200, with_vsd=False) == 1
    assert auto_workers(None, 400, 20_000, with_vsd=True) == 8  # ~2 min of work: all cores
    assert auto_workers(None, 3, 20_000, with_vsd=True) == 3  # at most one per image
    assert auto_workers(2, 40, 10, with_vsd=True) == 2  # an explicit count is honoured
    assert auto_workers(4, 1, 10, with_vsd=True) == 1
