"""Oracle for the dataset registry: dump what the BOP toolkit's own ``dataset_params.py`` (and the VSD
deltas and BOP'24 estimate caps of its evaluation scripts) says about every dataset, split and split type,
into ``tests/fixtures/dataset_params/toolkit_dataset_params.json.gz``; ``tests/test_dataset_registry.py``
compares ``hipose_bop/dataset_registry.py`` with it.

Runs the toolkit's unmodified library in its own venv (numpy < 2): the toolkit is read from a checkout
(``--bop-toolkit``, e.g. an extracted ``git archive`` of github.com/thodan/bop_toolkit), and only
``inout.load_cam_params`` is replaced in memory (it reads the camera file, which does not exist here;
the dump records the file's path instead). No dataset is needed: the parameters are static.

Usage: ``python scripts/oracle/dump_bop_toolkit_dataset_params.py --bop-toolkit PATH --python VENV/bin/python``
"""

from __future__ import annotations

import argparse
import datetime as _dt
import gzip
import hashlib
import json
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
OUT = REPO / "tests" / "fixtures" / "dataset_params"

# Split types tried per split, besides None and "pbr" (every one the toolkit's branches name).
SPLIT_TYPES = ("primesense", "kinect", "canon", "render_reconst", "synthetless", "render", "real", "synt")

