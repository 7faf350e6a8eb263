"""Table model and renderers: provenance on every cell, LaTeX structure, Markdown and CSV shape."""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path

import pytest
from tables_paper_latex import clean_cell, tabular_rows

from hipose_bop.tables import (
    TABLE_ORDER,
    Cell,
    Provenance,
    load_baselines,
    measured_to_records,
    merge_measured,
    save_measured_atomic,
    table_to_cells_csv,
    table_to_csv,
    table_to_latex,
    table_to_markdown,
)
from hipose_bop.tables.baselines import BaselineFormatError, baseline_dict_to_table
from hipose_bop.tables.cells import MISSING, decimals_of, text_to_value
from hipose_bop.tables.render import CELLS_CSV_HEADER, latex_escape

BASELINES = Path(__file__).resolve().parents[2] / "baselines"
DEMO = {"mode": "demo", "data": "demo dataset at datasets/demo", "run": "r1"}


@pytest.fixture(scope="module")
def quoted() -> dict:
    return load_baselines(BASELINES)


@pytest.fixture(scope="module")
def with_measured(quoted: dict) -> dict:
    records = measured_to_records([
        {"table": "tab1_ablation", "row": "A2", "column": "add_s", "value": 80.456, "provenance": DEMO},
        {"table": "tab1_ablation", "row": "X9", "row_label": "new variant & 100% _x_", "column": "add_s",
         "value": 70, "provenance": {"mode": "simulated", "data": "simulated predictions (seed 0)"}},
        {"table": "tab3_lmo_add", "row": "ape", "column": "ours_run", "column_label": "HiPose (hipose-bop)",
         "value": 50.0, "provenance": {"mode": "real", "data": "real lmo at /data/bop/lmo"}},
        {"table": "tab5_bop", "row": "hipose", "column": "lmo", "value": None, "provenance": DEMO},
    ])
    return {tid: merge_measured(t, records) for tid, t in quoted.items()}


def _all_tables(quoted: dict, with_measured: dict) -> list:
    return list(quoted.values()) + list(with_measured.values())


def test_every_cell_has_provenance(quoted: dict, with_measured: dict) -> None:
    for table in _all_tables(quoted, with_measured):
        for row, _column, cell in table.cells():
            assert isinstance(cell, Cell) and isinstance(cell.provenance, Provenance), (table.id, row.key)
            assert cell.provenance.kind in ("quoted", "measured", "missing")
            assert cell.text != ""
            if cell.provenance.kind == "quoted":
                assert cell.provenance.source.startswith("HiPose (CVPR 2024)") and cell.provenance.citation
            if cell.provenance.kind == "measured":
                assert cell.provenance.mode in ("demo", "simulated", "real") and cell.provenance.data


def test_quoted_cells_are_never_overwritten(quoted: dict, with_measured: dict) -> None:
    merged = with_measured["tab1_ablation"]
    assert merged.cell("A2", "add_s") == quoted["tab1_ablation"].cell("A2", "add_s")
    measured = merged.cell("A2", "add_s@measured")
    assert measured.text == "80.46" and measured.value == pytest.approx(80.456)  # column prints 2 decimals
    assert [c.key for c in merged.columns] == ["add_s", "add_s@measured"]
    assert merged.cell("A0", "add_s@measured").provenance == MISSING  # not measured -> em dash, not invented
    assert merged.cell("X9", "add_s").provenance.mode == "simulated"  # new row, new cell
    assert merged.mode_label() == "mixed (demo+simulated)"
    assert quoted["tab1_ablation"].mode_label() == "quoted"
    lmo = with_measured["tab3_lmo_add"]
    assert lmo.columns[-1].label == "HiPose (hipose-bop)" and lmo.mode_label() == "real"
    assert with_measured["tab5_bop"].cell("hipose", "lmo@measured").text == "—"


def _tabular_lines(latex: str) -> tuple[str, list[str]]:
    spec = re.search(r"\\begin\{tabular\}\{(.*)\}\n", latex).group(1)
    body = latex.split("\\begin{tabular}", 1)[1].split("\\end{tabular}", 1)[0]
    rows = [line.strip() for line in body.splitlines()[1:] if line.strip().endswith("\\\\")]
    return spec, rows


