"""Malformed BOP19 result CSVs, table-driven: ``check-submission`` exits 1 naming file:line:field,
``evaluate`` exits 2 with one line naming the file, and nothing on disk changes."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from hipose_bop.results import BOP19_HEADER, load_bop19_csv, validate_bop19_csv

from .conftest import TEST_DATA, CliResult, changed, snapshot

GT_ROWS = [e for e in load_bop19_csv(TEST_DATA / "lmo_test_gt_bop19.csv") if (e.scene_id, e.im_id) == (2, 3)]
CAN = next(e for e in GT_ROWS if e.obj_id == 5)
R_CAN = " ".join(str(v) for v in CAN.R.reshape(-1))
T_CAN = " ".join(str(v) for v in CAN.t_mm)


def _row(R: str = R_CAN, t: str = T_CAN, time: str = "1.0", score: str = "1.0", ids: str = "2,3,5") -> str:
    return f"{ids},{score},{R},{t},{time}"


def _mat(R: np.ndarray) -> str:
    return " ".join(str(float(v)) for v in R.reshape(-1))


REFLECTION = CAN.R @ np.diag([1.0, 1.0, -1.0])
# (case id, file bytes, expected field or message fragment of check-submission, line)
CSV_CASES: list[tuple[str, bytes, str, int | None]] = [
    ("det_minus_one", f"{BOP19_HEADER}\n{_row(R=_mat(REFLECTION))}\n".encode(), "det(R)", 2),
    ("two_R", f"{BOP19_HEADER}\n{_row(R=_mat(2 * CAN.R))}\n".encode(), "not a rotation", 2),
    ("zero_R", f"{BOP19_HEADER}\n{_row(R=_mat(np.zeros((3, 3))))}\n".encode(), "not a rotation", 2),
    ("time_inf", f"{BOP19_HEADER}\n{_row(time='inf')}\n".encode(), "time", 2),
    ("time_nan", f"{BOP19_HEADER}\n{_row(time='nan')}\n".encode(), "time", 2),
    ("score_inf", f"{BOP19_HEADER}\n{_row(score='inf')}\n".encode(), "score", 2),
    ("R_eight_numbers", f"{BOP19_HEADER}\n{_row(R='1 0 0 0 1 0 0 0')}\n".encode(), "R", 2),
    ("t_text", f"{BOP19_HEADER}\n{_row(t='1 2 x')}\n".encode(), "t", 2),
    ("negative_obj", f"{BOP19_HEADER}\n{_row(ids='2,3,-5')}\n".encode(), "obj_id", 2),
    ("six_fields", f"{BOP19_HEADER}\n2,3,5,1.0,{R_CAN},{T_CAN}\n".encode(), "line", 2),
    ("blank_line", f"{BOP19_HEADER}\n{_row()}\n\n{_row()}\n".encode(), "line", 3),
    ("no_header", f"{_row()}\n".encode(), "header", 1),
    ("latin1", f"{BOP19_HEADER}\n{_row()}\n".encode() + b"2,3,5,\xe9\n", "UTF-8", 3),
    ("utf16", f"{BOP19_HEADER}\n{_row()}\n".encode("utf-16"), "UTF-8", 1),
    ("nul_bytes", f"{BOP19_HEADER}\n".encode() + b"\x00" * 16 + b"\n", "line", 2),
]


@pytest.mark.parametrize(("case", "content", "fragment", "line"), CSV_CASES, ids=[c[0] for c in CSV_CASES])
def test_malformed_csv_refused_everywhere(case: str, content: bytes, fragment: str, line: int | None,
                                          tmp_path: Path, lmo_root: Path, cli: Callable[..., CliResult]) -> None:
    csv = tmp_path / "csv" / "bad_lmo-test.csv"
    csv.parent.mkdir()
    csv.write_bytes(content)
    before = snapshot(tmp_path)

    checked = cli("check-submission", csv)
    assert checked.rc == 1
    where = f"{csv}:{line}" if line is not None else str(csv)
    assert where in checked.out and fragment in checked.out, checked.out

    evaluated = cli("evaluate", csv, "--datasets-root", lmo_root, "--workers", "1", "--quiet")
    assert evaluated.rc == 2, evaluated.err
    err_lines = [ln for ln in evaluated.err.splitlines() if ln.strip()]
    assert len(err_lines) == 1 and str(csv) in err_lines[0] and "Traceback" not in evaluated.err, evaluated.err
    assert changed(before, snapshot(tmp_path)) == []


def test_allow_non_rotation_turns_the_refusal_into_a_warning(tmp_path: Path, lmo_root: Path,
                                                             cli: Callable[..., CliResult]) -> None:
    csv = tmp_path / "flip_lmo-test.csv"
    csv.write_text(f"{BOP19_HEADER}\n{_row(R=_mat(REFLECTION))}\n")
    checked = cli("check-submission", csv, "--allow-non-rotation")
    assert checked.rc == 0 and "warning:" in checked.out and "det(R)" in checked.out and "OK" in checked.out
    out = tmp_path / "ev"
    evaluated = cli("evaluate", csv, "--datasets-root", lmo_root, "--workers", "1", "--quiet", "--out", out,
                    "--allow-non-rotation")
    assert evaluated.rc == 0, evaluated.err
    assert "warning:" in evaluated.err and "non-rotation" in evaluated.err
    assert json.loads((out / "scores_bop19.json").read_text())["bop19_average_recall"] < 1.0


def test_rotation_tolerance_accepts_the_bop_ground_truth() -> None:
    """The LM-O GT rotations deviate from orthonormal by up to 0.0094: the stated tolerance keeps them."""
    assert [p for p in validate_bop19_csv(TEST_DATA / "lmo_test_gt_bop19.csv", check_name=False)] == []


def test_directory_as_csv(tmp_path: Path, lmo_root: Path, cli: Callable[..., CliResult]) -> None:
    folder = tmp_path / "dir_lmo-test.csv"
    folder.mkdir()
    before = snapshot(tmp_path)
    checked = cli("check-submission", folder)
    assert checked.rc == 1 and "is a folder" in checked.out
    evaluated = cli("evaluate", folder, "--datasets-root", lmo_root, "--quiet")
    assert evaluated.rc == 2 and str(folder) in evaluated.err and "Traceback" not in evaluated.err
    merged = cli("merge-results", folder, "-o", tmp_path / "m_lmo-test.csv")
    assert merged.rc == 2 and str(folder) in merged.err and "Traceback" not in merged.err
    assert changed(before, snapshot(tmp_path)) == []


@pytest.mark.parametrize("scene_id", ["10" * 20, "9223372036854775808", "1" * 5000])
def test_ids_beyond_int64_are_refused_naming_the_line(tmp_path: Path, scene_id: str) -> None:
    """An id of 2^63 or more (it went into int64 arrays and ended in an OverflowError traceback), or one
    past Python's integer-string limit, is a problem of its line."""
    from hipose_bop.results import validate_bop19_csv

    csv = tmp_path / "m_lmo-test.csv"
    csv.write_text("scene_id,im_id,obj_id,score,R,t,time\n"
                   f"{scene_id},3,5,0.9,1 0 0 0 1 0 0 0 1,0 0 500,0.1\n")
    problems = validate_bop19_csv(csv)
    assert [(p.line, p.field) for p in problems if p.severity == "error"] == [(2, "scene_id")]
    assert "below 2^63" in problems[0].message  # the CLI boundary cuts the echoed value
