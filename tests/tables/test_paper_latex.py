"""The small LaTeX reader behind the transcription check."""

from __future__ import annotations

import pytest
from tables_paper_latex import (
    clean_cell,
    float_environment,
    pgfplots_series,
    split_top_level,
    strip_comments,
    tabular_rows,
)

SNIPPET = r"""
\begin{table}
  \begin{tabular}{@{}l|c|c@{}}
    \toprule
    \multicolumn{2}{c|}{Method} & \makecell{AUC of\\ADD-S} \\ % a comment & 1
    \midrule
    \multirow{2}{*}{\rotatebox{90}{RGB}} & SO-Pose~\cite{di2021so} & \textbf{90.9} \\
     & FFB6D-CVPR21~\cite{he2021ffb6d} & 72.3$^*$ \\
    \cline{2-3}
    x & Random drop $20\%$ \_ $\rightarrow$ $\sim$CIR & 5 \\
    \bottomrule
  \end{tabular}
  \label{tab:x}
\end{table}
\begin{figure}
\addplot coordinates { (5,78.41) (6, 78.4) };
\addplot coordinates { (5,1) (6, 2.50) };
\legend{ape, can}
\label{fig:y}
\end{figure}
"""


def test_split_top_level_respects_braces_and_escapes() -> None:
    assert split_top_level(r"a & \makecell{b\\c} & d\&e", "&") == ["a ", r" \makecell{b\\c} ", r" d\&e"]
    assert split_top_level(r"1 \\ \makecell{x\\y} \\ 2", "\\\\") == ["1 ", r" \makecell{x\\y} ", " 2"]
    assert split_top_level("", "&") == [""]


def test_clean_cell_known_answers() -> None:
    assert clean_cell(r"\textbf{89.62}").text == "89.62" and clean_cell(r"\textbf{89.62}").bold
    assert clean_cell(r"ConvNext-B~\cite{Liu2022ACF} $\rightarrow$ ResNet34~\cite{He2015DeepRL}").text == \
        "ConvNext-B → ResNet34"
    assert clean_cell(r"$\sim$CIR~\cite{lipson2022coupled}").text == "~CIR"
    assert clean_cell(r"precision(\%)").text == "precision(%)" and not clean_cell("1").bold
    assert clean_cell(r"RCVPose 3D\_SingleModel").text == "RCVPose 3D_SingleModel"
    assert clean_cell(r"\multirow{3}{*}{\rotatebox{90}{RGB}}").text == "RGB"


def test_tabular_rows_on_snippet() -> None:
    rows = tabular_rows(SNIPPET, "tab:x")
    assert [[c.text for c in r] for r in rows] == [
        ["Method", "AUC of ADD-S"],
        ["RGB", "SO-Pose", "90.9"],
        ["", "FFB6D-CVPR21", "72.3*"],
        ["x", "Random drop 20% _ → ~CIR", "5"],
    ]
    assert rows[1][2].bold and not rows[2][2].bold


def test_pgfplots_series_on_snippet() -> None:
    assert pgfplots_series(SNIPPET, "fig:y") == {"ape": [("5", "78.41"), ("6", "78.4")],
                                               "can": [("5", "1"), ("6", "2.50")]}


def test_bad_input() -> None:
    with pytest.raises(KeyError, match="tab:nope"):
        float_environment(SNIPPET, "tab:nope")
    with pytest.raises(KeyError, match="legend"):
        pgfplots_series(SNIPPET.replace(r"\legend{ape, can}", ""), "fig:y")
    with pytest.raises(ValueError, match="2 plots but 1 legend"):
        pgfplots_series(SNIPPET.replace("ape, can", "ape"), "fig:y")
    assert strip_comments("a % b\nc \\% d") == "a \nc \\% d"
