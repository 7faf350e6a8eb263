"""BOP24 6D detection evaluation: the BOP toolkit's ``eval_bop24_pose.py`` against ``hipose-bop
evaluate --task bop24``, side by side on the same machine with the same number of workers.

Both run as fresh processes on the same submission (every GT of a demo dataset of ``--images`` test
images with ``--per-gt`` perturbed estimates plus ``--fp`` wrong ones per image); ours twice: with an
empty numba cache ("first run after install") and again ("warm"), each with a fresh error cache; and
once with automatic workers. Score differences above 1e-6 are reported. Prints a table, writes
``reports/bench_bop24.json``.

Usage: ``.venv/bin/python -m benchmarks.bench_bop24 --bop-toolkit /work/oracle/bop_toolkit
--venv /work/oracle/venv [--quick] [--workers 2] [--images 100]``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from benchmarks.toolkit_side_by_side import (  # noqa: E402
    REPO,
    Toolkit,
    demo_dataset,
    max_abs_diff,
    ours_evaluate,
    perturbed_submission,
)
from hipose_bop.data.io import atomic_write, dumps_strict  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bop-toolkit", required=True)
    parser.add_argument("--venv", required=True)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--images", type=int, default=100)
    parser.add_argument("--per-gt", type=int, default=2)
    parser.add_argument("--fp", type=int, default=4, help="wrong estimates per image")
    parser.add_argument("--quick", action="store_true", help="10 images (a smoke test, ~1 min)")
    parser.add_argument("--work-dir", default=None, help="scratch folder kept between runs (default: temporary)")
    parser.add_argument("--out", default=str(REPO / "reports" / "bench_bop24.json"))
    args = parser.parse_args()
    n_images = 10 if args.quick else args.images

    tmp = tempfile.TemporaryDirectory(prefix="bench_bop24_") if args.work_dir is None else None
    work = Path(args.work_dir or tmp.name)  # type: ignore[union-attr]
    root = demo_dataset(work / f"datasets_{n_images}", n_images)
    csv = work / "bench_demo-test.csv"
    n_est = perturbed_submission(root, csv, args.per_gt, args.fp)
    toolkit = Toolkit.prepare(Path(args.bop_toolkit), Path(args.venv), work, root)

    rows = []
    tk_s, tk_scores = toolkit.evaluate("bop24", csv, args.workers, work)
    rows.append({"run": f"bop_toolkit eval_bop24_pose.py --num_workers {args.workers}", "wall_s": tk_s})
    numba_dir = work / f"numba_{time.monotonic_ns()}"
    runs = ((f"ours --workers {args.workers}, first run (empty numba cache)", args.workers),
            (f"ours --workers {args.workers}, warm", args.workers), ("ours automatic workers, warm", None))
    for label, workers in runs:
        wall, scores = ours_evaluate("bop24", csv, root, workers, work, numba_cache=numba_dir)
        diff = max_abs_diff(scores, tk_scores)
        if diff > 1e-6:
            print(f"WARNING {label}: scores differ from the toolkit's by {diff:.3g}: {scores} vs {tk_scores}")
        rows.append({"run": label, "wall_s": wall, "speedup": tk_s / wall, "max_abs_score_diff": diff,
                     "scores_match_1e-6": diff <= 1e-6})

    print(f"BOP24, {n_images} images, {n_est} estimates, {args.workers} workers; "
          f"bop24_mAP {tk_scores['bop24_mAP']:.6f}")
    print(f"{'run':64s} {'wall s':>8s} {'speed-up':>9s}")
    for r in rows:
        print(f"{r['run']:64s} {r['wall_s']:8.2f} {r.get('speedup', 1.0):8.2f}x")
    report = {"benchmark": "bench_bop24", "quick": args.quick, "images": n_images, "estimates": n_est,
              "workers": args.workers,
              "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
              "note": "fresh processes, fresh error caches; the machine load is not controlled",
              "toolkit_scores": tk_scores, "rows": rows}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(out) as handle:
        handle.write(dumps_strict(report, indent=1) + "\n")
    print(f"wrote {out}")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
