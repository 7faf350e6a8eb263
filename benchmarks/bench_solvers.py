"""Solver speed on one core: region-table build, solve_reference, the hierarchical variants, A0 and
A1 (Open3D RANSAC) on the same inputs, 2730 points with about 80 % foreground.

Inputs: the real LM-O can frame (tests/fixtures/lmo_real_frame, scene 2 image 3), the can encoded by
hipose_bop.encoding (seed 0), predictions simulated with the calibrated ``paper_lmo`` preset.
Prints a table and writes reports/bench_solvers.json (atomically).

    .venv/bin/python -m benchmarks.bench_solvers [--instances 30] [--ransac-instances 10]
"""

from __future__ import annotations

import os

# One core: numpy/BLAS and Open3D's OpenMP must be limited before they are imported.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks.common import environment  # noqa: E402
from hipose_bop.data import BopDataset  # noqa: E402
from hipose_bop.data.io import atomic_write  # noqa: E402
from hipose_bop.encoding.regions import build_region_tables  # noqa: E402
from hipose_bop.encoding.surface import mesh_to_encoding  # noqa: E402
from hipose_bop.geometry import rotation_angle_deg  # noqa: E402
from hipose_bop.solvers import SolverObject, get_variant, solve, solve_reference  # noqa: E402
from hipose_bop.solvers.simulate import (  # noqa: E402
    SimulationConfig,
    depth_to_box_points,
    points_to_object_mask,
    simulate_prediction,
    simulation_object_from_arrays,
)

REPO = Path(__file__).resolve().parents[1]


def _timed(fn, repeats: int = 1) -> tuple[float, object]:
    """Best wall time of ``repeats`` calls (s) and the last result."""
    best, out = np.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def _cpu_timed(fn, repeats: int = 1) -> float:
    """Best process CPU time of ``repeats`` calls (s): less inflated than wall time when other
    processes share the cores (the single-threaded solvers use one core)."""
    best = np.inf
    for _ in range(repeats):
        start = time.process_time()
        fn()
        best = min(best, time.process_time() - start)
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=30)
    parser.add_argument("--ransac-instances", type=int, default=10)
    parser.add_argument("--out", type=Path, default=REPO / "reports" / "bench_solvers.json")
    args = parser.parse_args()

    ds = BopDataset(REPO / "tests" / "fixtures" / "lmo_real_frame", "lmo")
    mesh = ds.load_model(5)
    t_enc, enc = _timed(lambda: mesh_to_encoding(mesh.vertices_mm, mesh.faces, seed=0))
    table_times = [_timed(lambda: build_region_tables(enc.code_points_mm))[0] for _ in range(5)]
    tables = build_region_tables(enc.code_points_mm)
    sim_obj = simulation_object_from_arrays(enc.vertices_mm, enc.vertex_codes, enc.code_points_mm)
    gt = ds.gt("test", 2, 3)[1]
    # Real GT is slightly non-orthonormal; its nearest rotation keeps small rotation errors visible.
    U, _, Vt = np.linalg.svd(gt.R)
    R_gt_so3 = U @ Vt
    camera = ds.camera("test", 2, 3)
    points, _ = depth_to_box_points(ds.depth_mm("test", 2, 3), camera.K, [375.75, 226.625, 60.0, 89.875])
    on_object = points_to_object_mask(points, gt.R, gt.t_mm, sim_obj)
    paper_lmo = SimulationConfig.preset("paper_lmo")
    preds = [
        simulate_prediction(points, on_object, gt.R, gt.t_mm, sim_obj, paper_lmo, seed).prediction
        for seed in range(args.instances)
    ]
    fg = float(np.mean([(p.mask_prob > 0.5).mean() for p in preds]))
    obj = SolverObject(5, tables, icp_points_mm=enc.vertices_mm)

    rows = []

    def bench(name: str, fn, predictions) -> None:
        times, cpu, rot, trans, ok = [], [], [], [], 0
        for p in predictions:
            fn(p)  # warm caches so the median is the steady state
            elapsed, result = _timed(lambda p=p: fn(p), repeats=3)
            cpu.append(_cpu_timed(lambda p=p: fn(p), repeats=3))
            R, t, success = result
            times.append(elapsed)
            ok += bool(success)
            if success:
                rot.append(float(rotation_angle_deg(R, R_gt_so3)))
                trans.append(float(np.linalg.norm(t - gt.t_mm)))
        rows.append({
            "solver": name,
            "instances": len(predictions),
            "success": ok,
            "median_ms": 1000 * float(np.median(times)),
            "p95_ms": 1000 * float(np.percentile(times, 95)),
            "median_cpu_ms": 1000 * float(np.median(cpu)),
            "median_rot_err_deg": float(np.median(rot)) if rot else float("nan"),
            "median_trans_err_mm": float(np.median(trans)) if trans else float("nan"),
        })

    def variant_fn(name: str):
        variant = get_variant(name)

        def run(p):
            r = solve(variant, p, obj)
            return r.R, r.t_mm, r.success

        return run

    bench(
        "solve_reference",
        lambda p: solve_reference(p.xyz_m, p.mask_prob, p.code_prob, enc.code_points_mm, tables=tables),
        preds,
    )
    for name in ("hipose", "hipose_fast", "hipose_cumulative", "C0", "bit5", "A0", "A0w"):
        bench(name, variant_fn(name), preds)
    bench("hipose+icp", variant_fn("hipose+icp"), preds[: args.ransac_instances])
    bench("A1 (10 pts x 1000 it, 20 mm)", variant_fn("A1"), preds[: args.ransac_instances])

    report = {
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "cpus_used": 1,
            "load_average": [round(v, 2) for v in os.getloadavg()],
        },
        "environment": environment(),
        "inputs": {
            "frame": "lmo test 2/3, obj 5 (can)",
            "points_per_instance": int(preds[0].xyz_m.shape[0]),
            "foreground_fraction": fg,
            "preset": "paper_lmo",
        },
        "encoding_s": t_enc,
        "region_tables_s": float(np.median(table_times)),
        "solvers": rows,
    }
    print(f"points/instance {report['inputs']['points_per_instance']}, foreground {100 * fg:.1f} %")
    print(f"encoding (mesh_to_encoding) {t_enc:.2f} s; region tables {report['region_tables_s'] * 1000:.1f} ms")
    print(f"load average (1, 5, 15 min): {report['machine']['load_average']}")
    header = f"{'solver':32s} {'n':>3s} {'ok':>3s} {'median ms':>10s} {'p95 ms':>8s} {'cpu ms':>7s}"
    print(header + f" {'rot deg':>8s} {'trans mm':>9s}")
    for r in rows:
        print(
            f"{r['solver']:32s} {r['instances']:3d} {r['success']:3d} {r['median_ms']:10.2f} {r['p95_ms']:8.2f} "
            f"{r['median_cpu_ms']:7.2f} {r['median_rot_err_deg']:8.3f} {r['median_trans_err_mm']:9.3f}"
        )
    with atomic_write(args.out) as handle:
        json.dump(report, handle, indent=2, allow_nan=False)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
