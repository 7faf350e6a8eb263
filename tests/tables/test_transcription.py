"""Every number in baselines/ matches the paper's LaTeX (read at test time from ../shared/paper/)."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest
from tables_transcription import compare_with_latex

from hipose_bop.tables import TABLE_ORDER, load_baselines

REPO_ROOT = Path(__file__).resolve().parents[2]
PAPER_TEX = REPO_ROOT.parent / "shared" / "paper" / "hipose_cvpr2024.tex"
BASELINES = REPO_ROOT / "baselines"


@pytest.fixture(scope="module")
def tex() -> str:
    if not PAPER_TEX.is_file():
        pytest.skip(f"paper LaTeX not found at {PAPER_TEX} (needs the shared/ checkout next to the repo)")
    return PAPER_TEX.read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def baselines() -> dict:
    return load_baselines(BASELINES)


def test_every_paper_table_has_a_baselines_file(baselines: dict) -> None:
    assert set(baselines) == set(TABLE_ORDER)


def test_every_numeric_float_of_the_paper_is_transcribed(tex: str, baselines: dict) -> None:
    labels = set(re.findall(r"\\label\{((?:tab|fig):[^}]*)\}", tex))
    covered = {t.latex_label for t in baselines.values()}
    tables_in_paper = {label for label in labels if label.startswith("tab:")}
    assert tables_in_paper <= covered, f"untranscribed tables: {sorted(tables_in_paper - covered)}"
    assert "fig:ablation_initial_bit" in covered


@pytest.mark.parametrize("table_id", TABLE_ORDER)
def test_transcription_matches_latex(tex: str, baselines: dict, table_id: str) -> None:
    problems = compare_with_latex(baselines[table_id], tex)
    assert problems == []


def test_transcribed_cell_counts(baselines: dict) -> None:
    # Known sizes of the paper's tables: rows x value columns.
    expected = {"tab1_ablation": (10, 1), "tab2_outlier_precision": (1, 8), "fig4_initial_bit": (12, 9),
                "tab3_lmo_add": (9, 7), "tab4_ycbv_auc": (8, 2), "tab5_bop": (6, 6), "supp_ransac_grid": (3, 6),
                "supp_icp": (6, 1), "supp_noisy_depth": (3, 1), "supp_ycbv_per_object": (22, 8)}
    for table_id, (rows, cols) in expected.items():
        table = baselines[table_id]
        assert (len(table.rows), len(table.columns)) == (rows, cols), table_id
        assert all(len(r.cells) == cols for r in table.rows), table_id


def test_checker_detects_a_wrong_number(tex: str, baselines: dict) -> None:
    table = baselines["tab3_lmo_add"]
    row = table.row("cat")
    wrong = dict(row.cells, ffb6d=dataclasses.replace(row.cells["ffb6d"], text="45.8"))
    rows = [dataclasses.replace(r, cells=wrong) if r.key == "cat" else r for r in table.rows]
    problems = compare_with_latex(dataclasses.replace(table, rows=rows), tex)
    assert problems == ["tab3_lmo_add: row cat column ffb6d: baselines '45.8' != LaTeX '45.7'"]


def test_checker_detects_printed_form_bold_and_missing_rows(tex: str, baselines: dict) -> None:
    grid = baselines["supp_ransac_grid"]
    row = grid.row("500")
    as_float = dict(row.cells, **{"20": dataclasses.replace(row.cells["20"], text="89.0")})  # printed "89"
    not_bold = dict(row.cells, **{"10": dataclasses.replace(row.cells["10"], bold=False)})
    for cells, needle in ((as_float, "'89.0' != LaTeX '89'"), (not_bold, "bold False != LaTeX True")):
        rows = [dataclasses.replace(r, cells=cells) if r.key == "500" else r for r in grid.rows]
        problems = compare_with_latex(dataclasses.replace(grid, rows=rows), tex)
        assert len(problems) == 1 and needle in problems[0]
    dropped = dataclasses.replace(grid, rows=grid.rows[1:])
    dropped.extra = dict(grid.extra, raw_rows=grid.extra["raw_rows"][1:])
    assert any("has numbers but no baselines row" in p for p in compare_with_latex(dropped, tex))


def test_checker_detects_figure_mismatch(tex: str, baselines: dict) -> None:
    fig = baselines["fig4_initial_bit"]
    row = fig.row("15")
    fixed_typo = dict(row.cells, holepuncher=dataclasses.replace(row.cells["holepuncher"], text="94.96"))
    rows = [dataclasses.replace(r, cells=fixed_typo) if r.key == "15" else r for r in fig.rows]
    problems = compare_with_latex(dataclasses.replace(fig, rows=rows), tex)
    assert problems == ["fig4_initial_bit: holepuncher at 15: baselines '94.96' != LaTeX '95.96'"]
