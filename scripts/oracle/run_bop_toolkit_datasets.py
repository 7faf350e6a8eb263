#!/usr/bin/env python
"""Oracle for every registry dataset: the BOP toolkit's OWN, UNMODIFIED scripts score a seeded miniature of
each dataset, and what they write becomes ``tests/fixtures/oracle_datasets/<name>.json``.

For each dataset of ``hipose_bop.dataset_registry`` (or ``--datasets``):

1. ``hipose_bop.synth.miniature.write_miniature`` writes the miniature (the dataset's exact layout: folder,
   split folder, sensors and suffixes, true image sizes and extensions) and ``write_perturbed_results`` a
   seeded BOP19 CSV and a seeded COCO results JSON, in a temporary folder; the sha256 of every generated file
   is recorded (``inputs``), so the test tells a generator drift from a scoring difference;
2. in the toolkit's own virtual environment, with BOP_PATH / BOP_RESULTS_PATH / BOP_EVAL_PATH pointing at a
   copy of that miniature:
   - ``scripts/create_pose_results_file_from_gt.py`` (the GT as a results file: the check users run first);
   - ``scripts/eval_bop19_pose.py`` on both CSVs (``--renderer_type=vispy``, EGL surfaceless). Where the
     registry's ``bop19_refusal()`` is not None it is run anyway, once, and the failure recorded (the
     exception lines of its output);
   - ``scripts/eval_bop24_pose.py`` on both CSVs;
   - ``scripts/calc_gt_coco.py`` (amodal and modal boxes), ``scripts/create_coco_results_file_from_gt.py``
     and ``scripts/eval_bop22_coco.py`` (bbox, segm, modal bbox) on both COCO files. ``calc_gt_coco.py``
     walks every test scene id of ``dataset_params`` and stops on a missing ``scene_gt``: the toolkit's copy
     of the dataset (not the miniature) gets an empty ``scene_gt{suffix}.json`` / ``scene_gt_info{suffix}.json``
     (``{}``) in each scene folder the miniature does not have; the scores do not depend on them (the
     evaluations walk the scenes of the targets only);
3. records the scores (``scores_bop19.json``, ``scores_bop24.json``, ``scores_bop22_coco_*.json``), the recall
   of every (error, tau, threshold) and the AP of every (error, threshold, object), the toolkit's errors,
   digests of the toolkit's ``scene_gt_coco*.json`` (annotations and images without dates) and copies of the
   toolkit-made GT results files (``results/<name>/``).

The toolkit is extracted from its git snapshot (``git archive``; its ``bop_toolkit_lib/tests/data`` is left
out, the snapshot lacks some of its large files) and every extracted file is checked against the commit's
blob id, so nothing is patched. The COCO evaluation needs the toolkit's pycocotools fork
(github.com/MartinSmeyer/cocoapi); ``--cocoapi`` (a git snapshot) is built with the venv's pip into the work
folder and put first on PYTHONPATH; without it the venv's pycocotools is used and PROVENANCE.md says so.
HOT3D's MSPD needs ``hand_tracking_toolkit`` importable in the venv (checked; ``--htt`` names its snapshot for
the commit).

Usage (about 25 minutes on 2 cores with --jobs 2):

    .venv/bin/python scripts/oracle/run_bop_toolkit_datasets.py \\
        --bop-toolkit /work/.mirror/thodan+bop_toolkit/repo --venv /tmp/tkvenv \\
        --cocoapi /work/.mirror/MartinSmeyer+cocoapi/repo \\
        --htt /work/.mirror/facebookresearch+hand_tracking_toolkit/repo --jobs 2
"""

from __future__ import annotations

import argparse
import concurrent.futures
import datetime as _dt
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]

from hipose_bop.dataset_registry import REGISTRY, DatasetEntry, known_dataset_names  # noqa: E402
from hipose_bop.synth.miniature import (  # noqa: E402
    IMAGE_EXTS,
    image_content_digest,
    targets_folder,
    write_miniature,
    write_perturbed_results,
)

