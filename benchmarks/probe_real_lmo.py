"""A probe from synthetic to real: the shipped demo network on the real LM-O frame.

The demo network was trained on synthetic renders only (`hipose_bop/assets/demo_network.card.json`).
One of its six objects, demo object 1, is the LM-O can (obj 5): the same mesh, vertex for vertex, and
so the same 16-bit encoding. This script runs it on the one real LM-O frame the repository carries
(`tests/fixtures/lmo_real_frame`: scene 2, image 3, real RGB-D and GT) from the real YOLOX box of the
HiPose release (`tests/fixtures/detections/yolox_x_640_lmo_pbr_lmo_bop_test.json`), through `hipose-bop
run` with every demo solver, and reports each solver's pose error: MSSD (mm), MSPD (px), ADD (mm),
rotation (deg) and translation (mm) error, and whether ADD < 0.1 d. There is no target: it shows how
far a network trained on 400 procedural-texture renders carries to a real Kinect frame.

Usage: ``.venv/bin/python -m benchmarks.probe_real_lmo [--checkpoint hipose_bop/assets/demo_network.pt]
[--demo-dataset datasets/demo]``; the demo dataset supplies the can's encoding (``make demo`` makes
it). Prints a table and writes ``reports/probe_real_lmo.json``.
"""

from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import argparse  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from benchmarks.common import environment  # noqa: E402
from hipose_bop.atomic import atomic_write  # noqa: E402
from hipose_bop.data import BopDataset  # noqa: E402
from hipose_bop.data.bop import load_mesh_geometry  # noqa: E402
from hipose_bop.data.io import dumps_strict  # noqa: E402
from hipose_bop.file_io import portable_path  # noqa: E402
from hipose_bop.metrics import pose_error  # noqa: E402
from hipose_bop.model.shipped import load_shipped_checkpoint  # noqa: E402
from hipose_bop.pipeline.demo import DEMO_SOLVERS, SHIPPED_DEMO_NETWORK  # noqa: E402
from hipose_bop.pipeline.run import RunConfig, run  # noqa: E402
from hipose_bop.results import load_bop19_csv  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
FRAME = REPO / "tests" / "fixtures" / "lmo_real_frame"
YOLOX = REPO / "tests" / "fixtures" / "detections" / "yolox_x_640_lmo_pbr_lmo_bop_test.json"
DEMO_CAN, LMO_CAN, SCENE_ID, IM_ID = 1, 5, 2, 3


