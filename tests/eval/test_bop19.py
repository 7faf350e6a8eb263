"""BOP19 evaluation on the real LM-O frame (scene 2, image 3, target: obj 5) with the real renderer."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from hipose_bop.eval import Bop19Config, evaluate_bop19, score_error_tables, write_scores
from hipose_bop.geometry import axis_angle_to_matrix
from hipose_bop.metrics import PointModel, get_symmetry_transformations, mspd, mssd
from hipose_bop.results import PoseEstimate, load_bop19_csv, save_bop19_csv_atomic

DIAMETER = 201.403586


@pytest.fixture(scope="module")
def frame_rows(test_data_dir: Path) -> list[PoseEstimate]:
    return [e for e in load_bop19_csv(test_data_dir / "lmo_test_gt_bop19.csv") if (e.scene_id, e.im_id) == (2, 3)]


def _csv(tmp: Path, name: str, rows: list[PoseEstimate]) -> Path:
    return save_bop19_csv_atomic(tmp / name, rows)


def _perturbed(gt: PoseEstimate, angle_deg: float, shift_mm: tuple[float, float, float]) -> PoseEstimate:
    R = axis_angle_to_matrix(np.array([0.0, 0.0, np.deg2rad(angle_deg)])) @ gt.R
    return PoseEstimate(gt.scene_id, gt.im_id, gt.obj_id, 0.8, R, gt.t_mm + np.array(shift_mm), gt.time_s)


def test_gt_pose_scores_one(tmp_path: Path, frame_rows: list[PoseEstimate], lmo_frame_root: Path) -> None:
    # All 8 GT rows of the image go in; only the obj-5 target is evaluated.
    path = _csv(tmp_path, "gt_lmo-test.csv", frame_rows)
    scores = evaluate_bop19(path, lmo_frame_root, n_workers=1, progress=False, cache_dir=tmp_path / "cache")
    assert scores.bop_json() == {
        "bop19_average_recall": 1.0, "bop19_average_recall_mspd": 1.0, "bop19_average_recall_mssd": 1.0,
        "bop19_average_recall_vsd": 1.0, "bop19_average_time_per_image": 1.0,
    }
    err = scores.tables.errors
    assert len(err) == 1 and err["obj_id"].tolist() == [5] and err["gt_id"].tolist() == [1]
    assert float(err["mssd_mm"].iloc[0]) == 0.0 and float(err["mspd_px"].iloc[0]) == 0.0
    assert err[[f"vsd_{k}" for k in range(10)]].to_numpy().max() == 0.0
    assert scores.per_object[5]["ar"] == 1.0 and scores.per_object[5]["targets"] == 1
    assert scores.per_object[1]["targets"] == 0 and scores.per_scene[2]["ar"] == 1.0
    out = write_scores(scores, tmp_path / "out")
    data = json.loads(out.read_text())
    assert sorted(data) == ["bop19_average_recall", "bop19_average_recall_mspd", "bop19_average_recall_mssd",
                            "bop19_average_recall_vsd", "bop19_average_time_per_image"]
    assert (tmp_path / "out" / "errors_bop19.parquet").is_file()
    details = json.loads((tmp_path / "out" / "scores_bop19_details.json").read_text())
    assert len(details["recalls"]["vsd"]) == 100 and len(details["recalls"]["mssd"]) == 10

    # Cached: re-scoring with other thresholds needs no renderer at all.
    def no_renderer(width: int, height: int) -> None:
        raise AssertionError("the cache should have been used")

    strict = Bop19Config(mssd_ths=(0.0,), mspd_ths=(0.0,), vsd_ths=(0.0,))
    again = evaluate_bop19(path, lmo_frame_root, n_workers=1, progress=False, cache_dir=tmp_path / "cache",
                           renderer_factory=no_renderer, config=strict)
    assert again.ar == 0.0  # errors of exactly 0 are not < 0 (strict)


def test_perturbed_pose_scores_less(tmp_path: Path, frame_rows: list[PoseEstimate], lmo_frame_root: Path,
                                    test_data_dir: Path) -> None:
    gt = next(e for e in frame_rows if e.obj_id == 5)
    est = _perturbed(gt, 8.0, (12.0, -6.0, 25.0))
    path = _csv(tmp_path, "pert_lmo-test.csv", [est])
    scores = evaluate_bop19(path, lmo_frame_root, n_workers=1, progress=False)
    assert 0.0 < scores.ar < 1.0
    # Cross-check MSSD / MSPD recalls with the errors computed directly.
    import trimesh

    mesh = trimesh.load(lmo_frame_root / "lmo/models_eval/obj_000005.ply", process=False)
    pts = PointModel.from_points(np.asarray(mesh.vertices, dtype=np.float64))
    syms = get_symmetry_transformations({})
    K = np.array([572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0]).reshape(3, 3)
    e_mssd = mssd(est.R, est.t_mm, gt.R, gt.t_mm, pts, syms) / DIAMETER
    e_mspd = mspd(est.R, est.t_mm, gt.R, gt.t_mm, K, pts, syms)
    ths = np.arange(0.05, 0.51, 0.05)
    assert scores.ar_mssd == pytest.approx(np.mean(e_mssd < ths))
    assert scores.ar_mspd == pytest.approx(np.mean(e_mspd < np.arange(5, 51, 5)))
    assert 0.0 < scores.ar_vsd < 1.0
    vsd = scores.tables.errors[[f"vsd_{k}" for k in range(10)]].to_numpy()[0]
    assert np.all(np.diff(vsd) <= 0)  # a larger tau never increases the error
    # Far away estimate: the sphere shortcut gives VSD 1, MSSD inf.
    far = _perturbed(gt, 0.0, (400.0, 0.0, 0.0))
    scores_far = evaluate_bop19(_csv(tmp_path, "far_lmo-test.csv", [far]), lmo_frame_root, n_workers=1,
                                progress=False)
    assert scores_far.ar == 0.0
    assert np.isinf(scores_far.tables.errors["mssd_mm"].iloc[0])
    assert scores_far.tables.errors["vsd_0"].iloc[0] == 1.0


def test_top_inst_count_by_score_and_ties(tmp_path: Path, frame_rows: list[PoseEstimate],
                                          lmo_frame_root: Path) -> None:
    gt = next(e for e in frame_rows if e.obj_id == 5)
    bad = _perturbed(gt, 0.0, (150.0, 0.0, 0.0))
    good = PoseEstimate(2, 3, 5, 0.9, gt.R, gt.t_mm, 1.0)
    bad.score, bad.time_s = 0.5, 1.0
    s = evaluate_bop19(_csv(tmp_path, "a_lmo-test.csv", [bad, good]), lmo_frame_root, n_workers=1, progress=False)
    assert s.ar == 1.0 and s.tables.errors["est_id"].tolist() == [1]  # est_id = file order in the group
    bad.score = good.score = 0.7  # tie: the first in file order is kept (stable sort)
    s = evaluate_bop19(_csv(tmp_path, "b_lmo-test.csv", [bad, good]), lmo_frame_root, n_workers=1, progress=False)
    assert s.ar < 1.0 and s.tables.errors["est_id"].tolist() == [0]
    s = evaluate_bop19(_csv(tmp_path, "c_lmo-test.csv", [good, bad]), lmo_frame_root, n_workers=1, progress=False)
    assert s.ar == 1.0


def test_missing_estimate_and_bad_inputs(tmp_path: Path, frame_rows: list[PoseEstimate], lmo_frame_root: Path) -> None:
    others = [e for e in frame_rows if e.obj_id != 5]
    s = evaluate_bop19(_csv(tmp_path, "o_lmo-test.csv", others), lmo_frame_root, n_workers=1, progress=False)
    assert s.ar == 0.0 and len(s.tables.errors) == 0 and int(s.tables.gts["valid"].sum()) == 1
    with pytest.raises(ValueError, match="METHOD_DATASET-SPLIT"):
        evaluate_bop19(_csv(tmp_path, "noname.csv", others), lmo_frame_root, n_workers=1, progress=False)
    s = evaluate_bop19(tmp_path / "noname.csv", lmo_frame_root, dataset="lmo", n_workers=1, progress=False)
    assert s.ar == 0.0


def test_gt_validity_by_visibility(tmp_path: Path, frame_rows: list[PoseEstimate], lmo_frame_root: Path) -> None:
    """Two can instances, inst_count 1: only the more visible GT is a target (scene_gt_info given)."""
    root = tmp_path / "root"
    shutil.copytree(lmo_frame_root, root)
    scene = root / "lmo/test/000002"
    gt_json = json.loads((scene / "scene_gt.json").read_text())
    can = next(g for g in gt_json["3"] if g["obj_id"] == 5)
    second = dict(can, cam_t_m2c=[can["cam_t_m2c"][0] - 150.0, can["cam_t_m2c"][1], can["cam_t_m2c"][2] + 400.0])
    gt_json["3"].append(second)  # gt_id 8
    (scene / "scene_gt.json").write_text(json.dumps(gt_json))
    info = [{"bbox_obj": [0, 0, 1, 1], "bbox_visib": [0, 0, 1, 1], "px_count_all": 10, "px_count_valid": 10,
             "px_count_visib": 5, "visib_fract": 0.5} for _ in range(9)]
    info[8]["visib_fract"] = 0.9  # the added instance is the more visible one -> the only valid GT
    (scene / "scene_gt_info.json").write_text(json.dumps({"3": info}))
    gt = next(e for e in frame_rows if e.obj_id == 5)
    path = _csv(tmp_path, "v_lmo-test.csv", [gt])
    s = evaluate_bop19(path, root, n_workers=1, progress=False)
    assert s.tables.gts["valid"].tolist() == [False] * 8 + [True]
    assert s.ar == 0.0  # the estimate only matches the invalid GT
    assert sorted(s.tables.errors["gt_id"].tolist()) == [1, 8]  # compared with every GT of the object
    info[8]["visib_fract"] = 0.4
    (scene / "scene_gt_info.json").write_text(json.dumps({"3": info}))
    s = evaluate_bop19(_csv(tmp_path, "w_lmo-test.csv", [gt]), root, n_workers=1, progress=False)
    assert s.tables.gts["valid"].tolist()[1] and s.ar == 1.0
    # Without scene_gt_info the visibility is computed from the renders and the real depth: the
    # original can (gt 1) matches the sensor depth, the copy 400 mm behind the scene is hidden.
    (scene / "scene_gt_info.json").unlink()
    s = evaluate_bop19(_csv(tmp_path, "x_lmo-test.csv", [gt]), root, n_workers=1, progress=False)
    valid = s.tables.gts["valid"].tolist()
    visib = s.tables.gts["visib_fract"].to_numpy()
    assert visib[1] > visib[8] and valid[1] and not valid[8] and s.ar == 1.0


def test_rescore_errors_table_other_thresholds(tmp_path: Path, frame_rows: list[PoseEstimate],
                                                lmo_frame_root: Path) -> None:
    gt = next(e for e in frame_rows if e.obj_id == 5)
    s = evaluate_bop19(_csv(tmp_path, "r_lmo-test.csv", [_perturbed(gt, 3.0, (4.0, 0.0, 0.0))]), lmo_frame_root,
                       n_workers=1, progress=False)
    loose = score_error_tables(s.tables, Bop19Config(mssd_ths=(10.0,), mspd_ths=(1000.0,), vsd_ths=(1.01,)))
    assert loose.ar == 1.0


@pytest.mark.slow
def test_demo_dataset_multi_instance_gt_scores_one(tmp_path: Path) -> None:
    """A generated demo dataset (several instances per object, symmetric objects): GT as results
    scores 1, a perturbed copy less, identically in-process and with 2 worker processes."""
    from hipose_bop.data import BopDataset
    from hipose_bop.synth import DemoConfig, generate_demo_dataset

    generate_demo_dataset(tmp_path, DemoConfig.preset("tiny", instances_per_object=(1, 2),
                                                      test_images_per_scene=3), progress=False)
    ds = BopDataset(tmp_path, "demo")
    rng = np.random.default_rng(0)
    gt_rows, pert_rows = [], []
    for s in ds.scene_ids("test"):
        for i in ds.image_ids("test", s):
            for g, info in zip(ds.gt("test", s, i), ds.gt_info("test", s, i)):
                if info.visib_fract >= 0.1:
                    gt_rows.append(PoseEstimate(s, i, g.obj_id, 1.0, g.R, g.t_mm, 1.0))
                    pert_rows.append(PoseEstimate(s, i, g.obj_id, float(rng.random()), g.R,
                                                  g.t_mm + rng.normal(size=3) * 8, 1.0))
    assert any(t.inst_count > 1 for t in ds.targets_bop19())
    s_gt = evaluate_bop19(_csv(tmp_path, "gt_demo-test.csv", gt_rows[::-1]), tmp_path, n_workers=1, progress=False)
    assert s_gt.ar == 1.0
    path = _csv(tmp_path, "pert_demo-test.csv", pert_rows)
    one = evaluate_bop19(path, tmp_path, n_workers=1, progress=False)
    two = evaluate_bop19(path, tmp_path, n_workers=2, progress=False)
    assert 0.0 < one.ar < 1.0 and one.bop_json() == two.bop_json()


def test_torch_device_path_gives_the_same_errors(tmp_path: Path, frame_rows: list[PoseEstimate],
                                                 lmo_frame_root: Path) -> None:
    gt = next(e for e in frame_rows if e.obj_id == 5)
    path = _csv(tmp_path, "d_lmo-test.csv", [_perturbed(gt, 4.0, (5.0, 2.0, -3.0))])
    ref = evaluate_bop19(path, lmo_frame_root, n_workers=1, progress=False)
    dev = evaluate_bop19(path, lmo_frame_root, n_workers=1, progress=False, device="cpu")
    for col in ("mssd_mm", "mspd_px"):
        assert dev.tables.errors[col].iloc[0] == pytest.approx(ref.tables.errors[col].iloc[0], rel=1e-12)
    assert dev.bop_json() == ref.bop_json()


def test_cpu_and_gl_vsd_renderers_agree(tmp_path: Path, frame_rows: list[PoseEstimate], lmo_frame_root: Path) -> None:
    gt = next(e for e in frame_rows if e.obj_id == 5)
    ests = [_perturbed(gt, a, s) for a, s in ((0.0, (0.0, 0.0, 0.0)), (4.0, (5.0, 2.0, -3.0)), (15.0, (20.0, 0, 9.0)))]
    cols = [f"vsd_{k}" for k in range(10)]
    for k, est in enumerate(ests):
        path = _csv(tmp_path, f"r{k}_lmo-test.csv", [est])
        cpu = evaluate_bop19(path, lmo_frame_root, n_workers=1, progress=False)
        gl = evaluate_bop19(path, lmo_frame_root, n_workers=1, progress=False, config=Bop19Config(vsd_renderer="gl"))
        # Same BOP pixel conventions; at most a couple of edge pixels differ on ~4k-pixel silhouettes.
        np.testing.assert_allclose(cpu.tables.errors[cols].to_numpy(), gl.tables.errors[cols].to_numpy(), atol=2e-3)
        assert cpu.ar_vsd == gl.ar_vsd
    with pytest.raises(ValueError, match="vsd_renderer"):
        Bop19Config(vsd_renderer="vispy")
