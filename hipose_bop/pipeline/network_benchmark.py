"""A trained network measured on its dataset, and shipping it: the shared part of
``benchmarks/bench_demo_network.py`` (measures, reports) and ``scripts/ship_demo_network.py``
(exports the network with its model card and writes the simulator presets of the package).

:func:`measure_network` (all seeded; boxes are the GT-oracle boxes with 10 % jitter that ``make demo``
uses): ``hipose-bop run`` on the test split with every solver (predictions, BOP CSVs, BOP19 scores);
predictions on the run's validation images (``split_train_val`` of the training split: the images the
training loop held out), their error statistics and the fitted simulator (overall, per object, and
scaled to the paper's first-iteration precision); the solver study on the test predictions and on
simulated outputs. :func:`ship_network` exports first and measures the shipped fp16 weights themselves,
then puts those held-out metrics into the card.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hipose_bop.data import BopDataset
from hipose_bop.data.io import atomic_write, dumps_strict
from hipose_bop.pipeline.predict import load_networks, predict_split
from hipose_bop.pipeline.run import RunConfig, RunSummary, load_run_detections, run
from hipose_bop.solvers import error_stats, study
from hipose_bop.solvers.compare import objects_from_dataset
from hipose_bop.solvers.simulate import SimulationConfig
from hipose_bop.solvers.variants import expand_variant_names
from hipose_bop.train.config import load_config
from hipose_bop.train.dataset import validation_image_keys
from hipose_bop.train.export import export_shipped_checkpoint, update_card_metrics

__all__ = [
    "FULL_VARIANTS",
    "QUICK_VARIANTS",
    "BenchmarkSettings",
    "NetworkMeasurement",
    "ShipSettings",
    "fitted_preset_files",
    "held_out_metrics",
    "measure_network",
    "ship_network",
    "validation_images",
    "write_fitted_presets",
]

FULL_VARIANTS = ["table1", "hipose_reference", "hipose+icp", "bit_sweep"]
# --quick: Table-1 solvers plus the reference and ICP (no bit sweep).
QUICK_VARIANTS = ["table1", "hipose_reference", "hipose+icp"]
PAPER_FIRST_ITERATION_PRECISION = 0.661  # the paper's Table 2


@dataclass(frozen=True)
class BenchmarkSettings:
    """What to measure: the network ``checkpoint`` of the training run ``run_dir`` on ``dataset``.
    ``quick``: fewer solvers (:data:`QUICK_VARIANTS`), AR for A0 / A1 / A2 only, 8 validation images,
    500 bootstrap resamples; ``evaluate``: the BOP19 evaluation of the test run."""

    datasets_root: Path
    run_dir: Path
    checkpoint: Path
    dataset: str = "demo"
    work_dir: Path = Path("results/bench_demo_network")
    device: str = "cpu"
    seed: int = 0
    workers: int | None = None
    quick: bool = False
    evaluate: bool = True


@dataclass
class NetworkMeasurement:
    """What :func:`measure_network` measured."""

    settings: BenchmarkSettings
    dataset: BopDataset
    test_split: str
    train_split: str
    variants: list[str]
    summary: RunSummary  # the test run (BOP19 scores per solver)
    val_images: list[tuple[int, int]]
    stats: error_stats.ErrorStatistics  # on the validation images
    test_stats: error_stats.ErrorStatistics
    fitted: SimulationConfig
    per_object: dict[int, SimulationConfig]
    scaled: SimulationConfig  # the fit with error_scale bisected to the paper's precision
    scaled_precision: float  # the first-iteration precision it reached
    network: study.SolverStudy  # the solver study on the network's outputs
    simulated: study.SolverStudy  # ... on the fitted simulator's
    simulated_obj: study.SolverStudy  # ... per-object fit
    simulated_scaled: study.SolverStudy  # ... scaled fit
    gaps: dict[str, Any]
    gaps_obj: dict[str, Any]

    @property
    def ar(self) -> dict[str, Any]:
        """BOP19 average recall per solver of the test run."""
        return {v: s.get("bop19_average_recall") for v, s in self.summary.scores.items()}


@dataclass(frozen=True)
class ShipSettings:
    """Where the shipped network goes and what its model card says of the training (``machine``: the
    device that trained it; ``commit``: of the training code, default ``git rev-parse HEAD``)."""

    export_to: Path
    command: str
    machine: str
    commit: str | None = None


def validation_images(run_dir: Path, obj_ids: list[int], datasets_root: Path,
                      dataset: str) -> tuple[list[tuple[int, int]], str]:
    """The (scene, im) the training run held out for validation (same records, fraction and seed),
    and the training split's name."""
    config = load_config(run_dir / "config.yaml")
    ds_config = dataclasses.replace(config.dataset, root=str(datasets_root), name=dataset)
    return validation_image_keys(ds_config, obj_ids, config.schedule.seed), ds_config.split


