"""CLI faces: check-submission, merge-results, evaluate."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hipose_bop.cli import main
from hipose_bop.results import BOP19_HEADER, load_bop19_csv, save_bop19_csv_atomic


def test_check_submission_ok_and_problems(tmp_path: Path, test_data_dir: Path, capsys: pytest.CaptureFixture) -> None:
    good = save_bop19_csv_atomic(tmp_path / "gt_lmo-test.csv", load_bop19_csv(test_data_dir / "lmo_test_gt_bop19.csv"))
    bad = tmp_path / "bad_lmo-test.csv"
    bad.write_text(BOP19_HEADER + "\n2,3,5,0.9,1 0 0,1 2 3,1\n2,3,5,0.9,1 0 0 0 1 0 0 0 1,1 2 3,x")
    assert main(["check-submission", str(good)]) == 0
    assert capsys.readouterr().out.strip().endswith("gt_lmo-test.csv: OK")
    assert main(["check-submission", str(good), str(bad)]) == 1
    out = capsys.readouterr().out
    assert "bad_lmo-test.csv:2: R:" in out and "bad_lmo-test.csv:3: time:" in out


def test_merge_and_evaluate(tmp_path: Path, test_data_dir: Path, lmo_frame_root: Path,
                            capsys: pytest.CaptureFixture) -> None:
    rows = [e for e in load_bop19_csv(test_data_dir / "lmo_test_gt_bop19.csv") if (e.scene_id, e.im_id) == (2, 3)]
    a = save_bop19_csv_atomic(tmp_path / "a_lmo-test.csv", rows[:4])
    b = save_bop19_csv_atomic(tmp_path / "b_lmo-test.csv", rows[4:])
    merged = tmp_path / "hipose_lmo-test.csv"
    assert main(["merge-results", str(a), str(b), "-o", str(merged)]) == 0
    assert {e.time_s for e in load_bop19_csv(merged)} == {2.0}  # per-image sum over the two files
    capsys.readouterr()
    assert main(["evaluate", str(merged), "--datasets-root", str(lmo_frame_root), "--workers", "1", "--quiet",
                 "--out", str(tmp_path / "ev"), "--literature", "paper"]) == 0
    out = capsys.readouterr().out
    assert '"bop19_average_recall": 1.0' in out and "ADD(-S)<0.1d recall [paper]: mean 1.0000" in out
    scores = json.loads((tmp_path / "ev" / "scores_bop19.json").read_text())
    assert scores["bop19_average_time_per_image"] == 2.0
    assert main(["evaluate", str(tmp_path / "missing_lmo-test.csv"), "--datasets-root", str(lmo_frame_root),
                 "--quiet"]) == 2


@pytest.mark.slow
def test_evaluate_with_worker_processes(tmp_path: Path, test_data_dir: Path, lmo_frame_root: Path) -> None:
    """Two images (the real frame and a copy as image 4) through a spawn pool of 2 workers."""
    import shutil

    from hipose_bop.eval import evaluate_bop19

    root = tmp_path / "root"
    shutil.copytree(lmo_frame_root, root)
    scene = root / "lmo/test/000002"
    for sub in ("depth", "rgb"):
        shutil.copy(scene / sub / "000003.png", scene / sub / "000004.png")
    for name in ("scene_gt.json", "scene_camera.json"):
        data = json.loads((scene / name).read_text())
        data["4"] = data["3"]
        (scene / name).write_text(json.dumps(data))
    (root / "lmo/test_targets_bop19.json").write_text(json.dumps(
        [{"im_id": i, "inst_count": 1, "obj_id": 5, "scene_id": 2} for i in (3, 4)]))
    rows = [e for e in load_bop19_csv(test_data_dir / "lmo_test_gt_bop19.csv") if (e.scene_id, e.im_id) == (2, 3)]
    can = next(e for e in rows if e.obj_id == 5)
    moved = type(can)(2, 4, 5, 1.0, can.R, can.t_mm + [30.0, 0.0, 0.0], 1.0)
    path = save_bop19_csv_atomic(tmp_path / "gt_lmo-test.csv", rows + [moved])
    one = evaluate_bop19(path, root, n_workers=1, progress=False)
    two = evaluate_bop19(path, root, n_workers=2, progress=False)
    assert one.bop_json() == two.bop_json()
    assert 0.5 <= one.ar < 1.0
    assert one.tables.errors.equals(two.tables.errors)


def test_evaluate_literature_options(tmp_path: Path, test_data_dir: Path, lmo_frame_root: Path,
                                     capsys: pytest.CaptureFixture) -> None:
    """--image-set, --literature-min-score and --literature-instances reach the literature metrics."""
    rows = [e for e in load_bop19_csv(test_data_dir / "lmo_test_gt_bop19.csv") if (e.scene_id, e.im_id) == (2, 3)]
    low = save_bop19_csv_atomic(tmp_path / "low_lmo-test.csv", [type(e)(e.scene_id, e.im_id, e.obj_id, 0.4, e.R,
                                                                         e.t_mm, e.time_s) for e in rows])
    common = ["evaluate", str(low), "--datasets-root", str(lmo_frame_root), "--workers", "1", "--quiet",
              "--literature", "paper"]
    capsys.readouterr()
    assert main([*common, "--out", str(tmp_path / "a")]) == 0  # score 0.4 < 0.5: dropped as in test.py
    assert "ADD(-S)<0.1d recall [paper]: mean 0.0000" in capsys.readouterr().out
    assert main([*common, "--out", str(tmp_path / "b"), "--literature-min-score", "-1", "--image-set", "bop19",
                 "--literature-instances", "all"]) == 0
    assert "ADD(-S)<0.1d recall [paper]: mean 1.0000" in capsys.readouterr().out
    assert main([*common, "--out", str(tmp_path / "c"), "--image-set", str(tmp_path / "no_keyframes.txt")]) == 2
    assert "no_keyframes.txt" in capsys.readouterr().err
