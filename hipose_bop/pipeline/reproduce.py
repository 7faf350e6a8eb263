"""``make reproduce-tables``: re-run the declared runs whose inputs changed, then rebuild every table.

The runs file (``hipose_bop/configs/runs.yaml``, :data:`DEFAULT_RUNS_FILE`) declares each run
(:class:`RunSpec`, read through the config loader): its kind (``simulated`` solver studies on
simulated network outputs, or ``network`` runs of trained checkpoints), its data, its solver
variants and the tables it feeds. Each table a run can feed has one builder in
:data:`SIMULATED_TABLES` or :data:`NETWORK_TABLES` (table id -> the cells it gets). A run's
measured records are cached in ``results/measured/<id>.json`` next to ``<id>.inputs`` (the hash
of everything the run read, file contents included); an unchanged run is not repeated. Real BOP
data is used when configured through environment variables (see the runs file); otherwise the
network runs on real datasets are skipped and every table says it is in demo/simulated mode.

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
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from hipose_bop.config_loading import load_dataclass
from hipose_bop.data import BopDataset
from hipose_bop.data.io import atomic_write, dumps_strict, read_text
from hipose_bop.dataset_registry import REGISTRY
from hipose_bop.eval.literature import LiteratureResult, evaluate_literature
from hipose_bop.file_io import file_sha256
from hipose_bop.model.torch_file import load_torch_file
from hipose_bop.pipeline.demo import DemoRunConfig, prepare_demo_dataset, run_demo
from hipose_bop.pipeline.run import RunConfig, run_label
from hipose_bop.pipeline.run import run as run_pipeline
from hipose_bop.pipeline.sources import default_detections_dir, resolve_detections, table_preset
from hipose_bop.solvers import (
    SimulationConfig,
    compare_solvers,
    expand_variant_names,
    objects_from_dataset,
    simulate_dataset_predictions,
)
from hipose_bop.solvers import study as solver_study
from hipose_bop.solvers.compare import SolverComparison
from hipose_bop.solvers.simulate import preset_provenance
from hipose_bop.solvers.variants import TABLE1_IDS
from hipose_bop.tables import build_tables, default_baselines_dir

__all__ = ["DEFAULT_RUNS_FILE", "NETWORK_TABLES", "SIMULATED_TABLES", "RealRunCheck", "RunSpec", "RunsFile",
           "check_real", "format_check_real", "load_runs_file", "reproduce_tables", "run_inputs_hash", "run_sources"]

REAL_DATASETS = tuple(name for name, entry in REGISTRY.items() if entry.in_hipose_paper)  # HiPose reports on them
# The declared runs of `make reproduce-tables`, shipped with the package.
DEFAULT_RUNS_FILE = Path(__file__).resolve().parents[1] / "configs" / "runs.yaml"
# Where the runs file lived before it moved into the package: still read (with a warning) for one release.
_MOVED_RUNS_FILE = Path("benchmarks") / "runs.yaml"
RUN_KINDS = ("simulated", "network")


def _log(message: str) -> None:
    print(f"[reproduce {time.strftime('%H:%M:%S')}] {message}", flush=True)


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One declared run of the runs file (the comments of ``hipose_bop/configs/runs.yaml`` explain each
    key). A key left out is None, so :meth:`declared` gives back what the file said (the run's hash)."""

    id: str
    kind: str
    dataset: str | None = None
    simulation: str | None = None
    variants: list[str] | None = None
    tables: list[str] = dataclasses.field(default_factory=list)
    max_instances: int | None = None
    depth_variants: dict[str, dict[str, Any]] | None = None
    results: str | None = None
    solvers: list[str] | None = None
    detections: str | None = None
    image_set: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in RUN_KINDS:
            raise ValueError(f"kind must be 'simulated' or 'network'; got {self.kind!r}")
        if self.kind == "simulated" and self.variants is None:
            raise ValueError("a simulated run needs 'variants'")
        if self.kind == "network" and self.dataset is None:
            raise ValueError("a network run needs 'dataset'")
        for key, changes in (self.depth_variants or {}).items():
            if not isinstance(changes, Mapping):
                raise ValueError(f"depth_variants.{key}: expected a mapping of SimulationConfig fields, "
                                 f"got {changes!r}")

    @property
    def simulation_preset(self) -> str:
        return "paper_lmo" if self.simulation is None else self.simulation

    def declared(self) -> dict[str, Any]:
        """The run as the file declared it (the keys it set), the form its inputs hash reads."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


@dataclasses.dataclass(frozen=True)
class RunsFile:
    """The runs file: the demo dataset preset the demo runs use and the declared runs (unique ids)."""

    runs: list[RunSpec]
    demo_dataset_preset: str = "default"


_REQUIRED_RUN_KEYS = ("id", "kind")


def _load_run(raw: Any, where: str) -> RunSpec:
    if not isinstance(raw, dict) or any(key not in raw for key in _REQUIRED_RUN_KEYS):
        raise ValueError(f"{where}: every run needs 'id' and 'kind'")
    return load_dataclass(RunSpec, raw, source=f"{where} ({raw['id']})")


def _runs_path(path: str | Path | None) -> Path:
    if path is None:
        return DEFAULT_RUNS_FILE
    path = Path(path)
    if not path.exists() and path == _MOVED_RUNS_FILE:
        warnings.warn(f"{path} moved to {DEFAULT_RUNS_FILE} (the default of reproduce-tables --runs); reading that",
                      DeprecationWarning, stacklevel=3)
        return DEFAULT_RUNS_FILE
    return path


def load_runs_file(path: str | Path | None = None) -> RunsFile:
    """Parse and validate the runs file (None: :data:`DEFAULT_RUNS_FILE`); errors name the file, the
    run and the key."""
    path = _runs_path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: runs file not found")
    try:
        data = yaml.safe_load(read_text(path, "runs file"))  # names the file on a decode error
    except yaml.YAMLError as error:
        raise ValueError(f"{path}: not valid YAML ({' '.join(str(error).split())})") from None
    if not isinstance(data, dict) or not isinstance(data.get("runs"), list):
        raise ValueError(f"{path}: expected a mapping with a list under 'runs'")
    runs = [_load_run(raw, f"{path}: run {index}") for index, raw in enumerate(data["runs"])]
    seen: set[str] = set()
    for index, run in enumerate(runs):
        if run.id in seen:
            raise ValueError(f"{path}: run {index}: duplicate run id {run.id!r}")
        seen.add(run.id)
    return load_dataclass(RunsFile, {**data, "runs": runs}, source=str(path))


def load_runs(path: str | Path) -> dict[str, Any]:
    """Deprecated (use :func:`load_runs_file`): the runs file as a plain mapping of declared runs."""
    warnings.warn("load_runs is deprecated; use load_runs_file (typed RunSpec records)", DeprecationWarning,
                  stacklevel=2)
    spec = load_runs_file(path)
    return {"demo_dataset_preset": spec.demo_dataset_preset, "runs": [run.declared() for run in spec.runs]}


def _as_run(run: RunSpec | Mapping[str, Any]) -> RunSpec:
    """A run given as a mapping (the form before RunSpec) is checked into one."""
    return run if isinstance(run, RunSpec) else _load_run(dict(run), "run")


def _file_digest(path: Path) -> str:
    # The content, whatever the size: a cache is keyed on content (a checkpoint copied over with the
    # same size and an older mtime must still count as changed).
    return file_sha256(path) if path.is_file() else "missing"


def run_inputs_hash(run: RunSpec | Mapping[str, Any], files: Iterable[Path]) -> str:
    """Hash of a run's spec (as declared) and of every input file it reads."""
    declared = run.declared() if isinstance(run, RunSpec) else dict(run)
    digest = hashlib.sha256(json.dumps(declared, sort_keys=True, default=str).encode())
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


