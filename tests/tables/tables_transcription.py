"""Check a baselines table against the paper's LaTeX: every number (and bold mark) as printed."""

from __future__ import annotations

from typing import Any

from tables_paper_latex import pgfplots_series, tabular_rows

from hipose_bop.tables.cells import Table


def _is_number(text: str) -> bool:
    try:
        float(text.rstrip("*"))
    except ValueError:
        return False
    return True


def _row_latex_keys(table: Table) -> dict[str, str]:
    """{latex key (cleaned LaTeX text of the key cell): row key}."""
    raw_rows: list[dict[str, Any]] = table.extra.get("raw_rows", [])
    return {str(raw.get("latex_key", raw["key"])): str(raw["key"]) for raw in raw_rows}


def _row_latex_labels(table: Table) -> dict[str, str]:
    raw_rows: list[dict[str, Any]] = table.extra.get("raw_rows", [])
    return {str(raw["key"]): str(raw.get("latex_label", raw.get("label", raw["key"]))) for raw in raw_rows}


def _compare_tabular(table: Table, tex: str, spec: dict[str, Any]) -> list[str]:
    problems: list[str] = []
    key_cell = int(spec.get("key_cell", 0))
    label_cell = spec.get("label_cell")
    value_start = int(spec.get("value_start", key_cell + 1))
    ignore = set(spec.get("ignore_keys", []))
    latex_keys = _row_latex_keys(table)
    labels = _row_latex_labels(table)
    matched: set[str] = set()
    for index, cells in enumerate(tabular_rows(tex, spec["label"])):
        if len(cells) <= key_cell:
            continue
        key_text = cells[key_cell].text
        values = cells[value_start:]
        if key_text not in latex_keys:
            if key_text not in ignore and any(_is_number(c.text) for c in values):
                problems.append(f"{table.id}: LaTeX row {index} {key_text!r} has numbers but no baselines row")
            continue
        row_key = latex_keys[key_text]
        matched.add(row_key)
        if label_cell is not None and cells[int(label_cell)].text != labels[row_key]:
            problems.append(f"{table.id}: row {row_key}: label {labels[row_key]!r} != LaTeX "
                            f"{cells[int(label_cell)].text!r}")
        if len(values) != len(table.columns):
            problems.append(f"{table.id}: row {row_key}: {len(values)} LaTeX value cells, "
                            f"{len(table.columns)} columns")
            continue
        for column, latex_cell in zip(table.columns, values):
            cell = table.cell(row_key, column.key)
            printed = cell.text + cell.mark
            if cell.provenance.kind != "quoted" or printed != latex_cell.text:
                problems.append(f"{table.id}: row {row_key} column {column.key}: baselines {printed!r} "
                                f"!= LaTeX {latex_cell.text!r}")
            elif cell.bold != latex_cell.bold:
                problems.append(f"{table.id}: row {row_key} column {column.key}: bold {cell.bold} "
                                f"!= LaTeX {latex_cell.bold}")
    for row in table.rows:
        if row.key not in matched:
            problems.append(f"{table.id}: baselines row {row.key} not found in the LaTeX")
    return problems


def _compare_pgfplots(table: Table, tex: str, spec: dict[str, Any]) -> list[str]:
    problems: list[str] = []
    series = pgfplots_series(tex, spec["label"])
    if [c.key for c in table.columns] != list(series):
        problems.append(f"{table.id}: columns {[c.key for c in table.columns]} != legend {list(series)}")
    for name, points in series.items():
        xs = [x for x, _ in points]
        if xs != [r.key for r in table.rows]:
            problems.append(f"{table.id}: series {name}: x {xs} != rows {[r.key for r in table.rows]}")
        for x, y in points:
            try:
                cell = table.cell(x, name)
            except KeyError:
                continue
            if cell.text != y:
                problems.append(f"{table.id}: {name} at {x}: baselines {cell.text!r} != LaTeX {y!r}")
    return problems


def compare_with_latex(table: Table, tex: str) -> list[str]:
    """Mismatches between a baselines table and the LaTeX source (empty list = exact transcription).

    Uses the table's `latex` block: kind "tabular" (key_cell, label_cell?, value_start,
    ignore_keys?) or "pgfplots" (legend entries = columns, x = row keys).
    """
    spec = table.extra.get("latex") or {}
    if not isinstance(spec, dict) or "label" not in spec:
        return [f"{table.id}: no latex block (label) to check against"]
    if spec.get("kind", "tabular") == "pgfplots":
        return _compare_pgfplots(table, tex, spec)
    return _compare_tabular(table, tex, spec)
