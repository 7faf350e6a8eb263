#!/usr/bin/env python
"""Oracle for the BOP layout converters: run the BOP toolkit's own converter scripts and record what they write.

Run with the project's environment (it generates the inputs with this file's ``make_scenewise_split``,
which the tests import too), pointing at the BOP toolkit's git directory (or a checkout) and at a
separate virtual environment that has numpy < 2, ``webdataset`` and the toolkit's requirements:

    .venv/bin/python scripts/oracle/run_bop_toolkit_convert.py \
        --bop-toolkit PATH/bop_toolkit[.git] --venv PATH/venv --out tests/fixtures/layout_oracle

What it does:
1. generates two small scene-wise splits (2 scenes x 2 images, 64x48, seeded; see
   :func:`make_scenewise_split`): ``mixed`` (rgb PNG in scene 1, JPEG in scene 2, gray TIFF, 16-bit
   depth PNG, amodal and visible masks, one mask covering the top-left pixel) and ``pbr`` (rgb JPEG
   everywhere, no mask on the top-left pixel);
2. extracts the toolkit's ``bop_toolkit_lib`` (without its test data) into a temporary folder (the
   toolkit itself is never modified) and runs, with the other environment's python and
   ``PYTHONHASHSEED=0`` (the toolkit orders keys by iterating a ``set``):
   ``bop_toolkit_lib/dataset/convert_scenewise_to_imagewise.py --nprocs 1`` on both splits (its serial
   path, ``--nprocs 0``, calls the scene converter with one argument missing) and
   ``bop_toolkit_lib/dataset/convert_imagewise_to_webdataset.py`` with ``--maxcount 1000`` and
   ``--maxcount 3`` on the ``pbr`` imagewise output, and once on the ``mixed`` one (it fails: the
   members of every key are chosen from the first key's files);
3. converts both splits with ``hipose_bop.data.convert_layout`` too and reads every image with the
   toolkit's own readers (``bop_scenewise.load_image_data`` on the source, ``bop_imagewise`` /
   ``bop_webdataset.load_image_data`` on the toolkit's and on our outputs): rgb, depth in mm, masks, GT
   and GT info, recording where the layouts disagree (the toolkit's own RLE of a mask on the top-left
   pixel decodes inverted);
4. writes ``expected.json`` under --out: the SHA-256 of every generated input file, of every
   imagewise output file (byte-stable), and per webdataset run the shard names, the keys per shard, each
   member's name, size, SHA-256 and tar header fields, and the parsed ``key_to_shard.json`` (tar
   headers carry the write time, so shards are not byte-stable), the failure of the ``mixed`` run and
   the reader comparisons of step 3 (``toolkit_reads``); ``toolkit_webdataset/`` (the ``--maxcount 3``
   shards and key_to_shard.json the toolkit wrote for ``pbr``: real toolkit output, unterminated last
   shard included, for the reader tests); and ``PROVENANCE.md`` (toolkit commit, commands, date,
   versions).

No toolkit code is copied into the repository: only digests, facts about its outputs and that output.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

WIDTH, HEIGHT = 64, 48
# (scene_id, image ids, rgb extension) of each variant; im id 10 checks numeric (not text) key order.
VARIANTS: dict[str, tuple[tuple[int, tuple[int, ...], str], ...]] = {
    "mixed": ((1, (0, 3), ".png"), (2, (2, 10), ".jpg")),
    "pbr": ((1, (0, 3), ".jpg"), (2, (2, 10), ".jpg")),
}


def _write_json(path: Path, content: Any) -> None:
    """BOP-style JSON (one top-level entry per line, keys in numeric order), plain ``json`` only."""
    if isinstance(content, dict):
        items = sorted(content.items(), key=lambda kv: int(kv[0]))
        text = "{\n" + ",\n".join(f'  "{k}": {json.dumps(v, sort_keys=True, allow_nan=False)}'
                                    for k, v in items) + "\n}"
    else:
        text = json.dumps(content, sort_keys=True, allow_nan=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def _box(mask: np.ndarray) -> list[int]:
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return [-1, -1, -1, -1]
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())]


def make_scenewise_split(split_dir: Path, variant: str = "mixed", *, multisensor: bool = False,
                         empty_image: bool = False, seed: int = 7) -> list[Path]:
    """Write a small seeded BOP scene-wise split into ``split_dir`` (created) and return its files.

    Per scene: ``scene_camera.json`` (cam_K with integer zeros, depth_scale 0.1 or the integer 1,
    scene 2 also cam_R_w2c / cam_t_w2c), ``scene_gt.json`` (2 instances per image, one translation
    with an integer), ``scene_gt_info.json`` (from the masks), ``rgb/`` (PNG or JPEG per
    ``VARIANTS``), ``gray/`` (8-bit TIFF, written with pillow), ``depth/`` (16-bit PNG), ``mask/`` and ``mask_visib/``
    (0/255 PNGs). ``multisensor`` adds a ``photoneo`` stream (``rgb_photoneo/``,
    ``depth_photoneo/``, ``scene_camera_photoneo.json``, ``scene_gt_photoneo.json``,
    ``scene_gt_info_photoneo.json``, ``mask_visib_photoneo/``); ``empty_image`` gives scene 2's
    last image no GT instance (the toolkit's converter cannot convert that). Deterministic for a
    seed and an imageio/pillow version."""
    import imageio.v2 as imageio
    from PIL import Image

    rng = np.random.default_rng(seed)
    split_dir = Path(split_dir)
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH]
    for scene_id, im_ids, rgb_ext in VARIANTS[variant]:
        scene = split_dir / f"{scene_id:06d}"
        cameras: dict[str, Any] = {}
        gts: dict[str, Any] = {}
        infos: dict[str, Any] = {}
        for n, im_id in enumerate(im_ids):
            cam: dict[str, Any] = {"cam_K": [572.4114, 0, 32.5 + n, 0, 573.57043, 24.25, 0, 0, 1],
                                   "depth_scale": 0.1 if scene_id == 1 else 1}
            if scene_id == 2:
                cam["cam_R_w2c"] = [1, 0, 0, 0, 1, 0, 0, 0, 1]
                cam["cam_t_w2c"] = [0.5, -2, 1000.25]
            cameras[str(im_id)] = cam
            base = (xx[..., None] * 3 + yy[..., None] * 5 + np.array([0, 60, 120]) + 40 * scene_id + 17 * n)
            rgb = ((base + rng.integers(0, 24, base.shape)) % 256).astype(np.uint8)
            gray = ((xx * 2 + yy * 3 + rng.integers(0, 16, xx.shape) + 11 * im_id) % 256).astype(np.uint8)
            depth = (600 + 7 * xx + 3 * yy + rng.integers(0, 50, xx.shape) + 1000 * scene_id).astype(np.uint16)
            (scene / "rgb").mkdir(parents=True, exist_ok=True)
            (scene / "gray").mkdir(exist_ok=True)
            (scene / "depth").mkdir(exist_ok=True)
            if rgb_ext == ".jpg":
                imageio.imwrite(scene / "rgb" / f"{im_id:06d}.jpg", rgb, quality=95)
            else:
                imageio.imwrite(scene / "rgb" / f"{im_id:06d}.png", rgb)
            # pillow, not imageio: imageio's TIFF writer stamps the write time into the file.
            Image.fromarray(gray).save(scene / "gray" / f"{im_id:06d}.tif", format="TIFF")
            imageio.imwrite(scene / "depth" / f"{im_id:06d}.png", depth)
            n_inst = 0 if (empty_image and scene_id == 2 and n == len(im_ids) - 1) else 2
            gt_list, info_list = [], []
            for gt_idx in range(n_inst):
                # Instance 0 of scene 1 image 0 is truncated at the top-left corner (pixel (0, 0) set).
                corner = variant == "mixed" and scene_id == 1 and n == 0 and gt_idx == 0
                x0 = 0 if corner else int(rng.integers(2, 30))
                y0 = 0 if corner else int(rng.integers(2, 20))
                w, h = int(rng.integers(8, 30)), int(rng.integers(6, 24))
                amodal = (xx >= x0) & (xx < x0 + w) & (yy >= y0) & (yy < y0 + h)
                cx, cy = x0 + w // 2, y0 + h // 2
                occluder = (xx - cx) ** 2 + (yy - cy - h // 3) ** 2 < (w // 3) ** 2
                visib = amodal & ~occluder if gt_idx == 1 else amodal
                for folder, mask in (("mask", amodal), ("mask_visib", visib)):
                    (scene / folder).mkdir(exist_ok=True)
                    imageio.imwrite(scene / folder / f"{im_id:06d}_{gt_idx:06d}.png",
                                    mask.astype(np.uint8) * 255)
                gt_list.append({"cam_R_m2c": [1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0],
                                "cam_t_m2c": [round(float(rng.normal(0, 50)), 4), 12, 800.5 + gt_idx],
                                "obj_id": gt_idx + 1})
                n_all, n_vis = int(amodal.sum()), int(visib.sum())
                info_list.append({"bbox_obj": _box(amodal), "bbox_visib": _box(visib), "px_count_all": n_all,
                                  "px_count_valid": n_all, "px_count_visib": n_vis,
                                  "visib_fract": n_vis / n_all if n_all else 0.0})
            gts[str(im_id)] = gt_list
            infos[str(im_id)] = info_list
            if multisensor:
                for folder in ("rgb_photoneo", "depth_photoneo", "mask_visib_photoneo"):
                    (scene / folder).mkdir(exist_ok=True)
                imageio.imwrite(scene / "rgb_photoneo" / f"{im_id:06d}.png", rgb[::-1].copy())
                imageio.imwrite(scene / "depth_photoneo" / f"{im_id:06d}.png", depth[:, ::-1].copy())
                for gt_idx in range(n_inst):
                    mask = imageio.imread(scene / "mask_visib" / f"{im_id:06d}_{gt_idx:06d}.png")
                    imageio.imwrite(scene / "mask_visib_photoneo" / f"{im_id:06d}_{gt_idx:06d}.png",
                                    mask[::-1].copy())
        _write_json(scene / "scene_camera.json", cameras)
        _write_json(scene / "scene_gt.json", gts)
        _write_json(scene / "scene_gt_info.json", infos)
        if multisensor:
            _write_json(scene / "scene_camera_photoneo.json",
                        {k: {**v, "depth_scale": 0.05} for k, v in cameras.items()})
            _write_json(scene / "scene_gt_photoneo.json", gts)
            _write_json(scene / "scene_gt_info_photoneo.json", infos)
    return sorted(p for p in split_dir.rglob("*") if p.is_file())


# ------------------------------------------------------------------------------------ the oracle run


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _tree_digests(folder: Path) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): _sha256(p.read_bytes())
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _shard_facts(shard: Path) -> dict[str, Any]:
    with tarfile.open(shard, "r:") as tar:
        members = [m for m in tar.getmembers() if m.isfile()]
        rows: list[dict[str, Any]] = []
        for m in members:
            handle = tar.extractfile(m)
            assert handle is not None
            data = handle.read()
            rows.append({"name": m.name, "size": m.size, "sha256": _sha256(data), "mode": m.mode,
                         "uid": m.uid, "gid": m.gid, "uname": m.uname, "gname": m.gname,
                         "pax_headers": sorted(m.pax_headers)})
    raw = shard.read_bytes()
    return {"keys": len({m.name.split(".")[0] for m in members}), "members": rows,
            "ends_with_two_zero_blocks": raw.endswith(b"\0" * 1024), "size_multiple_of_10240": len(raw) % 10240 == 0}


# Runs in the toolkit's environment: its readers on a scene-wise split and on a converted copy of it.
_READ_WITH_TOOLKIT = r"""
import json, pathlib, sys
import numpy as np
from bop_toolkit_lib.dataset import bop_imagewise, bop_scenewise, bop_webdataset
scenewise, other, layout = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]), sys.argv[3]
flags = dict(load_rgb=True, load_depth=True, load_mask_visib=True, load_mask=True, load_gt=True, load_gt_info=True)
key_to_shard = json.loads((other / "key_to_shard.json").read_text()) if layout == "webdataset" else {}
shard_names = {}
for shard in other.glob("shard-*.tar") if layout == "webdataset" else []:
    import tarfile
    shard_names[shard.name] = tarfile.open(shard).getnames()
