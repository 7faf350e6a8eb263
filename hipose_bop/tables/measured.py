"""Measured values produced by this toolkit, merged into the quoted tables without overwriting them.

Schema (one JSON file per run under `results/measured/*.json`, or the `measured` dict passed to
`build_tables`): either a list of records or {"records": [record, ...]}, each record

    {"table": "tab3_lmo_add",            # a baselines table id
     "row": "ape", "column": "hipose",   # row / column keys (new keys create a new row / column)
     "value": 77.12,                     # number (or null for "not available")
     "text": "77.1",                     # optional display text (default: the column's decimals)
     "row_label": "...", "column_label": "...",   # optional labels for new rows / columns
     "provenance": {"mode": "demo" | "simulated" | "real",
                    "data": "demo dataset at datasets/demo",   # what it was measured on
                    "run": "runs.yaml#lmo_hipose"}}            # optional: the run that made it

Each record is read through the config loader (``MeasuredRecordEntry``): keys, row / column / text
strings, a finite number or null as value; an unknown key is refused (a typo would otherwise drop a
label silently), and every error is one line naming the file, the record and the key.

A measured value never replaces a quoted cell: when (row, column) already holds a quoted number the
value goes into a sibling column "<column>@measured" labelled "<label> (measured)", placed right
after the quoted column.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import MISSING, dataclass, fields, replace
from pathlib import Path
from typing import Any

from hipose_bop.atomic import write_text_atomic
from hipose_bop.config_loading import load_dataclass
from hipose_bop.data.io import dumps_strict
from hipose_bop.tables.cells import Cell, Column, Provenance, Row, Table, decimals_of

MEASURED_SUFFIX = "@measured"


@dataclass(frozen=True)
class MeasuredRecord:
    """One measured cell (see the module docstring for the JSON schema)."""

    table: str
    row: str
    column: str
    value: float | None
    provenance: Provenance
    text: str | None = None
    row_label: str | None = None
    column_label: str | None = None


@dataclass(frozen=True)
class MeasuredProvenanceEntry:
    """The ``provenance`` object of a measured record as written in the JSON file."""

    mode: str | None = None
    data: str | None = None
    run: str | None = None


@dataclass(frozen=True)
class MeasuredRecordEntry:
    """One measured record as written in the JSON file (module docstring), checked by the config loader."""

    table: str
    row: str
    column: str
    value: float | None
    provenance: MeasuredProvenanceEntry
    text: str | None = None
    row_label: str | None = None
    column_label: str | None = None

    def __post_init__(self) -> None:
        if self.value is not None and not math.isfinite(self.value):
            raise ValueError(f"value: must be a finite number or null, got {self.value!r}")

    def to_record(self) -> MeasuredRecord:
        """The cell it becomes (a measured provenance; ValueError when mode or data is not valid)."""
        prov = self.provenance
        provenance = Provenance(kind="measured", source="hipose-bop", mode=prov.mode, data=prov.data, run=prov.run)
        return MeasuredRecord(self.table, self.row, self.column, self.value, provenance, self.text, self.row_label,
                              self.column_label)


_REQUIRED_FIELDS = tuple(f.name for f in fields(MeasuredRecordEntry)
                         if f.default is MISSING and f.default_factory is MISSING)


def _record_from_dict(raw: Any, where: str) -> MeasuredRecord:
    if not isinstance(raw, Mapping):
        raise ValueError(f"{where}: a measured record must be a JSON object, got {type(raw).__name__}")
    for name in _REQUIRED_FIELDS:  # the loader fills absent fields with defaults; these have none
        if name not in raw:
            raise ValueError(f"{where}: missing field '{name}'")
    entry = load_dataclass(MeasuredRecordEntry, raw, source=where)
    try:
        return entry.to_record()
    except ValueError as error:
        raise ValueError(f"{where}: {error}") from None


def measured_to_records(measured: Any, source: str = "measured") -> list[MeasuredRecord]:
    """Parse a measured payload (list of records or {"records": [...]}) into MeasuredRecords; records
    already parsed (e.g. by :func:`load_measured_file`) are kept as they are."""
    if measured is None:
        return []
    items = measured.get("records") if isinstance(measured, Mapping) else measured
    if not isinstance(items, list):
        raise ValueError(f"{source}: expected a list of records or {{'records': [...]}}")
    return [raw if isinstance(raw, MeasuredRecord) else _record_from_dict(raw, f"{source}: record {i}")
            for i, raw in enumerate(items)]


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: not valid JSON: {error}") from error


def load_measured_file(path: str | os.PathLike[str]) -> list[MeasuredRecord]:
    """The records of one measured JSON file (``hipose-bop tables --measured``); errors name the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"measured file not found: {path}")
    return measured_to_records(_read_json(path), str(path))