def predict_with_oracle_boxes(dataset: BopDataset, split: str, networks: Any, images: list[tuple[int, int]],
                              out_dir: Path, *, seed: int, device: str) -> list[Any]:
    """Predictions of ``networks`` on ``images`` of ``split`` from GT-oracle boxes with the seeded 10 %
    jitter of ``make demo``, each with its GT attached (``study.attach_gt``); written under ``out_dir``."""
    detections = load_run_detections(dataset, split, "gt", image_set="test_all", gt_jitter_seed=seed)
    items = predict_split(dataset, split, detections, networks, out_dir, images=images, seed=seed, device=device,
                          progress=False)
    return study.attach_gt([p for item in items for p in item.predictions], dataset, split)


def measure_network(settings: BenchmarkSettings) -> NetworkMeasurement:
    """Every solver on the network's real outputs and the simulator fitted on its validation images
    (module docstring); predictions and the test run go to ``settings.work_dir`` (resumable)."""
    s = settings
    networks = load_networks(s.checkpoint, device=s.device)
    obj_ids = sorted(networks)
    dataset = BopDataset(s.datasets_root, s.dataset)
    test_split = dataset.params.test_split
    variants = QUICK_VARIANTS if s.quick else FULL_VARIANTS
    n_boot = 500 if s.quick else 2000
    names = expand_variant_names(variants)

    # The test split: predictions, CSVs and BOP19 scores in one resumable run.
    ar_solvers = ["A0", "A1", "A2"] if s.quick else names
    run_dir = s.work_dir / "test_run"
    summary = run(RunConfig(
        datasets_root=s.datasets_root, dataset=s.dataset, checkpoints=s.checkpoint, out_dir=run_dir,
        detections="gt", gt_jitter_seed=s.seed, solvers=tuple(ar_solvers), seed=s.seed, device=s.device,
        evaluate=s.evaluate, n_workers=s.workers, progress=False,
    ))
    test_preds = study.attach_gt(study.load_prediction_dir(run_dir), dataset, test_split)
    solver_objects, sim_objects = objects_from_dataset(dataset, obj_ids)

    # The validation images of the training run: fit the simulator there.
    val_images, train_split = validation_images(s.run_dir, obj_ids, s.datasets_root, s.dataset)
    if s.quick:
        val_images = val_images[:8]
    val_preds = predict_with_oracle_boxes(dataset, train_split, networks, val_images, s.work_dir / "val",
                                          seed=s.seed, device=s.device)
    stats = error_stats.measure_error_statistics(val_preds, sim_objects)
    fitted = error_stats.fit_simulation_config(stats, name="demo_network")
    test_stats = error_stats.measure_error_statistics(test_preds, sim_objects)

    # Solver studies: network and fitted simulator on the same instances.
    def solver_study(predictions: Any) -> study.SolverStudy:
        return study.run_solver_study(predictions, solver_objects, variants, n_boot=n_boot, seed=s.seed,
                                      progress=False)

    network = solver_study(test_preds)
    simulated = solver_study(error_stats.simulate_like(test_preds, sim_objects, fitted, s.seed))
    per_object = error_stats.fit_per_object(val_preds, sim_objects, name="demo_network")
    simulated_obj = solver_study(error_stats.simulate_like(test_preds, sim_objects, per_object, s.seed))
    # The fitted model scaled (error_scale only) to the paper's first-iteration precision, bisected on the
    # validation records (never on the test split); then the same study on the test records.
    scaled, scaled_precision = error_stats.scale_to_precision(val_preds, sim_objects, fitted,
                                                              PAPER_FIRST_ITERATION_PRECISION, seed=s.seed)
    scaled = dataclasses.replace(scaled, name="paper_lmo_fitted")
    simulated_scaled = solver_study(error_stats.simulate_like(test_preds, sim_objects, scaled, s.seed))
    return NetworkMeasurement(
        settings=s, dataset=dataset, test_split=test_split, train_split=train_split, variants=variants,
        summary=summary, val_images=val_images, stats=stats, test_stats=test_stats, fitted=fitted,
        per_object=per_object, scaled=scaled, scaled_precision=scaled_precision, network=network,
        simulated=simulated, simulated_obj=simulated_obj, simulated_scaled=simulated_scaled,
        gaps=study.simulator_gaps(network, simulated), gaps_obj=study.simulator_gaps(network, simulated_obj),
    )


