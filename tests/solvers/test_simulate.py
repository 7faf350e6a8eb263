"""Correspondence simulator: error model, seeds, presets, and the paper_lmo calibration on the
real LM-O can frame."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hipose_bop.geometry import random_rotations, rotation_angle_deg
from hipose_bop.solvers import SolverObject, solve
from hipose_bop.solvers.simulate import (
    SIMULATION_PRESETS,
    SimulationConfig,
    depth_to_box_points,
    input_precision,
    points_to_object_mask,
    simulate_prediction,
    simulation_object_from_arrays,
)


@pytest.fixture(scope="module")
def sim_obj(encoding):
    return simulation_object_from_arrays(*encoding)


@pytest.fixture(scope="module")
def scene(encoding):
    """Visible-ish model points under a pose, plus 500 background points."""
    rng = np.random.default_rng(0)
    vertices = encoding[0]
    R = random_rotations(1, rng)[0]
    t = np.array([20.0, -10.0, 800.0])
    cam = vertices[rng.choice(vertices.shape[0], 3000, replace=False)] @ R.T + t
    cam = cam[cam[:, 2] < t[2]]  # the half facing the camera
    background = rng.uniform([-100, -100, 900], [100, 100, 1000], size=(500, 3))
    points = np.concatenate([cam, background])
    is_object = np.arange(points.shape[0]) < cam.shape[0]
    return points, is_object, R, t


def test_clean_preset_is_exact(scene, sim_obj, tables):
    points, is_object, R, t = scene
    sim = simulate_prediction(points, is_object, R, t, sim_obj, SimulationConfig.preset("clean"), seed=1)
    p = sim.prediction
    assert p.xyz_m.dtype == np.float32 and p.code_prob.shape == (points.shape[0], 16)
    fg = p.mask_prob > 0.5
    np.testing.assert_array_equal(fg, is_object)
    codes = (p.code_prob[fg] > 0.5).astype(np.int64) @ (1 << np.arange(15, -1, -1))
    np.testing.assert_array_equal(codes, sim.gt_codes[is_object])
    assert input_precision(p, sim_obj.code_points_mm) > 0.97
    result = solve("A0", p, SolverObject(1, tables))
    assert rotation_angle_deg(result.R, R) < 0.5 and np.linalg.norm(result.t_mm - t) < 1.0


def test_seeded_and_reproducible(scene, sim_obj):
    points, is_object, R, t = scene
    cfg = SimulationConfig.preset("heavy")
    a = simulate_prediction(points, is_object, R, t, sim_obj, cfg, seed=3).prediction
    b = simulate_prediction(points, is_object, R, t, sim_obj, cfg, seed=3).prediction
    c = simulate_prediction(points, is_object, R, t, sim_obj, cfg, seed=4).prediction
    assert np.array_equal(a.code_prob, b.code_prob) and np.array_equal(a.xyz_m, b.xyz_m)
    assert not np.array_equal(a.code_prob, c.code_prob)


def test_error_model_statistics(scene, sim_obj):
    points, is_object, R, t = scene
    cfg = SimulationConfig(flip_max=0.4, flip_mid=10, mask_fp_rate=0.5, mask_fn_rate=0.2, n_points=10_000)
    probs = cfg.flip_probability()
    assert np.all(np.diff(probs) > 0) and probs[-1] < 0.4
    sim = simulate_prediction(points, is_object, R, t, sim_obj, cfg, seed=5)
    p = sim.prediction
    fg = p.mask_prob > 0.5
    assert abs(fg[~is_object].mean() - 0.5) < 0.1  # false positives
    assert abs(1.0 - fg[is_object].mean() - 0.2) < 0.05  # false negatives
    on = is_object
    flipped = (p.code_prob[on] > 0.5) != ((sim.gt_codes[on][:, None] >> np.arange(15, -1, -1)) & 1).astype(bool)
    np.testing.assert_allclose(flipped.mean(axis=0), probs, atol=0.06)
    conf = np.maximum(p.code_prob[on], 1 - p.code_prob[on])
    assert conf[flipped].mean() < conf[~flipped].mean()  # flipped bits are less confident


def test_depth_noise_and_dropout(scene, sim_obj):
    points, is_object, R, t = scene
    cfg = SimulationConfig(depth_noise_mm=3.0, dropout_rate=0.5, n_points=100_000)
    p = simulate_prediction(points, is_object, R, t, sim_obj, cfg, seed=6).prediction
    assert abs(p.xyz_m.shape[0] / points.shape[0] - 0.5) < 0.05


def test_old_spellings_warn_and_agree():
    from hipose_bop.solvers import simulate

    assert SimulationConfig.preset_names()[:4] == sorted(SIMULATION_PRESETS)
    assert {"demo_network", "paper_lmo_fitted"} <= set(SimulationConfig.preset_names())  # shipped fitted files
    with pytest.warns(DeprecationWarning, match=r"simulate\.get_preset\(\) is deprecated.*SimulationConfig\.preset"):
        assert simulate.get_preset("heavy") == SimulationConfig.preset("heavy")
    heavy = SimulationConfig.preset("heavy")
    with pytest.warns(DeprecationWarning, match="SimulationConfig.to_dict"):
        assert simulate.config_to_dict(heavy) == heavy.to_dict()
    with pytest.warns(DeprecationWarning, match="SimulationConfig.from_dict"):
        assert simulate.config_from_dict(heavy.to_dict()) == heavy


def test_presets_and_bad_input(scene, sim_obj):
    assert set(SIMULATION_PRESETS) >= {"clean", "mild", "paper_lmo", "heavy"}
    with pytest.raises(ValueError, match="unknown simulation preset"):
        SimulationConfig.preset("nope")
    with pytest.raises(ValueError, match="flip_max"):
        SimulationConfig(flip_max=1.5)
    points, is_object, R, t = scene
    with pytest.raises(ValueError, match="is_object"):
        simulate_prediction(points, is_object[:-1], R, t, sim_obj, SimulationConfig.preset("clean"), seed=0)
    with pytest.raises(ValueError, match="vertex_codes"):
        simulation_object_from_arrays(np.zeros((5, 3)), np.zeros(4), np.zeros((65536, 3)))


def test_paper_lmo_calibration_on_real_frame(lmo_frame_root, can_encoding):
    """paper_lmo reproduces the paper's first-iteration precision (66.1 %) on the real can frame."""
    from hipose_bop.data import BopDataset

    ds = BopDataset(lmo_frame_root, "lmo")
    enc = can_encoding
    obj = simulation_object_from_arrays(enc.vertices_mm, enc.vertex_codes, enc.code_points_mm)
    gt = ds.gt("test", 2, 3)[1]
    assert gt.obj_id == 5
    camera = ds.camera("test", 2, 3)
    box = [375.75, 226.625, 60.0, 89.875]  # the YOLOX detection of key 2/3, obj 5
    points, _ = depth_to_box_points(ds.depth_mm("test", 2, 3), camera.K, box)
    on_object = points_to_object_mask(points, gt.R, gt.t_mm, obj)
    assert 0.7 < on_object.mean() < 0.95
    precisions = []
    for seed in range(8):
        sim = simulate_prediction(points, on_object, gt.R, gt.t_mm, obj, SimulationConfig.preset("paper_lmo"), seed)
        precisions.append(input_precision(sim.prediction, obj.code_points_mm))
    assert np.mean(precisions) == pytest.approx(0.661, abs=0.015)
    no_errors = replace(SimulationConfig.preset("paper_lmo"), error_scale=0.0)
    clean = simulate_prediction(points, on_object, gt.R, gt.t_mm, obj, no_errors, 0)
    assert input_precision(clean.prediction, obj.code_points_mm) > 0.9  # the real depth alone is good


def test_pruning_beats_plain_kabsch_on_simulated_outliers(scene, sim_obj, tables):
    points, is_object, R, t = scene
    errors = {"hipose": [], "A0": []}
    for seed in range(4):
        p = simulate_prediction(points, is_object, R, t, sim_obj, SimulationConfig.preset("heavy"), seed).prediction
        for name in errors:
            result = solve(name, p, SolverObject(1, tables))
            assert result.success
            errors[name].append(np.linalg.norm(result.t_mm - t) + rotation_angle_deg(result.R, R))
    assert np.median(errors["hipose"]) < 0.5 * np.median(errors["A0"])
