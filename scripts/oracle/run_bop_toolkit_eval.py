"""Oracle: run the BOP toolkit's OWN scripts (``enumerate_test_targets.py``, ``eval_bop19_pose.py``,
``eval_bop24_pose.py``) in their own virtual environment (numpy < 2) on a small demo dataset and two
results files, and record what they output as test fixtures.

Writes (under ``--out``, default ``tests/fixtures/oracle``):
- ``bop19/inputs/datasets/demo/``: the minimal dataset the evaluations read (camera.json, models_eval/,
  test/<scene>/{scene_camera,scene_gt,scene_gt_info}.json and depth/), generated with
  ``hipose-bop make-demo`` from the config below; ``test_targets_bop19.json`` is the toolkit's own
  output, ``test_targets_bop24.json`` ours (the toolkit has no BOP24 mode in enumerate_test_targets.py);
- ``bop19/inputs/results/*.csv``: ``gt_demo-test.csv`` (every GT pose, score 1) and
  ``gtpert_demo-test.csv`` (seeded perturbation of the GT poses plus wrong, duplicate, tied,
  unknown-object, absent-object, low-visibility and >100-per-image rows);
- ``bop19/expected/<result>/``: the toolkit's ``scores_bop19.json`` and the recall of every
  (error, tau, threshold) from its ``scores_th=*.json``;
- ``bop24/expected/<result>/``: the toolkit's ``scores_bop24.json`` and the AP of every (error type,
  threshold, object) from its ``scores_th=*.json``;
- ``targets/expected/test_targets_bop19.json``: the toolkit's target list;
- ``PROVENANCE.md`` in each folder: toolkit commit, commands, date, input hashes.

The toolkit reads its paths from ``bop_toolkit_lib/config.py`` (environment BOP_PATH,
BOP_RESULTS_PATH, BOP_EVAL_PATH) and knows only its own datasets: a COPY of it in a temporary folder
is patched to know ``demo`` (object ids from models_info.json, scenes from the test folder, image size
from camera.json, VSD delta 15 mm); the original is never modified. VSD renders with the toolkit's
vispy renderer on EGL (Mesa llvmpipe when there is no GPU; ``EGL_PLATFORM=surfaceless``).

Usage: ``.venv/bin/python scripts/oracle/run_bop_toolkit_eval.py --bop-toolkit PATH --venv PATH``
(about 2-4 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]

# The demo dataset of the fixtures: 2 test scenes x 2 images of 320x240, objects 2-6 (object 1 has a
# 1.2 MB model), 1-3 instances per object and low cameras, so that instances occlude each other (one
# GT of scene 0 is below visib_fract 0.1).
DEMO_CONFIG = {
    "preset": "default", "name": "demo", "seed": 31, "n_train_scenes": 0, "n_test_scenes": 2,
    "test_images_per_scene": 2, "width": 320, "height": 240,
    "K": [286.2, 0.0, 162.5, 0.0, 286.0, 121.0, 0.0, 0.0, 1.0],
    "instances_per_object": [1, 3], "n_distractors": [2, 4], "distractor_pool": 3, "texture_px": 32,
    "target_texture": "original", "obj_ids": [2, 3, 4, 5, 6], "camera_elevation_deg": [5.0, 15.0],
}
SEED = 2024
UNKNOWN_OBJ_ID = 99
PATCH_NOTE = ("The toolkit copy's only changes: `bop_toolkit_lib/dataset_params.py` learns the dataset `demo` "
              "(LM-O's parameters with the demo's paths, object ids from models_info.json, scenes from the test "
              "folder, image size from camera.json); `vsd_deltas` of `eval_bop19_pose.py` and "
              "`eval_calc_errors.py` gain `\"demo\": 15`; `enumerate_test_targets.py` gets `\"dataset\": \"demo\"`. "
              "Paths come from BOP_PATH, BOP_RESULTS_PATH, BOP_EVAL_PATH.")

_DATASET_PARAMS_PATCH = '''

# ---- added by hipose-bop scripts/oracle/run_bop_toolkit_eval.py (in a temporary copy only) ----
_orig_get_model_params = get_model_params
_orig_get_split_params = get_split_params


def _demo_swap(p, datasets_path):
    old, new = join(datasets_path, "lmo"), join(datasets_path, "demo")
    return {k: (v.replace(old, new) if isinstance(v, str) else v) for k, v in p.items()}


def get_model_params(datasets_path, dataset_name, model_type=None):
    if dataset_name != "demo":
        return _orig_get_model_params(datasets_path, dataset_name, model_type)
    import json as _json
    p = _demo_swap(_orig_get_model_params(datasets_path, "lmo", model_type), datasets_path)
    with open(p["models_info_path"]) as f:
        info = _json.load(f)
    p["obj_ids"] = sorted(int(k) for k in info)
    p["symmetric_obj_ids"] = sorted(int(k) for k, v in info.items()
                                    if v.get("symmetries_discrete") or v.get("symmetries_continuous"))
    return p


def get_split_params(datasets_path, dataset_name, split, split_type=None):
    if dataset_name != "demo":
        return _orig_get_split_params(datasets_path, dataset_name, split, split_type)
    import json as _json
    p = _demo_swap(_orig_get_split_params(datasets_path, "lmo", split, split_type), datasets_path)
    p["name"] = "demo"
    split_dir = join(datasets_path, "demo", split)
    p["scene_ids"] = sorted(int(d) for d in os.listdir(split_dir) if d.isdigit())
    with open(join(datasets_path, "demo", "camera.json")) as f:
        cam = _json.load(f)
    p["im_size"] = (int(cam["width"]), int(cam["height"]))
    return p
'''


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run(cmd: list[str], env: dict[str, str] | None = None, cwd: Path | None = None, log: Path | None = None) -> None:
    print("+", " ".join(cmd), flush=True)
    with open(log, "a") if log else open(os.devnull, "w") as handle:
        proc = subprocess.run(cmd, env=env, cwd=cwd, stdout=handle if log else None,
                              stderr=subprocess.STDOUT if log else None)
    if proc.returncode != 0:
        raise SystemExit(f"failed ({proc.returncode}): {' '.join(cmd)}" + (f"; log: {log}" if log else ""))


def make_fixture_dataset(work: Path, dest: Path) -> None:
    """Generate the demo dataset and copy the files the evaluations read into ``dest``."""
    import yaml

    cfg_path = work / "demo_oracle.yaml"
    cfg_path.write_text(yaml.safe_dump(DEMO_CONFIG, sort_keys=True))
    gen = work / "generated"
    run([sys.executable, "-m", "hipose_bop", "make-demo", "--datasets-root", str(gen), "--config", str(cfg_path),
         "--quiet", "--no-validate"])  # no train split: validation would refuse it
    src = gen / "demo"
    if dest.exists():
        shutil.rmtree(dest)
    (dest / "models_eval").mkdir(parents=True)
    shutil.copy2(src / "camera.json", dest / "camera.json")
    for f in sorted((src / "models_eval").iterdir()):
        shutil.copy2(f, dest / "models_eval" / f.name)
    for scene in sorted(p for p in (src / "test").iterdir() if p.is_dir()):
        out = dest / "test" / scene.name
        (out / "depth").mkdir(parents=True)
        for name in ("scene_camera.json", "scene_gt.json", "scene_gt_info.json"):
            shutil.copy2(scene / name, out / name)
        for f in sorted((scene / "depth").iterdir()):
            shutil.copy2(f, out / "depth" / f.name)


def patched_toolkit(src: Path, dest: Path) -> Path:
    """A copy of the toolkit that knows the ``demo`` dataset (see the module docstring)."""
    shutil.copytree(src, dest, ignore=shutil.ignore_patterns(".git", "results", "outputs", "data"))
    params = dest / "bop_toolkit_lib" / "dataset_params.py"
    params.write_text(params.read_text() + _DATASET_PARAMS_PATCH)
    for script in ("eval_bop19_pose.py", "eval_calc_errors.py"):
        path = dest / "scripts" / script
        text = path.read_text()
        assert '"hope": 15,' in text, f"{path}: vsd_deltas table not found"
        path.write_text(text.replace('"hope": 15,', '"hope": 15,\n        "demo": 15,', 1))
    path = dest / "scripts" / "enumerate_test_targets.py"
    text = path.read_text()
    assert '"dataset": "tudl",' in text, f"{path}: dataset parameter not found"
    path.write_text(text.replace('"dataset": "tudl",', '"dataset": "demo",', 1))
    return dest


def make_results(dataset_root: Path, out_dir: Path) -> list[Path]:
    """The two results files (see the module docstring); seeded, so reruns write the same bytes."""
    from scipy.spatial.transform import Rotation

    from hipose_bop.data import BopDataset
    from hipose_bop.results import PoseEstimate, save_bop19_csv_atomic

    ds = BopDataset(dataset_root, "demo")
    rng = np.random.default_rng(SEED)
    images = [(s, i) for s in ds.scene_ids("test") for i in ds.image_ids("test", s)]
    all_objs = sorted(ds.models_info("eval"))
    gt_rows, pert = [], []
    for n, (scene_id, im_id) in enumerate(images):
        time_s = float(np.round(rng.uniform(0.1, 1.0), 3))
        gts = ds.gt("test", scene_id, im_id)
        infos = ds.gt_info("test", scene_id, im_id)
        for gt in gts:
            gt_rows.append(PoseEstimate(scene_id, im_id, gt.obj_id, 1.0, gt.R, gt.t_mm, -1.0))
        for g, (gt, info) in enumerate(zip(gts, infos)):
            if rng.uniform() < 0.1 and info.visib_fract >= 0.1:
                continue  # a missed instance
            for _ in range(int(rng.integers(1, 3))):  # 1-2 estimates per GT: duplicates become FPs
                angle = np.deg2rad(rng.uniform(0.0, 25.0))
                axis = rng.normal(size=3)
                R = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix() @ gt.R
                t = gt.t_mm + rng.normal(size=3) * rng.uniform(0.0, 25.0)
                score = float(np.round(rng.uniform(0.05, 1.0), 2))  # 2 decimals: ties across images
                pert.append(PoseEstimate(scene_id, im_id, gt.obj_id, score, R, t, time_s))
            if g == 0:  # an exact duplicate row (same pose, same score), in this image
                pert.append(PoseEstimate(**pert[-1].__dict__))
        present = sorted({gt.obj_id for gt in gts})
        # Wrong poses of a present object (FPs), an object absent from the image, an unknown object.
        for _ in range(2):
            R = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
            t = np.array([rng.uniform(-200, 200), rng.uniform(-150, 150), rng.uniform(500, 1200)])
            pert.append(PoseEstimate(scene_id, im_id, int(rng.choice(present)), float(np.round(rng.uniform(), 2)),
                                     R, t, time_s))
        absent = [o for o in all_objs if o not in present]
        if absent:
            pert.append(PoseEstimate(scene_id, im_id, absent[0], 0.9, np.eye(3), np.array([0.0, 0.0, 800.0]), time_s))
        pert.append(PoseEstimate(scene_id, im_id, UNKNOWN_OBJ_ID, 0.95, np.eye(3), np.array([0.0, 0.0, 800.0]),
                                 time_s))
        if n == 0:  # more than 100 estimates in one image: the toolkit keeps the 100 best
            gt = gts[0]
            for k in range(105):
                t = gt.t_mm + rng.normal(size=3) * 40.0
                pert.append(PoseEstimate(scene_id, im_id, gt.obj_id, float(np.round(0.01 + 0.002 * k, 3)), gt.R, t,
                                         time_s))
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / "gt_demo-test.csv", out_dir / "gtpert_demo-test.csv"]
    save_bop19_csv_atomic(paths[0], gt_rows)
    save_bop19_csv_atomic(paths[1], pert)
    return paths


def collect_bop19(eval_dir: Path) -> dict[str, float]:
    """Recall per (error, tau, threshold) from the toolkit's scores_th=*.json, keyed like
    hipose_bop.eval.Scores.recalls ("tau=..._th=..." for VSD, "th=..." otherwise)."""
    out: dict[str, float] = {}
    for sub in sorted(eval_dir.glob("error=*")):
        parts = dict(kv.split("=", 1) for kv in sub.name.split("_"))
        for f in sorted(sub.glob("scores_th=*.json")):
            th = f.name[len("scores_th="):].split("_min-visib")[0]
            key = f"{parts['error']}/" + (f"tau={parts['tau']}_" if "tau" in parts else "") + f"th={th}"
            out[key] = json.loads(f.read_text())["recall"]
    return out


def collect_bop24(eval_dir: Path) -> dict[str, dict[str, dict[str, float]]]:
    """AP per (error type, threshold, object) and targets per object from the toolkit's scores_th=*.json."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for sub in sorted(eval_dir.glob("error=*")):
        err = sub.name.split("_")[0].split("=")[1]
        for f in sorted(sub.glob("scores_th=*.json")):
            th = float(f.name[len("scores_th="):].split("_min-visib")[0])
            kind = "mssd_mm" if err == "mssd" and th >= 1.0 else err  # mm thresholds are 2..20
            data = json.loads(f.read_text())
            out.setdefault(kind, {})[f"{th:.3f}"] = data["scores"]
            out.setdefault("num_targets_per_object", {})["all"] = data["num_targets_per_object"]
    return out