def run_sources(run: RunSpec | Mapping[str, Any]) -> tuple[str, str]:
    """(detections, image set) of a real network run: its own keys, else its tables' preset; a run
    whose tables disagree must name them (ValueError)."""
    run = _as_run(run)
    presets = {table_preset(t, str(run.dataset)) for t in run.tables}
    if len(presets) > 1 and not (run.detections is not None and run.image_set is not None):
        raise ValueError(f"run {run.id}: tables {run.tables} use different detections / image sets "
                         f"{sorted(presets)}; split the run or name 'detections' and 'image_set'")
    detections, image_set = next(iter(presets)) if presets else ("bop23", "bop19")
    return (run.detections if run.detections is not None else detections,
            run.image_set if run.image_set is not None else image_set)


def _record(table: str, row: str, column: str, value: float | None, mode: str, data: str, run: str,
            row_label: str | None = None, column_label: str | None = None) -> dict[str, Any]:
    # NaN (e.g. an AUC with no error under 10 cm) is stored as "no value".
    stored = None if value is None or not math.isfinite(float(value)) else float(value)
    return {"table": table, "row": row, "column": column, "value": stored,
            "row_label": row_label, "column_label": column_label,
            "provenance": {"mode": mode, "data": data, "run": run}}


# ------------------------------------------------------------------ simulated solver studies
@dataclasses.dataclass(frozen=True)
class SimulatedCells:
    """What a simulated run's table builder reads: the run, the table, the variants run, their
    comparison on one depth variant (``row_key``, "" without depth variants), the provenance text."""

    run: RunSpec
    table: str
    variants: list[str]
    comparison: SolverComparison
    by_variant: dict[str, Any]  # variant -> its row of the comparison
    row_key: str
    data: str
    mode: str = "simulated"

    def record(self, row: str, column: str, value: float | None, **labels: str | None) -> dict[str, Any]:
        return _record(self.table, row, column, value, self.mode, self.data, self.run.id, **labels)

    def recall(self, variant: str) -> float:
        return self.by_variant[variant].add_s_recall_pct


