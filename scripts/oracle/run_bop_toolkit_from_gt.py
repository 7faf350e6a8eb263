#!/usr/bin/env python
"""Oracle for ``results-from-gt``: run the BOP toolkit's own GT-to-results scripts and keep what they write.

    .venv/bin/python scripts/oracle/run_bop_toolkit_from_gt.py \
        [--toolkit-git /work/.mirror/thodan+bop_toolkit/repo] [--rev HEAD] [--venv /tmp/tkvenv] \
        [--out tests/fixtures/results_from_gt]

The venv needs what the scripts import: numpy < 2, scipy, scikit-image, tqdm, pycocotools, imageio, pypng
(the toolkit runs from PYTHONPATH, not installed). What it does:

1. extracts the toolkit at ``--rev`` with ``git archive`` (without ``bop_toolkit_lib/tests/``, its own
   test data) into a temporary folder; the scripts run
   unmodified, only ``bop_toolkit_lib/dataset_params.py`` of a temporary copy learns the dataset ``demo``,
   with ``scripts/oracle/run_bop_toolkit_coco.py``'s patch (imported from it, one patch for both
   oracles): object ids and symmetric ids from models_info.json, scenes from the test folder, image
   size from camera.json;
2. copies the two committed demo datasets into temporary roots: the COCO oracle's
   (``tests/fixtures/oracle/coco/datasets``: masks, GT with visib_fract < 0.1, an emptied visible mask, two
   images left out of the targets) and the BOP19 oracle's (``tests/fixtures/oracle/bop19/inputs/datasets``);
   the COCO one gets a ``test_targets_bop24.json`` made of the (scene_id, im_id) of its BOP19 targets
   (kept under ``inputs/`` of the output; the toolkit's pose script reads that file by default);
3. runs ``calc_gt_coco.py`` (amodal and modal: the COCO script reads its files), then
   ``create_pose_results_file_from_gt.py`` (defaults; noise ``--stdt 5 --stdo 0.1 --seed 7``;
   ``--n_first 7``) and ``create_coco_results_file_from_gt.py`` (segm / bbox x amodal / modal) on the
   COCO dataset, and the pose script with its defaults on the BOP19 dataset;
4. writes under ``--out``: the files the scripts wrote (``coco_demo/``, ``bop19_demo/``), ``manifest.json``
   (one entry per run: file, dataset, arguments) and PROVENANCE.md (commit, commands, versions, SHA-256s).

``--min_visib_gt`` is not exercised: the toolkit's parser has no ``type`` for it, so a value given on the
command line is a str and the script fails comparing it with a float; only its default 0.0 can be run.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parents[2]
DATASETS = {
    "coco_demo": REPO / "tests" / "fixtures" / "oracle" / "coco" / "datasets",
    "bop19_demo": REPO / "tests" / "fixtures" / "oracle" / "bop19" / "inputs" / "datasets",
}
POSE_SCRIPT = "create_pose_results_file_from_gt.py"
COCO_SCRIPT = "create_coco_results_file_from_gt.py"
TOOLKIT_TESTS = "bop_toolkit_lib/tests"

# (dataset, script, results_name, extra toolkit arguments)
RUNS: tuple[tuple[str, str, str, tuple[str, ...]], ...] = (
    ("coco_demo", POSE_SCRIPT, "gt-results", ()),
    ("coco_demo", POSE_SCRIPT, "noisy", ("--stdt", "5", "--stdo", "0.1", "--seed", "7")),
    ("coco_demo", POSE_SCRIPT, "first7", ("--n_first", "7")),
    ("coco_demo", COCO_SCRIPT, "gt-results", ()),
    ("coco_demo", COCO_SCRIPT, "bbox", ("--ann_type", "bbox")),
    ("coco_demo", COCO_SCRIPT, "modal", ("--bbox_type", "modal")),
    ("coco_demo", COCO_SCRIPT, "modalbbox", ("--bbox_type", "modal", "--ann_type", "bbox")),
    ("bop19_demo", POSE_SCRIPT, "gt-results", ()),
)


def _coco_oracle() -> ModuleType:
    """scripts/oracle/run_bop_toolkit_coco.py as a module (for its dataset_params patch)."""
    path = Path(__file__).resolve().with_name("run_bop_toolkit_coco.py")
    spec = importlib.util.spec_from_file_location("run_bop_toolkit_coco", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _run(cmd: list[str], env: dict[str, str], log: list[str], cwd: Path | None = None) -> None:
    log.append(" ".join(cmd))
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=cwd)
    if proc.returncode != 0:
        sys.stderr.write(proc.stdout[-4000:] + proc.stderr[-4000:])
        raise SystemExit(f"failed ({proc.returncode}): {' '.join(cmd)}")


def _dataset_facts(ds_dir: Path) -> tuple[list[int], list[int], list[int], tuple[int, int]]:
    info = {int(k): v for k, v in json.loads((ds_dir / "models_eval" / "models_info.json").read_text()).items()}
    sym = [o for o, rec in info.items() if rec.get("symmetries_discrete") or rec.get("symmetries_continuous")]
    scenes = sorted(int(p.name) for p in (ds_dir / "test").iterdir() if p.is_dir() and p.name.isdigit())
    camera = json.loads((ds_dir / "camera.json").read_text())
    return sorted(info), sorted(sym), scenes, (int(camera["width"]), int(camera["height"]))


def _bop24_from_bop19(ds_dir: Path) -> Path:
    """test_targets_bop24.json: the (scene_id, im_id) of the BOP19 targets, first-seen order, toolkit layout."""
    seen: dict[tuple[int, int], None] = {}
    for rec in json.loads((ds_dir / "test_targets_bop19.json").read_text()):
        seen.setdefault((rec["scene_id"], rec["im_id"]), None)
    lines = [json.dumps({"im_id": i, "scene_id": s}, sort_keys=True, allow_nan=False) for s, i in seen]
    path = ds_dir / "test_targets_bop24.json"
    path.write_text("[\n" + ",\n".join(lines) + "\n]")
    return path


def _annotations(path: Path) -> list[dict]:
    return json.loads(path.read_text())["annotations"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--toolkit-git", type=Path, default=Path("/work/.mirror/thodan+bop_toolkit/repo"),
                        help="git dir of a BOP toolkit clone (read with git archive, never modified)")
    parser.add_argument("--rev", default="HEAD")
    parser.add_argument("--venv", type=Path, default=Path("/tmp/tkvenv"))
    parser.add_argument("--out", type=Path, default=REPO / "tests" / "fixtures" / "results_from_gt")
    args = parser.parse_args()

    patch = _coco_oracle()._patch_dataset_params
    python = args.venv / "bin" / "python"
    commit = subprocess.run(["git", "-C", str(args.toolkit_git), "rev-parse", args.rev], capture_output=True,
                            text=True, check=True).stdout.strip()
    commands: list[str] = []
    manifest: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="oracle_from_gt_") as tmp_name:
        tmp = Path(tmp_name)
        src = tmp / "bop_toolkit_src"
        src.mkdir()
        # bop_toolkit_lib/tests/ (the toolkit's own test data, large) is left out: a partial clone may lack it.
        archive = subprocess.run(["git", "-C", str(args.toolkit_git), "archive", commit, "--", ".",
                                  f":(exclude){TOOLKIT_TESTS}"], capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
        commands.append(f"git -C <toolkit> archive {commit} -- . ':(exclude){TOOLKIT_TESTS}' "
                        "| tar -x -C <tmp>/bop_toolkit_src")

        results: dict[str, Path] = {}
        envs: dict[str, dict[str, str]] = {}
        toolkits: dict[str, Path] = {}
        facts: dict[str, tuple] = {}
        for name, source in DATASETS.items():
            root = tmp / name / "datasets"
            shutil.copytree(source, root)
            ds_dir = root / "demo"
            if name == "coco_demo":
                _bop24_from_bop19(ds_dir)
            toolkit = tmp / name / "bop_toolkit"
            shutil.copytree(src, toolkit)
            facts[name] = _dataset_facts(ds_dir)
            patch(toolkit, *facts[name])
            results[name] = tmp / name / "results"
            toolkits[name] = toolkit
            env = dict(os.environ, PYTHONPATH=str(toolkit), BOP_PATH=str(root),
                       BOP_RESULTS_PATH=str(results[name]), BOP_EVAL_PATH=str(tmp / name / "eval"))
            env.pop("VIRTUAL_ENV", None)
            envs[name] = env

        coco_root = tmp / "coco_demo" / "datasets"
        for bbox_type in ("amodal", "modal"):
            _run([str(python), str(toolkits["coco_demo"] / "scripts" / "calc_gt_coco.py"), "--dataset", "demo",
                  "--dataset_split", "test", "--bbox_type", bbox_type, "--datasets_path", str(coco_root)],
                 envs["coco_demo"], commands)
        # The COCO oracle fixture holds calc_gt_coco.py's files of this dataset: they must be the same.
        expected = REPO / "tests" / "fixtures" / "oracle" / "coco" / "expected" / "test"
        same_coco_gt = all(
            _annotations(scene / name) == _annotations(expected / scene.name / name)
            for scene in sorted((coco_root / "demo" / "test").iterdir())
            for name in ("scene_gt_coco.json", "scene_gt_coco_modal.json"))

        for dataset, script, results_name, extra in RUNS:
            cmd = [str(python), str(toolkits[dataset] / "scripts" / script), "--dataset", "demo", "--split", "test",
                   "--results_path", str(results[dataset]), "--results_name", results_name, *extra]
            before = set(results[dataset].glob("*")) if results[dataset].is_dir() else set()
            _run(cmd, envs[dataset], commands, cwd=tmp)
            new = sorted(set(results[dataset].glob("*")) - before)
            if len(new) != 1:
                raise SystemExit(f"expected one new file from {' '.join(cmd)}; got {new}")
            options = dict(zip(extra[::2], extra[1::2]))
            manifest.append({"dataset": dataset, "script": script, "results_name": results_name,
                             "args": {k.lstrip("-"): v for k, v in options.items()},
                             "file": f"{dataset}/{new[0].name}"})

        out = args.out
        if out.exists():
            shutil.rmtree(out)
        for dataset in DATASETS:
            shutil.copytree(results[dataset], out / dataset)
        (out / "inputs" / "coco_demo").mkdir(parents=True)
        shutil.copy2(coco_root / "demo" / "test_targets_bop24.json", out / "inputs" / "coco_demo")
        (out / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True, allow_nan=False) + "\n")

        versions = subprocess.run([str(python), "-c", "import numpy, scipy, sys; print(sys.version.split()[0], "
                                   "numpy.__version__, scipy.__version__)"], capture_output=True,
                                  text=True).stdout.split()
        inputs = sorted(p for source in DATASETS.values() for p in source.rglob("*")
                        if p.is_file() and p.suffix == ".json")
        outputs = sorted(p for p in out.rglob("*") if p.is_file())
        lines = [
            "# Provenance of the results-from-gt oracle fixtures",
            "",
            f"- Written by `scripts/oracle/run_bop_toolkit_from_gt.py` on "
            f"{datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M')} UTC.",
            f"- BOP toolkit commit: `{commit}` (github.com/thodan/bop_toolkit), extracted with `git archive`; "
            f"`scripts/{POSE_SCRIPT}`, `scripts/{COCO_SCRIPT}` and `scripts/calc_gt_coco.py` ran unmodified.",
            "- Only change, in temporary copies: `bop_toolkit_lib/dataset_params.py` learns the dataset `demo` "
            "(`_patch_dataset_params` of `scripts/oracle/run_bop_toolkit_coco.py`, LM-O's parameters): "
            + "; ".join(f"{name}: obj_ids {f[0]}, symmetric {f[1]}, scene_ids {f[2]}, im_size {f[3]}"
                        for name, f in facts.items()) + ".",
            f"- Toolkit venv: python {versions[0] if versions else '?'}, numpy "
            f"{versions[1] if len(versions) > 1 else '?'}, scipy {versions[2] if len(versions) > 2 else '?'}; "
            "paths from BOP_PATH and BOP_RESULTS_PATH (`bop_toolkit_lib/config.py`).",
            "- Datasets: `coco_demo` = `tests/fixtures/oracle/coco/datasets` "
            "(+ `inputs/coco_demo/test_targets_bop24.json`, "
            "the (scene_id, im_id) of its BOP19 targets), "
            "`bop19_demo` = `tests/fixtures/oracle/bop19/inputs/datasets`.",
            f"- calc_gt_coco.py's scene_gt_coco[_modal].json annotations equal those of "
            f"`tests/fixtures/oracle/coco/expected/test/`: {'yes' if same_coco_gt else 'NO'}.",
            "- `--min_visib_gt` is not run: the toolkit's argparse gives it as a str (no `type`), and the "
            "script then fails on `float >= str`; only its default 0.0 is reachable from the command line.",
            "",
            "Commands (`<tmp>` is a temporary folder):",
            "",
            "```",
            *[c.replace(str(tmp), "<tmp>") for c in commands],
            "```",
            "",
            "Inputs (sha256, the JSON files the scripts read; the masks are those of the COCO oracle):",
            "",
            "```",
            *[f"{_sha256(p)}  {p.relative_to(REPO)}" for p in inputs],
            "```",
            "",
            "Outputs (sha256):",
            "",
            "```",
            *[f"{_sha256(p)}  {p.relative_to(out)}" for p in outputs],
            "```",
            "",
        ]
        (out / "PROVENANCE.md").write_text("\n".join(lines))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