@pytest.mark.parametrize("table_id", TABLE_ORDER)
def test_latex_structure(quoted: dict, with_measured: dict, table_id: str) -> None:
    for table in (quoted[table_id], with_measured[table_id]):
        latex = table_to_latex(table)
        begins = re.findall(r"\\begin\{(\w+\*?)\}", latex)
        ends = re.findall(r"\\end\{(\w+\*?)\}", latex)
        assert begins == ["table", "tabular"] and ends == ["tabular", "table"]
        assert latex.index("\\toprule") < latex.index("\\midrule") < latex.index("\\bottomrule")
        spec, rows = _tabular_lines(latex)
        n_cols = len(re.findall(r"[lcr]", spec.replace("@{}", "")))
        assert n_cols == len(table.columns) + 1
        has_groups = any(c.group for c in table.columns)
        assert len(rows) == len(table.rows) + 1 + has_groups  # (group header +) header + data rows
        for line in rows:
            cells = re.split(r"(?<!\\)&", line)
            spans = [int(m.group(1)) if (m := re.search(r"\\multicolumn\{(\d+)\}", c)) else 1 for c in cells]
            assert sum(spans) == n_cols, line
        for rule in re.findall(r"\\cmidrule\(lr\)\{(\d+)-(\d+)\}", latex):
            assert 2 <= int(rule[0]) <= int(rule[1]) <= n_cols
        no_comments = "\n".join(line for line in latex.splitlines() if not line.startswith("%"))
        assert no_comments.count("{") - no_comments.count("\\{") == no_comments.count("}") - no_comments.count("\\}")
        assert no_comments.count("$") % 2 == 0
        assert "Mode: " in latex.splitlines()[0] and "\\caption{" in latex


@pytest.mark.parametrize("table_id", TABLE_ORDER)
def test_latex_roundtrip_through_paper_reader(quoted: dict, table_id: str) -> None:
    # Our own LaTeX, read back with the reader used on the paper, gives every cell as printed.
    table = quoted[table_id]
    rows = tabular_rows(table_to_latex(table), f"tab:hipose_bop_{table_id}")
    body = rows[-len(table.rows):]
    for row, cells in zip(table.rows, body):
        assert cells[0].text == clean_cell(latex_escape(row.label)).text
        for column, latex_cell in zip(table.columns, cells[1:]):
            cell = table.cell(row.key, column.key)
            assert (latex_cell.text, latex_cell.bold) == (cell.text + cell.mark, cell.bold), (row.key, column.key)


def test_latex_group_header(quoted: dict) -> None:
    latex = table_to_latex(quoted["supp_ycbv_per_object"])
    assert r"\multicolumn{2}{c}{PVN3D}" in latex and r"\cmidrule(lr){8-9}" in latex
    assert "Object & AUC of ADD-S & AUC of ADD(-S) &" in latex
    assert r"\multicolumn{5}{c}{RGB-D Input}" in table_to_latex(quoted["tab3_lmo_add"])


def test_latex_escapes_and_markers(with_measured: dict) -> None:
    assert latex_escape("a_b & 100% #1 ~x {y}") == r"a\_b \& 100\% \#1 $\sim$x \{y\}"
    latex = table_to_latex(with_measured["tab1_ablation"])
    assert r"new variant \& 100\% \_x\_" in latex
    assert r"80.46$^{\dagger1}$" in latex and r"\textbf{89.62}" in latex


def test_markdown_shape_and_mode_line(quoted: dict, with_measured: dict) -> None:
    for table in _all_tables(quoted, with_measured):
        md = table_to_markdown(table)
        lines = md.splitlines()
        assert lines[0].startswith("### ") and lines[2].startswith("*Mode: ")
        rows = [line for line in lines if line.startswith("|")]
        assert len(rows) == len(table.rows) + 2
        for line in rows:
            assert len(re.findall(r"(?<!\\)\|", line)) == len(table.columns) + 2
    md = table_to_markdown(with_measured["tab1_ablation"])
    assert "80.46†1" in md and "†1 measured (demo) on demo dataset at datasets/demo, run r1." in md
    assert "Mode: quoted" in table_to_markdown(quoted["tab3_lmo_add"])


