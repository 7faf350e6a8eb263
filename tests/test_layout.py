"""The test tree mirrors the package, so a test is found where its subject lives.

Rule:
- ``tests/<x>/`` holds the tests of the package ``hipose_bop/<x>/``;
- the tests of a top-level module ``hipose_bop/<x>.py`` are ``tests/test_<x>.py``, or a folder
  ``tests/<x>/`` once they are several files (``tests/detections/``);
- ``tests/fixtures/`` holds every fixture file (data, oracle outputs, their ORIGIN.md / PROVENANCE.md)
  and ``tests/reliability/`` the cross-cutting tests (faults, signals, bounded memory); no other
  top-level folder is allowed;
- outside ``tests/fixtures/`` the tree holds Python files only, one folder deep.
"""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NOT_A_PACKAGE = {"fixtures", "reliability"}
SKIPPED = {"__pycache__"}


def _entries(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.name not in SKIPPED and not p.name.startswith("."))


def _tests_of_module_problem(folder: Path, package: Path) -> str | None:
    """None if ``folder`` is named after a package, or after a module and holds several test files."""
    if (package / folder.name / "__init__.py").is_file():
        return None
    if (package / f"{folder.name}.py").is_file():
        n_tests = len(list(folder.glob("test_*.py")))
        return None if n_tests >= 2 else (f"tests/{folder.name}/: one test file of module "
                                          f"hipose_bop/{folder.name}.py belongs in tests/test_{folder.name}.py")
    return f"tests/{folder.name}/: no package hipose_bop/{folder.name}/ (nor module {folder.name}.py) to mirror"


def layout_problems(tests: Path, package: Path) -> list[str]:
    """Every way ``tests`` breaks the rule of this module's docstring, one line each."""
    problems = [f"tests/{p.name}: fixture files belong in tests/fixtures/"
                for p in _entries(tests) if p.is_file() and p.suffix != ".py"]
    for folder in (p for p in _entries(tests) if p.is_dir() and p.name != "fixtures"):
        if folder.name not in NOT_A_PACKAGE and (problem := _tests_of_module_problem(folder, package)):
            problems.append(problem)
        for entry in _entries(folder):
            if entry.is_dir() or entry.suffix != ".py":
                problems.append(f"tests/{folder.name}/{entry.name}: fixture files and folders belong in "
                                "tests/fixtures/")
    return problems


def test_tests_mirror_the_package() -> None:
    problems = layout_problems(REPO / "tests", REPO / "hipose_bop")
    assert not problems, "the test tree no longer mirrors the package:\n" + "\n".join(problems)


# The check above must be able to fail.
@pytest.mark.parametrize("paths, expected", [
    (["tests/eval/test_x.py", "tests/reliability/test_y.py", "tests/fixtures/a/b.json", "tests/test_z.py"], []),
    (["tests/train/test_x.py"], ["tests/train/: no package hipose_bop/train/ (nor module train.py) to mirror"]),
    (["tests/geometry/test_x.py"], ["tests/geometry/: one test file of module hipose_bop/geometry.py belongs in "
                                    "tests/test_geometry.py"]),
    (["tests/geometry/test_x.py", "tests/geometry/test_y.py"], []),
    (["tests/eval/expected.json"], ["tests/eval/expected.json: fixture files and folders belong in tests/fixtures/"]),
    (["tests/eval/data/x.csv"], ["tests/eval/data: fixture files and folders belong in tests/fixtures/"]),
    (["tests/gt.csv"], ["tests/gt.csv: fixture files belong in tests/fixtures/"]),
])
def test_layout_problems_flags_each_break(tmp_path: Path, paths: list[str], expected: list[str]) -> None:
    for name in ("hipose_bop/eval/__init__.py", "hipose_bop/geometry.py", *paths):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("")
    assert layout_problems(tmp_path / "tests", tmp_path / "hipose_bop") == expected
