"""BOP24 6D detection scoring: AP interpolation, matching, the visibility rule, the per-image cap,
reuse of the BOP19 error tables, the CLI and bad input (the toolkit comparison is test_oracle_bop.py)."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hipose_bop.cli import main
from hipose_bop.data.io import BopFormatError
from hipose_bop.eval import Bop19Config, evaluate_bop19
from hipose_bop.eval.bop24 import (
    Bop24Config,
    _average_time,
    _greedy_assign,
    _select_estimates,
    calc_ap,
    evaluate_bop24,
    score_detection_tables,
)
from hipose_bop.eval.error_tables import ErrorTables, error_columns
from hipose_bop.eval.matching import match_poses
from hipose_bop.results import PoseEstimate, load_bop19_csv, save_bop19_csv_atomic

ORACLE = Path(__file__).resolve().parents[1] / "fixtures" / "oracle" / "bop19" / "inputs"


def _toolkit_calc_ap(rec: np.ndarray, pre: np.ndarray) -> float:
    """bop_toolkit score.calc_ap, transcribed loop for loop."""
    i = np.argsort(rec)
    mrec = np.concatenate(([0], np.array(rec)[i], [1]))
    mpre = np.concatenate(([0], np.array(pre)[i], [0]))
    vals = [np.max(mpre[mrec >= rt]) if np.any(mrec >= rt) else 0.0 for rt in np.linspace(0.0, 1.0, 101)]
    return float(np.mean(vals))


def test_calc_ap_equals_the_toolkit_formula() -> None:
    rng = np.random.default_rng(0)
    assert calc_ap(np.zeros(0), np.zeros(0)) == 0.0
    for _ in range(50):
        n = int(rng.integers(1, 30))
        tp = rng.uniform(size=n) < 0.6
        cum = np.cumsum(tp)
        rec = cum / float(max(1, int(rng.integers(int(cum[-1]), int(cum[-1]) + 5))) or 1)
        pre = cum / np.arange(1, n + 1)
        assert calc_ap(rec, pre) == _toolkit_calc_ap(rec, pre)
    # score.py's own example: TP pattern F T T F T F over 6 GTs.
    tp = np.array([False, True, True, False, True, False])
    rec, pre = np.cumsum(tp) / 6.0, np.cumsum(tp) / np.arange(1, 7)
    assert calc_ap(rec, pre) == pytest.approx(_toolkit_calc_ap(rec, pre), abs=0)


def test_greedy_assign_equals_match_poses_per_threshold() -> None:
    rng = np.random.default_rng(1)
    for _ in range(40):
        n_est, n_gt = int(rng.integers(1, 7)), int(rng.integers(1, 5))
        scores = np.round(rng.uniform(size=n_est), 1)  # ties
        errors = np.round(rng.uniform(0, 10, size=(n_est, n_gt)), 0)  # ties
        errors[rng.uniform(size=errors.shape) < 0.2] = np.inf
        ths = np.array([2.0, 5.0, 8.0])
        assign = _greedy_assign(scores, errors, ths)
        for k, th in enumerate(ths):
            assert assign[k].tolist() == match_poses(scores, errors, th).tolist()


def _tables(rows: list[tuple], gts: list[tuple], diam: float = 100.0) -> ErrorTables:
    cols = error_columns(Bop19Config().vsd_taus)
    err = pd.DataFrame([{**dict(zip(["scene_id", "im_id", "obj_id", "est_id", "gt_id", "score"], r[:6])),
                         **{f"vsd_{k}": np.nan for k in range(10)}, "mssd_mm": r[6], "mspd_px": r[7]}
                        for r in rows], columns=cols)
    g = pd.DataFrame(gts, columns=["scene_id", "im_id", "gt_id", "obj_id", "visib_fract", "im_rank"])
    meta = {"obj_ids": [1], "diameters": {1: diam}, "im_width": 640, "average_time_per_image": -1.0}
    return ErrorTables(err, g, meta)


def test_estimates_matched_to_low_visibility_gt_are_ignored() -> None:
    # Image with 2 GTs of object 1: gt 0 visible, gt 1 at visib 0.05. Three estimates: the best one
    # on gt 1 (ignored, not an FP), one on gt 0 (TP), one far off (FP, lowest score).
    gts = [(0, 0, 0, 1, 0.9, 0), (0, 0, 1, 1, 0.05, 0)]
    rows = [(0, 0, 1, 0, 0, 0.9, 500.0, 500.0), (0, 0, 1, 0, 1, 0.9, 1.0, 1.0),
            (0, 0, 1, 1, 0, 0.8, 1.0, 1.0), (0, 0, 1, 1, 1, 0.8, 500.0, 500.0),
            (0, 0, 1, 2, 0, 0.1, 900.0, 900.0), (0, 0, 1, 2, 1, 0.1, 900.0, 900.0)]
    scores = score_detection_tables(_tables(rows, gts))
    assert scores.num_targets_per_object == {1: 1}
    # Ranked: TP (0.8), FP (0.1): precision 1 up to recall 1 -> AP 1. Were the estimate on the ignored
    # GT (0.9) an FP, the precision at recall 1 would be 0.5 and the AP 0.5.
    assert scores.ap["mssd"][1] == [1.0] * 10 and scores.map_mssd == 1.0
    # The same estimates with that GT visible: two targets, both found.
    visible = score_detection_tables(_tables(rows, [(0, 0, 0, 1, 0.9, 0), (0, 0, 1, 1, 0.5, 0)]))
    assert visible.num_targets_per_object == {1: 2} and visible.map_mssd == 1.0
    # Nothing at all matched for the strictest mm threshold (2 mm) but the two 1 mm estimates.
    far = [(r[0], r[1], r[2], r[3], r[4], r[5], r[6] * 3, r[7]) for r in rows]  # 3, 1500, 2700 mm
    assert score_detection_tables(_tables(far, gts)).ap["mssd_mm"][1][0] == 0.0


def test_ties_across_images_follow_the_targets_order() -> None:
    # Two images, one GT each, equal scores: a TP in the image listed first ranks first.
    rows = [(0, 0, 1, 0, 0, 0.5, 1.0, 1.0), (0, 1, 1, 0, 0, 0.5, 900.0, 900.0)]
    gts_a = [(0, 0, 0, 1, 0.9, 0), (0, 1, 0, 1, 0.9, 1)]
    gts_b = [(0, 0, 0, 1, 0.9, 1), (0, 1, 0, 1, 0.9, 0)]
    ap_tp_first = score_detection_tables(_tables(rows, gts_a)).ap["mssd"][1][0]
    ap_fp_first = score_detection_tables(_tables(rows, gts_b)).ap["mssd"][1][0]
    assert ap_tp_first > ap_fp_first


def test_at_most_100_estimates_per_image_and_times() -> None:
    ests = [PoseEstimate(0, 0, 1 + k % 2, 0.001 * k, np.eye(3), np.zeros(3), 0.5) for k in range(130)]
    ests += [PoseEstimate(0, 1, 1, 0.3, np.eye(3), np.zeros(3), 0.25)]
    kept = _select_estimates(ests, 100)
    assert len(kept) == 101
    assert min(e.score for _, e in kept if e.im_id == 0) == pytest.approx(0.030)
    est_ids = sorted(i for i, e in kept if e.im_id == 0 and e.obj_id == 1)
    assert est_ids == list(range(15, 65))  # est_id = file-order index within (scene, im, obj)
    assert _average_time(kept) == pytest.approx(0.375)
    assert _average_time(kept + [(0, PoseEstimate(0, 2, 1, 0.1, np.eye(3), np.zeros(3), -1.0))]) == -1.0
    with pytest.raises(ValueError, match="scene 0 and image 1"):
        _average_time(kept + [(1, PoseEstimate(0, 1, 1, 0.1, np.eye(3), np.zeros(3), 0.5))])
    assert Bop24Config().estimates_per_image("xyzibd") == 200


def test_bop24_reuses_the_bop19_error_table(tmp_path: Path) -> None:
    csv = ORACLE / "results" / "gtpert_demo-test.csv"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fresh = evaluate_bop24(csv, ORACLE / "datasets", n_workers=1, progress=False)
        evaluate_bop19(csv, ORACLE / "datasets", n_workers=1, progress=False, cache_dir=tmp_path)
        reused = evaluate_bop24(csv, ORACLE / "datasets", n_workers=1, progress=False, cache_dir=tmp_path)
        cached = evaluate_bop24(csv, ORACLE / "datasets", n_workers=1, progress=False, cache_dir=tmp_path)
    assert reused.tables.meta["n_pairs_reused_from_bop19"] > 0
    assert fresh.tables.meta["n_pairs_reused_from_bop19"] == 0
    assert reused.bop_json() == fresh.bop_json() == cached.bop_json()
    cols = ["scene_id", "im_id", "obj_id", "est_id", "gt_id", "score", "mssd_mm", "mspd_px"]
    pd.testing.assert_frame_equal(reused.tables.errors[cols], fresh.tables.errors[cols], check_dtype=False)


def test_cli_evaluate_bop24_and_bad_targets(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    root = tmp_path / "root"
    shutil.copytree(ORACLE / "datasets" / "demo", root / "demo")
    csv = save_bop19_csv_atomic(tmp_path / "gt_demo-test.csv", load_bop19_csv(ORACLE / "results" / "gt_demo-test.csv"))
    assert main(["evaluate", "--task", "bop24", str(csv), "--datasets-root", str(root), "--quiet",
                 "--out", str(tmp_path / "ev")]) == 0
    scores = json.loads((tmp_path / "ev" / "scores_bop24.json").read_text())
    assert scores["bop24_mAP"] == 1.0 and scores["bop24_mAP_mssd_mm"] == 1.0
    details = json.loads((tmp_path / "ev" / "scores_bop24_details.json").read_text())
    assert set(details["ap"]) == {"mssd", "mssd_mm", "mspd"}
    capsys.readouterr()
    (root / "demo" / "test_targets_bop24.json").write_text('[{"scene_id": 0}]')
    assert main(["evaluate", "--task", "bop24", str(csv), "--datasets-root", str(root), "--quiet",
                 "--out", str(tmp_path / "ev2")]) == 2
    err = capsys.readouterr().err
    assert "test_targets_bop24.json" in err and "target 0" in err
    (root / "demo" / "test_targets_bop24.json").unlink()
    with pytest.raises(BopFormatError, match="hipose-bop targets --task bop24"):
        evaluate_bop24(csv, root, n_workers=1, progress=False)


@pytest.mark.slow  # spawns two interpreters
def test_bop24_worker_pool_gives_the_same_scores() -> None:
    csv = ORACLE / "results" / "gtpert_demo-test.csv"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        one = evaluate_bop24(csv, ORACLE / "datasets", n_workers=1, progress=False)
        two = evaluate_bop24(csv, ORACLE / "datasets", n_workers=2, progress=False)
    assert one.bop_json() == two.bop_json()
    cols = ["scene_id", "im_id", "obj_id", "est_id", "gt_id", "mssd_mm", "mspd_px"]
    pd.testing.assert_frame_equal(one.tables.errors[cols], two.tables.errors[cols])
