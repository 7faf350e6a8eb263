"""``make demo``: the whole toolkit end to end on the embedded demo dataset, on a CPU.

Steps (each reuses what a previous run left, so a rerun after an interruption resumes):
1. generate ``datasets/demo`` (BOP layout) and validate it by reading it back;
2. encode every model (16-bit hierarchical codes, ``models_codes/``);
3. train the ``demo`` network preset (resumable checkpoints under ``results/demo/train``);
4. detections: GT-oracle boxes with seeded jitter, written as a HiPose dict-format detection file
   and read back through the detection adapter (so that path is exercised);
5. predict, solve with every Table-1 solver (plus the exact reference and ICP), write one BOP CSV
   per solver, check each submission and evaluate it with the BOP19 protocol;
6. compare all solvers on simulated predictions (the paper's error level), the outlier-removal
   precision per iteration, and the literature metric ADD(-S);
7. write the measured numbers for the tables and print a summary table.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hipose_bop.data import BopDataset, load_json
from hipose_bop.data.io import atomic_write, dumps_strict

__all__ = ["DemoRunConfig", "run_demo", "prepare_demo_dataset", "DEMO_SOLVERS"]

# Table 1 of the paper (A0 Kabsch, A1 RANSAC, A2 = HiPose, B0-B2 trust bands, C0 mean criterion),
# the exact reference of the original code, and ICP after HiPose.
DEMO_SOLVERS = ("hipose_reference", "A0", "A1", "A2", "B0", "B1", "B2", "C0", "hipose_fast", "hipose+icp")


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


def _log(message: str) -> None:
    print(f"[demo {time.strftime('%H:%M:%S')}] {message}", flush=True)


def prepare_demo_dataset(datasets_root: Path, preset: str = "default", seed: int = 0,
                         code_labels: bool = True, progress: bool = True) -> BopDataset:
    """The demo dataset under ``datasets_root``, (re)generated when its config changed, validated by
    reading it back, encoded, and (``code_labels``) with its training code labels cached."""
    from hipose_bop.data.demo import DemoConfig, generate_demo_dataset, validate_demo_dataset
    from hipose_bop.encoding import cache_code_labels, encode_dataset

    demo_config = DemoConfig.preset(preset, seed=seed)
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


def _train(config: DemoRunConfig, dataset: BopDataset) -> Path:
    from hipose_bop.train import load_config, train

    out_dir = config.results_dir / "train"
    overrides = [f"dataset.root={dataset.root}", f"dataset.name={dataset.name}", f"logging.out_dir={out_dir}",
                 f"schedule.seed={config.seed}", *config.train_overrides]
    train_config = load_config(config.train_preset, overrides)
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
    _log(f"training the '{config.train_preset}' preset ({train_config.schedule.iterations} iterations, "
         f"batch {train_config.schedule.batch_size}); resumable")
    run_dir = Path(train(train_config, resume=True))
    return run_dir / "model_final.pt"


def _write_detections(config: DemoRunConfig, dataset: BopDataset) -> Path:
    from hipose_bop.detections import save_detections_dict_atomic
    from hipose_bop.pipeline.run import load_run_detections

    # GT-oracle boxes with 10 % seeded jitter stand in for a detector; writing them in the HiPose
    # dict format and reading the file back exercises the detection-file path of real runs.
    detections = load_run_detections(dataset, dataset.params.test_split, "gt", gt_jitter_seed=config.seed)
    path = config.results_dir / f"gt-oracle-jitter_{dataset.name}-{dataset.params.test_split}.json"
    save_detections_dict_atomic(path, detections)
    _log(f"wrote {len(detections)} detections to {path}")
    return path


def _compare_simulated(config: DemoRunConfig, dataset: BopDataset) -> dict[str, Any]:
    from hipose_bop.solvers import (
        compare_solvers,
        expand_variant_names,
        get_preset,
        objects_from_dataset,
        simulate_dataset_predictions,
        write_comparison,
    )

    objects, sim_objects = objects_from_dataset(dataset, dataset.params.obj_ids)
    predictions = simulate_dataset_predictions(dataset, dataset.params.test_split, sim_objects,
                                               get_preset(config.simulation_preset), seed=config.seed)
    variants = expand_variant_names(["table1", "hipose_reference", "bit_sweep", "icp"])
    comparison = compare_solvers(predictions, variants, objects, seed=config.seed, progress=config.progress)
    out_dir = config.reports_dir / "solvers"
    write_comparison(comparison, str(out_dir), stem="demo_simulated")
    _log(f"solver comparison on simulated predictions written to {out_dir}")
    return {"comparison": comparison, "n_predictions": len(predictions)}


def run_demo(config: DemoRunConfig) -> dict[str, Any]:
    """Run the whole demo; returns the summary that is also written to ``results/demo/summary.json``."""
    from hipose_bop.pipeline.run import RunConfig, run
    from hipose_bop.results import validate_bop19_csv

    start = time.perf_counter()
    config.results_dir.mkdir(parents=True, exist_ok=True)
    dataset = prepare_demo_dataset(config.datasets_root, config.dataset_preset, config.seed, progress=config.progress)
    checkpoint = _train(config, dataset)
    detections_path = _write_detections(config, dataset)
    run_config = RunConfig(dataset_root=dataset.root, dataset=dataset.name, checkpoints=checkpoint,
                           out_dir=config.results_dir / "run", detections=str(detections_path),
                           solvers=config.solvers, min_score=0.5, seed=config.seed, n_workers=config.n_workers,
                           progress=config.progress)
    summary = run(run_config)
    problems = {variant: [str(p) for p in validate_bop19_csv(path)] for variant, path in summary.csv_paths.items()}
    bad = {v: p for v, p in problems.items() if p}
    if bad:
        raise ValueError(f"demo submissions failed check-submission: {json.dumps(bad, indent=1, allow_nan=False)}")
    _log(f"{len(summary.csv_paths)} submissions pass check-submission")
    from hipose_bop.eval.literature import evaluate_literature

    add_s = {variant: 100.0 * evaluate_literature(path, dataset.root, dataset.name, progress=False).add_s_recall.pooled
             for variant, path in summary.csv_paths.items()}
    simulated = _compare_simulated(config, dataset)
    result = {
        "dataset": str(dataset.path),
        "checkpoint": str(checkpoint),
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


def format_demo_summary(result: dict[str, Any], simulated_markdown: str) -> str:
    """The table ``make demo`` prints: BOP scores of the network run per solver, then the solver
    comparison on simulated predictions."""
    lines = ["", "## HiPose demo: trained network on the demo test split (GT-oracle boxes with jitter)", "",
             "| solver | ADD(-S) 0.1d (%) | AR | AR_VSD | AR_MSSD | AR_MSPD | failures | time/image (s) |",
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
    lines += ["", "## Solvers on simulated predictions (paper_lmo error model)", "", simulated_markdown,
              "", f"demo finished in {result['wall_s']} s; details: results/demo/summary.json", ""]
    return "\n".join(lines)


def load_demo_summary(results_dir: str | Path) -> dict[str, Any]:
    return load_json(Path(results_dir) / "summary.json")
