"""``make reproduce-tables``: re-run the declared runs whose inputs changed, then rebuild every table.

The runs file (``benchmarks/runs.yaml``) declares each run: its kind (``simulated`` solver studies
on simulated network outputs, or ``network`` runs of trained checkpoints), its data, its solver
variants and the tables it feeds. A run's measured records are cached in
``results/measured/<id>.json`` next to ``<id>.inputs`` (the hash of everything the run read);
an unchanged run is not repeated. Real BOP data is used when configured through environment
variables (see the runs file); otherwise the network runs on real datasets are skipped and every
table says it is in demo/simulated mode.

A real run uses the detections and image set of its tables (:data:`hipose_bop.pipeline.sources.TABLE_PRESETS`:
FCOS on all LM-O test images / the YCB-V keyframes for Tab. 1, 3, 4; BOP'23 default detections on
the BOP'19 targets for Tab. 5) unless the run names its own; GT-oracle boxes only when a run asks
for ``detections: gt``. :func:`check_real` is the dry run of ``reproduce-tables --check-real``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import torch
import yaml

from hipose_bop.data import BopDataset
from hipose_bop.data.io import atomic_write, dumps_strict, file_sha256, read_text
from hipose_bop.dataset_registry import REGISTRY
from hipose_bop.eval.literature import evaluate_literature
from hipose_bop.pipeline.demo import DemoRunConfig, prepare_demo_dataset, run_demo
from hipose_bop.pipeline.run import RunConfig, run_label
from hipose_bop.pipeline.run import run as run_pipeline
from hipose_bop.pipeline.sources import default_detections_dir, resolve_detections, table_preset
from hipose_bop.solvers import (
    compare_solvers,
    expand_variant_names,
    get_preset,
    objects_from_dataset,
    simulate_dataset_predictions,
)
from hipose_bop.solvers import study as solver_study
from hipose_bop.solvers.simulate import preset_provenance
from hipose_bop.tables import build_tables

__all__ = ["RealRunCheck", "check_real", "format_check_real", "load_runs", "reproduce_tables", "run_inputs_hash",
           "run_sources"]

_RUN_KEYS = {"id", "kind", "dataset", "simulation", "variants", "tables", "max_instances", "depth_variants",
             "results", "solvers", "detections", "image_set"}
REAL_DATASETS = tuple(name for name, entry in REGISTRY.items() if entry.in_hipose_paper)  # HiPose reports on them


def _log(message: str) -> None:
    print(f"[reproduce {time.strftime('%H:%M:%S')}] {message}", flush=True)


def load_runs(path: str | Path) -> dict[str, Any]:
    """Parse and validate the runs file; errors name the file, the run and the key."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: runs file not found")
    try:
        data = yaml.safe_load(read_text(path, "runs file"))  # names the file on a decode error
    except yaml.YAMLError as error:
        raise ValueError(f"{path}: not valid YAML ({' '.join(str(error).split())})") from None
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
             dataset.targets_path("test_targets_bop19.json")]
    codes = dataset.path / "models_codes"
    if codes.is_dir():
        files += sorted(codes.glob("*.npz"))
    return files


def run_sources(run: dict[str, Any]) -> tuple[str, str]:
    """(detections, image set) of a real network run: its own keys, else its tables' preset; a run
    whose tables disagree must name them (ValueError)."""
    presets = {table_preset(t, run["dataset"]) for t in run.get("tables", [])}
    if len(presets) > 1 and not ("detections" in run and "image_set" in run):
        raise ValueError(f"run {run['id']}: tables {run['tables']} use different detections / image sets "
                         f"{sorted(presets)}; split the run or name 'detections' and 'image_set'")
    detections, image_set = next(iter(presets)) if presets else ("bop23", "bop19")
    return str(run.get("detections", detections)), str(run.get("image_set", image_set))


