"""Demo network benchmark: training curve, held-out bit accuracy per level, every solver on the network's
real outputs (ADD(-S) with bootstrap intervals, BOP19 AR, rotation / translation error), and the
simulator fitted on the validation images against the network, per solver and per pruning iteration.

Steps (all seeded; boxes are the GT-oracle boxes with 10 % jitter that ``make demo`` uses):
1. the learning curve from the run's ``train.csv`` / ``val.csv``;
2. ``hipose-bop run`` on the test split with every solver (predictions + BOP CSVs + BOP19 scores);
3. predictions on the run's validation images (``split_train_val`` of the training split: the
   images the training loop held out), the error statistics there and the fitted simulator;
4. the solver study (``hipose_bop.solvers.study``) on the test predictions, and the same study on
   simulated outputs (``simulate_like``: same points and poses, fitted error model); the gaps.

Usage: ``.venv/bin/python benchmarks/bench_demo_network.py --datasets-root DIR --run-dir RUN
[--checkpoint FILE] [--quick]``. The checkpoint defaults to the shipped model
(``hipose_bop/assets/demo_network.pt``, checked against its model card's SHA-256) or, when that
is absent, to ``RUN/checkpoints/model_final.pt``. ``--quick``: Table-1 solvers plus the reference and
ICP (no bit sweep), AR for A0 / A1 / A2 only, 8 validation images, 500 bootstrap resamples.
Prints a table and writes ``reports/bench_demo_network.json``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from hipose_bop.data.io import dumps_strict  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "hipose_bop" / "assets" / "demo_network.pt"
FULL_VARIANTS = ["table1", "hipose_reference", "hipose+icp", "bit_sweep"]
QUICK_VARIANTS = ["table1", "hipose_reference", "hipose+icp"]


def validation_images(run_dir: Path, obj_ids: list[int], datasets_root: Path,
                      dataset: str) -> tuple[list[tuple[int, int]], str]:
    """The (scene, im) the training run held out for validation (same records, fraction and seed),
    and the training split's name."""
    import dataclasses

    from hipose_bop.train.config import load_config
    from hipose_bop.train.dataset import BopFrameSource, split_train_val

    config = load_config(run_dir / "config.yaml")
    ds_config = dataclasses.replace(config.dataset, root=str(datasets_root), name=dataset)
    _, val = split_train_val(BopFrameSource(ds_config, obj_ids).instances(), ds_config.val_fraction,
                             config.schedule.seed)
    return sorted({(r.scene_id, r.im_id) for r in val}), ds_config.split


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets-root", type=Path, required=True)
    parser.add_argument("--dataset", default="demo")
    parser.add_argument("--run-dir", type=Path, required=True, help="training run folder (train.csv, config.yaml)")
    parser.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped model, else the run's")
    parser.add_argument("--work-dir", type=Path, default=Path("results/bench_demo_network"))
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=None, help="evaluation worker processes")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--no-ar", action="store_true", help="skip the BOP19 evaluation")
    parser.add_argument("--out", type=Path, default=REPO / "reports" / "bench_demo_network.json")
    parser.add_argument("--export-to", type=Path, default=None,
                        help="after measuring, write the checkpoint as a shipped fp16 .pt + model card here "
                        "(e.g. hipose_bop/assets/demo_network.pt) with these held-out metrics")
    parser.add_argument("--train-command", default=None, help="the training command, for the model card")
    parser.add_argument("--machine", default=None, help="the machine that trained it, for the model card")
    parser.add_argument("--commit", default=None, help="commit of the training code (default: git HEAD)")
    parser.add_argument("--write-presets", action="store_true",
                        help="write the fitted simulator as the preset hipose_bop/assets/sim_demo_network.json and "
                        "its error_scale-scaled version (first-iteration precision 66.1 %%, the paper's Table 2) as "
                        "hipose_bop/assets/sim_paper_lmo_fitted.json")
    args = parser.parse_args()
    if args.export_to is not None and (args.train_command is None or args.machine is None):
        parser.error("--export-to needs --train-command and --machine (they go into the model card)")

    from hipose_bop.data import BopDataset
    from hipose_bop.data.io import atomic_write
    from hipose_bop.model.shipped import read_learning_curve, verify_shipped_checkpoint
    from hipose_bop.pipeline import RunConfig, run
    from hipose_bop.pipeline.predict import load_networks, predict_split
    from hipose_bop.pipeline.run import load_run_detections
    from hipose_bop.solvers import error_stats, study
    from hipose_bop.solvers.compare import objects_from_dataset
    from hipose_bop.solvers.simulate import config_to_dict
    from hipose_bop.solvers.variants import expand_variant_names

    start = time.perf_counter()
    checkpoint = args.checkpoint or (SHIPPED if SHIPPED.is_file() else args.run_dir / "checkpoints" / "model_final.pt")
    if args.export_to is not None:
        # Export first and measure the shipped fp16 weights themselves; the metrics go into the card at the end.
        from hipose_bop.model.shipped import export_shipped_checkpoint

        export_shipped_checkpoint(checkpoint, args.export_to, command=args.train_command, run_dir=args.run_dir,
                                  machine=args.machine, commit=args.commit)
        checkpoint = args.export_to
    card = None
    if checkpoint.with_name(checkpoint.stem + ".card.json").is_file():
        card = verify_shipped_checkpoint(checkpoint)  # refuses a corrupt or edited file
    networks = load_networks(checkpoint, device=args.device)
    obj_ids = sorted(networks)
    dataset = BopDataset(args.datasets_root, args.dataset)
    test_split = dataset.params.test_split
    variants = QUICK_VARIANTS if args.quick else FULL_VARIANTS
    n_boot = 500 if args.quick else 2000
    names = expand_variant_names(variants)

    # 2. test split: predictions, CSVs and BOP19 scores in one resumable run.
    ar_solvers = ["A0", "A1", "A2"] if args.quick else names
    run_dir = args.work_dir / "test_run"
    summary = run(RunConfig(
        dataset_root=args.datasets_root, dataset=args.dataset, checkpoints=checkpoint, out_dir=run_dir,
        detections="gt", gt_jitter_seed=args.seed, solvers=tuple(ar_solvers), seed=args.seed, device=args.device,
        evaluate=not args.no_ar, n_workers=args.workers, progress=False,
    ))
    test_preds = study.attach_gt(study.load_prediction_dir(run_dir), dataset, test_split)
    solver_objects, sim_objects = objects_from_dataset(dataset, obj_ids)

    # 3. validation images of the training run: fit the simulator there.
    val_images, train_split = validation_images(args.run_dir, obj_ids, args.datasets_root, args.dataset)
    if args.quick:
        val_images = val_images[:8]
    val_detections = load_run_detections(dataset, train_split, "gt", image_set="test_all", gt_jitter_seed=args.seed)
    val_items = predict_split(dataset, train_split, val_detections, networks, args.work_dir / "val",
                              images=val_images, seed=args.seed, device=args.device, progress=False)
    val_preds = study.attach_gt([p for item in val_items for p in item.predictions], dataset, train_split)
    stats = error_stats.measure_error_statistics(val_preds, sim_objects)
    fitted = error_stats.fit_simulation_config(stats, name="demo_network")
    test_stats = error_stats.measure_error_statistics(test_preds, sim_objects)

    # 4. solver studies: network and fitted simulator on the same instances.
    network = study.run_solver_study(test_preds, solver_objects, variants, n_boot=n_boot, seed=args.seed,
                                     progress=False)
    simulated = study.run_solver_study(error_stats.simulate_like(test_preds, sim_objects, fitted, args.seed),
                                       solver_objects, variants, n_boot=n_boot, seed=args.seed, progress=False)
    gaps = study.simulator_gaps(network, simulated)
    per_object = error_stats.fit_per_object(val_preds, sim_objects, name="demo_network")
    simulated_obj = study.run_solver_study(error_stats.simulate_like(test_preds, sim_objects, per_object, args.seed),
                                           solver_objects, variants, n_boot=n_boot, seed=args.seed, progress=False)
    gaps_obj = study.simulator_gaps(network, simulated_obj)
    # The fitted model scaled (error_scale only) to the paper's first-iteration precision, bisected on the
    # validation records (never on the test split); then the same study on the test records.
    scaled, scaled_precision = error_stats.scale_to_precision(val_preds, sim_objects, fitted, 0.661, seed=args.seed)
    scaled = dataclasses.replace(scaled, name="paper_lmo_fitted")
    simulated_scaled = study.run_solver_study(error_stats.simulate_like(test_preds, sim_objects, scaled, args.seed),
                                              solver_objects, variants, n_boot=n_boot, seed=args.seed, progress=False)
    if args.write_presets:
        assets = REPO / "hipose_bop" / "assets"
        source = (f"{checkpoint.name} on its {len(val_images)} validation images ({args.dataset} {train_split}, "
                  f"seed {args.seed})")
        how = {fitted.name: f"fitted to the shipped demo network's measured error statistics ({source}; "
                            "error_stats.fit_simulation_config, benchmarks/bench_demo_network.py)",
               scaled.name: f"the demo_network fit with error_scale {scaled.error_scale}, bisected on the same "
                            f"validation records to the paper's 66.1 % first-iteration precision "
                            f"(reached {100 * scaled_precision:.1f} %; error_stats.scale_to_precision)"}
        for config in (fitted, scaled):
            with atomic_write(assets / f"sim_{config.name}.json") as handle:
                handle.write(dumps_strict({"config": config_to_dict(config), "how_fitted": how[config.name]},
                                          indent=1))
    paper = study.paper_numbers(REPO / "baselines")
    notes = [f"demo network: {checkpoint.name} on {args.dataset} {test_split}, GT-oracle boxes with 10 % jitter",
             f"fitted simulator: the measured error model of hipose_bop.solvers.simulate, each field set to the "
             f"network's statistic on the {len(val_images)} validation images of the run (fit_simulation_config), "
             "simulated on the points and GT poses of the test records (simulate_like)",
             "fitted per object: the same, one fit per object (fit_per_object)"]
    notes.append(f"fitted, scaled to 66.1 %: the fitted model with error_scale {scaled.error_scale} (bisected on the "
                 f"validation records to a first-iteration precision of {100 * scaled_precision:.1f} %)")
    markdown = study.study_to_markdown(network, paper, "demo network",
                                       {"fitted simulator": simulated, "fitted per object": simulated_obj,
                                        "fitted, scaled to 66.1 %": simulated_scaled}, notes)

    ar = {v: s.get("bop19_average_recall") for v, s in summary.scores.items()}
    report = {
        "checkpoint": str(checkpoint), "checkpoint_sha256": card.get("sha256") if card else None,
        "dataset": str(dataset.path), "test_split": test_split, "quick": args.quick, "seed": args.seed,
        "boxes": "GT-oracle boxes with 10 % seeded jitter (as make demo)",
        "machine": f"{platform.node()} ({platform.processor() or platform.machine()}), device {args.device}; "
                   "timings under shared load",
        "learning_curve": read_learning_curve(args.run_dir),
        "held_out_bit_accuracy_test": list(test_stats.bit_accuracy),
        "bit_accuracy_validation": list(stats.bit_accuracy),
        "bop19_ar": ar,
        "bop19_scores": summary.scores,
        "network": study.study_to_dict(network),
        "validation_images": [list(k) for k in val_images],
        "error_statistics_validation": stats.to_dict(),
        "error_statistics_test": test_stats.to_dict(),
        "fitted_simulator": config_to_dict(fitted),
        "simulated": study.study_to_dict(simulated),
        "simulator_gaps": gaps,
        "fitted_simulator_per_object": {str(k): config_to_dict(v) for k, v in per_object.items()},
        "simulated_per_object": study.study_to_dict(simulated_obj),
        "simulator_gaps_per_object": gaps_obj,
        "fitted_simulator_scaled": {**config_to_dict(scaled), "achieved_first_iteration_precision": scaled_precision},
        "simulated_scaled": study.study_to_dict(simulated_scaled),
        "wall_s": time.perf_counter() - start,
    }
    if args.export_to is not None:
        from hipose_bop.model.shipped import update_card_metrics

        held_out = {
            "split": f"{args.dataset} {test_split} (held-out scenes), GT-oracle boxes, 10 % jitter, seed {args.seed}",
            "measured_with": f"{checkpoint.name} (the shipped fp16 weights), benchmarks/bench_demo_network.py"
                             + (" --quick" if args.quick else ""),
            "bit_accuracy_per_level": list(test_stats.bit_accuracy),
            "add_s_pct": {v: [iv.value, iv.lo, iv.hi] for v, iv in network.add_s.items()},
            "bop19_ar": ar,
        }
        card = update_card_metrics(args.export_to, held_out)
        report["exported"] = {"path": str(args.export_to), "sha256": card["sha256"], "bytes": card["bytes"]}
        print(f"exported {args.export_to} ({card['bytes'] / 1e6:.1f} MB, sha256 {card['sha256'][:16]}...)")
    with atomic_write(args.out) as handle:
        handle.write(dumps_strict(report, indent=1))
    with atomic_write(args.out.with_suffix(".md")) as handle:
        handle.write(markdown)
    print("held-out bit accuracy (test): " + " ".join(f"{v:.3f}" for v in test_stats.bit_accuracy))
    print("| solver | ADD(-S) % [95 % CI] | AR | med. rot (deg) | med. trans (mm) | sim ADD(-S) % (gap) "
          "| sim per object (gap) |")
    print("|---|---|---|---|---|---|---|")
    for row in network.comparison.rows:
        iv, s, so = network.add_s[row.variant], simulated.add_s[row.variant], simulated_obj.add_s[row.variant]
        a = ar.get(row.variant)
        print(f"| {row.variant} | {iv.value:.1f} [{iv.lo:.1f}, {iv.hi:.1f}] | {'' if a is None else f'{a:.3f}'} | "
              f"{row.median_rot_err_deg:.1f} | {row.median_trans_err_mm:.1f} | {s.value:.1f} "
              f"({s.value - iv.value:+.1f}) | {so.value:.1f} ({so.value - iv.value:+.1f}) |")
    levels = zip(network.precision.get("A2", []), simulated.precision.get("A2", []),
                 simulated_scaled.precision.get("A2", []))
    print("A2 precision per iteration (network / fitted simulator / fitted, scaled to 66.1 %): "
          + ", ".join(f"{n.value:.1f}/{m.value:.1f}/{k.value:.1f}" for n, m, k in levels))
    print(f"max |sim - network| {gaps['max_abs_gap_pts']:.2f} points (per object "
          f"{gaps_obj['max_abs_gap_pts']:.2f}); within 3: {gaps['within']} (per object {gaps_obj['within']})")
    print(f"wrote {args.out} ({report['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