SEED = 0
N_SCENES = 1
IMAGES_PER_SCENE = 2
GT_METHOD = "gt-results"  # create_*_results_file_from_gt.py's default results_name
COCO_RUNS = (("bbox", "amodal"), ("segm", "amodal"), ("bbox", "modal"))
TIMEOUT_S = 3600
_EXC_LINE = re.compile(r"^([A-Za-z_][\w.]*(Error|Exception|Interrupt|Exit)):?( .*)?$")


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _git(git_dir: Path, *args: str) -> str:
    return subprocess.run(["git", f"--git-dir={git_dir}", *args], capture_output=True, text=True,
                          check=True).stdout


def _is_git_dir(path: Path) -> bool:
    return (path / "HEAD").is_file() and (path / "objects").is_dir()


def extract_snapshot(source: Path, dest: Path, exclude: tuple[str, ...] = ()) -> str:
    """Extract HEAD of a git snapshot (bare git dir) into dest, verify every file against its blob id,
    return the commit. A work tree is copied as is (commit from its .git if any)."""
    if dest.exists():
        shutil.rmtree(dest)
    if not _is_git_dir(source):
        shutil.copytree(source, dest, ignore=shutil.ignore_patterns(".git", "__pycache__"))
        try:
            return subprocess.run(["git", "-C", str(source), "rev-parse", "HEAD"], capture_output=True, text=True,
                                  check=True).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return "unknown"
    commit = _git(source, "rev-parse", "HEAD").strip()
    dest.mkdir(parents=True)
    spec = ["--", "."] + [f":(exclude){e}" for e in exclude]
    archive = subprocess.run(["git", f"--git-dir={source}", "archive", "HEAD", *spec], capture_output=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
    missing, changed = [], []
    for line in _git(source, "ls-tree", "-r", "HEAD").splitlines():
        meta, path = line.split("\t", 1)
        mode, kind, blob = meta.split()
        if kind != "blob" or any(path == e or path.startswith(e.rstrip("/") + "/") for e in exclude):
            continue
        target = dest / path
        if mode == "120000":
            continue  # symlinks: not used by the scripts
        if not target.is_file():
            missing.append(path)
            continue
        data = target.read_bytes()
        if hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest() != blob:
            changed.append(path)
    if missing or changed:
        raise SystemExit(f"{source}: snapshot extraction incomplete (missing {missing[:5]}, differing {changed[:5]})")
    return commit


def build_cocoapi(source: Path, venv_python: Path, work: Path) -> tuple[Path, str]:
    """Build the pycocotools fork from its snapshot into work/cocoapi_site (the venv's pip, no deps)."""
    src = work / "cocoapi"
    commit = extract_snapshot(source, src)
    site = work / "cocoapi_site"
    if site.exists():
        shutil.rmtree(site)
    proc = subprocess.run([str(venv_python), "-m", "pip", "install", "--no-deps", "--no-build-isolation", "--target",
                           str(site), str(src / "PythonAPI")], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"building the cocoapi fork failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return site, commit


def exception_lines(text: str) -> list[str]:
    """The exception lines (``KeyError: 'hbs'``, ``RuntimeError: ...``) of a log, in order, deduplicated."""
    out: list[str] = []
    for line in text.splitlines():
        line = line.strip()
        m = _EXC_LINE.match(line)
        if m and not line.startswith(("INFO", "WARNING")) and line not in out:
            out.append(line)
    return out


class Runner:
    """Runs toolkit scripts for one dataset and logs them; a failure is returned, not raised."""

    def __init__(self, toolkit: Path, env: dict[str, str], python: str, log: Path, work: Path) -> None:
        self.toolkit, self.env, self.python, self.log, self.work = toolkit, env, python, log, work
        self.commands: list[str] = []

    def __call__(self, script: str, *args: str) -> tuple[int, str, float]:
        cmd = [self.python, f"scripts/{script}", *args]
        shown = "python " + " ".join([f"scripts/{script}", *args]).replace(str(self.work), "$WORK")
        self.commands.append(shown)
        t0 = time.time()
        proc = subprocess.run(cmd, cwd=self.toolkit, env=self.env, capture_output=True, text=True, timeout=TIMEOUT_S)
        elapsed = time.time() - t0
        text = proc.stdout + proc.stderr
        with open(self.log, "a") as handle:
            handle.write(f"\n+ {shown}\n(rc {proc.returncode}, {elapsed:.1f} s)\n{text}")
        return proc.returncode, text, elapsed


def collect_bop19(eval_dir: Path) -> dict[str, float]:
    """Recall per (error, tau, threshold) from the toolkit's scores_th=*.json ("vsd/tau=0.050_th=0.050")."""
    out: dict[str, float] = {}
    for sub in sorted(eval_dir.glob("error=*")):
        parts = dict(kv.split("=", 1) for kv in sub.name.split("_"))
        for f in sorted(sub.glob("scores_th=*.json")):
            th = f.name[len("scores_th="):].split("_min-visib")[0]
            key = f"{parts['error']}/" + (f"tau={parts['tau']}_" if "tau" in parts else "") + f"th={th}"
            out[key] = json.loads(f.read_text())["recall"]
    return out


def collect_bop24(eval_dir: Path) -> dict[str, Any]:
    """AP per (error type, threshold, object) and targets per object from the toolkit's scores_th=*.json."""
    out: dict[str, Any] = {}
    for sub in sorted(eval_dir.glob("error=*")):
        err = sub.name.split("_")[0].split("=")[1]
        for f in sorted(sub.glob("scores_th=*.json")):
            th = float(f.name[len("scores_th="):].split("_min-visib")[0])
            kind = "mssd_mm" if err == "mssd" and th >= 1.0 else err  # the mm thresholds are 2..20
            data = json.loads(f.read_text())
            out.setdefault(kind, {})[f"{th:.3f}"] = data["scores"]
            out["num_targets_per_object"] = data["num_targets_per_object"]
    return out


def gt_coco_digest(path: Path) -> dict[str, Any]:
    """Digest of a toolkit scene_gt_coco*.json without its dates: images (id, file_name, width, height) and
    annotations as loaded, dumped with sorted keys."""
    data = json.loads(path.read_text())
    images = [{k: img[k] for k in ("id", "file_name", "width", "height")} for img in data["images"]]
    return {"images_sha256": hashlib.sha256(json.dumps(images, sort_keys=True).encode()).hexdigest(),
            "annotations_sha256": hashlib.sha256(json.dumps(data["annotations"], sort_keys=True).encode()).hexdigest(),
            "n_images": len(images), "n_annotations": len(data["annotations"]),
            "n_ignore": sum(1 for a in data["annotations"] if a.get("ignore")),
            "categories": [c["id"] for c in data["categories"]]}


def stub_scenes(entry: DatasetEntry, split_dir: Path) -> int:
    """Empty scene_gt / scene_gt_info files in the toolkit's copy for every test scene the miniature lacks."""
    n = 0
    for scene_id in entry.split_scene_ids("test", entry.test_split_type) or ():
        scene_dir = split_dir / f"{scene_id:06d}"
        if scene_dir.is_dir():
            continue
        suffix = entry.annotation_suffix("test", entry.test_split_type, scene_id)
        scene_dir.mkdir(parents=True)
        for stem in ("scene_gt", "scene_gt_info"):
            (scene_dir / f"{stem}{suffix}.json").write_text("{}")
        n += 1
    return n


def run_dataset(name: str, toolkit: Path, venv_bin: Path, cocoapi_site: Path | None, work_root: Path,
                out: Path) -> dict[str, Any]:
    entry = REGISTRY[name]
    work = work_root / name
    if work.exists():
        shutil.rmtree(work)
    gen_root, ours = work / "gen", work / "results"
    t0 = time.time()
    dataset_dir = write_miniature(gen_root, name, seed=SEED, n_scenes=N_SCENES, images_per_scene=IMAGES_PER_SCENE)
    csv_path, coco_path = write_perturbed_results(gen_root, name, ours, seed=SEED)
    t_gen = time.time() - t0
    inputs = {f"dataset/{p.relative_to(dataset_dir).as_posix()}": sha256(p)
              for p in sorted(dataset_dir.rglob("*")) if p.is_file()}
    base = targets_folder(gen_root, name)
    if base != dataset_dir:  # hbs: the toolkit reads the targets from <root>/hbs/
        inputs.update({f"base/{p.name}": sha256(p) for p in sorted(base.iterdir())})
    inputs.update({f"results/{p.name}": sha256(p) for p in (csv_path, coco_path)})
    inputs_content = {f"dataset/{p.relative_to(dataset_dir).as_posix()}": image_content_digest(p)
                      for p in sorted(dataset_dir.rglob("*")) if p.is_file() and p.suffix.lower() in IMAGE_EXTS}

    tk_root, tk_results, tk_eval = work / "tk_datasets", work / "tk_results", work / "tk_eval"
    shutil.copytree(dataset_dir, tk_root / entry.dataset_folder)
    if base != dataset_dir:
        shutil.copytree(base, tk_root / base.name)
    tk_results.mkdir(parents=True)
    tk_eval.mkdir(parents=True)
    for p in (csv_path, coco_path):
        shutil.copy2(p, tk_results / p.name)
    pythonpath = [str(toolkit)] + ([str(cocoapi_site)] if cocoapi_site is not None else [])
    env = {**os.environ, "PATH": f"{venv_bin}{os.pathsep}{os.environ.get('PATH', '')}",
           "PYTHONPATH": os.pathsep.join(pythonpath), "BOP_PATH": str(tk_root), "BOP_RESULTS_PATH": str(tk_results),
           "BOP_EVAL_PATH": str(tk_eval), "PYOPENGL_PLATFORM": "egl", "EGL_PLATFORM": "surfaceless",
           "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    env.pop("VIRTUAL_ENV", None)
    run = Runner(toolkit, env, str(venv_bin / "python"), work / "toolkit.log", work)
    record: dict[str, Any] = {"dataset": name, "dataset_folder": entry.dataset_folder, "seed": SEED,
                              "n_scenes": N_SCENES, "images_per_scene": IMAGES_PER_SCENE,
                              "test_split": entry.test_split, "bop19_refusal": entry.bop19_refusal(),
                              "inputs": inputs, "inputs_content": inputs_content, "bop19": {}, "bop24": {},
                              "coco": {}, "toolkit_files": {}, "gt_coco": {}, "notes": []}
    timings: dict[str, float] = {"generate": round(t_gen, 2)}
    fixture_results = out / "results" / name
    if fixture_results.exists():
        shutil.rmtree(fixture_results)
    fixture_results.mkdir(parents=True)

    rc, text, dt = run("create_pose_results_file_from_gt.py", "--dataset", name, "--split", "test",
                       "--results_path", str(tk_results))
    timings["create_pose_results_file_from_gt"] = round(dt, 1)
    gt_csv = tk_results / f"{GT_METHOD}_{name}-test_pose.csv"
    csvs = [csv_path.name]
    if rc == 0 and gt_csv.is_file():
        shutil.copy2(gt_csv, fixture_results / gt_csv.name)
        record["toolkit_files"][gt_csv.name] = sha256(gt_csv)
        csvs.append(gt_csv.name)
    else:
        record["notes"].append(f"create_pose_results_file_from_gt.py failed: {exception_lines(text)}")

    for csv_name in csvs:
        result_name = csv_name.split(".")[0]
        for task, script in (("bop19", "eval_bop19_pose.py"), ("bop24", "eval_bop24_pose.py")):
            if task == "bop19" and entry.bop19_refusal() is not None and csv_name != csvs[0]:
                continue  # a refused task runs once
            eval_dir = tk_eval / task
            rc, text, dt = run(script, "--renderer_type=vispy", f"--result_filenames={csv_name}",
                               f"--results_path={tk_results}", f"--eval_path={eval_dir}",
                               f"--targets_filename=test_targets_{task}.json", "--num_workers=1")
            timings[f"{task}/{result_name}"] = round(dt, 1)
            scores_path = eval_dir / result_name / f"scores_{task}.json"
            if rc != 0 or not scores_path.is_file():
                record[task][result_name] = {"error": exception_lines(text)[-6:], "returncode": rc,
                                             "last_line": text.strip().splitlines()[-1] if text.strip() else ""}
                continue
            detail = collect_bop19(eval_dir / result_name) if task == "bop19" else collect_bop24(eval_dir / result_name)
            record[task][result_name] = {"scores": json.loads(scores_path.read_text()),
                                         "recalls" if task == "bop19" else "ap": detail}

    split_dir = tk_root / entry.dataset_folder / entry.test_split
    real_scenes = sorted(p.name for p in split_dir.iterdir() if p.is_dir())
    n_stubs = stub_scenes(entry, split_dir)
    if n_stubs:
        record["notes"].append(f"calc_gt_coco.py: {n_stubs} empty stub scenes (scene_gt/scene_gt_info = {{}}) in the "
                               "toolkit's copy, for the test scene ids the miniature does not have")
    gt_coco_ok = True
    for bbox_type in ("amodal", "modal"):
        rc, text, dt = run("calc_gt_coco.py", "--dataset", name, "--dataset_split", "test", "--bbox_type", bbox_type,
                           "--datasets_path", str(tk_root))
        timings[f"calc_gt_coco/{bbox_type}"] = round(dt, 1)
        if rc != 0:
            gt_coco_ok = False
            record["gt_coco"][bbox_type] = {"error": exception_lines(text)[-6:], "returncode": rc}
            continue
        for scene in real_scenes:
            for path in sorted((split_dir / scene).glob("scene_gt_coco*.json")):
                if ("_modal" in path.name) == (bbox_type == "modal"):
                    record["gt_coco"][f"{scene}/{path.name}"] = gt_coco_digest(path)
    if gt_coco_ok:
        record["notes"].append("calc_gt_coco.py wrote scene_gt_coco for the evaluation stream: "
                               + ", ".join(k for k in record["gt_coco"] if "/" in k))
    coco_files = [coco_path.name]
    rc, text, dt = run("create_coco_results_file_from_gt.py", "--dataset", name, "--split", "test",
                       "--results_path", str(tk_results))
    timings["create_coco_results_file_from_gt"] = round(dt, 1)
    gt_json = tk_results / f"{GT_METHOD}_{name}-test_coco.json"
    if rc == 0 and gt_json.is_file():
        shutil.copy2(gt_json, fixture_results / gt_json.name)
        record["toolkit_files"][gt_json.name] = sha256(gt_json)
        coco_files.append(gt_json.name)
    else:
        record["notes"].append(f"create_coco_results_file_from_gt.py failed: {exception_lines(text)}")
    for json_name in coco_files:
        result_name = json_name.split(".")[0]
        per_result: dict[str, Any] = {}
        for ann_type, bbox_type in COCO_RUNS:
            key = ann_type if bbox_type == "amodal" else f"{ann_type}_{bbox_type}"
            rc, text, dt = run("eval_bop22_coco.py", f"--result_filenames={json_name}", f"--ann_type={ann_type}",
                               f"--bbox_type={bbox_type}", f"--results_path={tk_results}",
                               f"--eval_path={tk_eval / 'coco'}")
            timings[f"coco/{result_name}/{key}"] = round(dt, 1)
            suffix = "_modal" if (ann_type == "bbox" and bbox_type == "modal") else ""
            path = tk_eval / "coco" / result_name / f"scores_bop22_coco_{ann_type}{suffix}.json"
            if rc != 0 or not path.is_file():
                per_result[key] = {"error": exception_lines(text)[-6:], "returncode": rc}
            else:
                per_result[key] = {"scores": json.loads(path.read_text())}
        record["coco"][result_name] = per_result
    record["commands"] = run.commands
    record["timings_s"] = timings
    record["written_utc"] = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    (out / f"{name}.json").write_text(json.dumps(record, indent=1, sort_keys=True, allow_nan=False) + "\n")
    return record


def _summary(record: dict[str, Any]) -> str:
    toolkit_s = sum(v for k, v in record.get("timings_s", {}).items() if k != "generate")
    parts = [f"{record['dataset']} ({record.get('written_utc', '?')}, toolkit {toolkit_s:.0f} s):"]
    for task in ("bop19", "bop24"):
        for result, value in record[task].items():
            if "scores" in value:
                key = "bop19_average_recall" if task == "bop19" else "bop24_mAP"
                parts.append(f"{task}[{result.split('_')[0]}]={value['scores'][key]:.4f}")
            else:
                cause = " <- ".join(reversed(value["error"])) or value["last_line"]
                parts.append(f"{task}[{result.split('_')[0]}]=FAILED({cause})")
    for result, runs in record["coco"].items():
        for key, value in runs.items():
            parts.append(f"coco-{key}[{result.split('_')[0]}]="
                         + (f"{value['scores']['AP']:.4f}" if "scores" in value else f"FAILED({value['error'][-1:]})"))
    return " ".join(parts)


def write_provenance(out: Path, records: list[dict[str, Any]], info: dict[str, str], wall_s: float) -> None:
    lines = [
        "# Provenance of the per-dataset BOP toolkit oracle",
        "",
        f"- Written by `scripts/oracle/run_bop_toolkit_datasets.py`; last run "
        f"{_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')} for {info['datasets']} "
        f"({wall_s / 60:.1f} min wall, --jobs {info['jobs']}; each dataset's date below).",
        f"- BOP toolkit: github.com/thodan/bop_toolkit @`{info['toolkit_commit']}`, extracted from its git snapshot "
        "with `git archive` (without `bop_toolkit_lib/tests/data`), every file checked against the commit's blob "
        "ids: run UNMODIFIED.",
        f"- pycocotools: {info['pycocotools']}.",
        f"- hand_tracking_toolkit (HOT3D MSPD): {info['htt']}.",
        f"- Toolkit venv: python {info['python']}, numpy {info['numpy']} ({info['venv']}); VSD: "
        "`--renderer_type=vispy`, `PYOPENGL_PLATFORM=egl`, `EGL_PLATFORM=surfaceless` (Mesa llvmpipe).",
        f"- Generator: `hipose_bop.synth.miniature.write_miniature(root, name, seed={SEED}, n_scenes={N_SCENES}, "
        f"images_per_scene={IMAGES_PER_SCENE})` and `write_perturbed_results(root, name, results, seed={SEED})` "
        f"(our venv: python {info['our_python']}, numpy {info['our_numpy']}); the sha256 of every generated file "
        "is in each `<name>.json` under `inputs`.",
        "- Toolkit-made GT results files (`create_pose_results_file_from_gt.py`, "
        "`create_coco_results_file_from_gt.py`) are kept in `results/<name>/` (sha256 under `toolkit_files`).",
        "- `calc_gt_coco.py` reads every test scene id of `dataset_params`; the toolkit's COPY of each miniature "
        "got empty `scene_gt{suffix}.json` / `scene_gt_info{suffix}.json` in the scene folders the miniature lacks "
        "(the miniature itself and the scores are unaffected).",
        "",
        "Per dataset (BOP19 AR / BOP24 mAP of the perturbed and the GT results file, COCO AP):",
        "",
    ]
    lines += [f"- {_summary(r)}" for r in records]
    lines += ["", "Commands (per dataset, in the toolkit folder; $WORK is the temporary work folder):", "", "```"]
    for r in records:
        lines += [f"# {r['dataset']}", *r["commands"]]
    lines += ["```", ""]
    (out / "PROVENANCE.md").write_text("\n".join(lines))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bop-toolkit", required=True, type=Path, help="toolkit git snapshot (bare) or checkout")
    parser.add_argument("--venv", required=True, type=Path, help="the toolkit's venv (numpy<2, vispy, ...)")
    parser.add_argument("--cocoapi", type=Path, default=None, help="git snapshot of github.com/MartinSmeyer/cocoapi")
    parser.add_argument("--htt", type=Path, default=None, help="git snapshot of hand_tracking_toolkit (commit)")
    parser.add_argument("--out", type=Path, default=REPO / "tests" / "fixtures" / "oracle_datasets")
    parser.add_argument("--datasets", default=",".join(known_dataset_names()))
    parser.add_argument("--jobs", type=int, default=1, help="datasets run in parallel")
    parser.add_argument("--work-dir", type=Path, default=None, help="scratch folder (default: temporary, removed)")
    args = parser.parse_args()

    names = [n for n in args.datasets.split(",") if n]
    unknown = [n for n in names if n not in REGISTRY]
    if unknown:
        raise SystemExit(f"unknown datasets {unknown}")
    t_start = time.time()
    tmp = tempfile.TemporaryDirectory(prefix="oracle_datasets_") if args.work_dir is None else None
    work = Path(args.work_dir or tmp.name).resolve()  # type: ignore[union-attr]
    work.mkdir(parents=True, exist_ok=True)
    venv_bin = args.venv.resolve() / "bin"
    venv_python = venv_bin / "python"
    toolkit = work / "bop_toolkit"
    every = set(names) == set(known_dataset_names())
    info: dict[str, str] = {"jobs": str(args.jobs), "venv": str(args.venv),
                            "datasets": "every dataset" if every else ", ".join(names)}
    info["toolkit_commit"] = extract_snapshot(args.bop_toolkit.resolve(), toolkit, ("bop_toolkit_lib/tests/data",))
    cocoapi_site = None
    if args.cocoapi is not None:
        cocoapi_site, coco_commit = build_cocoapi(args.cocoapi.resolve(), venv_python, work)
        info["pycocotools"] = (f"the toolkit's fork github.com/MartinSmeyer/cocoapi @`{coco_commit}`, built from its "
                               "snapshot with the venv's pip (`--no-deps --no-build-isolation --target`) and put first "
                               "on PYTHONPATH")
    else:
        version = subprocess.run([str(venv_python), "-c", "import pycocotools, importlib.metadata as m; "
                                  "print(m.version('pycocotools'))"], capture_output=True, text=True).stdout.strip()
        info["pycocotools"] = (f"UPSTREAM pycocotools {version} of the venv (the fork was not given: GT `ignore` "
                               "flags are then overwritten by `iscrowd`)")
    probe = subprocess.run([str(venv_python), "-c", "import sys, numpy, hand_tracking_toolkit.camera as c; "
                            "print(sys.version.split()[0], numpy.__version__, c.__file__)"],
                           capture_output=True, text=True)
    if probe.returncode != 0:
        raise SystemExit(f"hand_tracking_toolkit is not importable in {args.venv}: {probe.stderr[-500:]}")
    py_version, np_version, htt_file = probe.stdout.split()
    info["python"], info["numpy"] = py_version, np_version
    htt_commit = _git(args.htt, "rev-parse", "HEAD").strip() if args.htt is not None and _is_git_dir(args.htt) else "?"
    info["htt"] = (f"github.com/facebookresearch/hand_tracking_toolkit @`{htt_commit}`, installed in the venv with "
                   f"`pip install --no-deps` ({htt_file})")
    import numpy

    info["our_python"], info["our_numpy"] = sys.version.split()[0], numpy.__version__
    args.out.mkdir(parents=True, exist_ok=True)

    records: dict[str, dict[str, Any]] = {}
    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = {pool.submit(run_dataset, n, toolkit, venv_bin, cocoapi_site, work, args.out): n for n in names}
        for future in concurrent.futures.as_completed(futures):
            record = future.result()
            records[record["dataset"]] = record
            print(f"[{time.time() - t_start:6.0f} s] {_summary(record)}", flush=True)
    # PROVENANCE.md covers every fixture present (a rerun of some datasets keeps the others' records)
    all_records = []
    for name in known_dataset_names():
        if name in records:
            all_records.append(records[name])
        elif (args.out / f"{name}.json").is_file():
            all_records.append(json.loads((args.out / f"{name}.json").read_text()))
    write_provenance(args.out, all_records, info, time.time() - t_start)
    print(f"wrote {args.out} ({time.time() - t_start:.0f} s)")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
