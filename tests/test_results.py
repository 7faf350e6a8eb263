"""BOP19 CSV I/O and validation (smoke, bad input, known answer, batch, dtype)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hipose_bop.results import (
    BOP19_HEADER,
    PoseEstimate,
    check_consistent_timings,
    estimates_to_image_times,
    load_bop19_csv,
    merge_bop19_csvs,
    parse_result_filename,
    save_bop19_csv_atomic,
    validate_bop19_csv,
)

ROW = "2,3,5,0.9,1 0 0 0 1 0 0 0 1,10 20 700,0.5"


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_load_real_gt_csv_without_final_newline(test_data_dir: Path) -> None:
    path = test_data_dir / "lmo_test_gt_bop19.csv"
    assert not path.read_bytes().endswith(b"\n")
    ests = load_bop19_csv(path)
    assert len(ests) == 1445
    assert {e.obj_id for e in ests} == {1, 5, 6, 8, 9, 10, 11, 12}
    assert len({(e.scene_id, e.im_id) for e in ests}) == 200
    assert ests[0].R.shape == (3, 3) and ests[0].t_mm.shape == (3,)
    assert ests[0].R.dtype == np.float64
    assert validate_bop19_csv(path, check_name=False) == []


def test_roundtrip_and_atomic(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    ests = [PoseEstimate(1, i // 2, 3 + i % 2, float(rng.random()), np.eye(3) * 1.0, rng.normal(size=3) * 100, 0.25)
            for i in range(6)]
    out = save_bop19_csv_atomic(tmp_path / "m_lmo-test.csv", ests)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m_lmo-test.csv"]  # no temp file left
    back = load_bop19_csv(out)
    assert len(back) == 6
    for a, b in zip(ests, back):
        assert (a.scene_id, a.im_id, a.obj_id) == (b.scene_id, b.im_id, b.obj_id)
        np.testing.assert_array_equal(a.t_mm, b.t_mm)  # str(float) round-trips exactly
        assert a.score == b.score
    assert out.read_text().startswith(BOP19_HEADER + "\n")
    assert validate_bop19_csv(out) == []


def test_final_newline_and_bom_tolerated(tmp_path: Path) -> None:
    p = _write(tmp_path / "a_lmo-test.csv", "\ufeff" + BOP19_HEADER + "\n" + ROW + "\n")
    ests = load_bop19_csv(p)
    assert len(ests) == 1 and ests[0].time_s == 0.5
    np.testing.assert_array_equal(ests[0].t_mm, [10, 20, 700])
    assert validate_bop19_csv(p) == []


@pytest.mark.parametrize(
    ("body", "field", "line"),
    [
        (ROW + ",extra", "line", 2),
        ("2,3,5,0.9,1 0 0 0 1 0 0 0,10 20 700,0.5", "R", 2),
        ("2,3,5,0.9,1 0 0 0 1 0 0 0 1,10 20,0.5", "t", 2),
        ("2,3,5,0.9,1 0 0 0 1 0 0 0 1,10 20 700,abc", "time", 2),
        ("2,x,5,0.9,1 0 0 0 1 0 0 0 1,10 20 700,0.5", "im_id", 2),
        ("2,3,5,nan,1 0 0 0 1 0 0 0 1,10 20 700,0.5", "score", 2),
        (ROW + "\n\n", "line", 3),  # a blank line has 1 field, as bop_toolkit rejects it
    ],
)
def test_malformed_rows_name_line_and_value(tmp_path: Path, body: str, field: str, line: int) -> None:
    p = _write(tmp_path / "m_lmo-test.csv", BOP19_HEADER + "\n" + body)
    problems = validate_bop19_csv(p)
    assert any(pr.field == field and pr.line == line for pr in problems), problems
    with pytest.raises(ValueError, match=f":{line}: {field}"):
        load_bop19_csv(p)


def test_header_and_name_and_empty(tmp_path: Path) -> None:
    p = _write(tmp_path / "bad-name.csv", "scene_id,im_id,obj_id,score,R,t\n" + ROW)
    fields = {pr.field for pr in validate_bop19_csv(p)}
    assert {"header", "file name"} <= fields
    empty = _write(tmp_path / "m_lmo-test.csv", BOP19_HEADER)
    assert [pr.field for pr in validate_bop19_csv(empty)] == ["content"]
    assert validate_bop19_csv(tmp_path / "missing_lmo-test.csv")[0].field == "file"


def test_time_consistency_within_1ms(tmp_path: Path) -> None:
    rows = [ROW, ROW.replace(",0.5", ",0.5009"), "2,4,5,0.9,1 0 0 0 1 0 0 0 1,10 20 700,0.5",
            "2,4,6,0.9,1 0 0 0 1 0 0 0 1,10 20 700,0.502"]
    p = _write(tmp_path / "m_lmo-test.csv", BOP19_HEADER + "\n" + "\n".join(rows))
    problems = validate_bop19_csv(p)
    assert len(problems) == 1 and problems[0].field == "time" and "image 4" in problems[0].message
    ests = load_bop19_csv(p)
    assert check_consistent_timings(ests) == [(2, 4, 0.5, 0.502)]
    with pytest.raises(ValueError, match="scene 2 and image 4"):
        estimates_to_image_times(ests)
    assert estimates_to_image_times(ests[:2]) == {(2, 3): 0.5009}
    ests[0].time_s = -1
    assert estimates_to_image_times([ests[0]]) is None


def test_parse_result_filename() -> None:
    n = parse_result_filename("hipose_tless-test-primesense_abc_1.csv")
    parts = (n.method, n.dataset, n.split, n.split_type, n.optional_id)
    assert parts == ("hipose", "tless", "test", "primesense", "abc_1")
    assert parse_result_filename("/x/gt_lmo-test.csv").split_type is None
    for bad in ("nounderscore.csv", "m_lmo.csv", "m_lmo-test.txt"):
        with pytest.raises(ValueError):
            parse_result_filename(bad)


def test_merge_per_object_files(tmp_path: Path) -> None:
    a = _write(tmp_path / "a_lmo-test.csv", BOP19_HEADER + "\n" + ROW + "\n" + ROW.replace("2,3,5", "2,4,5"))
    # HiPose-style per-detection times: two rows of one image with different times are summed.
    b = _write(tmp_path / "b_lmo-test.csv", BOP19_HEADER + "\n" + ROW.replace("2,3,5", "2,3,6").replace(",0.5", ",0.2")
               + "\n" + ROW.replace("2,3,5", "2,3,6").replace(",0.5", ",0.3") + "\n"
               + ROW.replace("2,3,5", "2,3,8").replace("0.9", "-1"))
    out = merge_bop19_csvs([a, b], tmp_path / "m_lmo-test.csv")
    ests = load_bop19_csv(out)
    assert len(ests) == 4  # the score -1 row is dropped
    times = {(e.im_id, e.obj_id): e.time_s for e in ests}
    assert times[(3, 5)] == pytest.approx(1.0) and times[(3, 6)] == pytest.approx(1.0)
    assert times[(4, 5)] == pytest.approx(0.5)
    assert validate_bop19_csv(out) == []
    out_max = merge_bop19_csvs([a, b], tmp_path / "x_lmo-test.csv", time_policy="max")
    assert {e.time_s for e in load_bop19_csv(out_max) if e.im_id == 3} == {0.5}
    with pytest.raises(ValueError, match="time_policy"):
        merge_bop19_csvs([a, b], tmp_path / "y_lmo-test.csv", time_policy="keep")
    with pytest.raises(ValueError):
        merge_bop19_csvs([a], tmp_path / "z.csv", time_policy="mean")


def test_pose_estimate_dtype() -> None:
    est = PoseEstimate(1, 2, 3, 1.0, np.eye(3, dtype=np.float32), [1, 2, 3])
    assert est.R.dtype == np.float64 and est.t_mm.dtype == np.float64 and est.time_s == -1.0
