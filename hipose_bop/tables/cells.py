"""Table cells: every cell carries a value and its provenance (quoted from a paper or measured here), in
rows and columns of a Table (the data behind every rendered table)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

PROVENANCE_KINDS = ("quoted", "measured", "missing")
MEASURED_MODES = ("demo", "simulated", "real")


@dataclass(frozen=True)
class Provenance:
    """Where a cell comes from.

    kind: "quoted" (copied from a paper: `source` = paper and table, `citation` = the method's
    bibliography key), "measured" (computed by this toolkit: `mode` in MEASURED_MODES and `data`
    = what it ran on, e.g. "demo dataset at datasets/demo" or "real lmo at /data/bop/lmo"), or
    "missing" (nothing quoted or measured for this cell; shown as an em dash, never invented).
    """

    kind: str
    source: str
    citation: str | None = None
    mode: str | None = None
    data: str | None = None
    run: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in PROVENANCE_KINDS:
            raise ValueError(f"provenance kind must be one of {PROVENANCE_KINDS}, got {self.kind!r}")
        if self.kind == "measured" and self.mode not in MEASURED_MODES:
            raise ValueError(f"measured provenance needs mode in {MEASURED_MODES}, got {self.mode!r}")
        if self.kind == "measured" and not self.data:
            raise ValueError("measured provenance needs `data` (what it was measured on)")

    def describe(self) -> str:
        """One line, e.g. "quoted: HiPose (CVPR 2024), Table 3 [wang2021gdr]"."""
        if self.kind == "quoted":
            return f"quoted: {self.source}" + (f" [{self.citation}]" if self.citation else "")
        if self.kind == "measured":
            run = f", run {self.run}" if self.run else ""
            return f"measured ({self.mode}) on {self.data}{run}"
        return f"missing: {self.source}"


MISSING = Provenance(kind="missing", source="not quoted and not measured")


@dataclass(frozen=True)
class Cell:
    """One table cell: `text` as displayed/printed, `value` the number (None for text or "-")."""

    text: str
    value: float | None
    provenance: Provenance
    bold: bool = False
    mark: str = ""


@dataclass(frozen=True)
class Column:
    key: str
    label: str
    citation: str | None = None
    group: str | None = None
    kind: str = "number"  # "number" or "text"


@dataclass
class Row:
    key: str
    label: str
    cells: dict[str, Cell]
    citation: str | None = None
    group: str | None = None


@dataclass
class Table:
    """A paper table (or figure data) with quoted and measured cells.

    `cell(row, column)` always returns a Cell: an absent entry is a MISSING cell.
    """

    id: str
    title: str
    source: str
    columns: list[Column]
    rows: list[Row]
    row_header: str = ""
    metric: str = ""
    dataset: str = ""
    notes: str = ""
    paper: str = ""
    latex_label: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def column(self, key: str) -> Column:
        for col in self.columns:
            if col.key == key:
                return col
        raise KeyError(f"table {self.id}: no column {key!r}")

    def row(self, key: str) -> Row:
        for row in self.rows:
            if row.key == key:
                return row
        raise KeyError(f"table {self.id}: no row {key!r}")

    def cell(self, row_key: str, column_key: str) -> Cell:
        return self.row(row_key).cells.get(column_key, Cell("—", None, MISSING))

    def cells(self) -> list[tuple[Row, Column, Cell]]:
        """Every (row, column, cell) in display order, missing cells included."""
        return [(r, c, self.cell(r.key, c.key)) for r in self.rows for c in self.columns]

    def modes(self) -> list[str]:
        """Sorted measured modes present in the table (empty: quoted only)."""
        # a measured provenance always has a mode (checked in Provenance.__post_init__)
        return sorted({c.provenance.mode for _, _, c in self.cells()
                       if c.provenance.kind == "measured" and c.provenance.mode is not None})

    def mode_label(self) -> str:
        """"quoted" (paper numbers only), one of MEASURED_MODES, or "mixed (demo+real)"."""
        modes = self.modes()
        if not modes:
            return "quoted"
        return modes[0] if len(modes) == 1 else "mixed (" + "+".join(modes) + ")"

    def measured_provenances(self) -> list[Provenance]:
        """Distinct measured provenances in first-appearance order (the legend of † markers)."""
        seen: list[Provenance] = []
        for _, _, cell in self.cells():
            if cell.provenance.kind == "measured" and cell.provenance not in seen:
                seen.append(cell.provenance)
        return seen


def text_to_value(text: str) -> float | None:
    """Number of a printed cell ("89.0" -> 89.0); None for "-", "—" or non-numeric text."""
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def decimals_of(text: str) -> int:
    """Decimal places of a printed number ("89.62" -> 2, "89" -> 0)."""
    return len(text.split(".", 1)[1]) if "." in text else 0
