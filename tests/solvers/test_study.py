"""Solver study: bootstrap intervals, paired verdicts, tables, GT attachment and the solver-study CLI."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from solvers_synthetic import random_case

from hipose_bop.solvers import Prediction, SolverObject
from hipose_bop.solvers.study import (
    attach_gt,
    bootstrap_mean_ci,
    paired_difference_ci,
    paper_numbers,
    run_solver_study,
    simulator_gaps,
    study_to_dict,
    study_to_markdown,
)

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def objects(tables, encoding):
    vertices = encoding[0][::20]
    return {1: SolverObject(1, tables, model_points_mm=vertices, diameter_mm=160.0, icp_points_mm=vertices)}


@pytest.fixture(scope="module")
def predictions(code_points):
    out = []
    for i in range(8):
        rate = 0.3 if i < 4 else 0.97  # half easy, half nearly all outliers: mixed hits
        xyz, mask, prob, R, t = random_case(np.random.default_rng(900 + i), code_points, n=600, outlier_rate=rate)
        out.append(Prediction(xyz, mask, prob, obj_id=1, im_id=i, R_gt=R, t_gt_mm=t))
    return out


def test_bootstrap_known_answers():
    constant = bootstrap_mean_ci([50.0] * 10, n_boot=200, seed=1)
    assert (constant.value, constant.lo, constant.hi) == (50.0, 50.0, 50.0)
    values = np.r_[np.zeros(50), np.full(50, 100.0)]
    a, b = bootstrap_mean_ci(values, seed=3), bootstrap_mean_ci(values, seed=3)
    assert a == b and a.value == 50.0 and 38 < a.lo < 45 and 55 < a.hi < 62  # binomial SE 5 points
    same = paired_difference_ci(values, values)
    assert (same.value, same.lo, same.hi) == (0.0, 0.0, 0.0)
    better = paired_difference_ci(values + 10.0, values)
    assert better.lo == better.hi == 10.0
    with pytest.raises(ValueError, match="shapes"):
        paired_difference_ci([1.0], [1.0, 2.0])


def test_study_on_tiny_prediction_set(predictions, objects):
    study = run_solver_study(predictions, objects, ["A0", "A2", "B0", "bit8"], n_boot=300, seed=0, progress=False)
    assert set(study.add_s) == {"A0", "A2", "B0", "bit8"} and study.n_instances == 8
    for iv in study.add_s.values():
        assert iv.lo <= iv.value <= iv.hi
    rows = {r.variant: r for r in study.comparison.rows}
    assert study.add_s["A2"].value == pytest.approx(rows["A2"].add_s_recall_pct)
    assert 0 < rows["A2"].add_s_recall_pct < 100  # the easy half is solved, the hopeless half is not
    assert len(study.precision["A2"]) == len(study.comparison.precision[0].per_level)
    pairs = {(d.a, d.b): d for d in study.pairwise}
    assert set(pairs) >= {("A0", "A2"), ("A0", "B0"), ("A2", "B0"), ("bit8", "A2")}
    for d in study.pairwise:
        assert d.verdict == ("tie" if d.diff.lo <= 0 <= d.diff.hi else (d.a if d.diff.lo > 0 else d.b))
    paper = paper_numbers(REPO / "baselines")
    assert paper["table1"]["A2"] == 89.62 and paper["table2"]["1"] == 66.1 and paper["fig4"]["8"] == 89.59
    md = study_to_markdown(study, paper, extra={"sim": study}, notes=["sim: the same study, as a stand-in"])
    assert "| A2 | 89.62 |" in md and "demo network" in md and "### Figure 4" in md and "| 8 | 89.59 |" in md
    assert "- sim: the same study" in md
    json.dumps(study_to_dict(study))
    gaps = simulator_gaps(study, study)
    assert gaps["within"] and gaps["max_abs_gap_pts"] == 0.0


def test_attach_gt_and_cli_on_real_frame(tmp_path, lmo_frame_with_codes):
    from hipose_bop.cli import main
    from hipose_bop.data import BopDataset
    from hipose_bop.solvers import load_predictions, save_predictions

    common = ["--datasets-root", str(lmo_frame_with_codes), "--dataset", "lmo"]
    sim_file = tmp_path / "sim.npz"
    assert main(["simulate-predictions", *common, "--preset", "mild", "--out", str(sim_file)]) == 0
    (sim,) = load_predictions(sim_file)
    dataset = BopDataset(lmo_frame_with_codes, "lmo")
    K = dataset.camera("test", sim.scene_id, sim.im_id).K
    uv = (K @ sim.t_gt_mm)[:2] / sim.t_gt_mm[2]
    # A record as `hipose-bop predict` writes it: a box, no GT.
    bare = replace(sim, R_gt=None, t_gt_mm=None, box_xywh=np.r_[uv - 40, 80, 80])
    save_predictions(tmp_path / "pred" / "predictions" / "000002_000003.npz", [bare])
    (matched,) = attach_gt([bare], dataset, "test")
    np.testing.assert_array_equal(matched.R_gt, sim.R_gt)
    far = replace(bare, box_xywh=np.r_[uv + 100, 50, 50])
    assert attach_gt([far], dataset, "test") == []
    out = tmp_path / "study"
    args = ["solver-study", "--predictions", str(tmp_path / "pred"), *common, "--out", str(out), "--variants", "A0",
            "A2", "--n-boot", "50", "--fit-predictions", str(tmp_path / "pred"), "--baselines", str(REPO / "baselines"),
            "--per-object"]
    assert main(args) == 0
    report = json.loads((out / "solver_study.json").read_text())
    assert [v["variant"] for v in report["network"]["variants"]] == ["A0", "A2"]
    assert set(report["fit"]["gaps"]["add_s_gap_pts"]) == {"A0", "A2"}
    assert report["fit"]["config"]["bit_hazard"] is not None
    assert (out / "demo_network_simulator.json").is_file() and set(report["fit_per_object"]["configs"]) == {"5"}
    assert "fitted simulator: the measured error model" in (out / "solver_study.md").read_text()


def test_cli_bad_prediction_folder(tmp_path, lmo_frame_root, capsys):
    from hipose_bop.cli import main

    code = main(["solver-study", "--predictions", str(tmp_path), "--datasets-root", str(lmo_frame_root),
                 "--dataset", "lmo", "--out", str(tmp_path / "o")])
    assert code == 2 and "no prediction files" in capsys.readouterr().err