def load_measured(results_dir: str | os.PathLike[str]) -> list[MeasuredRecord]:
    """All records of `results_dir/measured/*.json` (sorted by file name); none if the folder is absent."""
    folder = Path(results_dir) / "measured"
    records: list[MeasuredRecord] = []
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        records.extend(measured_to_records(_read_json(path), str(path)))
    return records


def _column_decimals(table: Table, column_key: str) -> int:
    texts = [r.cells[column_key].text for r in table.rows
             if column_key in r.cells and r.cells[column_key].value is not None]
    return max((decimals_of(t) for t in texts), default=2)


def merge_measured(table: Table, records: Iterable[MeasuredRecord]) -> Table:
    """A copy of `table` with the records for it added as measured cells (quoted cells untouched)."""
    columns = list(table.columns)
    rows = [Row(r.key, r.label, dict(r.cells), r.citation, r.group) for r in table.rows]
    row_index = {r.key: r for r in rows}
    for record in records:
        if record.table != table.id:
            continue
        row = row_index.get(record.row)
        if row is None:
            row = Row(record.row, record.row_label or record.row, {})
            rows.append(row)
            row_index[row.key] = row
        column_keys = [c.key for c in columns]
        column_key = record.column
        if column_key in column_keys and row.cells.get(column_key) is not None \
                and row.cells[column_key].provenance.kind == "quoted":
            quoted = columns[column_keys.index(column_key)]
            column_key = quoted.key + MEASURED_SUFFIX
            if column_key not in column_keys:
                columns.insert(column_keys.index(quoted.key) + 1,
                               replace(quoted, key=column_key, label=f"{quoted.label} (measured)", citation=None))
        elif column_key not in column_keys:
            columns.append(Column(column_key, record.column_label or record.column))
        if column_key in row.cells:
            raise ValueError(f"table {table.id}: two measured values for row {record.row!r} column {column_key!r}")
        decimals = _column_decimals(table, record.column) if record.column in column_keys else 2
        text = record.text or ("—" if record.value is None else f"{record.value:.{decimals}f}")
        row.cells[column_key] = Cell(text=text, value=record.value, provenance=record.provenance)
    return replace(table, columns=columns, rows=rows)


def check_records_known(records: Iterable[MeasuredRecord], table_ids: Iterable[str]) -> None:
    """Raise ValueError if a record names a table that has no baselines file."""
    known = set(table_ids)
    unknown = sorted({r.table for r in records if r.table not in known})
    if unknown:
        raise ValueError(f"measured records for unknown tables {unknown}; known: {sorted(known)}")


def measured_record_to_dict(record: MeasuredRecord) -> dict[str, Any]:
    """The JSON form of a record (inverse of the parser; optional fields only when set)."""
    out: dict[str, Any] = {"table": record.table, "row": record.row, "column": record.column,
                           "value": record.value}
    for name in ("text", "row_label", "column_label"):
        if getattr(record, name) is not None:
            out[name] = getattr(record, name)
    prov = {"mode": record.provenance.mode, "data": record.provenance.data}
    if record.provenance.run:
        prov["run"] = record.provenance.run
    out["provenance"] = prov
    return out


def save_measured_atomic(path: str | os.PathLike[str], records: Iterable[MeasuredRecord]) -> Path:
    """Write records as {"records": [...]} (e.g. results/measured/<run>.json), atomically."""
    payload = {"records": [measured_record_to_dict(r) for r in records]}
    return write_text_atomic(Path(path), dumps_strict(payload, where=str(path), indent=1, sort_keys=True) + "\n")
