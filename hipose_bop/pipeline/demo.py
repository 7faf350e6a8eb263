"""``make demo``: the whole toolkit end to end on the embedded demo dataset, on a CPU.

Steps (each reuses what a previous run left, so a rerun after an interruption resumes):
1. generate ``datasets/demo`` (BOP layout) and validate it by reading it back;
2. encode every model (16-bit hierarchical codes, ``models_codes/``);
3. train the ``demo`` network preset from scratch, a short run that shows training works (resumable
   checkpoints under ``results/demo/train``);
4. detections: GT-oracle boxes with seeded jitter, written as a HiPose dict-format detection file
   and read back through the detection adapter (so that path is exercised);
5. predict with the SHIPPED demo network (``hipose_bop/assets/demo_network.pt``, checked against the
   SHA-256 of its model card), solve with every Table-1 solver (plus the exact reference and ICP), write
   one BOP CSV per solver, check each submission and evaluate it with the BOP19 protocol; the held-out
   bit accuracy of the short run and of the shipped model side by side;
6. compare all solvers on simulated predictions (the paper's error level), the outlier-removal
   precision per iteration, and the literature metric ADD(-S) (``reports/solvers/demo_simulated*``
   without timings, so a rerun leaves them unchanged; ``results/demo/solvers/`` with them);
7. write the measured numbers for the tables and print a summary table.

``DemoRunConfig(network="trained")`` uses the short run's network instead of the shipped one;
``retrain=True`` (``hipose-bop demo --retrain``) reproduces the shipped model: its dataset preset
(``demo_network``), its training preset (``hipose_bop/configs/demo_network.yaml``, the shipped run's
config and step count), then checks the result against the shipped weights.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from hipose_bop.data import BopDataset, load_json
from hipose_bop.data.io import atomic_write, dumps_strict
from hipose_bop.detections import save_detections_dict_atomic
from hipose_bop.encoding import cache_code_labels, encode_dataset
from hipose_bop.eval.literature import evaluate_literature
from hipose_bop.model.convert import load_checkpoint_file
from hipose_bop.model.shipped import load_shipped_checkpoint, verify_shipped_checkpoint
from hipose_bop.pipeline.predict import load_networks, predict_split
from hipose_bop.pipeline.run import RunConfig, load_run_detections, run
from hipose_bop.results import validate_bop19_csv
from hipose_bop.solvers import (
    SimulationConfig,
    SolverComparison,
    compare_solvers,
    expand_variant_names,
    objects_from_dataset,
    simulate_dataset_predictions,
    write_comparison,
)
from hipose_bop.solvers.error_stats import bit_accuracy_per_level
from hipose_bop.solvers.study import attach_gt, load_prediction_dir
from hipose_bop.solvers.variants import TABLE1_IDS
from hipose_bop.synth import DemoConfig, generate_demo_dataset, validate_demo_dataset
from hipose_bop.train import load_config, train

__all__ = ["DemoRunConfig", "run_demo", "prepare_demo_dataset", "held_out_bit_accuracy", "compare_with_shipped",
           "write_simulated_comparison",
           "DEMO_SOLVERS", "SHIPPED_DEMO_NETWORK", "SHIPPED_DATASET_PRESET", "SHIPPED_TRAIN_PRESET"]

# Table 1 of the paper (A0 Kabsch, A1 RANSAC, A2 = HiPose, B0-B2 trust bands, C0 mean criterion),
# the exact reference of the original code, and ICP after HiPose.
DEMO_SOLVERS = ("hipose_reference", *TABLE1_IDS, "hipose_fast", "hipose+icp")

# The committed demo network (model card: demo_network.card.json beside it) and how it was made:
# the demo dataset preset `demo_network` (the default test split, 40 training scenes) and the train
# preset of the same name (hipose_bop/configs/demo_network.yaml).
SHIPPED_DEMO_NETWORK = Path(__file__).resolve().parents[1] / "assets" / "demo_network.pt"
SHIPPED_DATASET_PRESET = "demo_network"
SHIPPED_TRAIN_PRESET = "demo_network"
NETWORK_CHOICES = ("shipped", "trained")
SIMULATED_STEM = "demo_simulated"  # file stem of the simulated solver comparison (write_simulated_comparison)


@dataclass(frozen=True)
class DemoRunConfig:
    datasets_root: Path = Path("datasets")
    results_dir: Path = Path("results/demo")
    reports_dir: Path = Path("reports")
    dataset_preset: str = "default"
    train_preset: str = "demo"
    train_overrides: tuple[str, ...] = ()
    solvers: tuple[str, ...] = DEMO_SOLVERS
    simulation_preset: str = "paper_lmo"
    seed: int = 0
    n_workers: int | None = None
    progress: bool = True
    network: str = "shipped"  # the network of the results table: "shipped" or "trained" (the short run)
    retrain: bool = False  # reproduce the shipped model (hours on a CPU) and use it
    shipped_checkpoint: Path = SHIPPED_DEMO_NETWORK

    def __post_init__(self) -> None:
        if self.network not in NETWORK_CHOICES:
            raise ValueError(f"demo: network must be one of {NETWORK_CHOICES}; got {self.network!r}")


def _log(message: str) -> None:
    print(f"[demo {time.strftime('%H:%M:%S')}] {message}", flush=True)


def prepare_demo_dataset(datasets_root: Path, preset: str = "default", seed: int = 0,
                         code_labels: bool = True, progress: bool = True,
                         demo_config: DemoConfig | None = None) -> BopDataset:
    """The demo dataset under ``datasets_root``, (re)generated when its config changed, validated by
    reading it back, encoded, and (``code_labels``) with its training code labels cached.
    ``demo_config`` replaces the preset (and seed) by a whole config."""
    demo_config = demo_config or DemoConfig.preset(preset, seed=seed)
    path = Path(datasets_root) / demo_config.name
    stamp = path / "demo_config.json"
    wanted = json.dumps(demo_config.to_json(), sort_keys=True, default=str, allow_nan=False)
    if stamp.is_file() and stamp.read_text() == wanted:
        _log(f"dataset {path} is up to date")
    else:
        _log(f"generating the demo dataset ({preset} preset) into {path}")
        generate_demo_dataset(datasets_root, demo_config, progress=progress)
        with atomic_write(stamp) as handle:
            handle.write(wanted)
    problems = validate_demo_dataset(datasets_root, demo_config.name, recompute_gt_info=False)
    if problems:
        raise ValueError(f"{path}: the generated demo dataset is invalid:\n" + "\n".join(problems))
    _log("dataset validated (every file read back)")
    dataset = BopDataset(datasets_root, demo_config.name)
    encode_dataset(dataset, seed=seed, progress=progress)
    _log("models encoded (models_codes/)")
    if code_labels:
        written = cache_code_labels(dataset, "train_pbr", progress=progress)
        _log(f"training code labels cached (train_pbr_GT/, {written} new)")
    return dataset


def _train(config: DemoRunConfig, dataset: BopDataset, preset: str | None = None) -> Path:
    preset = preset or config.train_preset
    out_dir = config.results_dir / "train"
    overrides = [f"dataset.root={dataset.root}", f"dataset.name={dataset.name}", f"logging.out_dir={out_dir}",
                 f"schedule.seed={config.seed}", *config.train_overrides]
    train_config = load_config(preset, overrides)
    run_dir = Path(out_dir) / (train_config.logging.run_name or train_config.name)
    final = run_dir / "model_final.pt"
    stamp = run_dir / "demo_train_config.json"  # the config this run folder was started with
    wanted = json.dumps(dataclasses.asdict(train_config), sort_keys=True, default=str, allow_nan=False)
    if stamp.is_file() and stamp.read_text() == wanted:
        if final.is_file():
            _log(f"trained model found: {final}")
            return final
        _log("resuming the interrupted training from its newest checkpoint")
    else:
        if run_dir.exists():
            # Checkpoints of another config (or of an unknown one) must not be resumed.
            _log(f"training config changed: starting afresh (removing {run_dir})")
            shutil.rmtree(run_dir)
        run_dir.mkdir(parents=True)
        with atomic_write(stamp) as handle:
            handle.write(wanted)
    _log(f"training the '{preset}' preset ({train_config.schedule.iterations} iterations, "
         f"batch {train_config.schedule.batch_size}); resumable")
    run_dir = Path(train(train_config, resume=True))
    return run_dir / "model_final.pt"


def _write_detections(config: DemoRunConfig, dataset: BopDataset) -> Path:
    # GT-oracle boxes with 10 % seeded jitter stand in for a detector; writing them in the HiPose
    # dict format and reading the file back exercises the detection-file path of real runs.
    detections = load_run_detections(dataset, dataset.params.test_split, "gt", gt_jitter_seed=config.seed)
    path = config.results_dir / f"gt-oracle-jitter_{dataset.name}-{dataset.params.test_split}.json"
    save_detections_dict_atomic(path, detections)
    _log(f"wrote {len(detections)} detections to {path}")
    return path


def write_simulated_comparison(comparison: SolverComparison, results_dir: Path, reports_dir: Path) -> list[str]:
    """The simulated solver comparison as ``solvers/demo_simulated{.csv,_precision.csv,.md}`` twice: the run's
    copy under ``results_dir`` with the time columns, the tracked copy under ``reports_dir`` without them.
    Timings differ on every run; everything else is fixed by the seed, so a rerun of the demo leaves the
    tracked files unchanged byte for byte. Returns the paths written."""
    paths = write_comparison(comparison, str(Path(results_dir) / "solvers"), stem=SIMULATED_STEM)
    paths += write_comparison(comparison, str(Path(reports_dir) / "solvers"), stem=SIMULATED_STEM, timings=False)
    _log(f"solver comparison on simulated predictions written to {Path(reports_dir) / 'solvers'} "
         f"(with timings: {Path(results_dir) / 'solvers'})")
    return paths


def _compare_simulated(config: DemoRunConfig, dataset: BopDataset) -> dict[str, Any]:
    objects, sim_objects = objects_from_dataset(dataset, dataset.params.obj_ids)
    predictions = simulate_dataset_predictions(dataset, dataset.params.test_split, sim_objects,
                                               SimulationConfig.preset(config.simulation_preset), seed=config.seed)
    variants = expand_variant_names(["table1", "hipose_reference", "bit_sweep", "icp"])
    comparison = compare_solvers(predictions, variants, objects, seed=config.seed, progress=config.progress)
    write_simulated_comparison(comparison, config.results_dir, config.reports_dir)
    return {"comparison": comparison, "n_predictions": len(predictions)}


def held_out_bit_accuracy(dataset: BopDataset, split: str, predictions: Sequence[Any]) -> list[float]:
    """(16,) bit accuracy per level of a network's predictions on a held-out split: the records get
    their GT instance (``solvers.study.attach_gt``) and each object point its GT code (the code of the
    nearest encoding vertex, ``solvers.error_stats``)."""
    records = attach_gt(list(predictions), dataset, split)
    _, sim_objects = objects_from_dataset(dataset, sorted({p.obj_id for p in records}))
    return [float(v) for v in bit_accuracy_per_level(records, sim_objects)]


def compare_with_shipped(checkpoint: Path, shipped: Path) -> dict[str, Any]:
    """Does a (re)trained checkpoint give the shipped weights? Compares the fp16-rounded weights with
    the shipped fp16 state dict (verified against its card first): number of tensors that differ and
    the largest absolute difference."""
    reference = load_shipped_checkpoint(shipped)
    state = load_checkpoint_file(checkpoint)["model_state_dict"]
    differing, max_abs = 0, 0.0
    for name, value in reference.state_dict.items():
        mine = state[name]
        if mine.is_floating_point():
            mine = mine.half().float()
        if not torch.equal(mine.to(value.dtype), value):
            differing += 1
            max_abs = max(max_abs, float((mine.to(value.dtype) - value).abs().max()))
    return {"shipped": str(shipped), "checkpoint": str(checkpoint), "n_tensors": len(reference.state_dict),
            "n_tensors_differing": differing, "max_abs_diff": max_abs, "identical": differing == 0,
            "shipped_steps": reference.card.get("steps")}


def _network_for_results(config: DemoRunConfig, dataset: BopDataset) -> tuple[Path, Path | None, dict[str, Any]]:
    """(checkpoint of the results table, checkpoint of the short run or None, facts for the summary)."""
    if config.retrain:
        checkpoint = _train(config, dataset, SHIPPED_TRAIN_PRESET)
        facts: dict[str, Any] = {"network": "retrained", "retrain_check": compare_with_shipped(
            checkpoint, config.shipped_checkpoint)}
        check = facts["retrain_check"]
        _log(f"retrained model vs shipped {config.shipped_checkpoint.name}: "
             + ("identical weights (fp16)" if check["identical"] else
                f"{check['n_tensors_differing']} of {check['n_tensors']} tensors differ "
                f"(max |diff| {check['max_abs_diff']:.3g}; same seed gives the same numbers only on the same "
                "device type)"))
        return checkpoint, None, facts
    short = _train(config, dataset)
    if config.network == "trained":
        return short, short, {"network": "trained (the short run)"}

    card = verify_shipped_checkpoint(config.shipped_checkpoint)  # refuses a corrupt or edited file
    _log(f"shipped demo network {config.shipped_checkpoint} (sha256 {card['sha256'][:12]}..., {card['steps']} steps "
         f"on {card['machine']}) gives the results table")
    return config.shipped_checkpoint, short, {"network": "shipped", "shipped_card": {
        k: card.get(k) for k in ("file", "sha256", "bytes", "steps", "wall_time_s", "machine", "commit", "command")}}


def run_demo(config: DemoRunConfig) -> dict[str, Any]:
    """Run the whole demo; returns the summary that is also written to ``results/demo/summary.json``."""
    start = time.perf_counter()
    config.results_dir.mkdir(parents=True, exist_ok=True)
    preset = SHIPPED_DATASET_PRESET if config.retrain else config.dataset_preset
    dataset = prepare_demo_dataset(config.datasets_root, preset, config.seed, progress=config.progress)
    checkpoint, short_checkpoint, network_facts = _network_for_results(config, dataset)
    detections_path = _write_detections(config, dataset)
    run_config = RunConfig(datasets_root=dataset.root, dataset=dataset.name, checkpoints=checkpoint,
                           out_dir=config.results_dir / "run", detections=str(detections_path),
                           solvers=config.solvers, min_score=0.5, seed=config.seed, n_workers=config.n_workers,
                           progress=config.progress)
    summary = run(run_config)
    problems = {variant: [str(p) for p in validate_bop19_csv(path)] for variant, path in summary.csv_paths.items()}
    bad = {v: p for v, p in problems.items() if p}
    if bad:
        raise ValueError(f"demo submissions failed check-submission: {json.dumps(bad, indent=1, allow_nan=False)}")
    _log(f"{len(summary.csv_paths)} submissions pass check-submission")

    add_s = {variant: 100.0 * evaluate_literature(path, dataset.root, dataset.name, progress=False).add_s_recall.pooled
             for variant, path in summary.csv_paths.items()}
    test_split = dataset.params.test_split

    bit_accuracy = {network_facts["network"]: held_out_bit_accuracy(
        dataset, test_split, load_prediction_dir(run_config.out_dir))}
    if short_checkpoint is not None and short_checkpoint != checkpoint:
        # The short run on the same boxes, for the side-by-side bit accuracy (predictions are cached).
        detections = load_run_detections(dataset, test_split, str(detections_path), min_score=0.5)
        items = predict_split(dataset, test_split, detections, load_networks(short_checkpoint),
                              config.results_dir / "short_run", seed=config.seed, progress=False)
        bit_accuracy["trained (the short run)"] = held_out_bit_accuracy(
            dataset, test_split, [p for item in items for p in item.predictions])
    simulated = _compare_simulated(config, dataset)
    result = {
        "dataset": str(dataset.path),
        "checkpoint": str(checkpoint),
        "short_run_checkpoint": None if short_checkpoint is None else str(short_checkpoint),
        **network_facts,
        "held_out_bit_accuracy": bit_accuracy,
        "detections": str(detections_path),
        "n_images": summary.n_images,
        "n_predictions": summary.n_predictions,
        "csv_paths": {k: str(v) for k, v in summary.csv_paths.items()},
        "bop_scores": summary.scores,
        "add_s_recall_pct": add_s,
        "failures": summary.failures,
        "simulated_comparison": simulated["comparison"].rows_csv(),
        "wall_s": round(time.perf_counter() - start, 1),
        "config": {k: str(v) if isinstance(v, Path) else v for k, v in dataclasses.asdict(config).items()},
    }
    with atomic_write(config.results_dir / "summary.json") as handle:
        handle.write(dumps_strict(result, where=str(config.results_dir / "summary.json"), indent=2, default=str))
    print(format_demo_summary(result, simulated["comparison"].to_markdown()))
    return result


def _bit_accuracy_lines(bit_accuracy: dict[str, list[float]]) -> list[str]:
    """Held-out bit accuracy per network: bit 0, mean of bits 0-5 and of bits 6-9 (the targets' groups)."""
    lines = ["| network | bit 0 | bits 0-5 (mean) | bits 6-9 (mean) | bits 10-15 (mean) |", "|---|---|---|---|---|"]
    for name, acc in bit_accuracy.items():
        groups = (acc[0], sum(acc[0:6]) / 6, sum(acc[6:10]) / 4, sum(acc[10:16]) / 6)
        lines.append(f"| {name} | " + " | ".join(f"{g:.3f}" for g in groups) + " |")
    return lines


def format_demo_summary(result: dict[str, Any], simulated_markdown: str) -> str:
    """The table ``make demo`` prints: held-out bit accuracy of the networks, BOP scores of the network
    run per solver, then the solver comparison on simulated predictions."""
    network = result.get("network", "trained")
    lines = ["", f"## HiPose demo: the {network} network on the demo test split (GT-oracle boxes with jitter)", ""]
    if result.get("held_out_bit_accuracy"):
        lines += ["Held-out bit accuracy (demo test split, object points):", "",
                  *_bit_accuracy_lines(result["held_out_bit_accuracy"]), ""]
    lines += ["| solver | ADD(-S) 0.1d (%) | AR | AR_VSD | AR_MSSD | AR_MSPD | failures | time/image (s) |",
              "|---|---|---|---|---|---|---|---|"]
    keys = ("bop19_average_recall", "bop19_average_recall_vsd", "bop19_average_recall_mssd",
            "bop19_average_recall_mspd")
    for variant, scores in result["bop_scores"].items():
        cells = [f"{scores[k]:.3f}" if isinstance(scores.get(k), (int, float)) else "—" for k in keys]
        time_s = scores.get("bop19_average_time_per_image")
        time_text = f"{time_s:.3f}" if isinstance(time_s, (int, float)) else "—"
        add_s = result.get("add_s_recall_pct", {}).get(variant)
        add_text = f"{add_s:.1f}" if isinstance(add_s, (int, float)) else "—"
        lines.append(f"| {variant} | {add_text} | {' | '.join(cells)} | {result['failures'].get(variant, 0)} | "
                     f"{time_text} |")
    preset = result.get("config", {}).get("simulation_preset", "paper_lmo")
    lines += ["", f"## Solvers on simulated predictions ({preset} error model)", "", simulated_markdown,
              "", f"demo finished in {result['wall_s']} s; details: results/demo/summary.json", ""]
    return "\n".join(lines)


def load_demo_summary(results_dir: str | Path) -> dict[str, Any]:
    return load_json(Path(results_dir) / "summary.json")