mismatches, images = [], 0
for scene_dir in sorted(p for p in scenewise.iterdir() if p.is_dir()):
    for im_id in sorted(int(k) for k in json.loads((scene_dir / "scene_camera.json").read_text())):
        key = f"{int(scene_dir.name):06d}_{im_id:06d}"
        ref = bop_scenewise.load_image_data(scene_dir, im_id, **flags)
        if layout == "imagewise":
            got = bop_imagewise.load_image_data(other, key, **flags)
        else:
            shard = f"shard-{key_to_shard[key]:06d}.tar"
            suffix = ".jpg" if f"{key}.rgb.jpg" in shard_names[shard] else ".png"
            got = bop_webdataset.load_image_data(other / shard, key, rgb_suffix=suffix, **flags)
        images += 1
        for field in ("im_rgb", "im_depth"):
            if not (ref[field].dtype == got[field].dtype and np.array_equal(ref[field], got[field])):
                mismatches.append(f"{key} {field}")
        for field in ("mask", "mask_visib"):
            for n, (a, b) in enumerate(zip(ref[field] > 0, np.asarray(got[field]) > 0)):
                if not np.array_equal(a, b):
                    mismatches.append(f"{key} {field}[{n}]")
        for field in ("gt", "gt_info"):
            for n, (a, b) in enumerate(zip(ref[field], got[field])):
                if a.keys() != b.keys() or any(not np.array_equal(a[k], b[k]) for k in a):
                    mismatches.append(f"{key} {field}[{n}]")
