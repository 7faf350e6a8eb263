"""PNG plots: the initial-bit figure (Fig. 4) and the outlier-precision curve (Tab. 2).

Quoted series are solid lines, measured series dashed with a "(measured, <mode>)" legend entry.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: never needs a display
import matplotlib.pyplot as plt  # noqa: E402

from hipose_bop.atomic import atomic_write  # noqa: E402
from hipose_bop.tables.cells import Table  # noqa: E402


def _series(table: Table, column_key: str) -> tuple[list[int], list[float]]:
    """Indices of rows with a numeric cell in the column, and the values."""
    xs, ys = [], []
    for index, row in enumerate(table.rows):
        cell = table.cell(row.key, column_key)
        if cell.value is not None:
            xs.append(index)
            ys.append(cell.value)
    return xs, ys


def _column_style(table: Table, column_key: str) -> tuple[str, str]:
    """(line style, legend suffix) from the provenance of the column's cells."""
    kinds = {table.cell(r.key, column_key).provenance for r in table.rows}
    measured = sorted({p.mode for p in kinds if p.kind == "measured" and p.mode is not None})
    return ("--", f" (measured, {'+'.join(measured)})") if measured else ("-", "")


def _save(fig: plt.Figure, path: Path) -> Path:
    try:
        with atomic_write(path, "wb") as handle:  # atomic: readers never see a half-written PNG
            fig.savefig(handle, format="png", dpi=120, bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def initial_bit_to_png(table: Table, path: str | os.PathLike[str]) -> Path:
    """Plot ADD(-S) per object against the default initial bit (rows = bits, columns = objects)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for column in table.columns:
        xs, ys = _series(table, column.key)
        style, suffix = _column_style(table, column.key)
        width = 2.5 if column.key.startswith("mean") else 1.3
        label = column.label.removesuffix(" (measured)") + suffix
        ax.plot([table.rows[i].label for i in xs], ys, style, marker="o", markersize=3, linewidth=width, label=label)
    ax.set_xlabel("Default initial bit")
    ax.set_ylabel("ADD(-S) recall (%)")
    ax.set_title(f"{table.title}\n[{table.mode_label()}] {table.source}", fontsize=9)
    ax.grid(True, alpha=0.4)
    ax.legend(fontsize=7, ncol=3, loc="lower left")
    return _save(fig, Path(path))


def outlier_precision_to_png(table: Table, path: str | os.PathLike[str]) -> Path:
    """Plot correspondence precision per pruning iteration (columns = iterations, rows = series).

    Quoted values are a solid line per row; measured values (in the same column or its "@measured"
    sibling) a dashed line per row.
    """
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    base = [c for c in table.columns if not c.key.endswith("@measured")]
    keys = {c.key for c in table.columns}
    for row in table.rows:
        quoted: list[tuple[int, float]] = []
        measured: list[tuple[int, float]] = []
        for x, column in enumerate(base):
            cell = table.cell(row.key, column.key)
            target = quoted if cell.provenance.kind == "quoted" else measured
            if cell.value is not None:
                target.append((x, cell.value))
            sibling = column.key + "@measured"
            sibling_value = table.cell(row.key, sibling).value if sibling in keys else None
            if sibling_value is not None:
                measured.append((x, sibling_value))
        if quoted:
            ax.plot(*zip(*quoted), "-", marker="o", label=f"{row.label} (quoted)")
        if measured:
            ax.plot(*zip(*sorted(measured)), "--", marker="s", label=f"{row.label} (measured, {table.mode_label()})")
    ax.set_xticks(range(len(base)), [c.label for c in base])
    ax.set_xlabel("Pruning iteration")
    ax.set_ylabel("precision (%)")
    ax.set_title(f"{table.title}\n[{table.mode_label()}] {table.source}", fontsize=9)
    ax.grid(True, alpha=0.4)
    ax.legend(fontsize=8)
    return _save(fig, Path(path))
