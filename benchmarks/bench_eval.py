"""Whole BOP19 evaluation of a submission (`hipose-bop evaluate`), against a per-call model of bop_toolkit.

bop_toolkit cannot be installed here (no PyPI release, numpy<2 pin, no internet), so its time for
the same submission is *estimated*, not measured: every (estimate, GT) pair of the error table costs
it one VSD call (38.0 ms, 2 renders + distance images, docs/bop_rules.md §13.1) plus MSSD and MSPD at its
measured cost per symmetry and vertex (0.33 / 0.6 ms per symmetry at 29,954 vertices, scaled to the
model), divided by the number of workers. Its dataset/model loading and scoring are left out, so the
estimate is a lower bound of its time. Ours is measured end to end (worker start-up, loading,
rendering, errors, matching, scores) without the error cache.

The submission: every BOP19 target instance of the split gets ``--per-gt`` seeded perturbed
estimates (rotation 1-20 deg, translation 1-30 mm), so scores are neither 0 nor 1.
With ``--generate-images N`` a test-only demo dataset of N images (default demo settings, seed 3) is
generated into a temporary folder first, for a submission of realistic size.
Usage: ``python benchmarks/bench_eval.py [--datasets-root datasets] [--dataset demo] [--workers 1 2]
[--generate-images 200]``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from hipose_bop.data import BopDataset  # noqa: E402
from hipose_bop.data.io import atomic_write  # noqa: E402
from hipose_bop.eval import evaluate_bop19  # noqa: E402
from hipose_bop.geometry import axis_angle_to_matrix  # noqa: E402
from hipose_bop.metrics import get_symmetry_transformations  # noqa: E402
from hipose_bop.results import PoseEstimate, save_bop19_csv_atomic  # noqa: E402

BOP_VSD_MS = 38.0  # docs/bop_rules.md §13.1, 10 taus, 640x480
BOP_MSSD_MS_PER_SYM = 208.6 / 630  # at 29,954 vertices
BOP_MSPD_MS_PER_SYM = 393.7 / 630
BOP_REF_VERTICES = 29954


def perturbed_submission(ds: BopDataset, split: str, per_gt: int, seed: int) -> list[PoseEstimate]:
    rng = np.random.default_rng(seed)
    targets = ds.targets_bop19()
    images = sorted({(t.scene_id, t.im_id) for t in targets})
    wanted = {(t.scene_id, t.im_id, t.obj_id) for t in targets}
    ests = []
    for scene_id, im_id in images:
        for gt in ds.gt(split, scene_id, im_id):
            if (scene_id, im_id, gt.obj_id) not in wanted:
                continue
            for _ in range(per_gt):
                axis = rng.normal(size=3)
                angle = np.deg2rad(rng.uniform(1.0, 20.0))
                R = axis_angle_to_matrix(axis / np.linalg.norm(axis) * angle) @ gt.R
                t = gt.t_mm + rng.normal(size=3) * rng.uniform(1.0, 30.0) / np.sqrt(3.0)
                ests.append(PoseEstimate(scene_id, im_id, gt.obj_id, float(rng.uniform(0.1, 1.0)), R, t, 0.5))
    return ests


def bop_toolkit_estimate_s(ds: BopDataset, errors: object, n_workers: int) -> float:
    per_obj: dict[int, float] = {}
    for obj_id, info in ds.models_info().items():
        n_syms = len(get_symmetry_transformations(info, 0.01))
        scale = len(ds.load_model(obj_id, "eval").vertices_mm) / BOP_REF_VERTICES
        per_obj[int(obj_id)] = BOP_VSD_MS + n_syms * scale * (BOP_MSSD_MS_PER_SYM + BOP_MSPD_MS_PER_SYM)
    pairs = errors["obj_id"].value_counts()  # type: ignore[index]
    return float(sum(per_obj[int(o)] * int(c) for o, c in pairs.items())) / 1e3 / n_workers


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets-root", default="datasets")
    parser.add_argument("--dataset", default="demo")
    parser.add_argument("--split", default=None)
    parser.add_argument("--per-gt", type=int, default=3)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--generate-images", type=int, default=0,
                        help="evaluate on a generated test-only demo dataset of this many images instead")
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "reports" / "bench_eval.json"))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as generated:
        if args.generate_images > 0:
            from hipose_bop.synth import DemoConfig, generate_demo_dataset

            per_scene = min(50, args.generate_images)
            config = DemoConfig.preset("default", name="demoevalbench", seed=3, n_train_scenes=0,
                                       n_test_scenes=-(-args.generate_images // per_scene),
                                       test_images_per_scene=per_scene)
            generate_demo_dataset(generated, config, progress=True)
            args.datasets_root, args.dataset = generated, config.name
        return _bench(args)


def _bench(args: argparse.Namespace) -> int:
    ds = BopDataset(args.datasets_root, args.dataset)
    split = args.split or ds.params.test_split
    ests = perturbed_submission(ds, split, args.per_gt, args.seed)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        csv = save_bop19_csv_atomic(Path(tmp) / f"bench_{args.dataset}-{split}.csv", ests)
        for workers in args.workers:
            start = time.perf_counter()
            scores = evaluate_bop19(csv, args.datasets_root, split=split, n_workers=workers,
                                    cache_dir=Path(tmp) / f"cache{workers}", progress=False)
            ours = time.perf_counter() - start
            est = bop_toolkit_estimate_s(ds, scores.tables.errors, workers)
            rows.append({"workers": workers, "estimates": len(ests), "error_pairs": len(scores.tables.errors),
                         "ours_s": round(ours, 3), "bop_toolkit_estimate_s": round(est, 3),
                         "speedup_vs_estimate": round(est / ours, 2), "ar": round(scores.ar, 4)})
    print(f"{'workers':>7s} {'estimates':>9s} {'pairs':>6s} {'ours s':>8s} {'bop est s':>10s} {'x':>6s} {'AR':>7s}")
    for r in rows:
        print(f"{r['workers']:7d} {r['estimates']:9d} {r['error_pairs']:6d} {r['ours_s']:8.2f} "
              f"{r['bop_toolkit_estimate_s']:10.2f} {r['speedup_vs_estimate']:6.2f} {r['ar']:7.4f}")
    out = {"dataset": args.dataset, "generated_images": args.generate_images, "split": split,
           "per_gt": args.per_gt, "seed": args.seed,
           "bop_toolkit": "estimated from docs/bop_rules.md §13.1 per-call costs (lower bound; not measured)",
           "rows": rows}
    with atomic_write(args.out) as handle:
        json.dump(out, handle, indent=1, allow_nan=False)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