def _record(table: str, row: str, column: str, value: float | None, mode: str, data: str, run: str,
            row_label: str | None = None, column_label: str | None = None) -> dict[str, Any]:
    # NaN (e.g. an AUC with no error under 10 cm) is stored as "no value".
    stored = None if value is None or not math.isfinite(float(value)) else float(value)
    return {"table": table, "row": row, "column": column, "value": stored,
            "row_label": row_label, "column_label": column_label,
            "provenance": {"mode": mode, "data": data, "run": run}}


# ------------------------------------------------------------------ simulated solver studies
def _simulated_records(run: dict[str, Any], dataset: BopDataset, seed: int) -> list[dict[str, Any]]:
    objects, sim_objects = objects_from_dataset(dataset, dataset.params.obj_ids)
    base = get_preset(run.get("simulation", "paper_lmo"))
    data = (f"simulated predictions ({base.name} error model: "
            f"{preset_provenance(run.get('simulation', 'paper_lmo'))}) on the {dataset.name} test split")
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
                     data: str, image_set: str = "bop19", tag: str = "") -> list[dict[str, Any]]:
    """Measured cells of a network run; ``tag`` (detections label, "oracle", "optimistic") goes into
    the row / column labels so a table says what each measured cell was made with."""
    records: list[dict[str, Any]] = []
    suffix = f", {tag}" if tag else ""
    for variant, csv_path in summary["csv_paths"].items():
        lit = evaluate_literature(csv_path, dataset.root, dataset.name, split, progress=False, image_set=image_set)
        add_s = lit.add_s_recall
        recall = 100.0 * add_s.pooled
        for table_id in run["tables"]:
            if table_id == "tab1_ablation" and variant in ("A0", "A1", "A2", "B0", "B1", "B2", "C0"):
                # Its own column: the simulated study measures the same rows.
                records.append(_record(table_id, variant, f"add_s_{mode}_network", recall, mode, data, run["id"],
                                       column_label=f"ADD(-S), {mode} network{suffix}"))
            elif table_id == "tab3_lmo_add" and variant == "A2":
                names = dataset.params.obj_names
                for obj_id, value in add_s.per_object.items():
                    records.append(_record(table_id, names.get(obj_id, str(obj_id)), "hipose", 100.0 * value,
                                           mode, data, run["id"]))
            elif table_id == "tab4_ycbv_auc" and variant == "A2":
                label = f"HiPose (this toolkit{suffix})"
                records.append(_record(table_id, "hipose_bop", "auc_adds", 100.0 * lit.auc_adds.pooled, mode, data,
                                       run["id"], row_label=label))
                records.append(_record(table_id, "hipose_bop", "auc_add", 100.0 * lit.auc_add_s.pooled, mode, data,
                                       run["id"], row_label=label))
        if variant == "A2" and "tab5_bop" in run["tables"]:
            scores = summary["scores"].get(variant, {})
            ar = scores.get("bop19_average_recall")
            label = f"HiPose (this toolkit{suffix})"
            records.append(_record("tab5_bop", "hipose_bop", dataset.name, None if ar is None else 100 * ar, mode, data,
                                   run["id"], row_label=label, column_label=dataset.name))
            t = scores.get("bop19_average_time_per_image")
            records.append(_record("tab5_bop", "hipose_bop", "time_s", t, mode, data, run["id"], row_label=label))
    return records


