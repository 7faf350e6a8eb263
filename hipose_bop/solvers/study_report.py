"""``hipose-bop solver-study`` as one library call: the solver study of a prediction folder, optionally
beside a simulator fitted to other predictions, written to a folder.

:func:`write_solver_study` reads the records of ``hipose-bop predict`` (GT attached from the dataset,
``study.load_study_predictions``), runs the study (``study.run_solver_study``), measures the network's
error statistics and, with ``fit_predictions``, fits the simulator to them (``error_stats``), runs the
same study on simulated records and reports the gaps. It writes

- ``solver_study.json``: the whole report (network study, error statistics, fit, gaps);
- ``solver_study.md``: Table 1 / Table 2 / Figure 4 beside the paper's numbers;
- ``<fit_name>_simulator.json`` (with a fit) and ``<fit_name>_scaled_simulator.json`` (with
  ``scale_to_precision``): the fitted simulator configs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from hipose_bop.data import BopDataset
from hipose_bop.data.io import atomic_write, dumps_strict
from hipose_bop.solvers import error_stats, study
from hipose_bop.solvers.compare import objects_from_dataset

__all__ = ["SolverStudyRequest", "SolverStudyReport", "write_solver_study"]


@dataclass(frozen=True)
class SolverStudyRequest:
    """What one solver study reads and writes (the options of ``hipose-bop solver-study``).

    predictions: a ``hipose-bop predict`` output folder (or one ``.npz``) made on ``split`` of
    ``dataset`` under ``datasets_root``; out: the output folder; variants: names or presets (None =
    ``study.STUDY_VARIANTS``); baselines: the folder of the quoted paper tables; column: the name of
    the measured column. fit_predictions (on ``fit_split``, default ``split``): the records to fit
    the simulator on, named ``fit_name``; per_object: also one fit per object; scale_to_precision:
    also write the fit scaled to this first-iteration precision.
    """

    predictions: Path
    datasets_root: Path
    dataset: str
    out: Path
    baselines: Path
    split: str = "test"
    variants: Sequence[str] | None = None
    n_boot: int = 2000
    seed: int = 0
    max_instances: int | None = None
    column: str = "demo network"
    fit_predictions: Path | None = None
    fit_split: str | None = None
    fit_name: str = "demo_network"
    per_object: bool = False
    scale_to_precision: float | None = None
    encode_missing: bool = False


@dataclass(frozen=True)
class SolverStudyReport:
    """What :func:`write_solver_study` wrote: the Markdown, the two report files, every file written,
    and the fitted simulator's gaps to the network (None without a fit)."""

    markdown: str
    json_path: Path
    markdown_path: Path
    files: tuple[Path, ...]
    fit_gaps: dict[str, Any] | None

    def summary_lines(self) -> list[str]:
        """The lines the command prints after the Markdown."""
        lines = []
        if self.fit_gaps is not None:
            gaps = self.fit_gaps
            lines.append(f"fitted simulator vs network: max |gap| {gaps['max_abs_gap_pts']:.2f} points "
                         f"({'within' if gaps['within'] else 'NOT within'} {gaps['tolerance_pts']})")
        lines.append(f"wrote {self.json_path}, {self.markdown_path}")
        return lines


def _write_json(path: Path, data: object) -> Path:
    with atomic_write(path) as handle:  # strict JSON: NaN medians of empty groups become null
        handle.write(dumps_strict(data, where=str(path), indent=1))
    return path