def probe_checkpoint(shipped: Path, out: Path) -> dict:
    """The shipped weights (verified against the card) with object ids renamed: demo object 1 becomes
    LM-O object 5; the other five get ids no LM-O object has, so only the can is predicted."""
    checkpoint = load_shipped_checkpoint(shipped)
    meta = dict(checkpoint.meta)
    meta["obj_ids"] = [LMO_CAN if o == DEMO_CAN else 1000 + int(o) for o in meta["obj_ids"]]
    torch.save({"model_state_dict": checkpoint.state_dict, "meta": meta}, out)
    return checkpoint.card


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, default=SHIPPED_DEMO_NETWORK)
    parser.add_argument("--demo-dataset", type=Path, default=REPO / "datasets" / "demo",
                        help="the demo dataset (for the can's encoding, models_codes/obj_000001.npz)")
    parser.add_argument("--out", type=Path, default=REPO / "reports" / "probe_real_lmo.json")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    codes = args.demo_dataset / "models_codes" / f"obj_{DEMO_CAN:06d}.npz"
    if not codes.is_file():
        print(f"{codes}: the demo can's encoding is missing; run `make demo-data` (or pass --demo-dataset)",
              file=sys.stderr)
        return 2
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "datasets"
        shutil.copytree(FRAME, root)
        lmo = root / "lmo"
        (lmo / "models_codes").mkdir()
        shutil.copy(codes, lmo / "models_codes" / f"obj_{LMO_CAN:06d}.npz")
        (lmo / "models").mkdir(exist_ok=True)
        # The demo's copy of the can mesh (same vertices and faces as LM-O's, another PLY layout): the
        # encoding is keyed on the SHA-256 of the mesh it was made from.
        shutil.copy(args.demo_dataset / "models" / f"obj_{DEMO_CAN:06d}.ply", lmo / "models" / f"obj_{LMO_CAN:06d}.ply")
        shutil.copy(lmo / "models_eval" / "models_info.json", lmo / "models" / "models_info.json")
        detections = root / "detection_results" / "gdrnpp" / YOLOX.name
        detections.parent.mkdir(parents=True)
        shutil.copy(YOLOX, detections)
        ckpt = Path(tmp) / "probe.pt"
        card = probe_checkpoint(args.checkpoint, ckpt)
        summary = run(RunConfig(datasets_root=root, dataset="lmo", checkpoints=ckpt, out_dir=Path(tmp) / "run",
                                detections="yolox", solvers=DEMO_SOLVERS, seed=args.seed, evaluate=False,
                                n_workers=1, progress=False))
        dataset = BopDataset(root, "lmo")
        test_split = dataset.params.test_split
        gt = next(g for g in dataset.gt(test_split, SCENE_ID, IM_ID) if g.obj_id == LMO_CAN)
        R_g, t_g = gt.R, gt.t_mm
        K = dataset.camera(test_split, SCENE_ID, IM_ID).K
        vertices = load_mesh_geometry(dataset.model_path(LMO_CAN, "eval")).vertices_mm
        diameter = float(dataset.models_info("eval")[LMO_CAN].diameter_mm)
        identity = [{"R": np.eye(3), "t": np.zeros((3, 1))}]  # the can has no symmetry in LM-O
        rows = {}
        for solver, csv_path in summary.csv_paths.items():
            estimates = [e for e in load_bop19_csv(csv_path)
                         if (e.scene_id, e.im_id, e.obj_id) == (SCENE_ID, IM_ID, LMO_CAN)]
            if not estimates:
                rows[solver] = {"estimate": None}
                continue
            e = max(estimates, key=lambda x: x.score)
            add_mm = pose_error.add(e.R, e.t_mm, R_g, t_g, vertices)
            rows[solver] = {
                "mssd_mm": pose_error.mssd(e.R, e.t_mm, R_g, t_g, vertices, identity),
                "mspd_px": pose_error.mspd(e.R, e.t_mm, R_g, t_g, K, vertices, identity),
                "add_mm": add_mm, "add_below_0.1d": bool(add_mm < 0.1 * diameter),
                "rot_err_deg": pose_error.re(e.R, R_g), "trans_err_mm": pose_error.te(e.t_mm, t_g),
            }
    report = {
        "what": "shipped demo network (synthetic training only) on the real LM-O frame, scene 2 image 3, the can "
                "(obj 5 = demo object 1), real YOLOX box of the HiPose release",
        "checkpoint": portable_path(args.checkpoint, REPO), "checkpoint_sha256": card["sha256"], "steps": card["steps"],
        "can_diameter_mm": diameter, "seed": args.seed, "solvers": rows,
        "wall_s": round(time.perf_counter() - start, 1), "environment": environment(),
    }
    with atomic_write(args.out) as handle:
        handle.write(dumps_strict(report, indent=1))
    print("| solver | MSSD (mm) | MSPD (px) | ADD (mm) | ADD < 0.1 d | rot (deg) | trans (mm) |")
    print("|---|---|---|---|---|---|---|")
    for solver, r in rows.items():
        if r.get("estimate", 1) is None:
            print(f"| {solver} | no estimate | | | | | |")
            continue
        print(f"| {solver} | {r['mssd_mm']:.1f} | {r['mspd_px']:.1f} | {r['add_mm']:.1f} | "
              f"{'yes' if r['add_below_0.1d'] else 'no'} | {r['rot_err_deg']:.1f} | {r['trans_err_mm']:.1f} |")
    print(f"wrote {args.out} ({report['wall_s']} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
