"""``make reproduce-tables``: re-run the declared runs whose inputs changed, then rebuild every table.

The runs file (``benchmarks/runs.yaml``) declares each run: its kind (``simulated`` solver studies
on simulated network outputs, or ``network`` runs of trained checkpoints), its data, its solver
variants and the tables it feeds. A run's measured records are cached in
``results/measured/<id>.json`` next to ``<id>.inputs`` (the hash of everything the run read);
an unchanged run is not repeated. Real BOP data is used when configured through environment
variables (see the runs file); otherwise the network runs on real datasets are skipped and every
table says it is in demo/simulated mode.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import yaml

from hipose_bop.data import BopDataset
from hipose_bop.data.io import atomic_write

__all__ = ["load_runs", "reproduce_tables", "run_inputs_hash"]

_RUN_KEYS = {"id", "kind", "dataset", "simulation", "variants", "tables", "max_instances", "depth_variants",
             "results", "solvers"}


def _log(message: str) -> None:
    print(f"[reproduce {time.strftime('%H:%M:%S')}] {message}", flush=True)


def load_runs(path: str | Path) -> dict[str, Any]:
    """Parse and validate the runs file; errors name the file, the run and the key."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: runs file not found")
    data = yaml.safe_load(path.read_text())
    if not isinstance(data, dict) or not isinstance(data.get("runs"), list):
        raise ValueError(f"{path}: expected a mapping with a list under 'runs'")
    seen = set()
    for index, run in enumerate(data["runs"]):
        where = f"{path}: run {index}"
        if not isinstance(run, dict) or "id" not in run or "kind" not in run:
            raise ValueError(f"{where}: every run needs 'id' and 'kind'")
        unknown = sorted(set(run) - _RUN_KEYS)
        if unknown:
            raise ValueError(f"{where} ({run['id']}): unknown key(s) {unknown}; expected {sorted(_RUN_KEYS)}")
        if run["kind"] not in ("simulated", "network"):
            raise ValueError(f"{where} ({run['id']}): kind must be 'simulated' or 'network'; got {run['kind']!r}")
        if run["id"] in seen:
            raise ValueError(f"{where}: duplicate run id {run['id']!r}")
        seen.add(run["id"])
    return data


def _file_digest(path: Path) -> str:
    if not path.is_file():
        return "missing"
    stat = path.stat()
    if stat.st_size > 64 * 2**20:  # big checkpoints: size + mtime is enough to notice a change
        return f"{stat.st_size}:{stat.st_mtime_ns}"
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_inputs_hash(run: dict[str, Any], files: Iterable[Path]) -> str:
    """Hash of a run's spec and of every input file it reads."""
    digest = hashlib.sha256(json.dumps(run, sort_keys=True, default=str).encode())
    for path in sorted(set(files)):
        digest.update(f"{path}={_file_digest(path)}".encode())
    return digest.hexdigest()


def _dataset_files(dataset: BopDataset) -> list[Path]:
    files = [dataset.path / "dataset_info.json", dataset.models_dir("eval") / "models_info.json",
             dataset.path / "test_targets_bop19.json"]
    codes = dataset.path / "models_codes"
    if codes.is_dir():
        files += sorted(codes.glob("*.npz"))
    return files


def _record(table: str, row: str, column: str, value: float | None, mode: str, data: str, run: str,
            row_label: str | None = None, column_label: str | None = None) -> dict[str, Any]:
    return {"table": table, "row": row, "column": column, "value": None if value is None else float(value),
            "row_label": row_label, "column_label": column_label,
            "provenance": {"mode": mode, "data": data, "run": run}}