def _tab1_simulated(c: SimulatedCells) -> list[dict[str, Any]]:
    return [c.record(v, "add_s", c.recall(v)) for v in c.variants if v in c.by_variant]


def _tab2_simulated(c: SimulatedCells) -> list[dict[str, Any]]:
    precision = {p.variant: p for p in c.comparison.precision}
    chosen = precision.get("A2") or next(iter(precision.values()), None)
    if chosen is None:
        return []
    # A row of its own: the measured curve reads side by side with the paper's.
    row, label = f"precision_{chosen.variant}", f"precision (%), {chosen.variant}"
    records = [c.record(row, str(level), 100 * value, row_label=label)
               for level, value in enumerate(chosen.per_level, start=1)]
    return records + [c.record(row, "final", 100 * chosen.final, row_label=label)]


def _fig4_simulated(c: SimulatedCells) -> list[dict[str, Any]]:
    return [c.record(v[3:], "mean", c.recall(v)) for v in c.variants if v in c.by_variant and v.startswith("bit")]


def _ransac_grid_simulated(c: SimulatedCells) -> list[dict[str, Any]]:
    records = []
    for v in c.variants:
        parts = v.split("_")  # A1_n<N>_it<IT>
        if v in c.by_variant and len(parts) == 3:
            records.append(c.record(parts[2][2:], parts[1][1:], c.recall(v)))
    return records


_ICP_ROWS = {"A2": "hipose", "A2+icp": "hipose_icp", "A1": "hipose_ransac", "A1+icp": "hipose_ransac_icp"}
_ICP_ROW_LABELS = {"hipose_icp": "HiPose + ICP (predicted mask)", "hipose_ransac": "HiPose network + RANSAC Kabsch",
                   "hipose_ransac_icp": "HiPose network + RANSAC Kabsch + ICP"}


def _icp_simulated(c: SimulatedCells) -> list[dict[str, Any]]:
    rows = [(v, _ICP_ROWS.get(v, v)) for v in c.variants if v in c.by_variant]
    return [c.record(row, "add_s", c.recall(v), row_label=_ICP_ROW_LABELS.get(row)) for v, row in rows]


def _noisy_depth_simulated(c: SimulatedCells) -> list[dict[str, Any]]:
    return [c.record(c.row_key or "hipose", "add_s", c.recall("A2"))] if "A2" in c.by_variant else []


# Table id -> its cells from a simulated run.
SIMULATED_TABLES: dict[str, Callable[[SimulatedCells], list[dict[str, Any]]]] = {
    "tab1_ablation": _tab1_simulated,
    "tab2_outlier_precision": _tab2_simulated,
    "fig4_initial_bit": _fig4_simulated,
    "supp_ransac_grid": _ransac_grid_simulated,
    "supp_icp": _icp_simulated,
    "supp_noisy_depth": _noisy_depth_simulated,
}