def test_csv_wide_and_cells(with_measured: dict) -> None:
    table = with_measured["tab5_bop"]
    wide = list(csv.reader(io.StringIO(table_to_csv(table))))
    assert len(wide) == len(table.rows) + 1 and all(len(r) == len(table.columns) + 2 for r in wide)
    assert wide[1][wide[0].index("mean")] == "72.3*"
    cells = list(csv.DictReader(io.StringIO(table_to_cells_csv(table))))
    assert list(cells[0]) == CELLS_CSV_HEADER
    assert len(cells) == len(table.rows) * len(table.columns)
    assert all(c["provenance"] in ("quoted", "measured", "missing") for c in cells)
    ffb6d_time = next(c for c in cells if c["row"] == "ffb6d" and c["column"] == "time_s")
    assert (ffb6d_time["text"], ffb6d_time["mark"], ffb6d_time["citation"]) == ("0.19", "*", "he2021ffb6d")
    assert float(ffb6d_time["value"]) == 0.19


def test_values_and_dtypes(quoted: dict) -> None:
    grid = quoted["supp_ransac_grid"]
    assert grid.cell("500", "20").text == "89" and grid.cell("500", "20").value == 89.0
    assert isinstance(grid.cell("500", "20").value, float)
    assert quoted["tab5_bop"].cell("ffb6d", "tless").value is None  # "-" in the paper
    assert quoted["tab5_bop"].cell("gdrnpp", "refinement").value is None  # text column
    assert text_to_value("nan") is None and decimals_of("89.60") == 2 and decimals_of("89") == 0


def test_provenance_and_baseline_bad_input(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="kind"):
        Provenance(kind="guessed", source="x")
    with pytest.raises(ValueError, match="mode"):
        Provenance(kind="measured", source="x", mode="someday", data="d")
    with pytest.raises(ValueError, match="data"):
        Provenance(kind="measured", source="x", mode="demo")
    base = {"id": "t", "title": "T", "source": "S", "columns": [{"key": "a", "label": "A"}],
            "rows": [{"key": "r", "values": {"a": "1.0"}}]}
    assert baseline_dict_to_table(base, tmp_path / "t.yaml").cell("r", "a").value == 1.0
    for broken, needle in (
        ({**base, "rows": [{"key": "r", "values": {"a": 1.0}}]}, "quoted string as printed"),
        ({**base, "rows": [{"key": "r", "values": {"b": "1"}}]}, "unknown column 'b'"),
        ({k: v for k, v in base.items() if k != "source"}, "missing field 'source'"),
        ({**base, "rows": [{"key": "r", "values": {"a": "1"}, "bold": ["z"]}]}, "bold names columns"),
    ):
        with pytest.raises(BaselineFormatError, match=needle) as info:
            baseline_dict_to_table(broken, tmp_path / "t.yaml")
        assert "t.yaml" in str(info.value)


def test_measured_bad_input(quoted: dict) -> None:
    good = {"table": "tab1_ablation", "row": "A0", "column": "add_s", "value": 1.0, "provenance": DEMO}
    for broken, needle in (
        ({k: v for k, v in good.items() if k != "provenance"}, "record 0: missing field 'provenance'"),
        ({**good, "value": "high"}, "record 0: value: expected a number, got 'high'"),
        ({**good, "value": float("nan")}, "record 0: value: must be a finite number or null"),
        ({**good, "colour": "red"}, "m.json: record 0: unknown key 'colour'"),
        ({**good, "provenance": "demo"}, "record 0: provenance: expected a mapping"),
        ({**good, "provenance": {"mode": "guess", "data": "d"}}, "record 0: measured provenance needs mode"),
        ({**good, "provenance": {"mode": "demo"}}, "record 0: measured provenance needs `data`"),
    ):
        with pytest.raises(ValueError, match=needle):
            measured_to_records([broken], "m.json")
    with pytest.raises(ValueError, match="expected a list"):
        measured_to_records({"rows": []})
    twice = measured_to_records([good, good])
    with pytest.raises(ValueError, match="two measured values"):
        merge_measured(quoted["tab1_ablation"], twice)


def test_measured_save_roundtrip(tmp_path: Path) -> None:
    records = measured_to_records([
        {"table": "tab1_ablation", "row": "A0", "column": "add_s", "value": 1, "provenance": DEMO},
        {"table": "tab1_ablation", "row": "Z", "row_label": "z", "column": "add_s", "value": None, "text": "n/a",
         "provenance": {"mode": "real", "data": "lmo at /data"}},
    ])
    assert isinstance(records[0].value, float)
    path = save_measured_atomic(tmp_path / "measured" / "run.json", records)
    assert measured_to_records(json.loads(path.read_text()), str(path)) == records