def _demo_network_study_records(run: dict[str, Any], run_dir: Path, dataset: BopDataset, data: str,
                                seed: int) -> list[dict[str, Any]]:
    """Table 2 (precision per pruning level of A2) and Figure 4 (ADD(-S) per initial bit) measured on
    the demo network's own per-point outputs (``solvers.study``: records matched to their GT instance,
    every solver run on them), so those tables get a "demo network" row / column too."""
    wanted = [t for t in ("tab2_outlier_precision", "fig4_initial_bit") if t in run["tables"]]
    if not wanted:
        return []
    split = dataset.params.test_split
    predictions = solver_study.attach_gt(solver_study.load_prediction_dir(run_dir), dataset, split)
    objects, _ = objects_from_dataset(dataset, sorted({p.obj_id for p in predictions}))
    variants = (["A2"] if "tab2_outlier_precision" in wanted else []) + (
        ["bit_sweep"] if "fig4_initial_bit" in wanted else [])
    study = solver_study.run_solver_study(predictions, objects, variants, n_boot=1000, seed=seed, progress=False)
    data = f"{data}; per-point outputs of {len(predictions)} detections with GT (solver study, seed {seed})"
    records: list[dict[str, Any]] = []
    by_variant = {r.variant: r for r in study.comparison.rows}
    if "tab2_outlier_precision" in wanted:
        chosen = next((c for c in study.comparison.precision if c.variant == "A2"), None)
        if chosen is not None:
            row, label = "precision_A2_demo_network", "precision (%), A2, demo network (oracle boxes)"
            for level, value in enumerate(chosen.per_level, start=1):
                records.append(_record("tab2_outlier_precision", row, str(level), 100 * value, "demo", data,
                                       run["id"], row_label=label))
            records.append(_record("tab2_outlier_precision", row, "final", 100 * chosen.final, "demo", data,
                                   run["id"], row_label=label))
    if "fig4_initial_bit" in wanted:
        for variant, comparison_row in by_variant.items():
            if variant.startswith("bit"):
                records.append(_record("fig4_initial_bit", variant[3:], "demo_network",
                                       comparison_row.add_s_recall_pct, "demo", data, run["id"],
                                       column_label="ADD(-S), demo network (oracle boxes)"))
    return records


def _real_env(name: str, env: dict[str, str] | None = None) -> dict[str, str | None]:
    env = dict(os.environ) if env is None else env
    root = env.get("HIPOSE_BOP_DATASETS")
    return {"root": root, "checkpoints": env.get(f"HIPOSE_BOP_CHECKPOINTS_{name.upper()}"),
            "detections": env.get(f"HIPOSE_BOP_DETECTIONS_{name.upper()}"),
            "detections_dir": env.get("HIPOSE_BOP_DETECTIONS_DIR")}


def _tag(metadata: dict[str, Any]) -> str:
    det = metadata.get("detections", {})
    tag = "oracle boxes" if det.get("kind") == "oracle" else f"{det.get('label')} detections"
    if "best_on_test_original" in set(metadata.get("selection", {}).values()):
        tag += ", best-on-test checkpoint: optimistic"
    return tag


