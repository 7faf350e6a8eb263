"""``measure_error_statistics`` against a frozen fixture: every field of ``ErrorStatistics``, bit for bit.

The fixture ``tests/fixtures/solvers/error_statistics_seeded.json`` was written by this module's
``__main__`` (see its PROVENANCE.md) from the seeded inputs below, before the function was split
into accumulators (issue #20), so the split is checked against the code it replaced. Floats are
compared through ``json.dumps`` (shortest round-trip repr), which tells any two float64 apart.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hipose_bop.geometry import random_rotations
from hipose_bop.solvers.error_stats import BOUNDARY_EDGES_MM, CONF_BIN_EDGES, measure_error_statistics
from hipose_bop.solvers.simulate import (
    SimulationConfig,
    SimulationObject,
    simulate_prediction,
    simulation_object_from_arrays,
)

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "solvers" / "error_statistics_seeded.json"


def _measured_config() -> SimulationConfig:
    """Every part of the measured error model on: coherent first errors and sub-codes, bit bias,
    confidence histograms, boundary mask rates and a per-instance mask recall."""
    b = len(CONF_BIN_EDGES) - 1
    return SimulationConfig(
        name="measured", n_points=700, mask_conf_ab=(3.0, 1.0),
        bit_hazard=(0.3,) + (0.05,) * 7 + (0.15,) * 8, after_flip_rate=(0.5,) * 8 + (0.4,) * 8,
        coherence_mm=15.0, after_coherent=True, bit_bias=(0.4,) * 16, conf_bin_edges=CONF_BIN_EDGES,
        correct_conf_hist=tuple(tuple(float(k + 1) ** 2 for k in range(b)) for _ in range(16)),
        wrong_conf_hist=tuple(tuple(float(b - k) for k in range(b)) for _ in range(16)),
        boundary_edges_mm=BOUNDARY_EDGES_MM, mask_fn_by_boundary=(0.4, 0.3, 0.2, 0.1, 0.05, 0.02),
        mask_fp_by_boundary=(0.3, 0.2, 0.1, 0.05, 0.02, 0.01), instance_mask_recall_ab=(2.0, 2.0),
    )


def _configs() -> dict[str, SimulationConfig]:
    # "clean_small": no wrong bit (coherence rate 0: the NaN branch) and instances under 20 object points.
    return {
        "measured": _measured_config(),
        "paper_lmo": replace(SimulationConfig.preset("paper_lmo"), n_points=700),
        "clean_small": replace(SimulationConfig.preset("clean"), n_points=30),
    }


def seeded_cases(encoding) -> tuple[dict[str, list], SimulationObject]:
    """Per config, eight simulated records of the synthetic encoding (seeded scenes, seed [case, i])."""
    sim_obj = simulation_object_from_arrays(*encoding)
    rng = np.random.default_rng(20)
    scenes = []
    for R in random_rotations(8, rng):
        t = np.array([0.0, 0.0, 800.0]) + rng.normal(scale=20.0, size=3)
        cam = encoding[0][rng.choice(encoding[0].shape[0], 2000, replace=False)] @ R.T + t
        cam = cam[cam[:, 2] < t[2]]
        background = rng.uniform([-150, -150, 900], [150, 150, 1000], size=(600, 3))
        points = np.concatenate([cam, background])
        scenes.append((points, np.arange(points.shape[0]) < cam.shape[0], R, t))
    return {
        name: [simulate_prediction(p, o, R, t, sim_obj, config, [case, i], obj_id=1, im_id=i).prediction
               for i, (p, o, R, t) in enumerate(scenes)]
        for case, (name, config) in enumerate(_configs().items())
    }, sim_obj


def measured(encoding) -> dict[str, dict]:
    cases, sim_obj = seeded_cases(encoding)
    objects: dict[int, SimulationObject] = {1: sim_obj}
    return {name: measure_error_statistics(records, objects).to_dict() for name, records in cases.items()}


@pytest.mark.parametrize("name", sorted(_configs()))
def test_error_statistics_match_the_frozen_fixture(name, encoding):
    frozen = json.loads(FIXTURE.read_text())["cases"]
    got = measured(encoding)
    assert sorted(got) == sorted(frozen)
    # Field by field, so a failure names the statistic.
    for key, value in frozen[name].items():
        assert json.dumps(got[name][key]) == json.dumps(value), key
    assert sorted(got[name]) == sorted(frozen[name])


if __name__ == "__main__":  # regenerate: .venv/bin/python tests/solvers/test_error_stats_fixture.py
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from solvers_synthetic import synthetic_encoding

    payload = {"how_made": "tests/solvers/test_error_stats_fixture.py __main__ (see PROVENANCE.md)",
               "cases": measured(synthetic_encoding(seed=0))}
    FIXTURE.write_text(json.dumps(payload, indent=1) + "\n")
    print(f"wrote {FIXTURE}")