print(json.dumps({"images": images, "mismatches": mismatches}))
"""


def _extract_toolkit(source: Path, dest: Path) -> str:
    """Copy ``bop_toolkit_lib`` (without tests/, whose data the mirror may lack) out of a git dir or
    checkout into ``dest``; returns the commit."""
    commit = subprocess.run(["git", "-C", str(source), "rev-parse", "HEAD"], check=True, capture_output=True,
                            text=True).stdout.strip()
    names = subprocess.run(["git", "-C", str(source), "ls-tree", "-r", "--name-only", commit, "bop_toolkit_lib"],
                           check=True, capture_output=True, text=True).stdout.split()
    names = [n for n in names if "/tests/" not in n]
    archive = subprocess.run(["git", "-C", str(source), "archive", commit, "--", *names], check=True,
                             capture_output=True).stdout
    dest.mkdir(parents=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return commit


def _run(cmd: list[str], env: dict[str, str], log: list[str], check: bool = True) -> subprocess.CompletedProcess:
    log.append(" ".join(c if "\n" not in c else "<the toolkit-reader snippet of this script>" for c in cmd))
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise SystemExit(f"command failed ({proc.returncode}): {' '.join(cmd)}\n{proc.stdout}\n{proc.stderr}")
    return proc


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bop-toolkit", required=True, type=Path, help="BOP toolkit git dir or checkout (read only)")
    parser.add_argument("--venv", required=True, type=Path, help="venv with numpy<2, webdataset and the toolkit's "
                        "requirements")
    parser.add_argument("--out", type=Path, default=Path("tests/fixtures/layout_oracle"))
    args = parser.parse_args()
    python = args.venv / "bin" / "python"
    log: list[str] = []
    args.out.mkdir(parents=True, exist_ok=True)
    expected: dict[str, Any] = {"width": WIDTH, "height": HEIGHT, "inputs": {}, "imagewise": {}, "webdataset": {}}
    with tempfile.TemporaryDirectory(prefix="oracle_layout_") as tmp_name:
        tmp = Path(tmp_name)
        toolkit = tmp / "tk"
        commit = _extract_toolkit(args.bop_toolkit, toolkit)
        env = {**os.environ, "PYTHONPATH": str(toolkit), "PYTHONHASHSEED": "0"}
        script_dir = toolkit / "bop_toolkit_lib" / "dataset"
        for variant in VARIANTS:
            split = tmp / "in" / variant / "split"
            make_scenewise_split(split, variant)
            expected["inputs"][variant] = _tree_digests(split)
            imwise = tmp / "out" / variant / "split_imwise"
            imwise.parent.mkdir(parents=True)
            _run([str(python), str(script_dir / "convert_scenewise_to_imagewise.py"), "--input", str(split),
                  "--output", str(imwise), "--nprocs", "1"], env, log)
            expected["imagewise"][variant] = _tree_digests(imwise)
        runs = {"pbr_maxcount1000": ("pbr", 1000), "pbr_maxcount3": ("pbr", 3), "mixed_maxcount1000": ("mixed", 1000)}
        for run_name, (variant, maxcount) in runs.items():
            wds = tmp / "out" / variant / f"split_web_{maxcount}"
            proc = _run([str(python), str(script_dir / "convert_imagewise_to_webdataset.py"), "--input",
                         str(tmp / "out" / variant / "split_imwise"), "--output", str(wds), "--maxcount",
                         str(maxcount)], env, log, check=variant != "mixed")
            record: dict[str, Any] = {"variant": variant, "maxcount": maxcount, "returncode": proc.returncode}
            if proc.returncode != 0:
                record["error"] = proc.stderr.strip().splitlines()[-1].replace(str(tmp), "<tmp>")
            else:
                record["files"] = sorted(p.name for p in wds.iterdir())
                record["shards"] = {p.name: _shard_facts(p) for p in sorted(wds.glob("shard-*.tar"))}
                text = (wds / "key_to_shard.json").read_text()
                record["key_to_shard"] = dict(sorted(json.loads(text).items()))
                record["key_to_shard_is_one_line"] = "\n" not in text
                record["stdout"] = [line.replace(str(tmp), "<tmp>") for line in proc.stdout.strip().splitlines()]
                if run_name == "pbr_maxcount3":
                    kept = args.out / "toolkit_webdataset"
                    shutil.rmtree(kept, ignore_errors=True)
                    shutil.copytree(wds, kept)
            expected["webdataset"][run_name] = record
        from hipose_bop.data.convert_layout import convert_imagewise_to_webdataset, convert_scenewise_to_imagewise

        expected["toolkit_reads"] = {}
        for variant in VARIANTS:
            split, made = tmp / "in" / variant / "split", tmp / "out" / variant
            convert_scenewise_to_imagewise(split, made / "ours_imwise", progress=False)
            convert_imagewise_to_webdataset(made / "ours_imwise", made / "ours_web_3", 3, progress=False)
            candidates = {f"toolkit imagewise {variant}": (made / "split_imwise", "imagewise"),
                          f"ours imagewise {variant}": (made / "ours_imwise", "imagewise"),
                          f"ours webdataset {variant} maxcount3": (made / "ours_web_3", "webdataset")}
            if variant == "pbr":
                candidates[f"toolkit webdataset {variant} maxcount3"] = (made / "split_web_3", "webdataset")
            for name, (folder, layout) in candidates.items():
                proc = _run([str(python), "-c", _READ_WITH_TOOLKIT, str(split), str(folder), layout], env, log)
                expected["toolkit_reads"][name] = json.loads(proc.stdout.strip().splitlines()[-1])
        versions = subprocess.run([str(python), "-c", "import sys, numpy, webdataset, imageio, PIL; print(sys.version."
                                   "split()[0], numpy.__version__, webdataset.__version__, imageio.__version__, "
                                   "PIL.__version__)"], check=True, capture_output=True, text=True).stdout.split()
    expected["toolkit_commit"] = commit
    (args.out / "expected.json").write_text(json.dumps(expected, indent=1, sort_keys=True, allow_nan=False) + "\n")
    import imageio
    import PIL

    tmp_cmds = "\n".join(log).replace(str(tmp), "<tmp>")
    lines = [
        "# Provenance of the layout-converter oracle",
        "",
        f"- Written by `scripts/oracle/run_bop_toolkit_convert.py` on "
        f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d} (UTC).",
        f"- BOP toolkit: github.com/thodan/bop_toolkit @{commit}, `bop_toolkit_lib/` extracted with `git archive` "
        "into a temporary folder (its `tests/` left out) and run unmodified from there (PYTHONPATH).",
        f"- Toolkit environment: python {versions[0]}, numpy {versions[1]}, webdataset {versions[2]}, imageio "
        f"{versions[3]}, pillow {versions[4]}; `PYTHONHASHSEED=0` (the converters order keys by iterating a set).",
        f"- Inputs: `make_scenewise_split(split, variant)` of the script, variants {sorted(VARIANTS)}, generated with "
        f"python {sys.version.split()[0]}, numpy {np.__version__}, imageio {imageio.__version__}, pillow "
        f"{PIL.__version__} (their SHA-256 are in `expected.json` under `inputs`).",
        "- `expected.json` holds digests and facts only. `toolkit_webdataset/` is what the toolkit's "
        "`convert_imagewise_to_webdataset.py --maxcount 3` wrote for the `pbr` split (data only: the generated "
        "synthetic images and JSON in its tar shards, its `key_to_shard.json`). No toolkit code is stored.",
        "",
        "Commands (paths are temporary):",
        "",
        "```",
        f"{Path(sys.executable).name} scripts/oracle/run_bop_toolkit_convert.py --bop-toolkit <toolkit git dir> "
        f"--venv {args.venv} --out {args.out}",
        tmp_cmds,
        "```",
        "",
    ]
    (args.out / "PROVENANCE.md").write_text("\n".join(lines))
    print(f"wrote {args.out / 'expected.json'} and {args.out / 'PROVENANCE.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
