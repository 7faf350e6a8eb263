"""The shared part of the demo-network benchmark and scripts/ship_demo_network.py: the fitted presets it
writes are read back by the simulator's preset loader, and the card's held-out metrics name what made them."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace

from hipose_bop.pipeline.network_benchmark import (
    BenchmarkSettings,
    NetworkMeasurement,
    held_out_metrics,
    write_fitted_presets,
)
from hipose_bop.solvers.simulate import SimulationConfig


def _measurement() -> NetworkMeasurement:
    settings = BenchmarkSettings(datasets_root=Path("DATASETS"), run_dir=Path("run"),
                                 checkpoint=Path("demo_network.pt"), quick=True)
    fitted = dataclasses.replace(SimulationConfig.preset("mild"), name="demo_network")
    measured = NetworkMeasurement(**{f.name: None for f in dataclasses.fields(NetworkMeasurement)})
    interval = SimpleNamespace(value=35.0, lo=23.3, hi=46.7)
    summary = SimpleNamespace(scores={"A2": {"bop19_average_recall": 0.4}})
    return dataclasses.replace(
        measured, settings=settings, test_split="test", train_split="train_pbr", val_images=[(0, 1), (0, 2)],
        fitted=fitted, scaled=dataclasses.replace(fitted, name="paper_lmo_fitted", error_scale=2.0),
        scaled_precision=0.66, test_stats=SimpleNamespace(bit_accuracy=[0.8] * 16),
        network=SimpleNamespace(add_s={"A2": interval}), summary=summary)


def test_fitted_presets_load_as_simulator_presets(tmp_path: Path) -> None:
    written = write_fitted_presets(_measurement(), tmp_path, "scripts/ship_demo_network.py")
    assert [p.name for p in written] == ["sim_demo_network.json", "sim_paper_lmo_fitted.json"]
    assert SimulationConfig.preset(str(written[1])).error_scale == 2.0
    assert SimulationConfig.preset(str(written[0])).name == "demo_network"
    assert "scripts/ship_demo_network.py" in written[0].read_text()


def test_held_out_metrics_name_the_weights_and_the_tool() -> None:
    metrics = held_out_metrics(_measurement(), "scripts/ship_demo_network.py")
    assert metrics["measured_with"] == ("demo_network.pt (the shipped fp16 weights), "
                                        "scripts/ship_demo_network.py --quick")
    assert metrics["add_s_pct"] == {"A2": [35.0, 23.3, 46.7]} and metrics["bop19_ar"] == {"A2": 0.4}
    assert metrics["split"].startswith("demo test (held-out scenes)")