def write_solver_study(request: SolverStudyRequest) -> SolverStudyReport:
    """Run the study of ``request`` and write its files (module docstring)."""
    r = request
    dataset = BopDataset(r.datasets_root, r.dataset)
    if r.max_instances is not None and r.max_instances < 1:
        raise ValueError(f"solver-study --max-instances: must be at least 1; got {r.max_instances}")
    variants = study.STUDY_VARIANTS if r.variants is None else tuple(r.variants)
    predictions = study.load_study_predictions(r.predictions, dataset, r.split)
    if r.max_instances is not None:
        predictions = predictions[: r.max_instances]
    solver_objects, sim_objects = objects_from_dataset(dataset, sorted({p.obj_id for p in predictions}),
                                                       r.encode_missing, r.seed)
    network = study.run_solver_study(predictions, solver_objects, variants, n_boot=r.n_boot, seed=r.seed)
    out = Path(r.out)
    report: dict[str, Any] = {"predictions": str(r.predictions), "dataset": str(dataset.path),
                              "split": r.split, "network": study.study_to_dict(network),
                              "error_statistics": error_stats.measure_error_statistics(predictions,
                                                                                        sim_objects).to_dict()}
    extra = {}
    files: list[Path] = []
    if r.fit_predictions is not None:
        fit_split = r.fit_split or r.split
        fit_set = study.load_study_predictions(r.fit_predictions, dataset, fit_split)
        _, fit_objects = objects_from_dataset(dataset, sorted({p.obj_id for p in fit_set}), r.encode_missing, r.seed)
        stats = error_stats.measure_error_statistics(fit_set, fit_objects)
        config = error_stats.fit_simulation_config(stats, name=r.fit_name)
        simulated = study.run_solver_study(error_stats.simulate_like(predictions, sim_objects, config, r.seed),
                                           solver_objects, variants, n_boot=r.n_boot, seed=r.seed)
        extra["fitted simulator"] = simulated
        if r.per_object:
            per_object = error_stats.fit_per_object(fit_set, fit_objects, name=r.fit_name)
            simulated_obj = study.run_solver_study(
                error_stats.simulate_like(predictions, sim_objects, per_object, r.seed), solver_objects,
                variants, n_boot=r.n_boot, seed=r.seed)
            extra["fitted per object"] = simulated_obj
            report["fit_per_object"] = {"configs": {str(k): v.to_dict() for k, v in per_object.items()},
                                        "simulated": study.study_to_dict(simulated_obj),
                                        "gaps": study.simulator_gaps(network, simulated_obj)}
        report["fit"] = {"predictions": str(r.fit_predictions), "split": fit_split,
                         "statistics": stats.to_dict(), "config": config.to_dict(),
                         "simulated": study.study_to_dict(simulated), "gaps": study.simulator_gaps(network, simulated)}
        files.append(_write_json(out / f"{r.fit_name}_simulator.json",
                                 {"config": config.to_dict(), "fitted_on": str(r.fit_predictions)}))
        if r.scale_to_precision is not None:
            scaled, achieved = error_stats.scale_to_precision(fit_set, fit_objects, config, r.scale_to_precision,
                                                              r.seed)
            scaled = replace(scaled, name=r.fit_name + "_scaled")
            report["scaled"] = {"target_precision": r.scale_to_precision, "achieved": achieved,
                                "config": scaled.to_dict()}
            files.append(_write_json(out / f"{r.fit_name}_scaled_simulator.json", {"config": scaled.to_dict()}))
    json_path = _write_json(out / "solver_study.json", report)
    notes = []
    if "fit" in report:
        notes.append(f"fitted simulator: the measured error model of hipose_bop.solvers.simulate, each field set to "
                     f"the network's statistic on {r.fit_predictions} (fit_simulation_config), simulated on the "
                     "points and GT poses of the records above (simulate_like)")
    if "fitted per object" in extra:
        notes.append("fitted per object: the same, one fit per object (fit_per_object)")
    markdown = study.study_to_markdown(network, study.paper_numbers(r.baselines), r.column, extra, notes)
    markdown_path = out / "solver_study.md"
    with atomic_write(markdown_path) as handle:
        handle.write(markdown)
    return SolverStudyReport(markdown, json_path, markdown_path, (*files, json_path, markdown_path),
                             report["fit"]["gaps"] if "fit" in report else None)
