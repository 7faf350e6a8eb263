"""``merge-results`` never double-counts (failure class 6): the same input twice (same path, another
spelling of it, or the same content under another name) and an estimate that two inputs both hold are
refused with one line naming both files (exit 2), and no output is written. Summing the per-image
time over files is right only for disjoint inputs, so overlapping inputs are refused, not merged."""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from hipose_bop.results import BOP19_HEADER

from .conftest import CliResult, changed, snapshot

R = "1 0 0 0 1 0 0 0 1"


def _row(obj: int, im: int = 3, time: str = "0.5", t: str = "1 2 300") -> str:
    return f"2,{im},{obj},0.9,{R},{t},{time}"


def _csv(path: Path, *rows: str) -> Path:
    path.write_text("\n".join([BOP19_HEADER, *rows]) + "\n", encoding="utf-8")
    return path


def _same_path(d: Path) -> tuple[list[str], str]:
    a = _csv(d / "a_lmo-test.csv", _row(5), _row(6))
    return [str(a), str(a)], f"{a}: given twice"


def _same_path_other_spelling(d: Path) -> tuple[list[str], str]:
    a = _csv(d / "a_lmo-test.csv", _row(5))
    (d / "sub").mkdir()
    return [str(a), os.path.join(str(d), "sub", "..", "a_lmo-test.csv")], "given twice"


def _symlink(d: Path) -> tuple[list[str], str]:
    a = _csv(d / "a_lmo-test.csv", _row(5))
    (d / "link_lmo-test.csv").symlink_to(a)
    return [str(a), str(d / "link_lmo-test.csv")], "given twice"


def _same_content(d: Path) -> tuple[list[str], str]:
    a = _csv(d / "a_lmo-test.csv", _row(5), _row(6))
    b = d / "b_lmo-test.csv"
    shutil.copy(a, b)
    return [str(a), str(b)], f"{b}: same content as {a}"


def _shared_row(d: Path) -> tuple[list[str], str]:
    a = _csv(d / "a_lmo-test.csv", _row(5), _row(6))
    b = _csv(d / "b_lmo-test.csv", _row(8), _row(6, time="0.7"))  # another run's time, the same estimate
    return [str(a), str(b)], f"{b}:3: the same estimate (scene 2, image 3, object 6) as {a}:3"


# (case id, builder of the inputs, fragment of the one-line message)
MERGE_CASES: list[tuple[str, Callable[[Path], tuple[list[str], str]]]] = [
    ("same_path_twice", _same_path),
    ("same_path_other_spelling", _same_path_other_spelling),
    ("same_file_through_a_symlink", _symlink),
    ("same_content_two_names", _same_content),
    ("estimate_in_two_inputs", _shared_row),
]


@pytest.mark.parametrize(("case", "build"), MERGE_CASES, ids=[c[0] for c in MERGE_CASES])
def test_overlapping_inputs_refused(case: str, build: Callable[[Path], tuple[list[str], str]], tmp_path: Path,
                                   cli: Callable[..., CliResult]) -> None:
    inputs, fragment = build(tmp_path)
    out = tmp_path / "merged_lmo-test.csv"
    before = snapshot(tmp_path)
    result = cli("merge-results", *inputs, "-o", out)
    lines = [ln for ln in result.err.splitlines() if ln.strip()]
    assert result.rc == 2, (case, result.out, result.err)
    assert len(lines) == 1 and "Traceback" not in result.err, result.err
    assert fragment in lines[0], lines[0]
    assert not out.exists() and changed(before, snapshot(tmp_path)) == []


def test_disjoint_inputs_still_merge_with_summed_times(tmp_path: Path, cli: Callable[..., CliResult]) -> None:
    a = _csv(tmp_path / "a_lmo-test.csv", _row(5, time="0.5"))
    b = _csv(tmp_path / "b_lmo-test.csv", _row(6, time="0.25"), _row(6, time="0.25", t="5 5 500"))
    out = tmp_path / "m_lmo-test.csv"
    result = cli("merge-results", a, b, "-o", out)
    assert result.rc == 0, result.err
    rows = out.read_text().splitlines()[1:]
    assert len(rows) == 3 and {r.rsplit(",", 1)[1] for r in rows} == {"0.75"}