def _simulated_records(run: RunSpec, dataset: BopDataset, seed: int) -> list[dict[str, Any]]:
    unknown = [t for t in run.tables if t not in SIMULATED_TABLES]
    if unknown:
        raise ValueError(f"run {run.id}: table {unknown[0]!r} is not produced by simulated runs")
    objects, sim_objects = objects_from_dataset(dataset, dataset.params.obj_ids)
    base = SimulationConfig.preset(run.simulation_preset)
    data = (f"simulated predictions ({base.name} error model: "
            f"{preset_provenance(run.simulation_preset)}) on the {dataset.name} test split")
    variants = expand_variant_names(run.variants or [])
    records: list[dict[str, Any]] = []
    depth_variants = run.depth_variants or {"": {}}
    for row_key, changes in depth_variants.items():
        sim_config = dataclasses.replace(base, **changes)
        predictions = simulate_dataset_predictions(dataset, dataset.params.test_split, sim_objects, sim_config,
                                                   seed=seed, max_instances=run.max_instances, progress=False)
        comparison = compare_solvers(predictions, variants, objects, seed=seed, progress=False)
        by_variant = {r.variant: r for r in comparison.rows}
        for table in run.tables:
            cells = SimulatedCells(run, table, variants, comparison, by_variant, row_key, data)
            records += SIMULATED_TABLES[table](cells)
    return records


# ------------------------------------------------------------------ network runs
@dataclasses.dataclass(frozen=True)
class NetworkCells:
    """What a network run's table builder reads: the run, the table, one solver variant with its
    literature evaluation (``lit``) and BOP scores (``scores``), the dataset, the mode ("demo" or
    "real"), the provenance text and the label suffix (", <detections>") of its rows / columns."""

    run: RunSpec
    table: str
    variant: str
    lit: LiteratureResult
    scores: Mapping[str, Any]
    dataset: BopDataset
    mode: str
    data: str
    suffix: str

    def record(self, row: str, column: str, value: float | None, **labels: str | None) -> dict[str, Any]:
        return _record(self.table, row, column, value, self.mode, self.data, self.run.id, **labels)


def _tab1_network(c: NetworkCells) -> list[dict[str, Any]]:
    if c.variant not in TABLE1_IDS:
        return []
    # Its own column: the simulated study measures the same rows.
    return [c.record(c.variant, f"add_s_{c.mode}_network", 100.0 * c.lit.add_s_recall.pooled,
                     column_label=f"ADD(-S), {c.mode} network{c.suffix}")]


def _tab3_network(c: NetworkCells) -> list[dict[str, Any]]:
    if c.variant != "A2":
        return []
    names = c.dataset.params.obj_names
    return [c.record(names.get(obj_id, str(obj_id)), "hipose", 100.0 * value)
            for obj_id, value in c.lit.add_s_recall.per_object.items()]


def _tab4_network(c: NetworkCells) -> list[dict[str, Any]]:
    if c.variant != "A2":
        return []
    label = f"HiPose (this toolkit{c.suffix})"
    return [c.record("hipose_bop", "auc_adds", 100.0 * c.lit.auc_adds.pooled, row_label=label),
            c.record("hipose_bop", "auc_add", 100.0 * c.lit.auc_add_s.pooled, row_label=label)]


def _tab5_network(c: NetworkCells) -> list[dict[str, Any]]:
    if c.variant != "A2":
        return []
    ar = c.scores.get("bop19_average_recall")
    label = f"HiPose (this toolkit{c.suffix})"
    name = c.dataset.name
    records = [c.record("hipose_bop", name, None if ar is None else 100 * ar, row_label=label, column_label=name)]
    # The demo's time per image depends on the machine and its load: it stays in the run's summary
    # (results/demo/summary.json, bop_scores), out of the tracked tables, so that rerunning
    # `make reproduce-tables` rewrites reports/ byte for byte. A real run reports it as the paper does.
    if c.mode != "demo":
        records.append(c.record("hipose_bop", "time_s", c.scores.get("bop19_average_time_per_image"), row_label=label))
    return records


