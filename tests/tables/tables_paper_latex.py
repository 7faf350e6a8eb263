"""Read tables and pgfplots figures out of a paper's LaTeX source (for the transcription check).

Small, purpose-built parser: finds the float holding a `\\label`, splits its `tabular` into rows and
cells at brace depth 0 (so `\\makecell{a\\\\b}` stays one cell) and strips the markup the HiPose
paper uses (`\\textbf`, `\\cite`, `\\multirow`, `\\multicolumn`, `\\makecell`, `\\rotatebox`, math
symbols). A general LaTeX parser would be overkill and still not know these conventions.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

_FLOAT_BEGIN = re.compile(r"\\begin\{(table\*?|figure\*?)\}")
_RULES = re.compile(r"\\(?:toprule|midrule|bottomrule|hline)\b|\\cline\{[^}]*\}")
_UNWRAP_LAST_ARG = [
    re.compile(r"\\textbf\{([^{}]*)\}"),
    re.compile(r"\\textit\{([^{}]*)\}"),
    re.compile(r"\\rotatebox\{[^{}]*\}\{([^{}]*)\}"),
    re.compile(r"\\multirow\{[^{}]*\}\{[^{}]*\}\{([^{}]*)\}"),
    re.compile(r"\\multicolumn\{[^{}]*\}\{[^{}]*\}\{([^{}]*)\}"),
    re.compile(r"\\makecell\{([^{}]*)\}"),
]
_SYMBOLS = [
    (r"$\rightarrow$", "→"),
    (r"$\sim$", "~"),
    (r"$^*$", "*"),
    (r"\_", "_"),
    (r"\%", "%"),
    (r"\#", "#"),
    (r"\&", "&"),
]


@dataclass(frozen=True)
class LatexCell:
    """A cleaned cell: `text` without markup, `bold` if it was wrapped in \\textbf."""

    text: str
    bold: bool


def strip_comments(tex: str) -> str:
    """Drop LaTeX comments (an unescaped % to the end of the line)."""
    return re.sub(r"(?<!\\)%.*", "", tex)


def float_environment(tex: str, label: str) -> str:
    """Text of the table/figure float that holds `\\label{label}` (KeyError if absent)."""
    position = tex.find(f"\\label{{{label}}}")
    if position < 0:
        raise KeyError(f"label {label!r} not found in the LaTeX source")
    begins = [m for m in _FLOAT_BEGIN.finditer(tex, 0, position)]
    if not begins:
        raise KeyError(f"label {label!r} is not inside a table or figure")
    begin = begins[-1]
    end = tex.find(f"\\end{{{begin.group(1)}}}", position)
    return tex[begin.start(): end if end >= 0 else len(tex)]


def split_top_level(text: str, separator: str) -> list[str]:
    """Split at `separator` where brace depth is 0 (and the separator is not escaped)."""
    parts, depth, start, i = [], 0, 0, 0
    while i < len(text):
        ch = text[i]
        if ch == "\\" and i + 1 < len(text) and text[i + 1] in "{}&%":
            i += 2  # escaped brace/ampersand: not structure
            continue
        if ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
        elif depth == 0 and text.startswith(separator, i):
            parts.append(text[start:i])
            i += len(separator)
            start = i
            continue
        i += 1
    parts.append(text[start:])
    return parts


def tabular_body(env: str) -> str:
    """Content of the first `tabular` in `env`, without the column spec."""
    begin = env.find("\\begin{tabular}")
    if begin < 0:
        raise KeyError("no tabular environment")
    i = begin + len("\\begin{tabular}")
    # Skip the brace-balanced column spec, e.g. {@{}c|c|c@{}}.
    depth = 0
    while i < len(env):
        depth += {"{": 1, "}": -1}.get(env[i], 0)
        i += 1
        if depth == 0:
            break
    end = env.find("\\end{tabular}", i)
    return env[i:end]


def clean_cell(raw: str) -> LatexCell:
    """Cell text without markup: citations removed, wrappers unwrapped, symbols replaced."""
    bold = "\\textbf{" in raw
    text = re.sub(r"~?\\cite\{[^{}]*\}", "", raw)
    changed = True
    while changed:
        before = text
        for pattern in _UNWRAP_LAST_ARG:
            text = pattern.sub(r"\1", text)
        changed = text != before
    text = re.sub(r"\$\^\{([^{}$]*)\}\$", r"\1", text)  # superscript marks written as $^{*}$
    for latex, plain in _SYMBOLS:
        text = text.replace(latex, plain)
    text = text.replace("\\\\", " ").replace("$", "")
    return LatexCell(text=" ".join(text.split()), bold=bold)


def tabular_rows(tex: str, label: str) -> list[list[LatexCell]]:
    """Rows of cleaned cells of the tabular in the float labelled `label` (rules and empty rows dropped)."""
    body = strip_comments(tabular_body(float_environment(tex, label)))
    rows = []
    for chunk in split_top_level(body, "\\\\"):
        chunk = _RULES.sub(" ", chunk)
        if not chunk.strip():
            continue
        rows.append([clean_cell(cell) for cell in split_top_level(chunk, "&")])
    return rows


def pgfplots_series(tex: str, label: str) -> dict[str, list[tuple[str, str]]]:
    """{legend entry: [(x, y) as printed]} of the `\\addplot coordinates` in the labelled figure."""
    env = strip_comments(float_environment(tex, label))
    legend_match = re.search(r"\\legend\{([^{}]*)\}", env)
    if legend_match is None:
        raise KeyError(f"figure {label!r} has no \\legend")
    names = [name.strip() for name in legend_match.group(1).split(",")]
    plots = re.findall(r"\\addplot[^{]*coordinates\s*\{(.*?)\}", env, flags=re.S)
    if len(plots) != len(names):
        raise ValueError(f"figure {label!r}: {len(plots)} plots but {len(names)} legend entries")
    point = re.compile(r"\(\s*([^,()\s]+)\s*,\s*([^()\s]+)\s*\)")
    return {name: point.findall(coords) for name, coords in zip(names, plots)}