# ------------------------------------------------------------------ simulated solver studies
def _simulated_records(run: dict[str, Any], dataset: BopDataset, seed: int) -> list[dict[str, Any]]:
    from hipose_bop.solvers import (
        compare_solvers,
        expand_variant_names,
        get_preset,
        objects_from_dataset,
        simulate_dataset_predictions,
    )

    objects, sim_objects = objects_from_dataset(dataset, dataset.params.obj_ids)
    base = get_preset(run.get("simulation", "paper_lmo"))
    data = f"simulated predictions ({base.name} error model) on the {dataset.name} test split"
    mode = "simulated"
    variants = expand_variant_names(run["variants"])
    records: list[dict[str, Any]] = []
    depth_variants = run.get("depth_variants") or {"": {}}
    for row_key, changes in depth_variants.items():
        sim_config = dataclasses.replace(base, **changes)
        predictions = simulate_dataset_predictions(dataset, dataset.params.test_split, sim_objects, sim_config,
                                                   seed=seed, max_instances=run.get("max_instances"), progress=False)
        comparison = compare_solvers(predictions, variants, objects, seed=seed, progress=False)
        by_variant = {r.variant: r for r in comparison.rows}
        for table in run["tables"]:
            if table == "tab1_ablation":
                records += [_record(table, v, "add_s", by_variant[v].add_s_recall_pct, mode, data, run["id"])
                            for v in variants if v in by_variant]
            elif table == "tab2_outlier_precision":
                precision = {p.variant: p for p in comparison.precision}
                chosen = precision.get("A2") or next(iter(precision.values()), None)
                if chosen is not None:
                    # A row of its own: the measured curve reads side by side with the paper's.
                    row, label = f"precision_{chosen.variant}", f"precision (%), {chosen.variant}"
                    for level, value in enumerate(chosen.per_level, start=1):
                        records.append(_record(table, row, str(level), 100 * value, mode, data, run["id"],
                                               row_label=label))
                    records.append(_record(table, row, "final", 100 * chosen.final, mode, data, run["id"],
                                           row_label=label))
            elif table == "fig4_initial_bit":
                for v in variants:
                    if v in by_variant and v.startswith("bit"):
                        records.append(_record(table, v[3:], "mean", by_variant[v].add_s_recall_pct, mode, data,
                                               run["id"]))
            elif table == "supp_ransac_grid":
                for v in variants:
                    parts = v.split("_")  # A1_n<N>_it<IT>
                    if v in by_variant and len(parts) == 3:
                        records.append(_record(table, parts[2][2:], parts[1][1:], by_variant[v].add_s_recall_pct,
                                               mode, data, run["id"]))
            elif table == "supp_icp":
                names = {"A2": "hipose", "A2+icp": "hipose_icp", "A1": "hipose_ransac", "A1+icp": "hipose_ransac_icp"}
                labels = {"hipose_icp": "HiPose + ICP (predicted mask)",
                          "hipose_ransac": "HiPose network + RANSAC Kabsch",
                          "hipose_ransac_icp": "HiPose network + RANSAC Kabsch + ICP"}
                for v in variants:
                    if v in by_variant:
                        row = names.get(v, v)
                        records.append(_record(table, row, "add_s", by_variant[v].add_s_recall_pct, mode, data,
                                               run["id"], row_label=labels.get(row)))
            elif table == "supp_noisy_depth":
                if "A2" in by_variant:
                    records.append(_record(table, row_key or "hipose", "add_s", by_variant["A2"].add_s_recall_pct,
                                           mode, data, run["id"]))
            else:
                raise ValueError(f"run {run['id']}: table {table!r} is not produced by simulated runs")
    return records


# ------------------------------------------------------------------ network runs
def _network_records(run: dict[str, Any], summary: Any, dataset: BopDataset, split: str, mode: str,
                     data: str) -> list[dict[str, Any]]:
    from hipose_bop.eval.literature import evaluate_literature

    records: list[dict[str, Any]] = []
    for variant, csv_path in summary["csv_paths"].items():
        add_s = evaluate_literature(csv_path, dataset.root, dataset.name, split, progress=False).add_s_recall
        recall = 100.0 * add_s.pooled
        for table_id in run["tables"]:
            if table_id == "tab1_ablation" and variant in ("A0", "A1", "A2", "B0", "B1", "B2", "C0"):
                # Its own column: the simulated study measures the same rows.
                records.append(_record(table_id, variant, f"add_s_{mode}_network", recall, mode, data, run["id"],
                                       column_label=f"ADD(-S), {mode} network"))
            elif table_id == "tab3_lmo_add" and variant == "A2":
                names = dataset.params.obj_names
                for obj_id, value in add_s.per_object.items():
                    records.append(_record(table_id, names.get(obj_id, str(obj_id)), "hipose", 100.0 * value,
                                           mode, data, run["id"]))
        if variant == "A2" and "tab5_bop" in run["tables"]:
            scores = summary["scores"].get(variant, {})
            ar = scores.get("bop19_average_recall")
            records.append(_record("tab5_bop", "hipose_bop", dataset.name, None if ar is None else 100 * ar, mode, data,
                                   run["id"], row_label="HiPose (this toolkit)", column_label=dataset.name))
            t = scores.get("bop19_average_time_per_image")
            records.append(_record("tab5_bop", "hipose_bop", "time_s", t, mode, data, run["id"],
                                   row_label="HiPose (this toolkit)"))
    return records


