"""Latency of a small submission: where ``hipose-bop evaluate`` spends its time before and around the
error loop, and the whole evaluation against the BOP toolkit's scripts with the same workers.

1. Breakdown (fresh processes; BOP19 on the same submission): interpreter start-up; imports of the
   evaluate path; numba's raster kernel (VSD) compiled into an empty cache ("first run after
   install") and loaded from it ("warm"); the spawn of ``--workers`` pool workers (interpreter,
   imports, worker set-up) until each has answered once; loading the eval models (mesh, point model,
   symmetries); the error loop in one process; scoring.
2. End to end, BOP19 and BOP24: the toolkit's ``eval_bop19_pose.py`` / ``eval_bop24_pose.py``
   ``--num_workers W`` against ours with ``--workers W`` (first run and warm) and with automatic
   workers (none spawned for a small submission). Score differences above 1e-6 are reported.
Prints tables, writes ``reports/bench_small_submission.json``.

Usage: ``.venv/bin/python -m benchmarks.bench_small_submission --bop-toolkit /work/oracle/bop_toolkit
--venv /work/oracle/venv [--quick] [--images 40] [--workers 2]``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from benchmarks.common import environment  # noqa: E402
from benchmarks.toolkit_side_by_side import (  # noqa: E402
    REPO,
    Toolkit,
    demo_dataset,
    max_abs_diff,
    ours_evaluate,
    perturbed_submission,
)
from hipose_bop.data.io import atomic_write, dumps_strict  # noqa: E402

# Runs in a fresh interpreter: prints one JSON line of stage timings (seconds).
_BREAKDOWN = r"""
import json, os, sys, time
t0 = time.perf_counter()
import hipose_bop.cli, hipose_bop.cli.metrics
from hipose_bop.eval import bop19, workers as eval_workers
from hipose_bop.data import BopDataset
t_imports = time.perf_counter() - t0
csv, root, workers = sys.argv[1], sys.argv[2], int(sys.argv[3])
import numpy as np
from hipose_bop.render.raster import CpuDepthRenderer
t = time.perf_counter()
r = CpuDepthRenderer(64, 48)
r.add_object(1, np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0]], float), np.array([[0, 1, 2]]))
r.render_depth(1, np.eye(3), np.array([0.0, 0.0, 100.0]), np.array([[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]]))
t_numba = time.perf_counter() - t
ds = BopDataset(root, "demo")
cfg = bop19.Bop19Config()
setup = eval_workers.WorkerSetup(root, "demo", "test", cfg, 15.0, None, None)
t = time.perf_counter()
worker = eval_workers.ImageWorker(setup)
for obj_id in sorted({tg.obj_id for tg in ds.targets_bop19()}):
    worker.model(obj_id)
t_models = time.perf_counter() - t
t = time.perf_counter()
tables = bop19.compute_error_tables(csv, root, n_workers=1, progress=False)
t_errors = time.perf_counter() - t
t = time.perf_counter()
bop19.score_error_tables(tables)
t_score = time.perf_counter() - t
t_spawn = 0.0
if workers > 1:
    t = time.perf_counter()
    with eval_workers.spawn_pool(workers, setup, {}) as pool:
        [f.result() for f in [pool.submit(time.sleep, 0.2) for _ in range(workers)]]
    t_spawn = time.perf_counter() - t - 0.2
print(json.dumps({"imports_s": t_imports, "numba_raster_kernel_s": t_numba, "worker_spawn_s": t_spawn,
                  "models_s": t_models, "error_loop_s": t_errors - t_models, "scoring_s": t_score,
                  "pairs": int(len(tables.errors)), "images": int(tables.gts[["scene_id", "im_id"]]
                  .drop_duplicates().shape[0])}))
"""


def breakdown(csv: Path, root: Path, workers: int, numba_dir: Path) -> dict[str, float]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(numba_dir)}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True, env=env)
    start = time.perf_counter() - t0
    proc = subprocess.run([sys.executable, "-c", _BREAKDOWN, str(csv), str(root), str(workers)], env=env,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"breakdown failed: {proc.stderr[-2000:]}")
    return {"interpreter_start_s": start, **json.loads(proc.stdout.strip().splitlines()[-1])}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bop-toolkit", required=True)
    parser.add_argument("--venv", required=True)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--images", type=int, default=40)
    parser.add_argument("--per-gt", type=int, default=2)
    parser.add_argument("--fp", type=int, default=4, help="wrong estimates per image")
    parser.add_argument("--quick", action="store_true", help="8 images (a smoke test)")
    parser.add_argument("--work-dir", default=None, help="scratch folder kept between runs (default: temporary)")
    parser.add_argument("--out", default=str(REPO / "reports" / "bench_small_submission.json"))
    args = parser.parse_args()
    n_images = 8 if args.quick else args.images

    tmp = tempfile.TemporaryDirectory(prefix="bench_small_") if args.work_dir is None else None
    work = Path(args.work_dir or tmp.name)  # type: ignore[union-attr]
    root = demo_dataset(work / f"datasets_{n_images}", n_images)
    csv = work / "small_demo-test.csv"
    n_est = perturbed_submission(root, csv, args.per_gt, args.fp)

    numba_dir = work / f"numba_{time.monotonic_ns()}"
    stages = {"first_run": breakdown(csv, root, args.workers, numba_dir),
              "warm": breakdown(csv, root, args.workers, numba_dir)}
    print(f"Breakdown of ours (BOP19, {n_images} images, {n_est} estimates; seconds)")
    print(f"{'stage':26s} {'first run':>10s} {'warm':>8s}")
    for key in stages["warm"]:
        if key.endswith("_s"):
            print(f"{key[:-2]:26s} {stages['first_run'][key]:10.2f} {stages['warm'][key]:8.2f}")

    toolkit = Toolkit.prepare(Path(args.bop_toolkit), Path(args.venv), work, root)
    rows = []
    for task in ("bop19", "bop24"):
        tk_s, tk_scores = toolkit.evaluate(task, csv, args.workers, work)
        rows.append({"task": task, "run": f"bop_toolkit --num_workers {args.workers}", "wall_s": tk_s})
        numba_run = work / f"numba_e2e_{task}_{time.monotonic_ns()}"
        for label, workers in ((f"ours --workers {args.workers}, first run", args.workers),
                               (f"ours --workers {args.workers}, warm", args.workers),
                               ("ours automatic workers, warm", None)):
            wall, scores = ours_evaluate(task, csv, root, workers, work, numba_cache=numba_run)
            diff = max_abs_diff(scores, tk_scores)
            if diff > 1e-6:  # reported, not fatal: see the README (VSD of the CPU rasteriser at 1-2 edge pixels)
                print(f"WARNING {task} {label}: scores differ from the toolkit's by {diff:.3g}")
            rows.append({"task": task, "run": label, "wall_s": wall, "speedup": tk_s / wall,
                         "max_abs_score_diff": diff, "scores_match_1e-6": diff <= 1e-6})
    print(f"\nEnd to end ({n_images} images, {n_est} estimates, {args.workers} workers)")
    print(f"{'task':6s} {'run':40s} {'wall s':>8s} {'speed-up':>9s}")
    for r in rows:
        print(f"{r['task']:6s} {r['run']:40s} {r['wall_s']:8.2f} {r.get('speedup', 1.0):8.2f}x")
    report = {"benchmark": "bench_small_submission", "quick": args.quick, "images": n_images, "estimates": n_est,
              "workers": args.workers, "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
              "note": "fresh processes, fresh error caches; the machine load is not controlled",
              "breakdown": stages, "rows": rows, "environment": environment()}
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