# Table id -> its cells from one solver variant of a network run; the literature tables first, then
# those of the BOP scores (the order in which a variant's cells are stored). Tables of the demo
# network's solver study (Tab. 2, Fig. 4) come from _demo_network_study_records.
NETWORK_TABLES: dict[str, Callable[[NetworkCells], list[dict[str, Any]]]] = {
    "tab1_ablation": _tab1_network,
    "tab3_lmo_add": _tab3_network,
    "tab4_ycbv_auc": _tab4_network,
    "tab5_bop": _tab5_network,
}
_BOP_SCORE_TABLES = ("tab5_bop",)


def _network_records(run: RunSpec, summary: Any, dataset: BopDataset, split: str, mode: str,
                     data: str, image_set: str = "bop19", tag: str = "") -> list[dict[str, Any]]:
    """Measured cells of a network run; ``tag`` (detections label, "oracle", "optimistic") goes into
    the row / column labels so a table says what each measured cell was made with."""
    records: list[dict[str, Any]] = []
    suffix = f", {tag}" if tag else ""
    tables = [t for t in run.tables if t in NETWORK_TABLES and t not in _BOP_SCORE_TABLES]
    tables += [t for t in _BOP_SCORE_TABLES if t in run.tables]
    for variant, csv_path in summary["csv_paths"].items():
        lit = evaluate_literature(csv_path, dataset.root, dataset.name, split, progress=False, image_set=image_set)
        scores = summary["scores"].get(variant, {})
        for table in tables:
            cells = NetworkCells(run, table, variant, lit, scores, dataset, mode, data, suffix)
            records += NETWORK_TABLES[table](cells)
    return records


def _demo_network_study_records(run: RunSpec, run_dir: Path, dataset: BopDataset, data: str,
                                seed: int) -> list[dict[str, Any]]:
    """Table 2 (precision per pruning level of A2) and Figure 4 (ADD(-S) per initial bit) measured on
    the demo network's own per-point outputs (``solvers.study``: records matched to their GT instance,
    every solver run on them), so those tables get a "demo network" row / column too."""
    wanted = [t for t in ("tab2_outlier_precision", "fig4_initial_bit") if t in run.tables]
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
                                       run.id, row_label=label))
            records.append(_record("tab2_outlier_precision", row, "final", 100 * chosen.final, "demo", data,
                                   run.id, row_label=label))
    if "fig4_initial_bit" in wanted:
        for variant, comparison_row in by_variant.items():
            if variant.startswith("bit"):
                records.append(_record("fig4_initial_bit", variant[3:], "demo_network",
                                       comparison_row.add_s_recall_pct, "demo", data, run.id,
                                       column_label="ADD(-S), demo network (oracle boxes)"))
    return records


def _real_env(name: str, env: dict[str, str] | None = None) -> dict[str, str | None]:
    env = dict(os.environ) if env is None else env
    return {"datasets_root": env.get("HIPOSE_BOP_DATASETS"),
            "checkpoints": env.get(f"HIPOSE_BOP_CHECKPOINTS_{name.upper()}"),
            "detections": env.get(f"HIPOSE_BOP_DETECTIONS_{name.upper()}"),
            "detections_dir": env.get("HIPOSE_BOP_DETECTIONS_DIR")}


def _tag(metadata: dict[str, Any]) -> str:
    det = metadata.get("detections", {})
    tag = "oracle boxes" if det.get("kind") == "oracle" else f"{det.get('label')} detections"
    if "best_on_test_original" in set(metadata.get("selection", {}).values()):
        tag += ", best-on-test checkpoint: optimistic"
    return tag


