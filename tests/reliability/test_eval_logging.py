"""What the BOP toolkit logs or stops on, the pose evaluation says too (failure class 6, pose part),
table-driven on the committed oracle demo dataset: BOP'24's cap of estimates per image is warned with
its count, an empty submission is refused by ``evaluate`` (both tasks) as by ``check-submission``, and
``targets`` refuses a visibility fraction outside [0, 1] and an empty target list of a split with GT."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from hipose_bop.results import BOP19_HEADER

from .conftest import TEST_DATA, CliResult, changed, snapshot

ORACLE = TEST_DATA / "oracle" / "bop19" / "inputs"


@pytest.fixture()
def root(tmp_path: Path) -> Path:
    out = tmp_path / "root"
    shutil.copytree(ORACLE / "datasets", out)
    return out


def _lines(text: str, kind: str) -> list[str]:
    return [ln for ln in text.splitlines() if f"{kind}:" in ln]


# ------------------------------------------------------------------------------------ evaluate

# (case id, task, CSV content or None = the oracle's perturbed file, expected rc, kind of the one
# line, fragments of that line)
EVAL_CASES: list[tuple[str, str, str | None, int, str, tuple[str, ...]]] = [
    ("header_only_bop19", "bop19", f"{BOP19_HEADER}\n", 2, "error", ("holds no estimates",)),
    ("header_only_bop24", "bop24", f"{BOP19_HEADER}\n", 2, "error", ("holds no estimates",)),
    # gtpert has 122 estimates in image (0, 0): the toolkit logs "Ignored 22 estimates."
    ("cap_100_per_image_bop24", "bop24", None, 0, "warning",
     ("22 estimate(s) on 1 image(s)", "100 best-scored estimates per image", "Ignored 22 estimates")),
]


@pytest.mark.parametrize(("case", "task", "content", "rc", "kind", "fragments"), EVAL_CASES,
                         ids=[c[0] for c in EVAL_CASES])
def test_evaluate_says_what_the_toolkit_logs(case: str, task: str, content: str | None, rc: int, kind: str,
                                             fragments: tuple[str, ...], root: Path, tmp_path: Path,
                                             cli: Callable[..., CliResult]) -> None:
    csv = tmp_path / "csv" / ("gtpert_demo-test.csv" if content is None else "empty_demo-test.csv")
    csv.parent.mkdir()
    if content is None:
        shutil.copy(ORACLE / "results" / "gtpert_demo-test.csv", csv)
    else:
        csv.write_text(content)
    before = snapshot(tmp_path)
    result = cli("evaluate", csv, "--task", task, "--datasets-root", root, "--workers", "1", "--quiet",
                 "--out", tmp_path / "ev")
    assert result.rc == rc, (result.rc, result.err)
    assert "Traceback" not in result.err
    lines = [ln for ln in _lines(result.err, kind) if "unknown object" not in ln]  # gtpert has object 99 rows
    assert len(lines) == 1 and str(csv) in lines[0], result.err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    if rc:
        assert changed(before, snapshot(tmp_path)) == [], "a refused evaluation wrote something"


def test_cap_warning_comes_back_from_the_cache(root: Path, tmp_path: Path, cli: Callable[..., CliResult]) -> None:
    csv = tmp_path / "gtpert_demo-test.csv"
    shutil.copy(ORACLE / "results" / "gtpert_demo-test.csv", csv)
    args = ("evaluate", csv, "--task", "bop24", "--datasets-root", root, "--workers", "1", "--quiet",
            "--out", tmp_path / "ev")
    first, second = cli(*args), cli(*args)
    assert first.rc == second.rc == 0
    assert _lines(first.err, "warning") == _lines(second.err, "warning") and len(_lines(first.err, "warning")) == 2
    assert json.loads((tmp_path / "ev" / "scores_bop24.json").read_text())["bop24_mAP"] > 0.2


# ------------------------------------------------------------------------------------ targets


def _cap_visibility(root: Path) -> None:
    """Every GT instance of the test split at most 5 % visible: no target at the default 0.1."""
    for path in (root / "demo" / "test").glob("*/scene_gt_info.json"):
        data = json.loads(path.read_text())
        for records in data.values():
            for rec in records:
                rec["visib_fract"] = min(rec["visib_fract"], 0.05)
        path.write_text(json.dumps(data))


# (case id, task, --min-visib-fract or None, dataset edit, fragments of the one error line)
TARGET_CASES: list[tuple[str, str, str | None, Callable[[Path], None] | None, tuple[str, ...]]] = [
    ("above_one", "bop19", "1.5", None, ("--min-visib-fract", "[0, 1]", "1.5")),
    ("negative", "bop19", "-0.1", None, ("--min-visib-fract", "[0, 1]", "-0.1")),
    ("nan", "bop19", "nan", None, ("--min-visib-fract", "[0, 1]", "nan")),
    ("inf_bop24", "bop24", "inf", None, ("--min-visib-fract", "[0, 1]", "inf")),
    ("empty_from_split_with_gt", "bop19", None, _cap_visibility,
     ("test_targets_bop19.json", "split 'test'", "no GT instance", "visib_fract >= 0.1", "32 instances in 4 images")),
    ("empty_from_split_with_gt_bop24", "bop24", None, _cap_visibility,
     ("test_targets_bop24.json", "split 'test'", "no GT instance", "visib_fract >= 0.1")),
]


@pytest.mark.parametrize(("case", "task", "fract", "edit", "fragments"), TARGET_CASES,
                         ids=[c[0] for c in TARGET_CASES])
def test_targets_refuses_what_would_be_empty(case: str, task: str, fract: str | None,
                                             edit: Callable[[Path], None] | None, fragments: tuple[str, ...],
                                             root: Path, tmp_path: Path, cli: Callable[..., CliResult]) -> None:
    if edit is not None:
        edit(root)
    (root / "demo" / f"test_targets_{task}.json").unlink()
    before = snapshot(tmp_path)
    extra = [] if fract is None else [f"--min-visib-fract={fract}"]
    result = cli("targets", "--task", task, "--datasets-root", root, "--dataset", "demo", *extra)
    assert result.rc == 2, (result.rc, result.out, result.err)
    lines = [ln for ln in result.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "error:" in lines[0] and "Traceback" not in result.err, result.err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert changed(before, snapshot(tmp_path)) == [], "a refused targets command wrote something"


def test_targets_bounds_are_inclusive(root: Path, tmp_path: Path, cli: Callable[..., CliResult]) -> None:
    for fract in ("0", "1"):
        out = tmp_path / f"t{fract}.json"
        assert cli("targets", "--datasets-root", root, "--dataset", "demo", "--min-visib-fract", fract,
                   "--out", out).rc == 0
        assert json.loads(out.read_text())