def held_out_metrics(measured: NetworkMeasurement, tool: str) -> dict[str, Any]:
    """The model card's ``held_out_metrics`` (test split); ``tool``: what measured them, for the card."""
    s = measured.settings
    return {
        "split": f"{s.dataset} {measured.test_split} (held-out scenes), GT-oracle boxes, 10 % jitter, seed {s.seed}",
        "measured_with": f"{s.checkpoint.name} (the shipped fp16 weights), {tool}" + (" --quick" if s.quick else ""),
        "bit_accuracy_per_level": list(measured.test_stats.bit_accuracy),
        "add_s_pct": {v: [iv.value, iv.lo, iv.hi] for v, iv in measured.network.add_s.items()},
        "bop19_ar": measured.ar,
    }


def fitted_preset_files(measured: NetworkMeasurement, tool: str) -> dict[str, dict[str, Any]]:
    """{``sim_<name>.json``: its content} of the two fitted simulator presets (``demo_network`` and
    ``paper_lmo_fitted``, :meth:`hipose_bop.solvers.simulate.SimulationConfig.preset`), each saying how it was made."""
    s, fitted, scaled = measured.settings, measured.fitted, measured.scaled
    source = (f"{s.checkpoint.name} on its {len(measured.val_images)} validation images ({s.dataset} "
              f"{measured.train_split}, seed {s.seed})")
    how = {fitted.name: f"fitted to the shipped demo network's measured error statistics ({source}; "
                        f"error_stats.fit_simulation_config, {tool})",
           scaled.name: f"the demo_network fit with error_scale {scaled.error_scale}, bisected on the same "
                        f"validation records to the paper's 66.1 % first-iteration precision "
                        f"(reached {100 * measured.scaled_precision:.1f} %; error_stats.scale_to_precision)"}
    return {f"sim_{config.name}.json": {"config": config.to_dict(), "how_fitted": how[config.name]}
            for config in (fitted, scaled)}


def write_fitted_presets(measured: NetworkMeasurement, folder: Path, tool: str) -> list[Path]:
    """Write :func:`fitted_preset_files` into ``folder`` (the package's ``hipose_bop/assets``), atomically."""
    written = []
    for name, content in fitted_preset_files(measured, tool).items():
        with atomic_write(folder / name) as handle:
            handle.write(dumps_strict(content, indent=1))
        written.append(folder / name)
    return written


def ship_network(settings: BenchmarkSettings, ship: ShipSettings, tool: str) -> tuple[NetworkMeasurement,
                                                                                     dict[str, Any]]:
    """Export ``settings.checkpoint`` as a shipped fp16 network with its model card (``ship``), measure the
    exported weights themselves, and put those held-out metrics into the card; returns (measurement, card)."""
    export_shipped_checkpoint(settings.checkpoint, ship.export_to, command=ship.command, run_dir=settings.run_dir,
                              machine=ship.machine, commit=ship.commit)
    measured = measure_network(dataclasses.replace(settings, checkpoint=ship.export_to))
    card = update_card_metrics(ship.export_to, held_out_metrics(measured, tool))
    return measured, card
