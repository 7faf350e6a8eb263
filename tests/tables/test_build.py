"""build_tables end to end: baselines only, with measured results, index + HTML, plots, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from hipose_bop.cli import main as cli_main
from hipose_bop.tables import TABLE_ORDER, build_tables, markdown_to_html
from hipose_bop.tables.build import _tiny_markdown_to_html

BASELINES = Path(__file__).resolve().parents[2] / "baselines"
DEMO = {"mode": "demo", "data": "demo dataset at datasets/demo", "run": "demo_hipose"}


@pytest.fixture(scope="module")
def quoted_build(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("quoted")
    return build_tables(root / "results-missing", BASELINES, root / "reports"), root / "reports"


def test_builder_runs_with_only_baselines(quoted_build) -> None:
    result, reports = quoted_build
    assert result.measured_records == 0
    assert set(result.modes) == set(TABLE_ORDER) and set(result.modes.values()) == {"quoted"}
    for table_id in TABLE_ORDER:
        for name in (f"{table_id}.md", f"{table_id}.tex", f"{table_id}.csv", f"{table_id}.cells.csv"):
            path = reports / "tables" / name
            assert path.is_file() and path.stat().st_size > 0, name
        assert "Mode: quoted" in (reports / "tables" / f"{table_id}.md").read_text()
    assert not list(reports.rglob("*.tmp"))  # atomic writes leave no temp files
    assert all(p.is_file() for p in result.files)


def test_index_and_html(quoted_build) -> None:
    _, reports = quoted_build
    index = (reports / "index.md").read_text()
    assert "Overall mode: **quoted only" in index
    for table_id in TABLE_ORDER:
        assert f'<a id="{table_id}"></a>' in index and f"tables/{table_id}.tex" in index
    assert "![" in index and "figures/initial_bit.png" in index and "figures/outlier_precision.png" in index
    page = (reports / "index.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and page.count("<table>") >= len(TABLE_ORDER) + 1
    assert '<img alt="' in page and "89.62" in page


@pytest.mark.parametrize("name", ["initial_bit.png", "outlier_precision.png"])
def test_plots_are_real_pngs(quoted_build, name: str) -> None:
    _, reports = quoted_build
    image = iio.imread(reports / "figures" / name)
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 300 and image.dtype == np.uint8
    assert image.std() > 10  # not blank


def test_builder_with_measured_files_and_dict(tmp_path: Path) -> None:
    measured_dir = tmp_path / "results" / "measured"
    measured_dir.mkdir(parents=True)
    (measured_dir / "demo.json").write_text(json.dumps({"records": [
        {"table": "tab1_ablation", "row": "A2", "column": "add_s", "value": 80.5, "provenance": DEMO},
        {"table": "fig4_initial_bit", "row": "10", "column": "mean", "value": 85.0, "provenance": DEMO},
    ]}))
    extra = [{"table": "tab2_outlier_precision", "row": "precision", "column": "final", "value": 70,
              "provenance": {"mode": "simulated", "data": "simulated predictions (seed 0)"}}]
    result = build_tables(tmp_path / "results", BASELINES, tmp_path / "reports", measured=extra)
    assert result.measured_records == 3
    assert result.modes["tab1_ablation"] == "demo" and result.modes["tab2_outlier_precision"] == "simulated"
    assert result.modes["tab3_lmo_add"] == "quoted"  # rows that cannot be measured stay quoted
    md = (tmp_path / "reports" / "tables" / "tab1_ablation.md").read_text()
    assert "*Mode: demo" in md and "80.50†1" in md and "**89.62**" in md
    index = (tmp_path / "reports" / "index.md").read_text()
    assert "Overall mode: **demo + simulated (tables without measured cells are quoted only)**" in index
    cells = (tmp_path / "reports" / "tables" / "tab1_ablation.cells.csv").read_text()
    assert "measured,hipose-bop,,demo,demo dataset at datasets/demo,demo_hipose" in cells


def test_builder_bad_input(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="baselines folder"):
        build_tables(tmp_path, tmp_path / "nope", tmp_path / "reports")
    bad = [{"table": "tab99", "row": "a", "column": "b", "value": 1.0, "provenance": DEMO}]
    with pytest.raises(ValueError, match="unknown tables"):
        build_tables(tmp_path, BASELINES, tmp_path / "reports", measured=bad)
    (tmp_path / "measured").mkdir()
    (tmp_path / "measured" / "broken.json").write_text("{")
    with pytest.raises(ValueError, match="broken.json: not valid JSON"):
        build_tables(tmp_path, BASELINES, tmp_path / "reports")


def test_tiny_markdown_fallback() -> None:
    text = "# Title\n\nSome *mode* text with `code`.\n\n| a | b \\| c |\n|---|---:|\n| 1 | **2** |\n\n![fig](f.png)\n"
    page = _tiny_markdown_to_html(text)
    assert "<h1>Title</h1>" in page and "<em>mode</em>" in page and "<code>code</code>" in page
    assert "<table><tr><th>a</th><th>b | c</th></tr><tr><td>1</td><td><strong>2</strong></td></tr></table>" in page
    assert '<img alt="fig" src="f.png">' in page
    assert "<table>" in markdown_to_html(text)


def test_cli_tables(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = cli_main(["tables", "--results", str(tmp_path / "results"), "--reports", str(tmp_path / "rep"),
                     "--baselines", str(BASELINES)])
    assert code == 0
    out = capsys.readouterr().out
    assert "tab3_lmo_add" in out and "mode: quoted" in out and (tmp_path / "rep" / "index.html").is_file()
    assert cli_main(["tables", "--baselines", str(tmp_path / "none"), "--reports", str(tmp_path / "r2")]) == 2


def test_baselines_are_found_from_the_package(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    from hipose_bop.tables import default_baselines_dir

    assert default_baselines_dir() == BASELINES
    monkeypatch.chdir(tmp_path)  # no baselines/ here: the default does not depend on the working folder
    assert cli_main(["tables", "--results", str(tmp_path / "results"), "--reports", str(tmp_path / "rep")]) == 0
    assert "tab1_ablation" in capsys.readouterr().out


def test_cli_measured_file_errors_name_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "extra.json"
    bad.write_text(json.dumps([{"table": "tab1_ablation", "row": "A0", "column": "add_s", "value": 1.0,
                                "provenance": DEMO, "colour": "red"}]))
    assert cli_main(["tables", "--reports", str(tmp_path / "rep"), "--measured", str(bad)]) == 2
    assert f"{bad}: record 0: unknown key 'colour'" in capsys.readouterr().err
