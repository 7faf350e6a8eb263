#!/usr/bin/env python3
"""Ship a trained demo network: the package's assets from a training run.

Writes what ``hipose_bop/assets`` holds of the demo network (``benchmarks/bench_demo_network.py``
only measures):

* ``--export-to FILE.pt``: the checkpoint as a shipped fp16 state dict with its model card
  (``FILE.card.json``: SHA-256, command, portable config, commit, steps, wall time, machine, learning
  curve) and learning-curve PNG (:func:`hipose_bop.train.export.export_shipped_checkpoint`); then the
  exported fp16 weights themselves are measured on the held-out test split and the metrics go into
  the card (:func:`hipose_bop.pipeline.network_benchmark.ship_network`);
* ``--write-presets``: the simulator fitted on the run's validation images as the preset
  ``hipose_bop/assets/sim_demo_network.json``, and its ``error_scale``-scaled version (first-iteration
  precision 66.1 %, the paper's Table 2) as ``hipose_bop/assets/sim_paper_lmo_fitted.json``.

Usage::

    .venv/bin/python scripts/ship_demo_network.py --datasets-root DIR --run-dir RUN \\
        [--checkpoint FILE] [--quick] \\
        [--export-to hipose_bop/assets/demo_network.pt --train-command "..." --machine "..."] \\
        [--write-presets]

The checkpoint defaults to ``RUN/checkpoints/model_final.pt`` with ``--export-to``, else to the shipped
model (checked against its card) when there is one. The measurement is the benchmark's (same seeds,
GT-oracle boxes with 10 % jitter, ``--quick`` as there); its predictions go to ``--work-dir``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
ASSETS = REPO / "hipose_bop" / "assets"
SHIPPED = ASSETS / "demo_network.pt"
TOOL = "scripts/ship_demo_network.py"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets-root", type=Path, required=True)
    parser.add_argument("--dataset", default="demo")
    parser.add_argument("--run-dir", type=Path, required=True, help="training run folder (train.csv, config.yaml)")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="default: RUN/checkpoints/model_final.pt with --export-to, else the shipped model")
    parser.add_argument("--work-dir", type=Path, default=Path("results/ship_demo_network"))
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=None, help="evaluation worker processes")
    parser.add_argument("--quick", action="store_true", help="the benchmark's --quick measurement")
    parser.add_argument("--no-ar", action="store_true", help="skip the BOP19 evaluation")
    parser.add_argument("--export-to", type=Path, default=None,
                        help="write the checkpoint as a shipped fp16 .pt + model card here "
                        "(e.g. hipose_bop/assets/demo_network.pt) with the held-out metrics of the exported weights")
    parser.add_argument("--train-command", default=None, help="the training command, for the model card")
    parser.add_argument("--machine", default=None, help="the machine that trained it, for the model card")
    parser.add_argument("--commit", default=None, help="commit of the training code (default: git HEAD)")
    parser.add_argument("--write-presets", action="store_true",
                        help="write the fitted simulator as the preset hipose_bop/assets/sim_demo_network.json and "
                        "its error_scale-scaled version (first-iteration precision 66.1 %%, the paper's Table 2) as "
                        "hipose_bop/assets/sim_paper_lmo_fitted.json")
    args = parser.parse_args(argv)
    if args.export_to is None and not args.write_presets:
        parser.error("nothing to ship: give --export-to and/or --write-presets")
    if args.export_to is not None and (args.train_command is None or args.machine is None):
        parser.error("--export-to needs --train-command and --machine (they go into the model card)")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from hipose_bop.model.shipped import verify_shipped_checkpoint
    from hipose_bop.pipeline.network_benchmark import (
        BenchmarkSettings,
        ShipSettings,
        measure_network,
        ship_network,
        write_fitted_presets,
    )

    default = args.run_dir / "checkpoints" / "model_final.pt"
    if args.export_to is None and SHIPPED.is_file():
        default = SHIPPED
    checkpoint = args.checkpoint or default
    settings = BenchmarkSettings(
        datasets_root=args.datasets_root, run_dir=args.run_dir, checkpoint=checkpoint, dataset=args.dataset,
        work_dir=args.work_dir, device=args.device, seed=args.seed, workers=args.workers, quick=args.quick,
        evaluate=not args.no_ar)
    if args.export_to is not None:
        measured, card = ship_network(settings, ShipSettings(args.export_to, args.train_command, args.machine,
                                                             args.commit), TOOL)
        print(f"exported {args.export_to} ({card['bytes'] / 1e6:.1f} MB, sha256 {card['sha256'][:16]}...) "
              f"with its model card")
    else:
        if checkpoint.with_name(checkpoint.stem + ".card.json").is_file():
            verify_shipped_checkpoint(checkpoint)  # refuses a corrupt or edited file
        measured = measure_network(settings)
    if args.write_presets:
        for path in write_fitted_presets(measured, ASSETS, TOOL):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