def write_provenance(folder: Path, title: str, commit: str, commands: list[str], inputs: list[Path],
                     notes: str) -> None:
    lines = [f"# {title}", "", f"- BOP toolkit commit: `{commit}`",
             f"- Generated: {_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')} by "
             "`scripts/oracle/run_bop_toolkit_eval.py`", "- Commands (in a patched temporary copy of the toolkit, "
             "its own venv, numpy < 2):", ""]
    lines += [f"      {c}" for c in commands]
    lines += ["", "- Inputs (sha256):", ""]
    lines += [f"      {sha256(p)}  {p.relative_to(REPO) if p.is_relative_to(REPO) else p}" for p in inputs]
    lines += ["", notes, "", PATCH_NOTE, ""]
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "PROVENANCE.md").write_text("\n".join(lines))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bop-toolkit", required=True, help="BOP toolkit checkout (not modified)")
    parser.add_argument("--venv", required=True, help="venv with the toolkit's deps (numpy<2, vispy, its pycocotools)")
    parser.add_argument("--out", default=str(REPO / "tests" / "fixtures" / "oracle"))
    parser.add_argument("--workers", type=int, default=1, help="toolkit --num_workers")
    parser.add_argument("--work-dir", default=None, help="scratch folder (default: a temporary one, removed)")
    args = parser.parse_args()

    toolkit = Path(args.bop_toolkit).resolve()
    venv_bin = Path(args.venv).resolve() / "bin"
    out = Path(args.out).resolve()
    commit_file = toolkit / ".oracle_commit"
    commit = commit_file.read_text().strip() if commit_file.is_file() else subprocess.run(
        ["git", "-C", str(toolkit), "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()

    tmp = tempfile.TemporaryDirectory(prefix="bop_oracle_") if args.work_dir is None else None
    work = Path(args.work_dir or tmp.name).resolve()  # type: ignore[union-attr]
    work.mkdir(parents=True, exist_ok=True)
    fixture_ds = out / "bop19" / "inputs" / "datasets" / "demo"
    results_dir = out / "bop19" / "inputs" / "results"
    make_fixture_dataset(work, fixture_ds)

    tk = patched_toolkit(toolkit, work / "bop_toolkit")
    tk_root = work / "tk_datasets"
    if tk_root.exists():
        shutil.rmtree(tk_root)
    shutil.copytree(fixture_ds, tk_root / "demo")
    tk_results, tk_eval = work / "tk_results", work / "tk_eval"
    for d in (tk_results, tk_eval):
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
    env = {**os.environ, "PATH": f"{venv_bin}{os.pathsep}{os.environ.get('PATH', '')}", "PYTHONPATH": str(tk),
           "BOP_PATH": str(tk_root), "BOP_RESULTS_PATH": str(tk_results), "BOP_EVAL_PATH": str(tk_eval),
           "PYOPENGL_PLATFORM": "egl", "EGL_PLATFORM": "surfaceless", "OMP_NUM_THREADS": "1"}
    log = work / "toolkit.log"
    py = str(venv_bin / "python")
    check = subprocess.run([py, "-c", "import bop_toolkit_lib; print(bop_toolkit_lib.__file__)"], env=env,
                           capture_output=True, text=True, check=True).stdout.strip()
    assert check.startswith(str(tk)), f"the toolkit copy is not the one imported: {check}"

    commands = ["python scripts/enumerate_test_targets.py  (p['dataset'] = 'demo')"]
    run([py, "scripts/enumerate_test_targets.py"], env=env, cwd=tk, log=log)
    targets19 = tk_root / "demo" / "test_targets_bop19.json"
    shutil.copy2(targets19, fixture_ds / "test_targets_bop19.json")
    (out / "targets" / "expected").mkdir(parents=True, exist_ok=True)
    shutil.copy2(targets19, out / "targets" / "expected" / "test_targets_bop19.json")
    # BOP24 targets: ours (the toolkit has no BOP24 mode in enumerate_test_targets.py).
    run([sys.executable, "-m", "hipose_bop", "targets", "--task", "bop24", "--datasets-root", str(fixture_ds.parent),
         "--dataset", "demo"])
    shutil.copy2(fixture_ds / "test_targets_bop24.json", tk_root / "demo" / "test_targets_bop24.json")

    csvs = make_results(fixture_ds.parent, results_dir)
    for csv in csvs:
        shutil.copy2(csv, tk_results / csv.name)
    for task, script in (("bop19", "eval_bop19_pose.py"), ("bop24", "eval_bop24_pose.py")):
        for csv in csvs:
            cmd = ["scripts/" + script, "--renderer_type=vispy", f"--result_filenames={csv.name}",
                   f"--results_path={tk_results}", f"--eval_path={tk_eval / task}",
                   f"--targets_filename=test_targets_{task}.json", f"--num_workers={args.workers}"]
            commands.append("python " + " ".join(cmd).replace(str(work), "$WORK"))
            run([py, *cmd], env=env, cwd=tk, log=log)
            name = csv.stem
            expected = out / task / "expected" / name
            expected.mkdir(parents=True, exist_ok=True)
            shutil.copy2(tk_eval / task / name / f"scores_{task}.json", expected / f"scores_{task}.json")
            detail = collect_bop19(tk_eval / task / name) if task == "bop19" else collect_bop24(tk_eval / task / name)
            (expected / ("recalls.json" if task == "bop19" else "ap.json")).write_text(
                json.dumps(detail, indent=1, sort_keys=True, allow_nan=False) + "\n")
            print(task, name, json.loads((expected / f"scores_{task}.json").read_text()), flush=True)

    inputs = sorted(p for p in fixture_ds.rglob("*") if p.is_file()) + csvs
    cfg_note = ("The dataset: `hipose-bop make-demo --config` with\n\n    "
                + json.dumps(DEMO_CONFIG, sort_keys=True, allow_nan=False)
                + "\n\nreduced to the files the evaluations read. Results files: `make_results()` of the script "
                f"(seed {SEED}). `test_targets_bop19.json` of the dataset is the toolkit's output; "
                "`test_targets_bop24.json` is `hipose-bop targets --task bop24` (one record per image of the BOP19 "
                "targets; the toolkit at this commit has no BOP24 mode in enumerate_test_targets.py and its "
                "eval_bop24_pose.py reads only scene_id and im_id of each record).")
    write_provenance(out / "bop19", "BOP19 oracle (eval_bop19_pose.py, vispy VSD renderer on EGL)", commit,
                     [c for c in commands if "bop19" in c], inputs, cfg_note)
    write_provenance(out / "bop24", "BOP24 oracle (eval_bop24_pose.py)", commit,
                     [c for c in commands if "bop24" in c], inputs, "Inputs: `../bop19/inputs/`. " + cfg_note)
    write_provenance(out / "targets", "Targets oracle (enumerate_test_targets.py)", commit, commands[:1],
                     [p for p in inputs if p.name in ("scene_gt.json", "scene_gt_info.json")],
                     "Input: the dataset of `../bop19/inputs/datasets/demo` (scene_gt.json, scene_gt_info.json).")
    print(f"wrote {out}/{{bop19,bop24,targets}}; toolkit log: {log}")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
