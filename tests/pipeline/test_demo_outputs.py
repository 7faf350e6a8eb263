"""What `make demo` writes into tracked files stays the same on a rerun: the simulated solver comparison
keeps its timings (which differ on every run) in the run's copy under results/, and the tracked copy
under reports/ has only what the seed fixes."""

from __future__ import annotations

import csv
from pathlib import Path

from hipose_bop.pipeline.demo import SIMULATED_STEM, write_simulated_comparison
from hipose_bop.solvers.compare import TIMING_FIELDS, ComparisonRow, PrecisionRow, SolverComparison


def _comparison(time_ms: float) -> SolverComparison:
    """Two variants with fixed accuracy and the given timings (a rerun changes only those)."""
    rows = [ComparisonRow("A2", 60, 60, 100.0, 0.2243, 0.189, time_ms, 1.5 * time_ms),
            ComparisonRow("A1", 60, 59, 98.33333333333333, float("inf"), 1.96, 7 * time_ms, 9 * time_ms)]
    precision = [PrecisionRow("A2", 60, (0.636, 0.991, 0.994), 0.999)]
    return SolverComparison(rows=rows, precision=precision)


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((folder / "solvers").iterdir())}


def test_rerun_leaves_the_tracked_copy_byte_for_byte(tmp_path: Path) -> None:
    first = write_simulated_comparison(_comparison(4.25), tmp_path / "results1", tmp_path / "reports")
    tracked = _files(tmp_path / "reports")
    write_simulated_comparison(_comparison(5.5), tmp_path / "results2", tmp_path / "reports")
    assert _files(tmp_path / "reports") == tracked
    assert sorted(tracked) == sorted(f"{SIMULATED_STEM}{s}" for s in (".csv", ".md", "_precision.csv"))
    assert _files(tmp_path / "results1") != _files(tmp_path / "results2")  # the run's copies keep the timings
    assert len(first) == 6


def test_tracked_copy_has_no_time_columns_and_the_run_copy_has_them(tmp_path: Path) -> None:
    write_simulated_comparison(_comparison(4.25), tmp_path / "results", tmp_path / "reports")
    with (tmp_path / "reports" / "solvers" / f"{SIMULATED_STEM}.csv").open() as handle:
        tracked = list(csv.DictReader(handle))
    with (tmp_path / "results" / "solvers" / f"{SIMULATED_STEM}.csv").open() as handle:
        run = list(csv.DictReader(handle))
    assert not set(TIMING_FIELDS) & set(tracked[0])
    assert set(TIMING_FIELDS) <= set(run[0])
    # Apart from the timings, both copies say the same.
    assert tracked == [{k: v for k, v in row.items() if k not in TIMING_FIELDS} for row in run]
    markdown = (tmp_path / "reports" / "solvers" / f"{SIMULATED_STEM}.md").read_text()
    assert "time" not in markdown and "| A2 | 60 | 60 | 100.00 | 0.224 | 0.189 |" in markdown
    assert "time (ms)" in (tmp_path / "results" / "solvers" / f"{SIMULATED_STEM}.md").read_text()
