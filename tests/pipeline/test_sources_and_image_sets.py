"""Paper-comparable run defaults: per-table detections named as in the original release, no silent
fallback to GT boxes, the paper's image sets, unclipped boxes, and the dry run of real runs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from hipose_bop.cli import main as cli_main
from hipose_bop.data import BopDataset
from hipose_bop.eval.literature import evaluate_literature, read_keyframes, resolve_image_set
from hipose_bop.pipeline import RunConfig, load_run_detections
from hipose_bop.pipeline.reproduce import DEFAULT_RUNS_FILE, check_real, format_check_real, load_runs_file, run_sources
from hipose_bop.pipeline.sources import (
    DETECTION_SOURCES,
    MissingDetectionsError,
    resolve_detections,
    table_preset,
)

REPO = Path(__file__).resolve().parents[2]


def test_run_defaults_follow_the_original_test_script() -> None:
    config = RunConfig(Path("d"), "lmo", Path("c"), Path("o"))
    # BOP'23 default detections (the original's test configs), score >= 0.5, every instance, no clipping.
    assert (config.detections, config.min_score, config.instances, config.clip_boxes, config.image_set) == (
        "bop23", 0.5, "many", False, "bop19")


def test_table_presets_and_release_file_names() -> None:
    assert table_preset("tab3_lmo_add", "lmo") == ("fcos", "test_all")
    assert table_preset("tab1_ablation", "lmo") == ("fcos", "test_all")
    assert table_preset("tab4_ycbv_auc", "ycbv") == ("fcos", "keyframe")
    assert {table_preset("tab5_bop", d) for d in ("lmo", "ycbv", "tless")} == {("bop23", "bop19")}
    assert DETECTION_SOURCES[("lmo", "fcos")].file_name == "lmo/fcos_V57eSE_MSx1333_ColorAugAAEWeaker_8e_lmo_pbr.json"
    assert DETECTION_SOURCES[("ycbv", "fcos")].file_name == (
        "ycbv/fcos_V57eSE_MSx1333_ColorAugAAEWeaker_8e_ycbv_real_pbr_8e_test_keyframe.json")
    assert DETECTION_SOURCES[("lmo", "bop23")].file_name == (
        "gdrnpp/gdrnppdet-pbrreal_lmo-test_202a2f15-cbd0-49df-90de-650428c6d157.json")
    assert DETECTION_SOURCES[("ycbv", "bop23")].file_name == (
        "gdrnpp/gdrnppdet-pbr_ycbv-test_cfa8a0cb-5ebe-45d9-b9ba-1fd53633ca01.json")
    assert DETECTION_SOURCES[("tless", "bop23")].file_name == (
        "gdrnpp/gdrnppdet-pbr_tless-test_bed88a8e-1e0e-405b-8c62-8e7b83cf8934.json")
    with pytest.raises(ValueError, match="no real-data preset"):
        table_preset("tab3_lmo_add", "ycbv")
    runs = load_runs_file().runs
    real = {r.id: run_sources(r) for r in runs if r.kind == "network" and r.dataset != "demo"}
    assert real["lmo_network"] == ("fcos", "test_all") and real["lmo_bop"] == ("bop23", "bop19")
    assert real["ycbv_network"] == ("fcos", "keyframe")
    assert all(d != "gt" for d, _ in real.values())  # GT-oracle boxes only when asked for


def test_missing_detections_name_the_file_and_where_to_put_it(tmp_path: Path, lmo_frame_root: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(MissingDetectionsError, match=r"expected file lmo/fcos_V57eSE_MSx1333_ColorAugAAEWeaker_8e_"
                                                     r"lmo_pbr\.json under .*detection_results"):
        resolve_detections("lmo", "fcos", tmp_path / "detection_results")
    with pytest.raises(ValueError, match="no detection source 'fcos' for dataset 'demo'"):
        resolve_detections("demo", "fcos", tmp_path)
    oracle = resolve_detections("lmo", "gt", tmp_path)
    assert oracle.kind == "oracle" and oracle.label == "oracle"
    # Through the CLI: exit code 2, the file name in one line, no fallback, no traceback.
    code = cli_main(["run", "--datasets-root", str(lmo_frame_root), "--dataset", "lmo", "--checkpoints",
                     str(tmp_path / "none.pt"), "--out-dir", str(tmp_path / "run"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert "gdrnpp/gdrnppdet-pbrreal_lmo-test_202a2f15-cbd0-49df-90de-650428c6d157.json" in err
    assert "Traceback" not in err and not (tmp_path / "run").exists()


def test_boxes_are_not_clipped_unless_asked(tmp_path: Path, lmo_frame_root: Path) -> None:
    dets = {"2/3": [{"bbox_est": [-12.5, 400.0, 60.0, 100.0], "obj_id": 5, "score": 0.9, "time": 0.1},
                    {"bbox_est": [375.75, 226.625, 60.0, 89.875], "obj_id": 5, "score": 0.4, "time": 0.1},
                    {"bbox_est": [10.0, 10.0, 50.0, 50.0], "obj_id": 1, "score": 0.8, "time": 0.1}]}
    path = tmp_path / "dets.json"
    path.write_text(json.dumps(dets))
    ds = BopDataset(lmo_frame_root, "lmo")
    kept = load_run_detections(ds, "test", str(path), min_score=0.5)
    assert [d.obj_id for d in kept] == [5]  # BOP'19 targets: obj 5 only; score 0.4 dropped
    np.testing.assert_array_equal(kept.detections[0].bbox_xywh, [-12.5, 400.0, 60.0, 100.0])  # as the original
    clipped = load_run_detections(ds, "test", str(path), min_score=0.5, clip_boxes=True)
    np.testing.assert_array_equal(clipped.detections[0].bbox_xywh, [0.0, 400.0, 47.5, 80.0])
    every = load_run_detections(ds, "test", str(path), min_score=None, image_set="test_all")
    assert len(every) == 3
    one = load_run_detections(ds, "test", str(path), min_score=None, instances="one")
    assert [d.score for d in one] == [0.9]


def test_image_sets(tmp_path: Path, lmo_frame_root: Path) -> None:
    ds = BopDataset(lmo_frame_root, "lmo")
    assert [(t.scene_id, t.im_id, t.obj_id) for t in resolve_image_set(ds, "test", "bop19")] == [(2, 3, 5)]
    every = resolve_image_set(ds, "test", "test_all")
    assert sorted(t.obj_id for t in every) == [1, 5, 6, 8, 9, 10, 11, 12]  # every GT instance of the image
    keyframes = tmp_path / "keyframe.txt"
    keyframes.write_text("# PoseCNN keyframes\n0002/000003\n\n")
    assert read_keyframes(keyframes) == [(2, 3)]
    assert len(resolve_image_set(ds, "test", str(keyframes))) == 8
    keyframes.write_text("0002/000003\nbad line here\n")
    with pytest.raises(ValueError, match=r"keyframe\.txt: line 2: expected <scene_id>/<im_id>"):
        read_keyframes(keyframes)
    with pytest.raises(FileNotFoundError, match="keyframe.txt"):
        resolve_image_set(ds, "test", "keyframe")  # <dataset>/keyframe.txt is not there


def test_literature_score_threshold_is_a_named_option(tmp_path: Path, lmo_frame_root: Path,
                                                      test_data_dir: Path) -> None:
    rows = [r for r in (test_data_dir / "lmo_test_gt_bop19.csv").read_text().splitlines()[1:]
            if r.startswith("2,3,5,")]
    header = "scene_id,im_id,obj_id,score,R,t,time\n"
    good = tmp_path / "gt_lmo-test.csv"
    good.write_text(header + rows[0] + "\n")
    assert evaluate_literature(good, lmo_frame_root, progress=False).add_s_recall.pooled == 1.0
    low = tmp_path / "low_lmo-test.csv"
    low.write_text(header + rows[0].replace(",1.0,", ",0.3,", 1) + "\n")
    result = evaluate_literature(low, lmo_frame_root, progress=False)
    assert result.add_s_recall.pooled == 0.0 and result.min_score == 0.5  # dropped like the original's test.py
    assert evaluate_literature(low, lmo_frame_root, progress=False, min_score=None).add_s_recall.pooled == 1.0
    assert result.image_set == "bop19" and result.n_images == 1


def test_check_real_lists_what_is_missing(tmp_path: Path) -> None:
    runs = DEFAULT_RUNS_FILE
    checks = check_real(runs, env={})
    assert {c.run_id for c in checks} == {"lmo_network", "lmo_bop", "ycbv_network", "ycbv_bop", "tless_network"}
    assert all(not c.ready for c in checks)
    text = format_check_real(checks)
    assert "HIPOSE_BOP_DATASETS (a BOP datasets root) is not set" in text and "0 of 5 real runs ready" in text
    # A datasets root with LM-O, its BOP'23 file and a checkpoint: lmo_bop becomes ready.
    root = tmp_path / "datasets"
    (root / "lmo").mkdir(parents=True)
    (root / "lmo" / "test_targets_bop19.json").write_text("[]")
    bop23 = root / "detection_results" / DETECTION_SOURCES[("lmo", "bop23")].file_name
    bop23.parent.mkdir(parents=True)
    shutil.copy(REPO / "tests" / "fixtures" / "detections" / "bop23_default_sample_ycbv.json", bop23)
    import torch

    ckpt = tmp_path / "ckpt" / "obj_000005" / "model_final.pt"
    ckpt.parent.mkdir(parents=True)
    torch.save({"model_state_dict": {}, "meta": {"backbone_weights": {"choice": "file", "sha256": "ab" * 32},
                                                 "selection": "best_on_test_original"}}, ckpt)
    env = {"HIPOSE_BOP_DATASETS": str(root), "HIPOSE_BOP_CHECKPOINTS_LMO": str(ckpt.parent.parent)}
    by_id = {c.run_id: c for c in check_real(runs, env=env)}
    assert by_id["lmo_bop"].ready, by_id["lmo_bop"].missing
    assert by_id["lmo_bop"].detections_file == str(bop23)
    assert by_id["lmo_bop"].selection[str(ckpt)] == "best_on_test_original"
    assert "sha256:" + "ab" * 32 in by_id["lmo_bop"].backbone_weights[str(ckpt)]
    assert any("fcos_V57eSE" in m for m in by_id["lmo_network"].missing)
