"""Measured error statistics and the fitted simulator: the fit recovers a known error model from
predictions simulated with it, and is reproducible from its seed."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hipose_bop.geometry import random_rotations
from hipose_bop.solvers.error_stats import (
    BOUNDARY_EDGES_MM,
    CONF_BIN_EDGES,
    bit_accuracy_per_level,
    fit_per_object,
    fit_simulation_config,
    measure_error_statistics,
    scale_to_precision,
    simulate_like,
)
from hipose_bop.solvers.simulate import (
    SimulationConfig,
    input_precision,
    simulate_prediction,
    simulation_object_from_arrays,
)

HAZARD = (0.02,) * 4 + (0.05,) * 4 + (0.1,) * 4 + (0.25,) * 4
AFTER = (0.5,) * 8 + (0.4,) * 8
B = len(CONF_BIN_EDGES) - 1
CORRECT = tuple(tuple(float(b + 1) ** 2 for b in range(B)) for _ in range(16))  # confident
WRONG = tuple(tuple(float(B - b) for b in range(B)) for _ in range(16))  # unsure
FN = (0.4, 0.3, 0.2, 0.1, 0.05, 0.02)
FP = (0.3, 0.2, 0.1, 0.05, 0.02, 0.01)


def known_config(coherence_mm: float = 0.0) -> SimulationConfig:
    return SimulationConfig(
        name="known", mask_conf_ab=(3.0, 1.0), bit_hazard=HAZARD, after_flip_rate=AFTER, coherence_mm=coherence_mm,
        conf_bin_edges=CONF_BIN_EDGES, correct_conf_hist=CORRECT, wrong_conf_hist=WRONG,
        boundary_edges_mm=BOUNDARY_EDGES_MM, mask_fn_by_boundary=FN, mask_fp_by_boundary=FP,
    )


@pytest.fixture(scope="module")
def sim_obj(encoding):
    return simulation_object_from_arrays(*encoding)


@pytest.fixture(scope="module")
def scenes(encoding):
    """Eight instances: the camera-facing half of the model under a random pose, in front of a
    background plane 100-200 mm behind it."""
    rng = np.random.default_rng(3)
    vertices = encoding[0]
    out = []
    for R in random_rotations(8, rng):
        t = np.array([0.0, 0.0, 800.0])
        cam = vertices[rng.choice(vertices.shape[0], 3000, replace=False)] @ R.T + t
        cam = cam[cam[:, 2] < t[2]]
        background = rng.uniform([-150, -150, 900], [150, 150, 1000], size=(1200, 3))
        points = np.concatenate([cam, background])
        out.append((points, np.arange(points.shape[0]) < cam.shape[0], R, t))
    return out


def simulated(scenes, sim_obj, config, seed):
    return [simulate_prediction(p, o, R, t, sim_obj, config, [seed, i], obj_id=1, im_id=i).prediction
            for i, (p, o, R, t) in enumerate(scenes)]


def normalised(rows):
    a = np.asarray(rows, dtype=np.float64)
    return a / a.sum(axis=1, keepdims=True)


def test_fit_recovers_known_error_model(scenes, sim_obj):
    predictions = simulated(scenes, sim_obj, known_config(), seed=0)
    stats = measure_error_statistics(predictions, {1: sim_obj})
    fit = fit_simulation_config(stats)
    at_risk = np.cumprod(np.concatenate([[1.0], 1 - np.asarray(HAZARD)[:-1]])) * stats.n_object_points
    h = np.asarray(HAZARD)
    assert np.all(np.abs(np.asarray(fit.bit_hazard) - h) <= 4 * np.sqrt(h * (1 - h) / at_risk) + 0.005)
    np.testing.assert_allclose(fit.after_flip_rate[1:], AFTER[1:], atol=0.06)
    assert np.abs(normalised(fit.correct_conf_hist) - normalised(CORRECT)).sum(axis=1).max() < 0.06
    assert np.abs(normalised(fit.wrong_conf_hist)[8:] - normalised(WRONG)[8:]).sum(axis=1).max() < 0.2
    counts_obj, counts_bg = np.asarray(stats.mask_object_counts), np.asarray(stats.mask_background_counts)
    cases = ((fit.mask_fn_by_boundary, FN, counts_obj), (fit.mask_fp_by_boundary, FP, counts_bg))
    for measured, truth, counts in cases:
        ok = counts >= 300
        assert ok.sum() >= 3
        np.testing.assert_allclose(np.asarray(measured)[ok], np.asarray(truth)[ok], atol=0.06)
    np.testing.assert_allclose(fit.mask_conf_ab, (3.0, 1.0), rtol=0.15)
    assert fit.coherence_mm < 3.0  # independent draws: no spatial coherence
    # Marginal bit accuracy agrees with the helper used for held-out accuracy.
    np.testing.assert_allclose(bit_accuracy_per_level(predictions, {1: sim_obj}), stats.bit_accuracy)


def test_fit_recovers_coherence_length(scenes, sim_obj):
    truth = 20.0
    config = replace(known_config(truth), bit_hazard=(0.3,) + (0.05,) * 15)
    lengths = []
    for seed in range(3):
        stats = measure_error_statistics(simulated(scenes, sim_obj, config, seed), {1: sim_obj})
        assert stats.coherence_level == 0 and stats.neighbour_wrong_fraction > 0.8
        lengths.append(fit_simulation_config(stats).coherence_mm)
    assert abs(np.mean(lengths) - truth) < 0.3 * truth, lengths


def test_fit_recovers_coherent_subcodes_and_instance_mask_recall(scenes, sim_obj):
    base = replace(known_config(20.0), bit_hazard=(0.3,) + (0.05,) * 15)
    independent = measure_error_statistics(simulated(scenes, sim_obj, base, 0), {1: sim_obj})
    assert abs(independent.after_neighbour_agreement - 0.5) < 0.05
    assert not fit_simulation_config(independent).after_coherent
    coherent = measure_error_statistics(simulated(scenes, sim_obj, replace(base, after_coherent=True), 0),
                                        {1: sim_obj})
    assert coherent.after_neighbour_agreement > 0.8 and fit_simulation_config(coherent).after_coherent
    spread = replace(base, instance_mask_recall_ab=(2.0, 2.0))  # mean 0.5, sd 0.22
    predictions = [p for seed in range(4) for p in simulated(scenes, sim_obj, spread, seed)]
    stats = measure_error_statistics(predictions, {1: sim_obj})
    recalls = np.asarray(stats.instance_mask_recall)
    assert recalls.size == 32 and abs(recalls.mean() - 0.5) < 0.1 and 0.15 < recalls.std() < 0.3
    a, b = fit_simulation_config(stats).instance_mask_recall_ab
    assert abs(a / (a + b) - recalls.mean()) < 1e-6


def test_fit_is_reproducible_from_its_seed(scenes, sim_obj):
    def fit(seed):
        return fit_simulation_config(measure_error_statistics(simulated(scenes, sim_obj, known_config(15.0), seed),
                                                              {1: sim_obj}))

    a, b, c = fit(7), fit(7), fit(8)
    assert a == b and a != c
    assert SimulationConfig.from_dict(a.to_dict()) == a
    base = simulated(scenes, sim_obj, known_config(), seed=0)
    x, y = simulate_like(base, {1: sim_obj}, a, seed=1), simulate_like(base, {1: sim_obj}, a, seed=1)
    assert all(np.array_equal(p.code_prob, q.code_prob) and np.array_equal(p.mask_prob, q.mask_prob)
               for p, q in zip(x, y))
    np.testing.assert_array_equal(x[0].xyz_m, base[0].xyz_m)  # same points as the records it imitates


def test_scale_to_precision_and_json_preset(tmp_path, scenes, sim_obj):
    base = simulated(scenes[:3], sim_obj, known_config(), seed=0)
    objects = {1: sim_obj}
    config = known_config()
    unscaled = np.mean([input_precision(p, sim_obj.code_points_mm) for p in simulate_like(base, objects, config)])
    target = unscaled - 0.1
    scaled, achieved = scale_to_precision(base, objects, config, target, iterations=10)
    assert scaled.error_scale > 1.0 and abs(achieved - target) < 0.02
    with pytest.raises(ValueError, match="outside"):
        scale_to_precision(base, objects, config, 1.5, iterations=2)
    path = tmp_path / "fitted.json"
    import json

    path.write_text(json.dumps({"config": scaled.to_dict()}))
    assert SimulationConfig.preset(str(path)) == scaled
    path.write_text("{}")
    assert SimulationConfig.preset(str(path)) == SimulationConfig()
    path.write_text('{"config": {"bogus": 1}}')
    with pytest.raises(ValueError, match="fitted.json: not a simulation config"):
        SimulationConfig.preset(str(path))


def test_bad_measured_fields_are_refused():
    with pytest.raises(ValueError, match="both bit_hazard and after_flip_rate"):
        SimulationConfig(bit_hazard=HAZARD)
    with pytest.raises(ValueError, match="bit_hazard must be 16 rates"):
        SimulationConfig(bit_hazard=(0.1,) * 3, after_flip_rate=AFTER)
    with pytest.raises(ValueError, match="together"):
        SimulationConfig(conf_bin_edges=CONF_BIN_EDGES)
    with pytest.raises(ValueError, match="mask_fn_by_boundary must be 6 rates"):
        SimulationConfig(boundary_edges_mm=BOUNDARY_EDGES_MM, mask_fn_by_boundary=(0.1,), mask_fp_by_boundary=FP)


def test_fitted_preset_from_assets(tmp_path, monkeypatch):
    import json

    from hipose_bop.solvers import simulate

    path = tmp_path / "sim_demo_network.json"
    path.write_text(json.dumps({"config": known_config(12.0).to_dict()}))
    monkeypatch.setattr(simulate, "_fitted_preset_files", lambda: {"demo_network": path})
    assert SimulationConfig.preset("demo_network") == known_config(12.0)
    assert SimulationConfig.preset("paper_lmo").name == "paper_lmo"  # shipped parametric presets come first
    with pytest.raises(ValueError, match="demo_network"):
        SimulationConfig.preset("nope")
    # What a table says of its error model: the file's own account, else the file's name.
    assert simulate.preset_provenance("demo_network") == "error model read from sim_demo_network.json"
    path.write_text(json.dumps({"config": known_config(12.0).to_dict(), "how_fitted": "fitted to X"}))
    assert simulate.preset_provenance("demo_network") == "fitted to X"
    assert SimulationConfig.preset("demo_network") == known_config(12.0)
    assert "calibrated on the real LM-O can frame" in simulate.preset_provenance("paper_lmo")


def test_shipped_fitted_presets_load() -> None:
    """The presets fitted to the shipped demo network (benchmarks/bench_demo_network.py --write-presets)."""
    from hipose_bop.solvers import simulate

    for name in ("demo_network", "paper_lmo_fitted"):
        assert SimulationConfig.preset(name).name == name
        assert "fitted" in simulate.preset_provenance(name) or "bisected" in simulate.preset_provenance(name)


def test_fit_per_object_and_per_object_simulation(scenes, sim_obj):
    easy = replace(known_config(), bit_hazard=(0.01,) * 16)
    hard = replace(known_config(), bit_hazard=(0.3,) * 16)
    records = [replace(p, obj_id=1) for p in simulated(scenes, sim_obj, easy, 0)]
    records += [replace(p, obj_id=2) for p in simulated(scenes, sim_obj, hard, 0)]
    records += [replace(p, obj_id=3) for p in simulated(scenes[:2], sim_obj, hard, 0)]
    objects = {1: sim_obj, 2: sim_obj, 3: sim_obj}
    fits = fit_per_object(records, objects, min_instances=5)
    assert abs(fits[1].bit_hazard[0] - 0.01) < 0.01 and abs(fits[2].bit_hazard[0] - 0.3) < 0.03
    assert fits[3].name == "demo_network" and 0.1 < fits[3].bit_hazard[0] < 0.25  # too few: pooled fit
    sims = simulate_like(records[:8] + records[8:16], objects, fits, seed=0)
    acc = [bit_accuracy_per_level(sims[:8], objects)[0], bit_accuracy_per_level(sims[8:], objects)[0]]
    assert acc[0] > 0.97 and 0.6 < acc[1] < 0.8


def test_fit_recovers_per_instance_bit_bias(scenes, sim_obj):
    flat = replace(known_config(), bit_hazard=(0.15,) * 16)
    biased = replace(flat, bit_bias=(0.5,) * 16)
    fit_flat = fit_simulation_config(measure_error_statistics(simulated(scenes, sim_obj, flat, 0), {1: sim_obj}))
    fit_biased = fit_simulation_config(measure_error_statistics(simulated(scenes, sim_obj, biased, 0), {1: sim_obj}))
    assert max(fit_flat.bit_bias[:6]) < 0.15
    np.testing.assert_allclose(fit_biased.bit_bias[:6], 0.5, atol=0.15)
    np.testing.assert_allclose(fit_biased.bit_hazard[:6], 0.15, atol=0.03)  # the bias leaves the mean hazard
