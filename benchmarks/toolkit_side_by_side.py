"""Shared parts of bench_bop24.py and bench_small_submission.py: a demo dataset of N test images, a
perturbed submission, the BOP toolkit's own evaluation scripts run in their venv (a patched temporary
copy that knows the ``demo`` dataset, as scripts/oracle/run_bop_toolkit_eval.py makes it) and ours
run through the CLI, each timed end to end as a fresh process."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _oracle_module():  # scripts/ is not a package
    spec = importlib.util.spec_from_file_location("run_bop_toolkit_eval",
                                                  REPO / "scripts" / "oracle" / "run_bop_toolkit_eval.py")
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


@dataclass
class Toolkit:
    """A patched copy of the BOP toolkit and the environment its scripts run in."""

    root: Path
    env: dict[str, str]
    python: str

    @classmethod
    def prepare(cls, bop_toolkit: Path, venv: Path, work: Path, datasets_root: Path) -> Toolkit:
        copy = work / "bop_toolkit"
        if copy.exists():
            shutil.rmtree(copy)
        _oracle_module().patched_toolkit(bop_toolkit.resolve(), copy)
        venv_bin = venv.resolve() / "bin"
        env = {**os.environ, "PATH": f"{venv_bin}{os.pathsep}{os.environ.get('PATH', '')}", "PYTHONPATH": str(copy),
               "BOP_PATH": str(datasets_root.resolve()), "PYOPENGL_PLATFORM": "egl", "EGL_PLATFORM": "surfaceless"}
        return cls(copy, env, str(venv_bin / "python"))

    def evaluate(self, task: str, csv: Path, workers: int, work: Path) -> tuple[float, dict[str, float]]:
        """Wall seconds and scores of ``eval_{task}_pose.py`` on ``csv`` (a fresh eval folder)."""
        results, eval_dir = work / "tk_results", work / f"tk_eval_{task}_{workers}"
        results.mkdir(parents=True, exist_ok=True)
        shutil.copy2(csv, results / csv.name)
        if eval_dir.exists():
            shutil.rmtree(eval_dir)
        cmd = [self.python, f"scripts/eval_{task}_pose.py", "--renderer_type=vispy", f"--result_filenames={csv.name}",
               f"--results_path={results}", f"--eval_path={eval_dir}", f"--targets_filename=test_targets_{task}.json",
               f"--num_workers={workers}"]
        env = {**self.env, "BOP_RESULTS_PATH": str(results), "BOP_EVAL_PATH": str(eval_dir)}
        with open(work / f"toolkit_{task}.log", "a") as log:
            t0 = time.perf_counter()
            rc = subprocess.run(cmd, env=env, cwd=self.root, stdout=log, stderr=subprocess.STDOUT).returncode
            wall = time.perf_counter() - t0
        if rc != 0:
            raise SystemExit(f"BOP toolkit failed ({rc}): see {work / f'toolkit_{task}.log'}")
        return wall, json.loads((eval_dir / csv.stem / f"scores_{task}.json").read_text())


def ours_evaluate(task: str, csv: Path, datasets_root: Path, workers: int | None, work: Path,
                  numba_cache: Path | None = None) -> tuple[float, dict[str, float]]:
    """Wall seconds and scores of ``hipose-bop evaluate --task TASK`` as a fresh process, with a fresh
    error cache (the numba cache is the given folder: empty = first run after install)."""
    out = work / f"ours_{task}_{workers}_{time.monotonic_ns()}"
    cmd = [sys.executable, "-m", "hipose_bop", "evaluate", "--task", task, str(csv), "--datasets-root",
           str(datasets_root), "--out", str(out), "--quiet"]
    if workers is not None:
        cmd += ["--workers", str(workers)]
    env = dict(os.environ)
    if numba_cache is not None:
        env["NUMBA_CACHE_DIR"] = str(numba_cache)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"hipose-bop evaluate failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return wall, json.loads((out / f"scores_{task}.json").read_text())


def demo_dataset(root: Path, n_images: int, seed: int = 3, width: int = 640, height: int = 480) -> Path:
    """A test-only demo dataset of ``n_images`` images (default demo objects) with both target files;
    reused when it is already there."""
    ds = root / "demo"
    if (ds / "test_targets_bop24.json").is_file():
        return root
    import yaml

    root.mkdir(parents=True, exist_ok=True)
    cfg = root / "demo_bench.yaml"
    cfg.write_text(yaml.safe_dump({"preset": "default", "name": "demo", "seed": seed, "n_train_scenes": 0,
                                   "n_test_scenes": 1, "test_images_per_scene": n_images, "width": width,
                                   "height": height}))
    subprocess.run([sys.executable, "-m", "hipose_bop", "make-demo", "--datasets-root", str(root), "--config",
                    str(cfg), "--quiet", "--no-validate"], check=True)
    subprocess.run([sys.executable, "-m", "hipose_bop", "targets", "--task", "bop24", "--datasets-root", str(root),
                    "--dataset", "demo"], check=True, capture_output=True)
    return root


def perturbed_submission(datasets_root: Path, path: Path, per_gt: int, n_fp: int, seed: int = 0) -> int:
    """Every GT of the BOP19 target images gets ``per_gt`` perturbed estimates (1-20 deg, 1-30 mm) and
    each image ``n_fp`` wrong ones; per-image time constant. Returns the number of estimates."""
    from scipy.spatial.transform import Rotation

    from hipose_bop.data import BopDataset
    from hipose_bop.results import PoseEstimate, save_bop19_csv_atomic

    ds = BopDataset(datasets_root, "demo")
    rng = np.random.default_rng(seed)
    images = sorted({(t.scene_id, t.im_id) for t in ds.targets_bop19()})
    ests = []
    for scene_id, im_id in images:
        time_s = float(np.round(rng.uniform(0.1, 1.0), 3))
        gts = ds.gt("test", scene_id, im_id)
        for gt in gts:
            for _ in range(per_gt):
                axis = rng.normal(size=3)
                R = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.deg2rad(rng.uniform(1, 20))).as_matrix()
                t = gt.t_mm + rng.normal(size=3) * rng.uniform(1.0, 30.0) / np.sqrt(3.0)
                ests.append(PoseEstimate(scene_id, im_id, gt.obj_id, float(rng.uniform(0.1, 1.0)), R @ gt.R, t, time_s))
        for _ in range(n_fp):
            gt = gts[int(rng.integers(len(gts)))]
            R = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
            t = gt.t_mm + rng.normal(size=3) * 80.0
            ests.append(PoseEstimate(scene_id, im_id, gt.obj_id, float(rng.uniform(0.0, 0.5)), R, t, time_s))
    save_bop19_csv_atomic(path, ests)
    return len(ests)


def max_abs_diff(a: dict[str, float], b: dict[str, float]) -> float:
    return max(abs(float(a[k]) - float(b[k])) for k in b)