def _network_run(run: dict[str, Any], datasets_root: Path, results_dir: Path, reports_dir: Path, seed: int,
                 demo_preset: str) -> tuple[list[dict[str, Any]], list[Path], str] | None:
    name = run["dataset"]
    if name == "demo":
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
        card = demo_summary.get("shipped_card")
        network = (f"shipped demo network hipose_bop/assets/{card['file']} (sha256 {str(card['sha256'])[:12]}..., "
                   f"{card['steps']} steps)" if card else f"demo network {summary['checkpoint']}")
        data = (f"demo dataset ({dataset.path}), {network}; ORACLE boxes: detections "
                f"GT-oracle boxes with 10 % jitter ({demo_summary.get('detections')}), image set bop19")
        files = [summary_path, *(Path(p) for p in summary["csv_paths"].values())]
        records = _network_records(run, summary, dataset, dataset.params.test_split, "demo", data, tag="oracle boxes")
        records += _demo_network_study_records(run, demo_dir / "run", dataset, data, seed)
        return records, files, "demo"
    real = _real_env(name)
    real_root, checkpoints = real["root"], real["checkpoints"]
    if not real_root or not checkpoints:
        _log(f"run {run['id']}: skipped (set HIPOSE_BOP_DATASETS and HIPOSE_BOP_CHECKPOINTS_{name.upper()} "
             f"to measure it on real {name} data; `reproduce-tables --check-real` lists what it needs)")
        return None
    detections, image_set = run_sources(run)
    detections = real["detections"] or detections
    out_dir = results_dir / "real" / run["id"]
    config = RunConfig(dataset_root=Path(real_root), dataset=name, checkpoints=Path(checkpoints), out_dir=out_dir,
                       detections=detections,
                       detections_dir=Path(real["detections_dir"]) if real["detections_dir"] else None,
                       image_set=image_set, solvers=tuple(run.get("solvers", ["A2"])), seed=seed)
    run_summary = run_pipeline(config)
    dataset = BopDataset(Path(real_root), name)
    summary_dict = {"csv_paths": {k: str(v) for k, v in run_summary.csv_paths.items()}, "scores": run_summary.scores}
    data = f"real {name} at {dataset.path}, checkpoints {checkpoints}; {run_label(run_summary.metadata)}"
    files = [Path(checkpoints)] if Path(checkpoints).is_file() else sorted(Path(checkpoints).rglob("*.pt"))
    if run_summary.metadata["detections"].get("path"):
        files.append(Path(run_summary.metadata["detections"]["path"]))
    records = _network_records(run, summary_dict, dataset, dataset.params.test_split, "real", data,
                               image_set=image_set, tag=_tag(run_summary.metadata))
    return records, files, "real"


def _demo_dataset(datasets_root: Path, preset: str, seed: int) -> BopDataset:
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
            handle.write(dumps_strict({"records": records}, where=str(out_path), indent=1, sort_keys=True))
        with atomic_write(stamp) as handle:
            handle.write(inputs)
        _log(f"run {run['id']}: {len(records)} measured cells in {time.perf_counter() - start:.1f} s")
    result = build_tables(results_dir, Path(baselines_dir), reports_dir)
    _log(f"tables written to {reports_dir} (modes: {result.modes})")
    return result


# ------------------------------------------------------------------ dry run (--check-real)
@dataclasses.dataclass
class RealRunCheck:
    """What one real run would use (``None`` = not configured) and what is missing."""

    run_id: str
    dataset: str
    tables: list[str]
    dataset_path: str | None
    checkpoints: dict[str, str]
    detections: str
    detections_file: str | None
    image_set: str
    image_set_file: str | None
    backbone_weights: dict[str, str]
    selection: dict[str, str]
    missing: list[str]

    @property
    def ready(self) -> bool:
        return not self.missing


def _checkpoint_facts(path: Path) -> tuple[str, str, str]:
    """(sha256, backbone weights, selection) of one checkpoint; reads its meta through a memory map."""
    try:
        data = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
        meta = data.get("meta", {}) if isinstance(data, dict) else {}
    except Exception as error:  # noqa: BLE001 - a dry run reports, it does not stop
        return file_sha256(path), f"unreadable checkpoint ({type(error).__name__})", "?"
    weights = meta.get("backbone_weights") or {}
    if weights:
        text = str(weights.get("choice")) + (f" sha256:{weights['sha256']}" if weights.get("sha256") else "")
    else:
        text = str(meta.get("config", {}).get("model", {}).get("backbone_weights") or "none") + " (not recorded)"
    return file_sha256(path), text, str(meta.get("selection", "last"))


