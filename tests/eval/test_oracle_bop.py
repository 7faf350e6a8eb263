"""Our BOP19 and BOP24 evaluations and target lists against the BOP toolkit's own scripts.

The fixtures in tests/fixtures/oracle/{bop19,bop24,targets}/ were written by
scripts/oracle/run_bop_toolkit_eval.py (see each PROVENANCE.md): the toolkit's eval_bop19_pose.py,
eval_bop24_pose.py and enumerate_test_targets.py ran in their own venv on the committed inputs
(bop19/inputs/: a small demo dataset and two results files). Every score is compared to 1e-6.
"""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import pytest

from hipose_bop.data import BopDataset
from hipose_bop.eval import evaluate_bop19
from hipose_bop.eval.bop24 import evaluate_bop24
from hipose_bop.eval.targets import enumerate_targets_bop19

ORACLE = Path(__file__).resolve().parents[1] / "fixtures" / "oracle"
ROOT = ORACLE / "bop19" / "inputs" / "datasets"
RESULTS = ORACLE / "bop19" / "inputs" / "results"
NAMES = ("gt_demo-test", "gtpert_demo-test")
TOL = 1e-6


def _quiet(fn, *args, **kwargs):  # the perturbed file has unknown-object rows on purpose
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


@pytest.fixture(scope="module")
def bop19_scores() -> dict:
    return {name: _quiet(evaluate_bop19, RESULTS / f"{name}.csv", ROOT, n_workers=1, progress=False)
            for name in NAMES}


@pytest.fixture(scope="module")
def bop24_scores() -> dict:
    return {name: _quiet(evaluate_bop24, RESULTS / f"{name}.csv", ROOT, n_workers=1, progress=False)
            for name in NAMES}


def test_fixtures_are_small_and_have_provenance() -> None:
    size = sum(p.stat().st_size for sub in ("bop19", "bop24", "targets") for p in (ORACLE / sub).rglob("*")
               if p.is_file())
    assert size < 1_000_000
    for sub in ("bop19", "bop24", "targets"):
        text = (ORACLE / sub / "PROVENANCE.md").read_text()
        assert "BOP toolkit commit: `" in text and "Inputs (sha256)" in text


@pytest.mark.parametrize("name", NAMES)
def test_bop19_scores_match_the_toolkit(bop19_scores: dict, name: str) -> None:
    expected = json.loads((ORACLE / "bop19" / "expected" / name / "scores_bop19.json").read_text())
    ours = bop19_scores[name].bop_json()
    assert set(ours) == set(expected)
    for key, value in expected.items():
        assert ours[key] == pytest.approx(value, abs=TOL), key


@pytest.mark.parametrize("name", NAMES)
def test_bop19_recall_per_threshold_matches_the_toolkit(bop19_scores: dict, name: str) -> None:
    expected = json.loads((ORACLE / "bop19" / "expected" / name / "recalls.json").read_text())
    ours = {}
    for kind, table in bop19_scores[name].recalls.items():
        for key, recall in table.items():
            parts = dict(kv.split("=") for kv in key.split("_"))
            label = (f"tau={float(parts['tau']):.3f}_" if "tau" in parts else "") + f"th={float(parts['th']):.3f}"
            ours[f"{kind}/{label}"] = recall
    assert set(ours) == set(expected) and len(expected) == 120
    for key, value in expected.items():
        assert ours[key] == pytest.approx(value, abs=TOL), key


@pytest.mark.parametrize("name", NAMES)
def test_bop24_scores_match_the_toolkit(bop24_scores: dict, name: str) -> None:
    expected = json.loads((ORACLE / "bop24" / "expected" / name / "scores_bop24.json").read_text())
    ours = bop24_scores[name].bop_json()
    assert set(ours) == set(expected)
    for key, value in expected.items():
        assert ours[key] == pytest.approx(value, abs=TOL), key


@pytest.mark.parametrize("name", NAMES)
def test_bop24_ap_per_object_and_threshold_matches_the_toolkit(bop24_scores: dict, name: str) -> None:
    expected = json.loads((ORACLE / "bop24" / "expected" / name / "ap.json").read_text())
    scores = bop24_scores[name]
    n_checked = 0
    for kind in ("mssd", "mssd_mm", "mspd"):
        assert len(expected[kind]) == 10
        for th_text, per_obj in expected[kind].items():
            k = [f"{t:.3f}" for t in scores.thresholds[kind]].index(th_text)
            for obj, ap in per_obj.items():
                assert scores.ap[kind][int(obj)][k] == pytest.approx(ap, abs=TOL), (kind, th_text, obj)
                n_checked += 1
    assert n_checked == 3 * 10 * 5
    targets = {int(o): n for o, n in expected["num_targets_per_object"]["all"].items()}
    assert scores.num_targets_per_object == targets


def test_perturbed_file_exercises_the_rules(bop24_scores: dict) -> None:
    """The perturbed file is not trivial: scores strictly between 0 and 1, a GT below visib 0.1
    ignored, more than 100 estimates in one image."""
    scores = bop24_scores["gtpert_demo-test"]
    assert 0.2 < scores.map_mssd < 0.9 and 0.2 < scores.map_mspd < 0.9
    gts = scores.tables.gts
    assert ((gts["visib_fract"] < 0.1) & (gts["visib_fract"] > 0)).any()
    assert scores.tables.meta["n_estimates"] - scores.tables.meta["n_estimates_kept"] > 0


def test_targets_bop19_match_the_toolkit(tmp_path: Path) -> None:
    expected = json.loads((ORACLE / "targets" / "expected" / "test_targets_bop19.json").read_text(),
                          object_pairs_hook=list)
    ours = enumerate_targets_bop19(BopDataset(ROOT, "demo"), "test")
    assert [list(rec.items()) for rec in ours] == expected  # same records, order and key order
    root = tmp_path / "root"
    shutil.copytree(ROOT / "demo", root / "demo")
    from hipose_bop.cli import main

    assert main(["targets", "--task", "bop19", "--datasets-root", str(root), "--dataset", "demo"]) == 0
    written = json.loads((root / "demo" / "test_targets_bop19.json").read_text(), object_pairs_hook=list)
    assert written == expected


@pytest.mark.slow  # llvmpipe renders: ~20 s on 2 loaded cores
def test_bop19_with_the_gl_vsd_renderer_matches_the_toolkit() -> None:
    """The OpenGL depth renderer gives the toolkit's VSD too (the CPU rasteriser, the default, can
    differ from it at one or two edge pixels on larger images; not on this dataset)."""
    from hipose_bop.eval import Bop19Config

    name = "gtpert_demo-test"
    ours = _quiet(evaluate_bop19, RESULTS / f"{name}.csv", ROOT, n_workers=1, progress=False,
                  config=Bop19Config(vsd_renderer="gl")).bop_json()
    expected = json.loads((ORACLE / "bop19" / "expected" / name / "scores_bop19.json").read_text())
    for key, value in expected.items():
        assert ours[key] == pytest.approx(value, abs=TOL), key
