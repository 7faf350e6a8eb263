"""Read the quoted paper numbers in `baselines/*.yaml` into Tables (every cell provenance "quoted").

One YAML file per paper table or figure (schema in baselines/README.md): `id`, `title`, `source`,
`paper`, `columns` [{key, label, citation?, group?, kind?}], `rows` [{key, label, citation?,
values {column: "as printed"}, bold?, marks?}] and a `latex` block used by the transcription check.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from hipose_bop.tables.cells import Cell, Column, Provenance, Row, Table, text_to_value

_REQUIRED_TOP = ("id", "title", "source", "columns", "rows")


def default_baselines_dir() -> Path:
    """The repository's ``baselines/`` folder, found from this file (so a command works from any
    working folder). A package installed without its repository has none beside it; it reads
    ``./baselines`` as before."""
    beside_package = Path(__file__).resolve().parents[2] / "baselines"
    return beside_package if beside_package.is_dir() else Path("baselines")


class BaselineFormatError(ValueError):
    """A baselines file does not have the documented form (message names file and field)."""


def _need(mapping: Any, key: str, path: Path, where: str) -> Any:
    if not isinstance(mapping, dict) or key not in mapping:
        raise BaselineFormatError(f"{path}: {where}: missing field '{key}'")
    return mapping[key]


def baseline_dict_to_table(data: dict[str, Any], path: Path) -> Table:
    """Validate one parsed baselines YAML and turn it into a Table of quoted cells."""
    for key in _REQUIRED_TOP:
        _need(data, key, path, "top level")
    columns = []
    for index, col in enumerate(data["columns"]):
        where = f"columns[{index}]"
        columns.append(
            Column(
                key=str(_need(col, "key", path, where)),
                label=str(_need(col, "label", path, where)),
                citation=col.get("citation"),
                group=col.get("group"),
                kind=str(col.get("kind", "number")),
            )
        )
    column_keys = [c.key for c in columns]
    if len(set(column_keys)) != len(column_keys):
        raise BaselineFormatError(f"{path}: columns: duplicate column keys {column_keys}")
    source = str(data["source"])
    rows = []
    for index, raw in enumerate(data["rows"]):
        where = f"rows[{index}]"
        key = str(_need(raw, "key", path, where))
        values = _need(raw, "values", path, where)
        if not isinstance(values, dict):
            raise BaselineFormatError(f"{path}: {where} ({key}): 'values' must be a mapping column -> text")
        bold = {str(b) for b in raw.get("bold", [])}
        marks = {str(k): str(v) for k, v in (raw.get("marks") or {}).items()}
        cells = {}
        for col_key, text in values.items():
            col_key = str(col_key)
            if col_key not in column_keys:
                raise BaselineFormatError(f"{path}: {where} ({key}): unknown column '{col_key}'")
            if not isinstance(text, str):
                # Numbers must be quoted strings so "89" and "89.0" stay exactly as printed.
                raise BaselineFormatError(
                    f"{path}: {where} ({key}) column '{col_key}': value must be a quoted string as printed, "
                    f"got {text!r}"
                )
            column = columns[column_keys.index(col_key)]
            citation = column.citation or raw.get("citation") or data.get("paper")
            cells[col_key] = Cell(
                text=text,
                value=None if column.kind == "text" else text_to_value(text),
                provenance=Provenance(kind="quoted", source=source, citation=citation),
                bold=col_key in bold,
                mark=marks.get(col_key, ""),
            )
        unknown_bold = bold - set(values)
        if unknown_bold:
            raise BaselineFormatError(f"{path}: {where} ({key}): bold names columns without values {unknown_bold}")
        rows.append(Row(key=key, label=str(raw.get("label", key)), cells=cells,
                        citation=raw.get("citation"), group=raw.get("group")))
    row_keys = [r.key for r in rows]
    if len(set(row_keys)) != len(row_keys):
        raise BaselineFormatError(f"{path}: rows: duplicate row keys")
    latex = data.get("latex") or {}
    return Table(
        id=str(data["id"]),
        title=str(data["title"]),
        source=source,
        columns=columns,
        rows=rows,
        row_header=str(data.get("row_header", "")),
        metric=str(data.get("metric", "")),
        dataset=str(data.get("dataset", "")),
        notes=str(data.get("notes", "")),
        paper=str(data.get("paper", "")),
        latex_label=str(latex.get("label", "")),
        extra={"latex": latex, "raw_rows": data["rows"], "path": str(path)},
    )


def load_baseline(path: str | os.PathLike[str]) -> Table:
    """Load one baselines YAML file into a Table."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as error:
        raise BaselineFormatError(f"{path}: not valid YAML: {error}") from error
    if not isinstance(data, dict):
        raise BaselineFormatError(f"{path}: top level must be a mapping")
    return baseline_dict_to_table(data, path)


def load_baselines(baselines_dir: str | os.PathLike[str]) -> dict[str, Table]:
    """All `*.yaml` tables of a baselines folder, keyed by table id (sorted by file name)."""
    folder = Path(baselines_dir)
    if not folder.is_dir():
        raise FileNotFoundError(f"baselines folder not found: {folder}")
    tables: dict[str, Table] = {}
    for path in sorted(folder.glob("*.yaml")):
        table = load_baseline(path)
        if table.id in tables:
            raise BaselineFormatError(f"{path}: duplicate table id '{table.id}'")
        tables[table.id] = table
    return tables