def check_real(runs_file: str | Path, env: dict[str, str] | None = None) -> list[RealRunCheck]:
    """For each real network run of the runs file: what it would use and what is missing. Reads
    only file metadata and checkpoint headers (and hashes the checkpoint files); runs nothing."""
    spec = load_runs(runs_file)
    checks = []
    for run in spec["runs"]:
        if run["kind"] != "network" or run.get("dataset") not in REAL_DATASETS:
            continue
        name = run["dataset"]
        real = _real_env(name, env)
        detections, image_set = run_sources(run)
        detections = real["detections"] or detections
        missing: list[str] = []
        root = Path(real["root"]) if real["root"] else None
        dataset_path = None
        if root is None:
            missing.append("HIPOSE_BOP_DATASETS (a BOP datasets root) is not set")
        else:
            dataset_path = root / name
            if not dataset_path.is_dir():
                missing.append(f"dataset folder {dataset_path}")
        checkpoints: dict[str, str] = {}
        backbone: dict[str, str] = {}
        selection: dict[str, str] = {}
        if not real["checkpoints"]:
            missing.append(f"HIPOSE_BOP_CHECKPOINTS_{name.upper()} (a model_final.pt or a folder of them) is not set")
        else:
            ckpt = Path(real["checkpoints"])
            files = [ckpt] if ckpt.is_file() else sorted(ckpt.rglob("model_final.pt")) if ckpt.is_dir() else []
            if not files:
                missing.append(f"checkpoints: no model_final.pt at {ckpt}")
            for file in files:
                sha, weights, select = _checkpoint_facts(file)
                checkpoints[str(file)], backbone[str(file)], selection[str(file)] = sha, weights, select
                if weights.startswith("none"):
                    missing.append(f"{file}: trained without ImageNet backbone weights (not comparable with the paper)")
        det_dir = Path(real["detections_dir"]) if real["detections_dir"] else (
            default_detections_dir(root) if root is not None else Path("<HIPOSE_BOP_DATASETS>/detection_results"))
        resolved = resolve_detections(name, detections, det_dir, check=False, digest=False)
        det_file = None if resolved.path is None else str(resolved.path)
        if resolved.path is not None and not resolved.path.is_file():
            missing.append(f"detections file {resolved.path} (from the HiPose release's hipose/detection_results/)")
        image_file = None
        if image_set not in ("bop19", "test_all"):
            image_file = str((dataset_path or Path(f"<HIPOSE_BOP_DATASETS>/{name}")) / "keyframe.txt"
                             if image_set == "keyframe" else Path(image_set))
            if not Path(image_file).is_file():
                missing.append(f"keyframe file {image_file} (PoseCNN keyframe.txt, one <scene>/<im> per line)")
        elif image_set == "bop19" and dataset_path is not None:
            if not (dataset_path / "test_targets_bop19.json").is_file():
                missing.append(f"{dataset_path / 'test_targets_bop19.json'}")
        checks.append(RealRunCheck(run["id"], name, list(run.get("tables", [])),
                                   None if dataset_path is None else str(dataset_path), checkpoints,
                                   f"{detections} ({resolved.description})", det_file, image_set, image_file,
                                   backbone, selection, missing))
    return checks


def format_check_real(checks: Sequence[RealRunCheck]) -> str:
    """The text ``reproduce-tables --check-real`` prints."""
    lines = []
    for c in checks:
        lines.append(f"{c.run_id} ({c.dataset}; tables {', '.join(c.tables)}): "
                     + ("ready" if c.ready else f"NOT READY, {len(c.missing)} missing"))
        lines.append(f"  dataset:          {c.dataset_path or '-'}")
        if c.checkpoints:
            for path, sha in c.checkpoints.items():
                lines.append(f"  checkpoint:       {path} sha256:{sha[:16]}  selection: {c.selection[path]}")
                lines.append(f"  backbone weights: {c.backbone_weights[path]}")
        else:
            lines.append("  checkpoint:       -")
            lines.append("  backbone weights: - (recorded in the checkpoints)")
        lines.append(f"  detections:       {c.detections}")
        lines.append(f"    file:           {c.detections_file or '-'}")
        lines.append(f"  image set:        {c.image_set}" + (f" ({c.image_set_file})" if c.image_set_file else ""))
        lines += [f"  missing: {m}" for m in c.missing]
    ready = sum(c.ready for c in checks)
    lines.append(f"{ready} of {len(checks)} real runs ready")
    return "\n".join(lines)
