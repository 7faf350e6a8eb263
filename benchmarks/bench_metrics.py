"""Per-call CPU cost of the BOP pose errors vs the issue's targets and bop_toolkit's reference timings.

Setup as docs/bop_rules.md §13.1: a 16-gon prism of about 30k vertices (diameter ~120 mm), LM-O K, 640x480,
pose 700 mm away, estimate 5 deg and (3, -2, 6) mm off; symmetries 16 (discrete), 315 (continuous axis)
and 630 (continuous + flip). One thread (BLAS / torch limited to 1). Median and min over repeated calls.
Usage: ``python -m benchmarks.bench_metrics [--repeats 20] [--out reports/bench_metrics.json]``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core, as the targets; before numpy loads BLAS
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import trimesh  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

from benchmarks.common import environment, prism_mesh  # noqa: E402
from hipose_bop.data.io import atomic_write  # noqa: E402
from hipose_bop.geometry import axis_angle_to_matrix  # noqa: E402
from hipose_bop.metrics import PointModel, add, adi, get_symmetry_transformations, mspd, mssd, re, te  # noqa: E402
from hipose_bop.metrics.nearest import NearestGrid  # noqa: E402
from hipose_bop.metrics.pose_error import vsd_from_depths  # noqa: E402

K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
TAUS = np.arange(0.05, 0.51, 0.05)

# docs/bop_rules.md §13.1, run 1 median (ms) on the reference 2-core machine; issue targets (ms).
BOP_REF_MS = {"mssd_16": 5.69, "mspd_16": 14.56, "mssd_315": 99.4, "mspd_315": 190.9, "mssd_630": 208.6,
              "mspd_630": 393.7, "vsd_10tau_with_render": 38.0, "render_depth": 9.05, "add": 1.30,
              "adi": 46.9, "re": 0.008, "te": 0.002, "symmetries_630": 5.7}
TARGET_MS = {"mssd_630": 10.0, "mspd_630": 20.0, "mssd_630_can30k": 10.0, "mspd_630_can30k": 20.0,
             "adi_can30k": 5.0, "vsd_10tau_no_render": 10.0, "vsd_10tau_with_render": 10.0,
             "adi": 5.0, "adi_can30k_rot0.2deg": 5.0, "adi_can30k_rot1deg": 5.0, "adi_can30k_rot5deg": 5.0,
             "adi_can30k_rot20deg": 5.0}


def time_call(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    fn()  # warm-up (lazy trees, caches)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return float(np.median(samples) * 1e3), float(np.min(samples) * 1e3)


def run(repeats: int) -> dict[str, object]:
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    mesh = prism_mesh()
    pts = np.asarray(mesh.vertices, dtype=np.float64)
    model = PointModel.from_points(pts)
    diameter = float(np.max(np.linalg.norm(pts[model.hull_idx][:, None] - pts[model.hull_idx][None], axis=2)))
    R_g = axis_angle_to_matrix(np.array([0.4, -0.3, 0.2]))
    t_g = np.array([15.0, -10.0, 700.0])
    axis = np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0)
    R_e = axis_angle_to_matrix(axis * np.deg2rad(5.0)) @ R_g
    t_e = t_g + np.array([3.0, -2.0, 6.0])
    flip = [1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1]
    rot16 = [axis_angle_to_matrix(np.array([0, 0, k * 2 * np.pi / 16])) for k in range(1, 8)]
    disc16 = []
    for R in [np.eye(3)] + rot16:
        for F in (np.eye(3), np.diag([1.0, -1.0, -1.0])):
            T = np.eye(4)
            T[:3, :3] = R @ F
            disc16.append(T.reshape(-1).tolist())
    syms = {
        16: get_symmetry_transformations({"symmetries_discrete": disc16[1:]}),
        315: get_symmetry_transformations({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}),
        630: get_symmetry_transformations({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}],
                                           "symmetries_discrete": [flip]}),
    }
    rows: dict[str, tuple[float, float]] = {}
    notes = []
    for n, s in syms.items():
        rows[f"mssd_{n}"] = time_call(lambda s=s: mssd(R_e, t_e, R_g, t_g, model, s), repeats)
        rows[f"mspd_{n}"] = time_call(lambda s=s: mspd(R_e, t_e, R_g, t_g, K, model, s), repeats)
    # A real, curved model: the LM-O can plus face centroids (~30k points, ~1.8k hull vertices).
    can = trimesh.load(Path(__file__).resolve().parents[1] / "tests/fixtures/lmo_real_frame/lmo/models_eval"
                       / "obj_000005.ply", process=False)
    can_pts = np.concatenate([np.asarray(can.vertices, float), np.asarray(can.triangles_center, float)[:8000]])
    can_model = PointModel.from_points(can_pts)
    rows["mssd_630_can30k"] = time_call(lambda: mssd(R_e, t_e, R_g, t_g, can_model, syms[630]), repeats)
    rows["mspd_630_can30k"] = time_call(lambda: mspd(R_e, t_e, R_g, t_g, K, can_model, syms[630]), repeats)
    # Per-estimate cost of a long evaluation: the grid exists (adi builds it after ADI_GRID_AFTER_CALLS calls).
    rows["adi_can30k_first_calls_tree"] = time_call(lambda: adi(R_e, t_e, R_g, t_g, can_model), repeats)
    _ = can_model.nearest
    _ = model.nearest
    rows["adi_can30k"] = time_call(lambda: adi(R_e, t_e, R_g, t_g, can_model), repeats)
    rows["symmetries_630"] = time_call(lambda: get_symmetry_transformations(
        {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}], "symmetries_discrete": [flip]}),
        repeats)
    rows["add"] = time_call(lambda: add(R_e, t_e, R_g, t_g, model), repeats)
    rows["adi"] = time_call(lambda: adi(R_e, t_e, R_g, t_g, model), repeats)
    rows["adi_bop_style_tree_per_call"] = time_call(
        lambda: cKDTree(pts @ R_e.T + t_e).query(pts @ R_g.T + t_g, k=1), repeats)
    rows["re"] = time_call(lambda: re(R_e, R_g), repeats)
    rows["te"] = time_call(lambda: te(t_e, t_g), repeats)
    rows["point_model_precompute"] = time_call(lambda: PointModel.from_points(pts), max(3, repeats // 4))
    # ADD-S (exact grid of hipose_bop.metrics.nearest) at several rotation errors, same (3, -2, 6) mm offset,
    # and two gross errors (far queries); the grid's one-time build; the cKDTree query ADI used before.
    for deg in (0.2, 1.0, 5.0, 20.0, 90.0):
        R_d = axis_angle_to_matrix(axis * np.deg2rad(deg)) @ R_g
        rows[f"adi_can30k_rot{deg:g}deg"] = time_call(lambda R_d=R_d: adi(R_d, t_e, R_g, t_g, can_model), repeats)
    t_far = t_g + np.array([0.0, 0.0, 200.0])
    rows["adi_can30k_5deg_200mm_off"] = time_call(lambda: adi(R_e, t_far, R_g, t_g, can_model), repeats)
    q_can = ((can_pts @ R_g.T + t_g) - t_e) @ R_e
    rows["adi_can30k_ckdtree_query"] = time_call(lambda: can_model.tree.query(q_can, k=1), repeats)
    rows["adi_precompute"] = time_call(lambda: NearestGrid.build(pts, tree=model.tree), max(3, repeats // 4))
    rows["adi_precompute_can30k"] = time_call(lambda: NearestGrid.build(can_pts, tree=can_model.tree),
                                              max(3, repeats // 4))
    for name, grid in (("prism", model.nearest), ("can30k", can_model.nearest)):
        tiers = ", ".join(f"{t['cell_mm']:.1f}/{t['band_mm']:.0f}/{t['cells']}/{t['mean_list']:.0f}"
                          for t in grid.tiers())
        notes.append(f"adi grid ({name}): first build {grid.build_s:.2f} s (in the warm-up call), "
                     f"{grid.nbytes / 1e6:.1f} MB; tiers cell mm/band mm/cells/mean list: {tiers}")

    try:
        from hipose_bop.render import CpuDepthRenderer, Renderer

        gl = Renderer(640, 480)
        gl.add_object(1, pts, np.asarray(mesh.faces, dtype=np.int64))
        cpu = CpuDepthRenderer(640, 480, fallback=gl)
        cpu.add_object(1, pts, np.asarray(mesh.faces, dtype=np.int64))
        depth_gt = cpu.render_depth(1, R_g, t_g, K)
        depth_est = cpu.render_depth(1, R_e, t_e, K)
        depth_test = np.where(depth_gt > 0, depth_gt + 2.0, 900.0).astype(np.float32)
        # VSD renders with the CPU rasteriser by default (eval Bop19Config.vsd_renderer = "cpu").
        rows["render_depth"] = time_call(lambda: cpu.render_depth(1, R_e, t_e, K), repeats)
        rows["render_depth_gl"] = time_call(lambda: gl.render_depth(1, R_e, t_e, K), repeats)
        rows["vsd_10tau_no_render"] = time_call(
            lambda: vsd_from_depths(depth_est, depth_gt, depth_test, K, 15.0, TAUS, True, diameter), repeats)

        def vsd_full(renderer: object) -> None:
            d_e = renderer.render_depth(1, R_e, t_e, K)  # type: ignore[attr-defined]
            d_g = renderer.render_depth(1, R_g, t_g, K)  # type: ignore[attr-defined]
            vsd_from_depths(d_e, d_g, depth_test, K, 15.0, TAUS, True, diameter)

        rows["vsd_10tau_with_render"] = time_call(lambda: vsd_full(cpu), repeats)
        rows["vsd_10tau_with_gl_render"] = time_call(lambda: vsd_full(gl), repeats)
        gl_vsd = vsd_from_depths(gl.render_depth(1, R_e, t_e, K), gl.render_depth(1, R_g, t_g, K), depth_test, K,
                                 15.0, TAUS, True, diameter)
        cpu_vsd = vsd_from_depths(depth_est, depth_gt, depth_test, K, 15.0, TAUS, True, diameter)
        notes.append(f"renderers: CPU rasteriser (VSD default) and GL {gl.gl_renderer}; object covers "
                     f"{int((depth_gt > 0).sum())} px; VSD max |cpu - gl| over the taus: "
                     f"{max(abs(a - b) for a, b in zip(cpu_vsd, gl_vsd)):.2e}")
    except Exception as error:  # a machine without EGL still gets the geometric timings
        notes.append(f"VSD rows skipped: renderer unavailable ({error})")

    try:  # whole BOP19 evaluation of the real LM-O frame (1 target, VSD renders included), no cache
        from hipose_bop.eval import evaluate_bop19
        from hipose_bop.results import load_bop19_csv, save_bop19_csv_atomic

        data = Path(__file__).resolve().parents[1] / "tests" / "fixtures"
        ests = [e for e in load_bop19_csv(data / "lmo_test_gt_bop19.csv") if (e.scene_id, e.im_id) == (2, 3)]
        with tempfile.TemporaryDirectory() as tmp:
            csv = save_bop19_csv_atomic(Path(tmp) / "gt_lmo-test.csv", ests)
            rows["evaluate_bop19_lmo_frame"] = time_call(
                lambda: evaluate_bop19(csv, data / "lmo_real_frame", n_workers=1, progress=False), max(3, repeats // 4))
    except Exception as error:
        notes.append(f"whole-evaluation row skipped ({error})")

    table = []
    for name, (median, best) in rows.items():
        table.append({"call": name, "median_ms": round(median, 4), "min_ms": round(best, 4),
                      "target_ms": TARGET_MS.get(name), "bop_toolkit_ms": BOP_REF_MS.get(name),
                      "meets_target": None if name not in TARGET_MS else bool(median <= TARGET_MS[name])})
    return {
        "model": {"vertices": int(len(pts)), "faces": int(len(mesh.faces)), "hull_vertices": int(len(model.hull_idx)),
                  "diameter_mm": diameter},
        "model_can30k": {"points": int(len(can_pts)), "hull_vertices": int(len(can_model.hull_idx))},
        "image": [640, 480],
        "repeats": repeats,
        "threads": 1,
        "bop_toolkit_reference": "docs/bop_rules.md §13.1 run 1 (2-core reference machine, same setup)",
        "notes": notes,
        "rows": table,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "reports" / "bench_metrics.json"))
    args = parser.parse_args()
    result = {**run(args.repeats), "environment": environment()}
    print(f"model: {result['model']}")
    print(f"{'call':32s} {'median ms':>10s} {'min ms':>9s} {'target':>8s} {'bop ms':>8s}  ok")
    for row in result["rows"]:
        target = "" if row["target_ms"] is None else f"{row['target_ms']:.1f}"
        ref = "" if row["bop_toolkit_ms"] is None else f"{row['bop_toolkit_ms']:.3f}"
        ok = "" if row["meets_target"] is None else ("yes" if row["meets_target"] else "NO")
        print(f"{row['call']:32s} {row['median_ms']:10.3f} {row['min_ms']:9.3f} {target:>8s} {ref:>8s}  {ok}")
    for note in result["notes"]:
        print(note)
    with atomic_write(args.out) as handle:
        json.dump(result, handle, indent=1, allow_nan=False)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
