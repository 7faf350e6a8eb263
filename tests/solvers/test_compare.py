"""compare_solvers table, its files, and the compare-solvers / simulate-predictions CLI."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from solvers_synthetic import random_case

from hipose_bop.solvers import Prediction, SolverObject, expand_variant_names
from hipose_bop.solvers.compare import add_error_mm, adi_error_mm, compare_solvers, write_comparison


@pytest.fixture(scope="module")
def objects(tables, encoding):
    vertices = encoding[0][::20]
    return {1: SolverObject(1, tables, model_points_mm=vertices, diameter_mm=160.0, icp_points_mm=vertices)}


@pytest.fixture(scope="module")
def predictions(code_points):
    out = []
    for i in range(6):
        xyz, mask, prob, R, t = random_case(np.random.default_rng(500 + i), code_points, n=800, outlier_rate=0.45)
        out.append(Prediction(xyz, mask, prob, obj_id=1, im_id=i, R_gt=R, t_gt_mm=t))
    return out


def test_add_and_adi_known_answers():
    pts = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 2.0, 0], [0, -2.0, 0]])
    I = np.eye(3)
    assert add_error_mm(I, np.array([0, 0, 3.0]), I, np.zeros(3), pts) == pytest.approx(3.0)
    flip = np.diag([-1.0, -1.0, 1.0])  # a 180 deg turn maps this point set onto itself
    assert add_error_mm(flip, np.zeros(3), I, np.zeros(3), pts) == pytest.approx(3.0)
    assert adi_error_mm(flip, np.zeros(3), I, np.zeros(3), pts) == pytest.approx(0.0)


def test_compare_table_and_files(tmp_path, predictions, objects):
    table = compare_solvers(predictions, ["hipose", "A0", "A1_n10_it200", "bit12"], objects, progress=False)
    rows = {r.variant: r for r in table.rows}
    assert list(rows) == ["hipose", "A0", "A1_n10_it200", "bit12"]
    assert all(r.n_instances == 6 for r in rows.values())
    assert rows["hipose"].add_s_recall_pct == 100.0
    assert rows["hipose"].median_rot_err_deg < rows["A0"].median_rot_err_deg
    assert rows["hipose"].p95_time_ms >= rows["hipose"].median_time_ms > 0
    precision = {p.variant: p for p in table.precision}
    assert set(precision) == {"hipose", "bit12"}
    assert len(precision["hipose"].per_level) == 7 and len(precision["bit12"].per_level) == 5
    assert precision["hipose"].final > precision["hipose"].per_level[0]
    paths = write_comparison(table, str(tmp_path), "cmp")
    with open(paths[0]) as handle:
        parsed = list(csv.DictReader(handle))
    assert [r["variant"] for r in parsed] == list(rows)
    assert "it 7" in open(paths[2]).read()


def test_failures_count_as_misses(objects, code_points):
    xyz, mask, prob, R, t = random_case(np.random.default_rng(600), code_points, n=50)
    mask = np.zeros(50)
    table = compare_solvers([Prediction(xyz, mask, prob, 1, R_gt=R, t_gt_mm=t)], ["A0"], objects, progress=False)
    row = table.rows[0]
    assert row.n_success == 0 and row.add_s_recall_pct == 0.0 and row.median_trans_err_mm == np.inf


def test_bad_inputs(predictions, objects, code_points):
    xyz, mask, prob, _, _ = random_case(np.random.default_rng(601), code_points, n=50)
    with pytest.raises(ValueError, match="no GT pose"):
        compare_solvers([Prediction(xyz, mask, prob, 1)], ["A0"], objects, progress=False)
    with pytest.raises(ValueError, match="no SolverObject for obj_id 7"):
        compare_solvers([Prediction(xyz, mask, prob, 7, R_gt=np.eye(3), t_gt_mm=np.zeros(3))], ["A0"], objects)
    with pytest.raises(ValueError, match="unknown solver variant"):
        compare_solvers(predictions, ["A9"], objects, progress=False)


def test_variant_presets_expand():
    names = expand_variant_names(["table1", "A0", "bit_sweep"])
    assert names[:7] == ["A0", "A1", "A2", "B0", "B1", "B2", "C0"]
    assert names.count("A0") == 1 and names[-1] == "bit16" and len(names) == 19
    assert len(expand_variant_names(["ransac_grid"])) == 18


def test_cli_simulate_then_compare_on_real_frame(tmp_path, lmo_frame_with_codes):
    from hipose_bop.cli import main

    common = ["--datasets-root", str(lmo_frame_with_codes), "--dataset", "lmo"]
    out = tmp_path / "sim.npz"
    assert main(["simulate-predictions", *common, "--out", str(out)]) == 0
    assert main(
        ["compare-solvers", *common, "--predictions", str(out), "--variants", "hipose", "A0",
         "--out-dir", str(tmp_path), "--stem", "real"]
    ) == 0
    rows = list(csv.DictReader(open(tmp_path / "real.csv")))
    assert [r["variant"] for r in rows] == ["hipose", "A0"] and rows[0]["n_instances"] == "1"
    assert float(rows[0]["add_s_recall_pct"]) == 100.0


def test_cli_errors_are_reported(tmp_path, lmo_frame_root, capsys):
    from hipose_bop.cli import main

    code = main(["compare-solvers", "--datasets-root", str(lmo_frame_root), "--dataset", "lmo"])
    assert code == 2 and "encode-missing" in capsys.readouterr().err
    code = main(
        ["compare-solvers", "--datasets-root", str(lmo_frame_root), "--dataset", "lmo", "--encode-missing",
         "--predictions", str(tmp_path / "missing.npz")]
    )
    assert code == 2 and "not found" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_encode_missing_on_the_fly(tmp_path, lmo_frame_root):
    from hipose_bop.cli import main

    args = ["compare-solvers", "--datasets-root", str(lmo_frame_root), "--dataset", "lmo", "--encode-missing",
            "--variants", "default", "--out-dir", str(tmp_path)]
    assert main(args) == 0
    assert (tmp_path / "compare_solvers.md").is_file()
