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
Prints a table and writes ``reports/bench_demo_network.json``. The measuring is
:mod:`hipose_bop.pipeline.network_benchmark`; exporting the network and writing the package's assets
(model card, simulator presets) is ``scripts/ship_demo_network.py`` (``--export-to`` and
``--write-presets`` here are deprecated aliases of it, for one release).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from hipose_bop.data.io import dumps_strict  # noqa: E402
from hipose_bop.file_io import portable_path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "hipose_bop" / "assets" / "demo_network.pt"
TOOL = "benchmarks/bench_demo_network.py"
SHIP_SCRIPT = "scripts/ship_demo_network.py"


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
    # Deprecated (one release): exporting and writing the package's assets is scripts/ship_demo_network.py.
    parser.add_argument("--export-to", type=Path, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--train-command", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--machine", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--commit", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--write-presets", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.export_to is not None and (args.train_command is None or args.machine is None):
        parser.error("--export-to needs --train-command and --machine (they go into the model card)")
    if args.export_to is not None or args.write_presets:
        print(f"warning: --export-to / --write-presets are deprecated here: use {SHIP_SCRIPT} (same options)",
              file=sys.stderr)

    from hipose_bop.data.io import atomic_write
    from hipose_bop.model.shipped import verify_shipped_checkpoint
    from hipose_bop.pipeline.network_benchmark import (
        BenchmarkSettings,
        ShipSettings,
        measure_network,
        ship_network,
        write_fitted_presets,
    )
    from hipose_bop.solvers import study
    from hipose_bop.train.export import read_learning_curve

    start = time.perf_counter()
    checkpoint = args.checkpoint or (SHIPPED if SHIPPED.is_file() else args.run_dir / "checkpoints" / "model_final.pt")
    settings = BenchmarkSettings(
        datasets_root=args.datasets_root, run_dir=args.run_dir, checkpoint=checkpoint, dataset=args.dataset,
        work_dir=args.work_dir, device=args.device, seed=args.seed, workers=args.workers, quick=args.quick,
        evaluate=not args.no_ar)
    card = None
    if args.export_to is not None:
        # Export first and measure the shipped fp16 weights themselves; the metrics go into the card.
        measured, card = ship_network(settings, ShipSettings(args.export_to, args.train_command, args.machine,
                                                             args.commit), TOOL)
        checkpoint = args.export_to
    else:
        if checkpoint.with_name(checkpoint.stem + ".card.json").is_file():
            card = verify_shipped_checkpoint(checkpoint)  # refuses a corrupt or edited file
        measured = measure_network(settings)
    if args.write_presets:
        write_fitted_presets(measured, REPO / "hipose_bop" / "assets", TOOL)
    network, simulated, simulated_obj = measured.network, measured.simulated, measured.simulated_obj
    simulated_scaled, scaled, scaled_precision = measured.simulated_scaled, measured.scaled, measured.scaled_precision
    stats, test_stats, gaps, gaps_obj = measured.stats, measured.test_stats, measured.gaps, measured.gaps_obj
    dataset, test_split, val_images = measured.dataset, measured.test_split, measured.val_images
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

    ar = measured.ar
    report = {
        "checkpoint": portable_path(checkpoint, REPO), "checkpoint_sha256": card.get("sha256") if card else None,
        "dataset": portable_path(dataset.path, REPO), "test_split": test_split, "quick": args.quick, "seed": args.seed,
        "boxes": "GT-oracle boxes with 10 % seeded jitter (as make demo)",
        "machine": f"{platform.node()} ({platform.processor() or platform.machine()}), device {args.device}; "
                   "timings under shared load",
        "learning_curve": read_learning_curve(args.run_dir),
        "held_out_bit_accuracy_test": list(test_stats.bit_accuracy),
        "bit_accuracy_validation": list(stats.bit_accuracy),
        "bop19_ar": ar,
        "bop19_scores": measured.summary.scores,
        "network": study.study_to_dict(network),
        "validation_images": [list(k) for k in val_images],
        "error_statistics_validation": stats.to_dict(),
        "error_statistics_test": test_stats.to_dict(),
        "fitted_simulator": measured.fitted.to_dict(),
        "simulated": study.study_to_dict(simulated),
        "simulator_gaps": gaps,
        "fitted_simulator_per_object": {str(k): v.to_dict() for k, v in measured.per_object.items()},
        "simulated_per_object": study.study_to_dict(simulated_obj),
        "simulator_gaps_per_object": gaps_obj,
        "fitted_simulator_scaled": {**scaled.to_dict(), "achieved_first_iteration_precision": scaled_precision},
        "simulated_scaled": study.study_to_dict(simulated_scaled),
        "wall_s": time.perf_counter() - start,
    }
    if args.export_to is not None and card is not None:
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