def _network_run(run: dict[str, Any], datasets_root: Path, results_dir: Path, reports_dir: Path, seed: int,
                 demo_preset: str) -> tuple[list[dict[str, Any]], list[Path], str] | None:
    name = run["dataset"]
    if name == "demo":
        from hipose_bop.pipeline.demo import DemoRunConfig, run_demo

        demo_dir = results_dir / run.get("results", "demo")
        summary_path = demo_dir / "summary.json"
        if not summary_path.is_file():
            _log("no demo run found: running the demo (dataset, training, prediction, evaluation)")
            run_demo(DemoRunConfig(datasets_root=datasets_root, results_dir=demo_dir,
                                   reports_dir=reports_dir,
                                   dataset_preset=demo_preset, seed=seed))
        demo_summary = json.loads(summary_path.read_text())
        summary = {"csv_paths": demo_summary["csv_paths"], "scores": demo_summary["bop_scores"],
                   "checkpoint": demo_summary["checkpoint"]}
        dataset = BopDataset(datasets_root, "demo")
        data = f"demo dataset ({dataset.path}), demo network {summary['checkpoint']}"
        files = [summary_path, *(Path(p) for p in summary["csv_paths"].values())]
        return _network_records(run, summary, dataset, dataset.params.test_split, "demo", data), files, "demo"
    real_root = os.environ.get("HIPOSE_BOP_DATASETS")
    checkpoints = os.environ.get(f"HIPOSE_BOP_CHECKPOINTS_{name.upper()}")
    if not real_root or not checkpoints:
        _log(f"run {run['id']}: skipped (set HIPOSE_BOP_DATASETS and HIPOSE_BOP_CHECKPOINTS_{name.upper()} "
             f"to measure it on real {name} data)")
        return None
    from hipose_bop.pipeline.run import RunConfig
    from hipose_bop.pipeline.run import run as run_pipeline

    detections = os.environ.get(f"HIPOSE_BOP_DETECTIONS_{name.upper()}", "gt")
    out_dir = results_dir / "real" / name
    config = RunConfig(dataset_root=Path(real_root), dataset=name, checkpoints=Path(checkpoints), out_dir=out_dir,
                       detections=detections, solvers=tuple(run.get("solvers", ["A2"])), seed=seed)
    summary = run_pipeline(config)
    dataset = BopDataset(Path(real_root), name)
    summary_dict = {"csv_paths": {k: str(v) for k, v in summary.csv_paths.items()}, "scores": summary.scores}
    data = f"real {name} at {dataset.path}, checkpoints {checkpoints}, detections {detections}"
    files = [Path(checkpoints)] if Path(checkpoints).is_file() else sorted(Path(checkpoints).rglob("*.pt"))
    return _network_records(run, summary_dict, dataset, dataset.params.test_split, "real", data), files, "real"


def _demo_dataset(datasets_root: Path, preset: str, seed: int) -> BopDataset:
    from hipose_bop.pipeline.demo import prepare_demo_dataset

    # The simulated studies need encodings, not training labels.
    return prepare_demo_dataset(datasets_root, preset, seed, code_labels=False)


def reproduce_tables(
    runs_file: str | Path,
    datasets_root: str | Path = "datasets",
    results_dir: str | Path = "results",
    reports_dir: str | Path = "reports",
    only: Sequence[str] | None = None,
    seed: int = 0,
    baselines_dir: str | Path = "baselines",
) -> Any:
    """Re-run every declared run whose inputs changed and rebuild all tables and figures."""
    from hipose_bop.tables import build_tables

    spec = load_runs(runs_file)
    datasets_root, results_dir, reports_dir = Path(datasets_root), Path(results_dir), Path(reports_dir)
    measured_dir = results_dir / "measured"
    preset = spec.get("demo_dataset_preset", "default")
    demo_dataset = None
    for run in spec["runs"]:
        if only and run["id"] not in only:
            continue
        out_path = measured_dir / f"{run['id']}.json"
        stamp = measured_dir / f"{run['id']}.inputs"
        if run["kind"] == "simulated":
            demo_dataset = demo_dataset or _demo_dataset(datasets_root, preset, seed)
            inputs = run_inputs_hash(run, _dataset_files(demo_dataset))
            if out_path.is_file() and stamp.is_file() and stamp.read_text() == inputs:
                _log(f"run {run['id']}: inputs unchanged, reusing {out_path}")
                continue
            start = time.perf_counter()
            records = _simulated_records(run, demo_dataset, seed)
        else:
            if run["dataset"] == "demo":
                demo_dataset = demo_dataset or _demo_dataset(datasets_root, preset, seed)
            start = time.perf_counter()
            outcome = _network_run(run, datasets_root, results_dir, reports_dir, seed, preset)
            if outcome is None:
                continue
            records, files, _ = outcome
            inputs = run_inputs_hash(run, files)
        measured_dir.mkdir(parents=True, exist_ok=True)
        with atomic_write(out_path) as handle:
            json.dump({"records": records}, handle, indent=1, sort_keys=True)
        with atomic_write(stamp) as handle:
            handle.write(inputs)
        _log(f"run {run['id']}: {len(records)} measured cells in {time.perf_counter() - start:.1f} s")
    result = build_tables(results_dir, Path(baselines_dir), reports_dir)
    _log(f"tables written to {reports_dir} (modes: {result.modes})")
    return result
