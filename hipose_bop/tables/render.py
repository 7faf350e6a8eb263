"""Render Tables to Markdown, LaTeX (booktabs) and CSV; every rendering states each cell's provenance.

Quoted cells are printed as in the paper; measured cells carry a dagger with a legend number
(†1, †2, ...) explained under the table; missing cells are an em dash. The long CSV
(`table_to_cells_csv`) gives the full provenance of every single cell.
"""

from __future__ import annotations

import csv
import io

from hipose_bop.tables.cells import Cell, Provenance, Table

_LATEX_ESCAPES = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"$\sim$",
    "^": r"\textasciicircum{}",
    "→": r"$\rightarrow$",
    "—": "---",
}


def mode_sentence(table: Table) -> str:
    """The line at the top of every rendering saying which mode the table is in."""
    mode = table.mode_label()
    if mode == "quoted":
        return (f"Mode: quoted — no measured results for this table; every cell is quoted from "
                f"{table.source}.")
    return (f"Mode: {mode} — cells marked † are measured by hipose-bop ({mode}); unmarked cells are "
            f"quoted from {table.source}.")


def _marker(cell: Cell, legend: list[Provenance]) -> str:
    if cell.provenance.kind != "measured":
        return ""
    return f"†{legend.index(cell.provenance) + 1}"


def _column_header(label: str, citation: str | None) -> str:
    return f"{label} [{citation}]" if citation else label


def _row_header(label: str, citation: str | None, column_citations: bool) -> str:
    # Cite per row only when the columns do not already carry the method citations.
    return f"{label} [{citation}]" if citation and not column_citations else label


def _md_escape(text: str) -> str:
    return text.replace("|", r"\|").replace("*", r"\*")


def table_to_markdown(table: Table, heading_level: int = 3) -> str:
    """GitHub-flavoured Markdown: heading, mode line, the table, the † legend and notes."""
    legend = table.measured_provenances()
    column_citations = any(c.citation for c in table.columns)
    header = [table.row_header or " "] + [_column_header(c.label, c.citation) for c in table.columns]
    lines = [
        f"{'#' * heading_level} {table.title}",
        "",
        f"*{mode_sentence(table)}*",
        "",
        "| " + " | ".join(_md_escape(h) for h in header) + " |",
        "|" + "---|" + "---:|" * len(table.columns),
    ]
    for row in table.rows:
        cells = [_md_escape(_row_header(row.label, row.citation, column_citations))]
        for column in table.columns:
            cell = table.cell(row.key, column.key)
            text = _md_escape(cell.text + cell.mark)
            if cell.bold:
                text = f"**{text}**"
            cells.append(text + _marker(cell, legend))
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for index, provenance in enumerate(legend, start=1):
        lines.append(f"†{index} {provenance.describe()}.  ")
    if table.metric:
        lines.append(f"Metric: {table.metric}.  ")
    if table.notes:
        lines.append(f"Notes: {_md_escape(table.notes)}  ")
    lines.append("Citation keys in brackets are bibliography keys of the HiPose paper.")
    return "\n".join(lines) + "\n"


def latex_escape(text: str) -> str:
    """Escape LaTeX special characters of plain text."""
    return "".join(_LATEX_ESCAPES.get(ch, ch) for ch in text)


def _latex_cell(cell: Cell, legend: list[Provenance]) -> str:
    text = latex_escape(cell.text)
    if cell.bold:
        text = rf"\textbf{{{text}}}"
    if cell.mark:
        text += f"$^{{{latex_escape(cell.mark)}}}$"
    if cell.provenance.kind == "measured":
        text += rf"$^{{\dagger{legend.index(cell.provenance) + 1}}}$"
    return text


def _latex_group_header(table: Table) -> list[str]:
    """A \\multicolumn header over consecutive columns of the same group, with \\cmidrule lines."""
    if not any(c.group for c in table.columns):
        return []
    spans: list[tuple[str, int]] = []
    for column in table.columns:
        group = column.group or ""
        if spans and spans[-1][0] == group:
            spans[-1] = (group, spans[-1][1] + 1)
        else:
            spans.append((group, 1))
    cells, rules, start = [""], [], 2  # column 1 holds the row labels
    for group, width in spans:
        if group:
            cells.append(rf"\multicolumn{{{width}}}{{c}}{{{latex_escape(group)}}}")
            rules.append(rf"\cmidrule(lr){{{start}-{start + width - 1}}}")
        else:
            cells.extend([""] * width)
        start += width
    return ["    " + " & ".join(cells) + r" \\", "    " + " ".join(rules)]


def table_to_latex(table: Table) -> str:
    """A booktabs `table` float, ready to paste (needs \\usepackage{booktabs})."""
    legend = table.measured_provenances()
    spec = "@{}l" + "c" * len(table.columns) + "@{}"
    # Under a group header the group name would repeat in every label ("PVN3D AUC of ADD-S").
    header = [latex_escape(table.row_header)] + [
        latex_escape(c.label.removeprefix(f"{c.group} ") if c.group else c.label) for c in table.columns
    ]
    citations = [f"{c.label}={c.citation}" for c in table.columns if c.citation]
    citations += [f"{r.label}={r.citation}" for r in table.rows if r.citation]
    lines = [
        f"% {table.id}: generated by `hipose-bop tables`. {mode_sentence(table)}",
        "% Citation keys (HiPose paper bibliography): " + ("; ".join(citations) or "none"),
        r"\begin{table}[t]",
        r"  \centering",
        rf"  \begin{{tabular}}{{{spec}}}",
        r"    \toprule",
        *_latex_group_header(table),
        "    " + " & ".join(header) + r" \\",
        r"    \midrule",
    ]
    for row in table.rows:
        cells = [latex_escape(row.label)] + [_latex_cell(table.cell(row.key, c.key), legend) for c in table.columns]
        lines.append("    " + " & ".join(cells) + r" \\")
    lines += [r"    \bottomrule", r"  \end{tabular}"]
    caption = f"{table.title}. {mode_sentence(table)}"
    if legend:
        caption += " " + " ".join(f"†{i}: {p.describe()}." for i, p in enumerate(legend, start=1))
    if table.notes:
        caption += f" {table.notes}"
    caption_tex = latex_escape(caption).replace("†", r"$^\dagger$")
    lines += [rf"  \caption{{{caption_tex}}}",
              rf"  \label{{tab:hipose_bop_{table.id}}}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def table_to_csv(table: Table) -> str:
    """Wide CSV as displayed: row key, row label, one column per table column (text + mark)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["row", table.row_header or "label"] + [c.label for c in table.columns])
    for row in table.rows:
        writer.writerow([row.key, row.label] + [
            (lambda cell: cell.text + cell.mark)(table.cell(row.key, c.key)) for c in table.columns
        ])
    return buffer.getvalue()


CELLS_CSV_HEADER = ["table", "row", "row_label", "column", "column_label", "text", "value", "bold", "mark",
                    "provenance", "source", "citation", "mode", "data", "run"]


def table_to_cells_csv(table: Table) -> str:
    """Long CSV, one line per cell with its full provenance (kind, source, citation, mode, data, run)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CELLS_CSV_HEADER)
    for row, column, cell in table.cells():
        p = cell.provenance
        writer.writerow([table.id, row.key, row.label, column.key, column.label, cell.text,
                         "" if cell.value is None else repr(cell.value), int(cell.bold), cell.mark,
                         p.kind, p.source, p.citation or "", p.mode or "", p.data or "", p.run or ""])
    return buffer.getvalue()
