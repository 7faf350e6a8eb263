"""BOP'24 on a 1920x1080 dataset: the BOP toolkit's own, unmodified ``eval_bop24_pose.py`` against
``hipose-bop evaluate --task bop24``, side by side on the same machine with the same number of workers.

The dataset is a seeded HOPEv2 miniature in HOPEv2's exact layout (1920x1080 images, objects 1..28,
``hipose_bop.synth.miniature``) with ``--images`` test images; the submission is
``write_perturbed_results``'s (GT-perturbed estimates, duplicates, false positives, ties). The
miniature's eval models (100-300 vertices) are subdivided ``--subdivide`` times (x4 vertices each, the
same surface) so that the per-estimate work is that of real BOP eval models (thousands of vertices),
not start-up alone; both evaluations read the same files. Both run as
fresh processes; ours with an empty numba cache ("first run after install"), again ("warm"), and with
automatic workers, each with a fresh error cache. Score differences above 1e-6 are reported. Prints a
table, writes ``reports/bench_bop24_hopev2.json``.

Usage: ``.venv/bin/python -m benchmarks.bench_bop24_hopev2 --bop-toolkit PATH --venv PATH [--images 40]
[--workers 2]`` (PATH: a checkout of github.com/thodan/bop_toolkit and its venv with numpy < 2).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from benchmarks.toolkit_side_by_side import ours_evaluate  # noqa: E402
from hipose_bop.atomic import write_text_atomic  # noqa: E402
from hipose_bop.data.io import dumps_strict  # noqa: E402
from hipose_bop.synth.miniature import write_miniature, write_perturbed_results  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DATASET = "hopev2"


def subdivide_eval_models(dataset_dir: Path, times: int) -> int:
    """Subdivide every ``models_eval`` PLY ``times`` times (midpoints: the surface and the diameter stay);
    returns the mean vertex count."""
    import trimesh

    counts = []
    for path in sorted((dataset_dir / "models_eval").glob("obj_*.ply")):
        mesh = trimesh.load(path, process=False, force="mesh")
        vertices, faces = mesh.vertices, mesh.faces
        for _ in range(times):
            vertices, faces = trimesh.remesh.subdivide(vertices, faces)
        trimesh.Trimesh(vertices, faces, process=False).export(path, file_type="ply", encoding="binary")
        counts.append(len(vertices))
    return int(sum(counts) / max(len(counts), 1))


def toolkit_bop24(toolkit: Path, venv: Path, datasets_root: Path, csv: Path, workers: int,
                  work: Path) -> tuple[float, dict[str, float]]:
    """Wall seconds and scores of the toolkit's unmodified ``scripts/eval_bop24_pose.py``, fresh eval folder."""
    results, eval_dir = work / "tk_results", work / f"tk_eval_{time.monotonic_ns()}"
    results.mkdir(parents=True, exist_ok=True)
    shutil.copy2(csv, results / csv.name)
    env = {**os.environ, "PATH": f"{venv / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}", "PYTHONPATH": str(toolkit),
           "BOP_PATH": str(datasets_root), "BOP_RESULTS_PATH": str(results), "BOP_EVAL_PATH": str(eval_dir)}
    cmd = [str(venv / "bin" / "python"), "scripts/eval_bop24_pose.py", f"--result_filenames={csv.name}",
           f"--results_path={results}", f"--eval_path={eval_dir}", "--targets_filename=test_targets_bop24.json",
           f"--num_workers={workers}"]
    with open(work / "toolkit.log", "a") as log:
        t0 = time.perf_counter()
        rc = subprocess.run(cmd, env=env, cwd=toolkit, stdout=log, stderr=subprocess.STDOUT).returncode
        wall = time.perf_counter() - t0
    if rc != 0:
        raise SystemExit(f"BOP toolkit failed ({rc}): see {work / 'toolkit.log'}")
    return wall, json.loads((eval_dir / csv.stem / "scores_bop24.json").read_text())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bop-toolkit", required=True, type=Path)
    parser.add_argument("--venv", required=True, type=Path)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--images", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--subdivide", type=int, default=3, help="subdivisions of the eval models (x4 vertices each)")
    parser.add_argument("--out", type=Path, default=REPO / "reports" / "bench_bop24_hopev2.json")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="bench_bop24_hopev2_") as tmp:
        work = Path(tmp)
        root = work / "datasets"
        t0 = time.perf_counter()
        write_miniature(root, DATASET, seed=args.seed, n_scenes=1, images_per_scene=args.images)
        csv, _ = write_perturbed_results(root, DATASET, work / "results", seed=args.seed)
        n_vertices = subdivide_eval_models(root / DATASET, args.subdivide)
        n_est = sum(1 for _ in open(csv)) - 1
        print(f"generated {DATASET} ({args.images} images of 1920x1080, {n_est} estimates, eval models of "
              f"{n_vertices} vertices on average) in "
              f"{time.perf_counter() - t0:.1f} s")
        rows = []
        tk_s, tk_scores = toolkit_bop24(args.bop_toolkit.resolve(), args.venv.resolve(), root, csv, args.workers, work)
        rows.append({"run": f"bop_toolkit eval_bop24_pose.py --num_workers {args.workers}", "wall_s": tk_s})
        numba = work / "numba"
        for label, workers in ((f"ours --workers {args.workers}, first run (empty numba cache)", args.workers),
                               (f"ours --workers {args.workers}, warm", args.workers),
                               ("ours automatic workers, warm", None)):
            wall, scores = ours_evaluate("bop24", csv, root, workers, work, numba_cache=numba)
            diff = max(abs(float(scores[k]) - float(v)) for k, v in tk_scores.items())
            if diff > 1e-6:
                print(f"WARNING {label}: scores differ from the toolkit's by {diff:.3g}")
            rows.append({"run": label, "wall_s": wall, "speedup": tk_s / wall, "max_abs_score_diff": diff,
                         "scores_match_1e-6": diff <= 1e-6})
    print(f"BOP24 on {DATASET} (1920x1080), {args.images} images, {n_est} estimates, {args.workers} workers; "
          f"bop24_mAP {tk_scores['bop24_mAP']:.6f}")
    print(f"{'run':64s} {'wall s':>8s} {'speed-up':>9s}")
    for r in rows:
        print(f"{r['run']:64s} {r['wall_s']:8.2f} {r.get('speedup', 1.0):8.2f}x")
    report = {"benchmark": "bench_bop24_hopev2", "dataset": DATASET, "image_size": [1920, 1080],
              "images": args.images, "estimates": n_est, "workers": args.workers, "seed": args.seed,
              "subdivide": args.subdivide, "mean_eval_model_vertices": n_vertices,
              "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
              "toolkit": "unmodified scripts/eval_bop24_pose.py",
              "note": "fresh processes, fresh error caches; nothing else ran on the machine",
              "toolkit_scores": tk_scores, "rows": rows}
    write_text_atomic(args.out, dumps_strict(report, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