def _network_run(run: RunSpec, datasets_root: Path, results_dir: Path, reports_dir: Path, seed: int,
                 demo_preset: str) -> tuple[list[dict[str, Any]], list[Path], str] | None:
    name = str(run.dataset)
    if name == "demo":
        demo_dir = results_dir / (run.results if run.results is not None else "demo")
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
    real_datasets_root, checkpoints = real["datasets_root"], real["checkpoints"]
    if not real_datasets_root or not checkpoints:
        _log(f"run {run.id}: skipped (set HIPOSE_BOP_DATASETS and HIPOSE_BOP_CHECKPOINTS_{name.upper()} "
             f"to measure it on real {name} data; `reproduce-tables --check-real` lists what it needs)")
        return None
    detections, image_set = run_sources(run)
    detections = real["detections"] or detections
    out_dir = results_dir / "real" / run.id
    config = RunConfig(datasets_root=Path(real_datasets_root), dataset=name, checkpoints=Path(checkpoints),
                       out_dir=out_dir, detections=detections,
                       detections_dir=Path(real["detections_dir"]) if real["detections_dir"] else None,
                       image_set=image_set, seed=seed,
                       solvers=tuple(run.solvers if run.solvers is not None else ["A2"]))
    run_summary = run_pipeline(config)
    dataset = BopDataset(Path(real_datasets_root), name)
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
    runs_file: str | Path | None = None,
    datasets_root: str | Path = "datasets",
    results_dir: str | Path = "results",
    reports_dir: str | Path = "reports",
    only: Sequence[str] | None = None,
    seed: int = 0,
    baselines_dir: str | Path | None = None,
) -> Any:
    """Re-run every declared run whose inputs changed and rebuild all tables and figures
    (``runs_file`` None: :data:`DEFAULT_RUNS_FILE`; ``baselines_dir`` None: the repository's ``baselines/``)."""
    spec = load_runs_file(runs_file)
    datasets_root, results_dir, reports_dir = Path(datasets_root), Path(results_dir), Path(reports_dir)
    measured_dir = results_dir / "measured"
    preset = spec.demo_dataset_preset
    demo_dataset = None
    for run in spec.runs:
        if only and run.id not in only:
            continue
        out_path = measured_dir / f"{run.id}.json"
        stamp = measured_dir / f"{run.id}.inputs"
        if run.kind == "simulated":
            demo_dataset = demo_dataset or _demo_dataset(datasets_root, preset, seed)
            inputs = run_inputs_hash(run, _dataset_files(demo_dataset))
            if out_path.is_file() and stamp.is_file() and stamp.read_text() == inputs:
                _log(f"run {run.id}: inputs unchanged, reusing {out_path}")
                continue
            start = time.perf_counter()
            records = _simulated_records(run, demo_dataset, seed)
        else:
            if run.dataset == "demo":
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
        _log(f"run {run.id}: {len(records)} measured cells in {time.perf_counter() - start:.1f} s")
    baselines = default_baselines_dir() if baselines_dir is None else Path(baselines_dir)
    result = build_tables(results_dir, baselines, reports_dir)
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
        data = load_torch_file(path, mmap=True)
        meta = data.get("meta", {}) if isinstance(data, dict) else {}
    except Exception as error:  # noqa: BLE001 - a dry run reports, it does not stop
        return file_sha256(path), f"unreadable checkpoint ({type(error).__name__})", "?"
    weights = meta.get("backbone_weights") or {}
    if weights:
        text = str(weights.get("choice")) + (f" sha256:{weights['sha256']}" if weights.get("sha256") else "")
    else:
        text = str(meta.get("config", {}).get("model", {}).get("backbone_weights") or "none") + " (not recorded)"
    return file_sha256(path), text, str(meta.get("selection", "last"))


def check_real(runs_file: str | Path | None = None, env: dict[str, str] | None = None) -> list[RealRunCheck]:
    """For each real network run of the runs file: what it would use and what is missing. Reads
    only file metadata and checkpoint headers (and hashes the checkpoint files); runs nothing."""
    spec = load_runs_file(runs_file)
    checks = []
    for run in spec.runs:
        if run.kind != "network" or run.dataset not in REAL_DATASETS:
            continue
        name = str(run.dataset)
        real = _real_env(name, env)
        detections, image_set = run_sources(run)
        detections = real["detections"] or detections
        missing: list[str] = []
        datasets_root = Path(real["datasets_root"]) if real["datasets_root"] else None
        dataset_path = None
        if datasets_root is None:
            missing.append("HIPOSE_BOP_DATASETS (a BOP datasets root) is not set")
        else:
            dataset_path = datasets_root / name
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
            default_detections_dir(datasets_root) if datasets_root is not None
            else Path("<HIPOSE_BOP_DATASETS>/detection_results"))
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
        checks.append(RealRunCheck(run.id, name, list(run.tables),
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