_DUMP = textwrap.dedent('''
    import ast, json, os, sys, traceback
    from bop_toolkit_lib import dataset_params as dp, inout

    inout.load_cam_params = lambda path: {}  # the camera file is not read; its path is recorded
    root = "/D"
    split_types = [None, "pbr"] + json.loads(sys.argv[1])
    out = {"datasets": {}}

    def scrub(value):
        if isinstance(value, str):
            return value.replace(root + "/", "")
        if isinstance(value, dict):
            return {str(k): scrub(v) for k, v in value.items() if not callable(v)}
        if isinstance(value, (list, tuple)):
            return [scrub(v) for v in value]
        return value

    names = ["lm", "lmo", "tless", "tudl", "tyol", "ruapc", "icmi", "icbin", "itodd", "itoddmv", "hbs", "hb",
             "ycbv", "hope", "hopev2", "hot3d", "handal", "ipd", "xyzibd"]
    for name in names:
        rec = {}
        for model_type in (None, "eval", "cad"):
            m = dp.get_model_params(root, name, model_type)
            rec.setdefault("models", {})[str(model_type)] = scrub(m)
        try:
            rec["camera"] = scrub(dp.get_camera_params(root, name))
        except Exception as e:
            rec["camera"] = {"error": f"{type(e).__name__}: {e}"}
        splits = {}
        for split in ("train", "val", "test"):
            for st in split_types:
                key = f"{split}/{st}"
                try:
                    p = dp.get_split_params(root, name, split, st)
                except Exception as e:
                    splits[key] = {"error": f"{type(e).__name__}: {e}"}
                    continue
                s = {k: scrub(v) for k, v in p.items() if not callable(v) and not k.endswith("_tpath")}
                s["image_tpaths"] = sorted(k for k in p
                                           if k.endswith("_tpath") and not k.startswith(("scene_", "mask")))
                scenes = p.get("scene_ids") or []
                per_scene = {}
                for scene in sorted(set([scenes[0], scenes[-1]]) if scenes else []):
                    try:
                        keys = dp.scene_tpaths_keys(p["eval_modality"], p["eval_sensor"], scene)
                        mod = dp.get_scene_sensor_or_modality(p["eval_modality"], scene)
                        sen = dp.get_scene_sensor_or_modality(p["eval_sensor"], scene)
                        per_scene[str(scene)] = {
                            "eval_sensor": sen, "eval_modality": mod,
                            "im_size": list(dp.get_im_size(p, mod, sen)),
                            "files": {k: scrub(p[v]) if v in p else None for k, v in keys.items()},
                        }
                    except Exception as e:
                        per_scene[str(scene)] = {"error": f"{type(e).__name__}: {e}"}
                s["per_scene"] = per_scene
                splits[key] = s
        rec["splits"] = splits
        out["datasets"][name] = rec

    # VSD deltas of eval_bop19_pose.py (the dict literal of its p["errors"][0]) and eval_calc_errors.py.
    tk = os.path.dirname(os.path.dirname(dp.__file__))
    for script in ("eval_bop19_pose.py", "eval_calc_errors.py"):
        tree = ast.parse(open(os.path.join(tk, "scripts", script)).read())
        for node in ast.walk(tree):
            if isinstance(node, ast.Dict):
                keys = [k.value for k in node.keys if isinstance(k, ast.Constant)]
                if "vsd_deltas" in keys:
                    value = node.values[keys.index("vsd_deltas")]
                    out.setdefault("vsd_deltas", {})[script] = ast.literal_eval(value)
    # BOP'24 estimate caps: the default of eval_bop24_pose.py and the dataset branches that change it.
    caps = {}
    for script in ("eval_bop24_pose.py", "eval_calc_errors.py"):
        src = open(os.path.join(tk, "scripts", script)).read()
        tree = ast.parse(src)
        for node in ast.walk(tree):
            if isinstance(node, ast.If) and isinstance(node.test, ast.Compare):
                test = ast.unparse(node.test)
                body = ast.unparse(node.body[0]) if node.body else ""
                if "max_num_estimates_per_image" in body:
                    caps.setdefault(script, []).append([test, body])
            if isinstance(node, ast.Dict):
                keys = [k.value for k in node.keys if isinstance(k, ast.Constant)]
                if "max_num_estimates_per_image" in keys:
                    value = node.values[keys.index("max_num_estimates_per_image")]
                    caps.setdefault(script + ":default", ast.literal_eval(value))
    out["bop24_caps"] = caps
    print(json.dumps(out, indent=1, sort_keys=True))
''')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bop-toolkit", required=True, type=Path, help="a checkout of github.com/thodan/bop_toolkit")
    parser.add_argument("--python", required=True, help="the toolkit venv's python (numpy < 2)")
    parser.add_argument("--commit", required=True, help="the toolkit commit the checkout is of")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    cmd = [args.python, "-c", _DUMP, json.dumps(list(SPLIT_TYPES), allow_nan=False)]
    result = subprocess.run(cmd, env={"PYTHONPATH": str(args.bop_toolkit.resolve()), "PATH": "/usr/bin:/bin"},
                            capture_output=True, text=True, check=False)
    if result.returncode != 0:
        sys.stderr.write(result.stderr)
        return 1
    data = json.loads(result.stdout)
    args.out.mkdir(parents=True, exist_ok=True)
    dump = args.out / "toolkit_dataset_params.json.gz"  # gzip: the scene id lists repeat (1.3 MB -> 70 KB)
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False) + "\n"
    dump.write_bytes(gzip.compress(text.encode(), mtime=0))
    digest = hashlib.sha256(gzip.decompress(dump.read_bytes())).hexdigest()
    version = subprocess.run([args.python, "-c", "import sys, numpy; print(sys.version.split()[0], numpy.__version__)"],
                             capture_output=True, text=True, check=True).stdout.split()
    (args.out / "PROVENANCE.md").write_text(
        "# Provenance of `toolkit_dataset_params.json.gz`\n\n"
        f"- BOP toolkit commit: `{args.commit}` (github.com/thodan/bop_toolkit), unmodified.\n"
        f"- Generated: {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC by "
        "`scripts/oracle/dump_bop_toolkit_dataset_params.py` (python "
        f"{version[0]}, numpy {version[1]}).\n"
        "- What it holds: for every dataset of the toolkit's `dataset_params.py`, `get_model_params` (model "
        "types None, eval, cad), `get_camera_params` (the camera file's path: `inout.load_cam_params` is "
        "replaced in memory, no file is read) and `get_split_params` for train/val/test x split types "
        f"None, pbr, {', '.join(SPLIT_TYPES)} (an exception is recorded as its message), with the "
        "evaluation files, sensor, modality and image size of the first and last scene through "
        "`scene_tpaths_keys` / `get_im_size`; the `vsd_deltas` literals of `scripts/eval_bop19_pose.py` "
        "and `scripts/eval_calc_errors.py`; the BOP'24 estimate caps of `scripts/eval_bop24_pose.py` and "
        "`scripts/eval_calc_errors.py` (the default and the dataset branches, as source text).\n"
        "- Paths are relative to the datasets root.\n"
        f"- sha256 of the JSON (decompressed): `{digest}`\n\n"
        "Command:\n\n"
        "    python scripts/oracle/dump_bop_toolkit_dataset_params.py --bop-toolkit $TK --python "
        "$VENV/bin/python --commit " + args.commit + "\n")
    print(f"wrote {dump} ({dump.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
