"""Training-recipe study of the demo network (issue #22): short runs of one budget, one factor
changed at a time from the shipped recipe, selected on the validation images only.

Every run is resumable (kill it and start the same command again; finished runs are not redone),
so the whole study can run in the background over several sessions. Nothing else may be timed on
the machine while it runs; the step wall times it reports are those of the machine as it was.

Usage::

    .venv/bin/python benchmarks/bench_training_study.py --datasets-root DIR [--work-dir DIR]
        [--steps 1500] [--only RUN_ID ...] [--no-train] [--list]

``--no-train`` evaluates the finished runs and reports the others as pending. Prints the table
and writes ``reports/bench_training_study.json``, the curves ``docs/figures/training_study_curves.png``
and the generated block of ``docs/training_study.md``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

from hipose_bop.atomic import atomic_write  # noqa: E402
from hipose_bop.pipeline import training_study as ts  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets-root", type=Path, required=True)
    parser.add_argument("--work-dir", type=Path, default=Path("results/training_study"))
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--only", nargs="*", default=None, help="run ids to train (default: all, in order)")
    parser.add_argument("--no-train", action="store_true", help="evaluate and report the finished runs only")
    parser.add_argument("--list", action="store_true", help="list the run ids and their overrides")
    parser.add_argument("--out", type=Path, default=REPO / "reports" / "bench_training_study.json")
    parser.add_argument("--doc", type=Path, default=REPO / "docs" / "training_study.md")
    parser.add_argument("--machine", default=f"{platform.node()} ({os.cpu_count()} CPU cores)")
    args = parser.parse_args()

    shipped = REPO / "hipose_bop" / "assets" / "demo_network.pt"
    study = ts.StudyConfig(datasets_root=args.datasets_root.resolve(), work_dir=args.work_dir.resolve(),
                           steps=args.steps, reference_checkpoint=shipped if shipped.is_file() else None)
    if args.list:
        for setting in study.settings:
            print(f"{setting.run_id:60s} {setting.dataset:10s} {' '.join(setting.overrides)}")
        return 0
    if args.only is not None:
        known = {s.run_id for s in study.settings}
        if unknown := sorted(set(args.only) - known):
            parser.error(f"--only: unknown run ids {unknown}; see --list")
    if not args.no_train:
        for setting in study.settings:
            if args.only is None or setting.run_id in args.only:
                # Each dataset just before its first run: the larger one takes a while to generate.
                ts.prepare_study_datasets(dataclasses.replace(study, settings=(setting,)), progress=False)
                ts.train_setting(study, setting)
    rows = ts.run_study(study, train_missing=False)

    base = ts.setting_train_config(study, study.settings[0])
    report = {
        "steps": study.steps, "batch_size": base.schedule.batch_size, "train_preset": study.train_preset,
        "validation": "the training images each run held out (val_fraction "
                      f"{base.dataset.val_fraction}, its seed), GT-oracle boxes with 10 % jitter (seed "
                      f"{study.eval_seed}); bits: mean held-out bit accuracy on the predicted object points; "
                      "A2: ADD(-S) 0.1d of HiPose pruning, no ICP, 95 % bootstrap interval",
        "machine": f"{args.machine}, torch_threads {base.torch_threads}, shared with other work",
        "rows": rows,
        "seed_spread": ts.seed_spread(rows),
    }
    with atomic_write(args.out) as handle:
        handle.write(json.dumps(report, indent=1, allow_nan=False, default=float))
    curves = args.doc.parent / "figures" / "training_study_curves.png"
    ts.plot_study_curves(rows, curves)
    block = ts.study_doc_block(report, os.path.relpath(curves, args.doc.parent))
    doc = args.doc.read_text() if args.doc.is_file() else "# Training-recipe study of the demo network\n"
    with atomic_write(args.doc) as handle:
        handle.write(ts.replace_doc_block(doc, block))
    print(ts.study_table_markdown(rows, study.steps))
    print(f"wrote {args.out}, {curves}, {args.doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
