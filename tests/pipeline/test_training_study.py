"""The training-recipe study (hipose_bop.pipeline.training_study): its settings are valid configs
that change one factor each, its bookkeeping, and docs/training_study.md made from its report."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from hipose_bop.pipeline import training_study as ts
from hipose_bop.train.config import load_config

REPO = Path(__file__).resolve().parents[2]


def _study(tmp_path: Path) -> ts.StudyConfig:
    return ts.StudyConfig(datasets_root=tmp_path / "datasets", work_dir=tmp_path / "work", steps=1500)


def test_every_setting_is_a_valid_config_one_factor_from_the_shipped_recipe(tmp_path: Path) -> None:
    study = _study(tmp_path)
    assert len({s.run_id for s in study.settings}) == len(study.settings)
    base = dataclasses.asdict(ts.setting_train_config(study, study.settings[0]))
    assert study.settings[0].factor == ts.SHIPPED and not study.settings[0].overrides
    shipped = dataclasses.asdict(load_config("demo_network"))
    for section in ("loss", "optim", "model"):
        assert base[section] == shipped[section]  # the reference is the shipped recipe, shortened
    assert base["schedule"]["iterations"] == 1500 and base["dataset"]["n_points"] == 1024
    for setting in study.settings[1:]:
        config = dataclasses.asdict(ts.setting_train_config(study, setting))
        changed = {(section, key) for section in ("loss", "optim", "model", "dataset", "schedule")
                   for key in base[section] if config[section][key] != base[section][key]}
        touched = {tuple(o.split("=")[0].split(".")) for o in setting.overrides}
        if setting.dataset != "demo":
            touched |= {("dataset", "name")}
        assert changed <= touched and changed, (setting.run_id, changed)
        assert {section for section, _ in changed} <= {"loss", "optim", "model", "dataset", "schedule"}


def test_the_factors_of_the_issue_are_all_there() -> None:
    factors = {(s.factor, s.setting) for s in ts.STUDY_SETTINGS}
    assert {f for f, _ in factors} == {ts.SHIPPED, "bit weights", "learning rate", "points per crop", "crop size",
                                       "training images", "heads"}
    assert (ts.SHIPPED, "seed 1") in factors  # the run-to-run spread
    assert set(ts.STUDY_DATASETS) == {s.dataset for s in ts.STUDY_SETTINGS}


def test_step_wall_time_from_the_throughput_log() -> None:
    rows = [{"step": 50.0, "samples_per_s": 8.0}, {"step": 100.0, "samples_per_s": 4.0},
            {"step": 150.0, "samples_per_s": 0.01}]  # the last interval was paused: it does not count
    assert ts.step_wall_time_s(rows, batch_size=8) == pytest.approx(150 * 8 / 4)
    assert ts.step_wall_time_s([], batch_size=8) == 0.0


def _done(setting: str, bits: tuple[float, float, float], a2: float) -> dict:
    return {"status": "done", "factor": ts.SHIPPED, "setting": setting, "bits 0-5": bits[0], "bits 6-9": bits[1],
            "bits 10-15": bits[2], "a2_add_s_pct": [a2, a2 - 5, a2 + 5], "steps": 1500, "step_wall_time_s": 1800.0}


def test_table_spread_and_doc_block() -> None:
    rows = [_done("seed 0", (0.7, 0.55, 0.5), 40.0), _done("seed 1", (0.68, 0.52, 0.5), 37.5),
            {"status": "pending", "factor": "heads", "setting": "one shared head", "steps": 250}]
    table = ts.study_table_markdown(rows, 1500)
    assert "| shipped recipe | seed 0 | 0.700 | 0.550 | 0.500 | 40.0 [35.0, 45.0] | 1500 | 30 |" in table
    assert "| heads | one shared head | pending | | | | 250/1500 | |" in table
    spread = ts.seed_spread(rows)
    assert spread == pytest.approx({"bits 0-5": 0.02, "bits 6-9": 0.03, "bits 10-15": 0.0, "a2_pts": 2.5})
    assert ts.seed_spread(rows[:1]) is None
    report = {"rows": rows, "steps": 1500, "batch_size": 8, "train_preset": "demo_network", "validation": "v",
              "machine": "m", "seed_spread": spread}
    block = ts.study_doc_block(report, "figures/c.png")
    doc = "# Title\n\nprose\n\n" + block + "\nmore prose\n"
    assert ts.replace_doc_block(doc, block) == doc  # idempotent
    other = ts.study_doc_block({**report, "machine": "other"}, None)
    replaced = ts.replace_doc_block(doc, other)
    assert "prose\n\n" in replaced and replaced.endswith("\nmore prose\n") and "Machine: other" in replaced


def test_the_committed_doc_is_made_from_the_committed_report() -> None:
    report_path = REPO / "reports" / "bench_training_study.json"
    doc_path = REPO / "docs" / "training_study.md"
    if not report_path.is_file():
        pytest.fail("reports/bench_training_study.json is missing (run benchmarks/bench_training_study.py)")
    report = json.loads(report_path.read_text())
    doc = doc_path.read_text()
    block = ts.study_doc_block(report, "figures/training_study_curves.png")
    assert block.strip() in doc, "docs/training_study.md differs from its report; rerun the benchmark --no-train"
