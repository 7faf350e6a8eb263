#!/usr/bin/env python
"""Oracle for the BOP'22 COCO evaluation: run the BOP toolkit's own scripts and record what they write.

Run with the project's environment (it generates the inputs with ``hipose_bop``), pointing at a BOP
toolkit checkout and at a separate virtual environment that has numpy < 2, the toolkit's fork of
pycocotools (github.com/MartinSmeyer/cocoapi) and ``bop_toolkit_lib``:

    PYOPENGL_PLATFORM=egl .venv/bin/python scripts/oracle/run_bop_toolkit_coco.py \
        --bop-toolkit PATH/bop_toolkit --venv PATH/venv [--cocoapi PATH/cocoapi] --out tests/fixtures/oracle/coco

What it does:
1. generates a small demo dataset (2 test scenes x 3 images, seeded) with ``hipose_bop.synth`` and
   perturbs its annotations so every rule is exercised: three GT instances get visib_fract < 0.1
   (ignored), one visible mask is emptied (instance skipped), one image is dropped from the targets;
2. writes a seeded, perturbed COCO results file: jittered boxes and masks, missed instances, false
   positives (duplicates, random boxes, small boxes), boxes inconsistent with their masks,
   compressed and uncompressed RLE, and a record on an image outside the targets;
3. copies the toolkit into a temporary folder and patches the COPY's ``dataset_params.py`` so it knows
   the dataset "demo" (object ids, scene ids, image size); the checkout itself is never modified;
4. runs the copy's ``scripts/calc_gt_coco.py`` (amodal and modal) and ``scripts/eval_bop22_coco.py``
   (bbox, segm, bbox modal; and bbox on a copy of the results with some times missing) with the other
   environment's python;
5. writes under --out: ``datasets/demo/`` (the inputs the COCO tools read: GT JSON, masks, targets,
   camera and models_info; no images), ``results/``, ``expected/`` (the toolkit's scene_gt_coco*.json
   and scores), and PROVENANCE.md (commits, commands, date, input hashes).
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
import tempfile
from pathlib import Path

import numpy as np

RESULT_NAME = "perturbed_demo-test"
NOTIME_NAME = "perturbed-notime_demo-test"
SCENE_FILES = ("scene_gt.json", "scene_gt_info.json", "scene_camera.json")


def _demo_config(seed: int):  # noqa: ANN202 - DemoConfig imported lazily
    from hipose_bop.synth import DemoConfig

    return DemoConfig(name="demo", seed=seed, n_train_scenes=0, train_images_per_scene=0, n_test_scenes=2,
                      test_images_per_scene=3, instances_per_object=(1, 2), n_distractors=(2, 3),
                      distractor_pool=3, camera_distance_mm=(550.0, 2000.0))  # far enough for small GT


def _save_bop_json(path: Path, content: object) -> None:
    from hipose_bop.data import save_json_atomic

    save_json_atomic(path, content)


def _perturb_annotations(ds_dir: Path) -> list[str]:
    """Lower some visib_fract below 0.1, empty one visible mask, drop one image from the targets."""
    import imageio.v2 as imageio

    notes = []
    scenes = sorted(p for p in (ds_dir / "test").iterdir() if p.is_dir())
    for scene, changes in zip(scenes, (((0, 1), (1, 3)), ((1, 0),))):
        info_path = scene / "scene_gt_info.json"
        info = json.loads(info_path.read_text())
        for im_id, gt_idx in changes:
            info[str(im_id)][gt_idx]["visib_fract"] = 0.05
            notes.append(f"{scene.name}/{im_id} gt {gt_idx}: visib_fract set to 0.05 (ignored GT)")
        _save_bop_json(info_path, info)
    for scene, name in ((scenes[0], "000000_000004.png"), (scenes[0], "000001_000000.png"),
                        (scenes[1], "000000_000001.png")):
        path = scene / "mask_visib" / name
        mask = imageio.imread(path)
        cols = np.flatnonzero(mask.any(axis=0))
        mask[:, : (cols[0] + cols[-1]) // 2] = 0  # occlude the left half: modal box != amodal box
        imageio.imwrite(path, mask)
        notes.append(f"{scene.name}/{name}: left half of the visible mask cleared (occlusion)")
    mask_path = scenes[1] / "mask_visib" / "000001_000002.png"
    mask = imageio.imread(mask_path)
    imageio.imwrite(mask_path, np.zeros_like(mask))
    notes.append(f"{scenes[1].name}/{mask_path.name}: visible mask emptied (instance skipped)")
    targets_path = ds_dir / "test_targets_bop19.json"
    dropped = {(0, 2), (1, 2)}
    targets = [t for t in json.loads(targets_path.read_text()) if (t["scene_id"], t["im_id"]) not in dropped]
    _save_bop_json(targets_path, targets)
    notes.append("targets: images 0/2 and 1/2 removed (their GT and results are left out; the results of 1/2 "
                 "keep image id 2, which scene 1's shifted image 0 also gets, so the toolkit's time check stops "
                 "early there)")
    return notes


def _rle(mask: np.ndarray, compressed: bool) -> dict:
    from pycocotools import mask as mask_utils

    from hipose_bop.data.gt_coco import binary_mask_to_rle

    if not compressed:
        return binary_mask_to_rle(mask)
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"counts": rle["counts"].decode("ascii"), "size": [int(s) for s in rle["size"]]}


def _box(mask: np.ndarray) -> list[float]:
    from hipose_bop.data.gt_coco import bbox_from_binary_mask

    return [float(v) for v in bbox_from_binary_mask(mask)]


def _perturbed_results(ds_root: Path, seed: int) -> list[dict]:
    """Seeded COCO results over every test image (targets or not)."""
    from hipose_bop.data import BopDataset

    rng = np.random.default_rng(seed)
    ds = BopDataset(ds_root, "demo")
    obj_ids = list(ds.params.obj_ids)
    records = []
    for scene_id in ds.scene_ids("test"):
        for im_id in ds.image_ids("test", scene_id):
            time_s = float(np.round(rng.uniform(0.05, 0.5), 4))
            gts = ds.gt("test", scene_id, im_id)
            image_records = []
            for gt_idx, gt in enumerate(gts):
                if rng.random() < 0.15:
                    continue  # missed detection
                mask = ds.mask("test", scene_id, im_id, gt_idx, visible=True)
                if not mask.any():
                    mask = ds.mask("test", scene_id, im_id, gt_idx, visible=False)
                shift = rng.integers(-3, 4, size=2)
                mask = np.roll(mask, tuple(int(s) for s in shift), axis=(0, 1))
                if rng.random() < 0.3:  # a coarser mask: its box
                    ys, xs = np.nonzero(mask)
                    if ys.size:
                        mask = np.zeros_like(mask)
                        mask[ys.min():ys.max() + 1, xs.min():xs.max() + 1] = True
                if not mask.any():
                    continue
                box = np.asarray(_box(mask))
                box = box + rng.normal(0, 0.04, 4) * np.r_[box[2:], box[2:]]
                box[2:] = np.maximum(box[2:], 1.0)
                if rng.random() < 0.2:  # box inconsistent with the mask (area = w*h in loadRes)
                    box[2:] *= rng.uniform(0.4, 1.8)
                score = float(np.round(rng.uniform(0.3, 1.0), 4))
                category = gt.obj_id if rng.random() > 0.1 else int(rng.choice(obj_ids))  # some wrong class
                image_records.append({"bbox": [float(np.round(v, 2)) for v in box], "category_id": category,
                                      "image_id": im_id, "scene_id": scene_id, "score": score, "time": time_s,
                                      "segmentation": _rle(mask, compressed=rng.random() > 0.2)})
                if rng.random() < 0.25:  # duplicate: a false positive once the first is matched
                    dup = dict(image_records[-1], score=float(np.round(score * rng.uniform(0.3, 0.9), 4)))
                    dup["bbox"] = [float(np.round(v + rng.normal(0, 3), 2)) for v in dup["bbox"]]
                    image_records.append(dup)
            for _ in range(int(rng.integers(1, 4))):  # random false positives, some small
                h, w = (int(v) for v in ds.params.im_size[::-1])
                side = rng.uniform(10, 28) if rng.random() < 0.4 else rng.uniform(40, 140)
                x0, y0 = rng.uniform(0, w - side), rng.uniform(0, h - side)
                mask = np.zeros((h, w), dtype=bool)
                mask[int(y0):int(y0 + side), int(x0):int(x0 + side)] = True
                image_records.append({"bbox": _box(mask), "category_id": int(rng.choice(obj_ids)),
                                      "image_id": im_id, "scene_id": scene_id,
                                      "score": float(np.round(rng.uniform(0.01, 0.6), 4)), "time": time_s,
                                      "segmentation": _rle(mask, compressed=True)})
            records += image_records
    return records


def _patch_dataset_params(toolkit: Path, obj_ids: list[int], sym_ids: list[int], scene_ids: list[int],
                          im_size: tuple[int, int]) -> None:
    path = toolkit / "bop_toolkit_lib" / "dataset_params.py"
    text = path.read_text()
    anchors = {
        '        "lmo": [1, 5, 6, 8, 9, 10, 11, 12],\n': f'        "demo": {obj_ids},\n',
        '        "lmo": [10, 11],\n': f'        "demo": {sym_ids},\n',
        '    # Linemod-Occluded (LM-O).\n    elif dataset_name == "lmo":\n':
            f'    elif dataset_name == "demo":\n        p["scene_ids"] = {scene_ids}\n'
            f'        p["im_size"] = {tuple(im_size)}\n\n',
    }
    for anchor, insert in anchors.items():
        if text.count(anchor) != 1:
            raise SystemExit(f"{path}: anchor not found exactly once (toolkit changed?): {anchor!r}")
        text = text.replace(anchor, insert + anchor)
    path.write_text(text)


def _run(cmd: list[str], env: dict[str, str], log: list[str]) -> None:
    log.append(" ".join(cmd))
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.stderr.write(proc.stdout[-4000:] + proc.stderr[-4000:])
        raise SystemExit(f"failed ({proc.returncode}): {' '.join(cmd)}")


def _commit(path: Path) -> str:
    marker = path / ".oracle_commit"
    if marker.is_file():
        return marker.read_text().strip()
    try:
        return subprocess.run(["git", "-C", str(path), "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bop-toolkit", required=True, type=Path, help="BOP toolkit checkout (not modified)")
    parser.add_argument("--venv", required=True, type=Path, help="venv with numpy<2, the cocoapi fork, bop_toolkit_lib")
    parser.add_argument("--cocoapi", type=Path, default=None, help="the cocoapi fork checkout (for its commit)")
    parser.add_argument("--out", type=Path, default=Path("tests/fixtures/oracle/coco"))
    parser.add_argument("--seed", type=int, default=13)
    args = parser.parse_args()

    from hipose_bop.data import BopDataset
    from hipose_bop.synth import generate_demo_dataset

    python = args.venv / "bin" / "python"
    commands: list[str] = []
    with tempfile.TemporaryDirectory(prefix="oracle_coco_") as tmp_name:
        tmp = Path(tmp_name)
        generate_demo_dataset(tmp / "gen", _demo_config(args.seed), progress=False)
        ds_root = tmp / "datasets"
        src, dst = tmp / "gen" / "demo", ds_root / "demo"
        for name in ("camera.json", "test_targets_bop19.json", "models_eval/models_info.json"):
            (dst / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src / name, dst / name)
        for scene in sorted((src / "test").iterdir()):
            for name in SCENE_FILES:
                (dst / "test" / scene.name).mkdir(parents=True, exist_ok=True)
                shutil.copy2(scene / name, dst / "test" / scene.name / name)
            for folder in ("mask", "mask_visib"):
                shutil.copytree(scene / folder, dst / "test" / scene.name / folder)
        notes = _perturb_annotations(dst)

        results_dir = tmp / "results"
        results_dir.mkdir()
        records = _perturbed_results(ds_root, args.seed)
        results_file = results_dir / f"{RESULT_NAME}.json"
        _save_bop_json(results_file, records)

        ds = BopDataset(ds_root, "demo")
        info = ds.models_info("eval")
        toolkit = tmp / "bop_toolkit"
        shutil.copytree(args.bop_toolkit, toolkit, ignore=shutil.ignore_patterns(".git", "__pycache__"))
        _patch_dataset_params(toolkit, sorted(info), sorted(o for o, i in info.items() if i.is_symmetric),
                              ds.scene_ids("test"), tuple(ds.params.im_size))
        eval_dir = tmp / "eval"
        env = dict(os.environ, PYTHONPATH=str(toolkit), BOP_PATH=str(ds_root), BOP_RESULTS_PATH=str(results_dir),
                   BOP_EVAL_PATH=str(eval_dir))
        env.pop("VIRTUAL_ENV", None)
        gt_work = tmp / "gt_work"
        shutil.copytree(ds_root, gt_work)
        for bbox_type in ("amodal", "modal"):
            _run([str(python), str(toolkit / "scripts" / "calc_gt_coco.py"), "--dataset", "demo",
                  "--dataset_split", "test", "--bbox_type", bbox_type, "--datasets_path", str(gt_work)],
                 env, commands)
        env["BOP_PATH"] = str(gt_work)
        for ann_type, bbox_type in (("bbox", "amodal"), ("segm", "amodal"), ("bbox", "modal")):
            _run([str(python), str(toolkit / "scripts" / "eval_bop22_coco.py"), "--result_filenames",
                  results_file.name, "--ann_type", ann_type, "--bbox_type", bbox_type], env, commands)
        # The same records, every 7th without a time: average_time_per_image becomes -1.
        notime_file = results_dir / f"{NOTIME_NAME}.json"
        _save_bop_json(notime_file, [{k: v for k, v in r.items() if k != "time" or i % 7} for i, r in
                                     enumerate(records)])
        _run([str(python), str(toolkit / "scripts" / "eval_bop22_coco.py"), "--result_filenames",
              notime_file.name, "--ann_type", "bbox"], env, commands)

        out = args.out
        if out.exists():
            shutil.rmtree(out)
        shutil.copytree(ds_root, out / "datasets")
        (out / "results").mkdir(parents=True)
        shutil.copy2(results_file, out / "results" / results_file.name)
        shutil.copy2(notime_file, out / "results" / notime_file.name)
        expected = out / "expected"
        for scene in sorted((gt_work / "demo" / "test").iterdir()):
            for name in ("scene_gt_coco.json", "scene_gt_coco_modal.json"):
                (expected / "test" / scene.name).mkdir(parents=True, exist_ok=True)
                shutil.copy2(scene / name, expected / "test" / scene.name / name)
        for path in sorted((eval_dir / RESULT_NAME).glob("scores_*.json")):
            shutil.copy2(path, expected / path.name)
        (expected / NOTIME_NAME).mkdir()
        for path in sorted((eval_dir / NOTIME_NAME).glob("scores_*.json")):
            shutil.copy2(path, expected / NOTIME_NAME / path.name)

        versions = subprocess.run([str(python), "-c", "import numpy, sys; print(sys.version.split()[0], "
                                   "numpy.__version__)"], capture_output=True, text=True).stdout.split()
        inputs = sorted(p for p in out.rglob("*") if p.is_file() and "expected" not in p.parts)
        digest = hashlib.sha256("".join(_sha256(p) for p in inputs).encode()).hexdigest()
        scores = {str(p.relative_to(expected)): json.loads(p.read_text())
                  for p in sorted(expected.rglob("scores_*.json"))}
        lines = [
            "# Provenance of the COCO oracle fixtures",
            "",
            f"- Written by `scripts/oracle/run_bop_toolkit_coco.py` on {datetime.date.today().isoformat()} (UTC).",
            f"- BOP toolkit: github.com/thodan/bop_toolkit @{_commit(args.bop_toolkit)}, run from a temporary copy "
            "whose `bop_toolkit_lib/dataset_params.py` was patched to know the dataset `demo` "
            f"(obj_ids {sorted(info)}, scene_ids {ds.scene_ids('test')}, im_size {tuple(ds.params.im_size)}).",
            "- pycocotools: the toolkit's fork github.com/MartinSmeyer/cocoapi"
            + (f" @{_commit(args.cocoapi)}" if args.cocoapi else "") + f"; python {' '.join(versions)} (numpy).",
            f"- Inputs: demo dataset `DemoConfig(seed={args.seed}, 2 test scenes x 3 images, "
            "instances_per_object (1, 2), camera_distance_mm (550, 2000))`, perturbed: " + "; ".join(notes) + ".",
            f"- Results: `results/{results_file.name}`, {len(records)} records, seed {args.seed}; "
            f"`results/{notime_file.name}`: the same without `time` in every 7th record (scores in "
            f"`expected/{NOTIME_NAME}/`).",
            f"- SHA-256 over the input files' SHA-256s (datasets/ and results/, sorted paths): {digest}",
            "",
            "Commands (paths are temporary):",
            "",
            "```",
            *commands,
            "```",
            "",
            "Scores written by the toolkit:",
            "",
            "```json",
            json.dumps(scores, indent=1, sort_keys=True, allow_nan=False),
            "```",
            "",
        ]
        (out / "PROVENANCE.md").write_text("\n".join(lines))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
