"""Render time per 640x480 frame: the real LM-O can (45,666 faces) and a 6-object scene.

Modes: depth only, colour + depth (+ instance), face ids; plus the GT-info cost per object (one depth
render on the 3W x 3H canvas, as calc_gt_info.py does). Then the depth-only CPU rasteriser
(:class:`hipose_bop.render.CpuDepthRenderer`) next to GL depth on the can at 700 mm and on the 30k-vertex
prism of bench_metrics.py (median and min wall ms, agreement with GL), and its first-call (JIT) cost.
Prints a table and writes reports/bench_render.json (atomically).
Usage: ``python -m benchmarks.bench_render [--repeats 20]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
REPO = Path(__file__).resolve().parents[1]

from benchmarks.common import environment, prism_mesh  # noqa: E402
from hipose_bop.data import load_mesh  # noqa: E402
from hipose_bop.data.gt_info import compute_gt_info_for_image  # noqa: E402
from hipose_bop.data.io import atomic_write  # noqa: E402
from hipose_bop.geometry import axis_angle_to_matrix  # noqa: E402
from hipose_bop.render import CpuDepthRenderer, Lighting, PointLight, Renderer, get_shared_context  # noqa: E402

W, H = 640, 480
K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
CAN = REPO / "tests/fixtures/lmo_real_frame/lmo/models_eval/obj_000005.ply"
# pybullet_data meshes (docs/install.md §10.1); scaled so that the largest extent is `size_mm`.
PYBULLET_MESHES = [("duck.obj", 120.0), ("soccerball.obj", 100.0), ("bunny.obj", 110.0),
                   ("objects/mug.obj", 100.0), ("lego/lego.obj", 90.0)]


def _timed(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall and process-CPU milliseconds (CPU includes llvmpipe's threads: on a shared,
    loaded machine it is the steadier measure of the work)."""
    fn()  # warm-up (shader compile, framebuffer allocation)
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return 1000.0 * statistics.median(wall), 1000.0 * statistics.median(cpu)


def _add_pybullet_meshes(renderer: Renderer) -> list[tuple[int, str, int]]:
    import pybullet_data
    import trimesh

    added = []
    for k, (name, size_mm) in enumerate(PYBULLET_MESHES):
        mesh = trimesh.load(Path(pybullet_data.getDataPath()) / name, force="mesh", process=False)
        extent = np.ptp(np.asarray(mesh.vertices), axis=0).max()
        mesh.apply_translation(-np.asarray(mesh.vertices).mean(0))
        obj_id = 10 + k
        renderer.add_trimesh(obj_id, mesh, scale_to_mm=size_mm / extent)
        added.append((obj_id, name, len(mesh.faces)))
    return added


def _timed_min(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median and min wall milliseconds after one warm-up call."""
    fn()
    wall = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(wall), 1000.0 * min(wall)


_FIRST_CALL = """
import time, numpy as np
t0 = time.perf_counter()
from hipose_bop.render.raster import CpuDepthRenderer
r = CpuDepthRenderer(64, 48)
r.add_object(1, [[-10.0, -10.0, 100.0], [10.0, -10.0, 100.0], [0.0, 10.0, 100.0]], [[0, 1, 2]])
K = np.array([[100.0, 0.0, 32.0], [0.0, 100.0, 24.0], [0.0, 0.0, 1.0]])
t1 = time.perf_counter()
import numba
t2 = time.perf_counter()
r.render_depth(1, np.eye(3), np.zeros(3), K)
t3 = time.perf_counter()
print(1000 * (t2 - t1), 1000 * (t3 - t2))
"""


def _cpu_first_call_ms(cold: bool) -> tuple[float, float]:
    """(import numba, first render_depth) wall ms in a fresh process; the first render compiles the kernel
    (``cold``: an empty Numba cache) or loads it from Numba's on-disk cache."""
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as cache:
        if cold:
            env["NUMBA_CACHE_DIR"] = cache  # an empty cache: compile from scratch
        out = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, check=True, capture_output=True,
                             text=True, timeout=600).stdout
    import_ms, first_ms = out.split()
    return float(import_ms), float(first_ms)


def _cpu_raster_rows(renderer: Renderer, can, R_can: np.ndarray, repeats: int) -> dict[str, object]:
    """CPU rasteriser vs GL depth (same process, same poses): timings and agreement."""
    prism = prism_mesh()
    cases = [("can @700mm", 5, can.vertices_mm, can.faces, R_can, np.array([0.0, 0.0, 700.0])),
             ("prism 30k @700mm", 90, np.asarray(prism.vertices), np.asarray(prism.faces),
              axis_angle_to_matrix(np.array([0.4, -0.3, 0.2])), np.array([15.0, -10.0, 700.0]))]
    numba_import_ms, cold_ms = _cpu_first_call_ms(cold=True)
    _, warm_cache_ms = _cpu_first_call_ms(cold=False)
    cpu = CpuDepthRenderer(W, H)
    rows = []
    for label, obj_id, v, f, R, t in cases:
        cpu.add_object(obj_id, v, f)
        if not renderer.has_object(obj_id):
            renderer.add_object(obj_id, v, f)
        a, b = cpu.render_depth(obj_id, R, t, K), renderer.render_depth(obj_id, R, t, K)
        common = (a > 0) & (b > 0)
        dz = np.abs(a[common].astype(np.float64) - b[common])
        cpu_med, cpu_min = _timed_min(lambda o=obj_id, R=R, t=t: cpu.render_depth(o, R, t, K), repeats)
        roi_med, roi_min = _timed_min(lambda o=obj_id, R=R, t=t: cpu.render_depth_roi(o, R, t, K), repeats)
        gl_med, gl_min = _timed_min(lambda o=obj_id, R=R, t=t: renderer.render_depth(o, R, t, K), repeats)
        rows.append({
            "scene": label, "vertices": len(v), "faces": len(f), "pixels": int((a > 0).sum()),
            "cpu_depth_ms": cpu_med, "cpu_depth_min_ms": cpu_min, "cpu_roi_ms": roi_med, "cpu_roi_min_ms": roi_min,
            "gl_depth_ms": gl_med, "gl_depth_min_ms": gl_min,
            "silhouette_px_differing_from_gl": int(((a > 0) != (b > 0)).sum()),
            "max_abs_depth_diff_vs_gl_mm": float(dz.max()), "px_depth_diff_vs_gl_over_1e-3mm": int((dz > 1e-3).sum()),
        })
    return {"numba_import_ms": numba_import_ms, "first_call_cold_jit_ms": cold_ms,
            "first_call_cached_jit_ms": warm_cache_ms, "rows": rows}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--out", type=Path, default=REPO / "reports" / "bench_render.json")
    args = parser.parse_args()

    t0 = time.perf_counter()
    ctx = get_shared_context()
    t_context = time.perf_counter() - t0
    renderer = Renderer(W, H)
    can = load_mesh(CAN)
    t0 = time.perf_counter()
    renderer.add_mesh(5, can)
    t_add_can = time.perf_counter() - t0
    others = _add_pybullet_meshes(renderer)

    R_can = axis_angle_to_matrix(np.array([1.9, 0.4, -0.3]))
    can_pose = [(5, R_can, np.array([0.0, 0.0, 700.0]))]
    grid = [(-150.0, -90.0), (0.0, -90.0), (150.0, -90.0), (-150.0, 90.0), (0.0, 90.0), (150.0, 90.0)]
    ids = [5] + [o for o, _, _ in others]
    scene = [
        (obj_id, axis_angle_to_matrix(np.array([0.4 * k, 0.7, -0.2 * k])), np.array([x, y, 800.0 + 30 * k]))
        for k, (obj_id, (x, y)) in enumerate(zip(ids, grid))
    ]
    lights = Lighting(ambient=(0.3, 0.3, 0.3), lights=(PointLight((200.0, -400.0, 0.0), intensity=0.8),),
                      specular=0.2)

    rows = []
    modes = {"depth": ("depth",), "rgb_depth": ("rgb", "depth", "instance"), "face_ids": ("face_ids", "instance")}
    for label, instances in (("can (45,666 faces)", can_pose), ("6 objects", scene)):
        row: dict[str, object] = {"scene": label, "faces": sum(renderer._objects[o].n_faces for o, _, _ in instances)}
        for key, mode in modes.items():
            wall, cpu = _timed(lambda inst=instances, m=mode: renderer.render(inst, K, modes=m, lights=lights),
                               args.repeats)
            row[f"{key}_ms"], row[f"{key}_cpu_ms"] = wall, cpu
        rows.append(row)
    # GT-info for the 6-object scene: one 3W x 3H depth render per object + the visibility maths.
    sensor = renderer.render(scene, K, modes=("depth",)).depth_mm
    from hipose_bop.data import GtInstance

    gts = [GtInstance(o, R, t) for o, R, t in scene]
    n_gt = max(3, args.repeats // 4)
    gt_info = {
        canvas: _timed(lambda c=canvas: compute_gt_info_for_image(renderer, None, gts, K, sensor, (W, H),
                                                                  large_canvas=c), n_gt)
        for canvas in ("auto", "always")
    }
    cpu_raster = _cpu_raster_rows(renderer, can, R_can, args.repeats)
    renderer.close()

    print(f"GL renderer: {ctx.renderer} ({ctx.version}); {W}x{H}; median of {args.repeats} after warm-up")
    print(f"context creation {1000 * t_context:.0f} ms, add_object(can) {1000 * t_add_can:.0f} ms")
    header = f"{'scene':<24} {'faces':>8} {'depth':>13} {'rgb+depth':>13} {'face ids':>13}"
    print(header + "   (wall ms; process CPU ms in brackets)")
    print("-" * len(header))
    for r in rows:
        cells = " ".join(f"{r[k + '_ms']:>6.1f} ({r[k + '_cpu_ms']:.0f})" for k in modes)
        print(f"{r['scene']:<24} {r['faces']:>8} {cells}")
    for canvas, (wall, cpu) in gt_info.items():
        what = "W x H unless truncated" if canvas == "auto" else f"every object at {3 * W}x{3 * H}, as BOP"
        print(f"gt_info of the 6-object image, large_canvas={canvas!r} ({what}): {wall:.1f} ms ({cpu:.0f} CPU)")
    print(f"\nCPU depth rasteriser (CpuDepthRenderer) vs GL depth, same poses; wall ms median / min of {args.repeats}")
    print(f"first render in a fresh process: {cpu_raster['first_call_cold_jit_ms']:.0f} ms (Numba compile, empty "
          f"cache), {cpu_raster['first_call_cached_jit_ms']:.0f} ms (on-disk cache); plus import numba "
          f"{cpu_raster['numba_import_ms']:.0f} ms")
    header = (f"{'scene':<18} {'faces':>7} {'px':>6} {'cpu depth':>13} {'cpu roi':>13} {'GL depth':>13} "
              f"{'sil diff':>8} {'max dz':>8}")
    print(header)
    print("-" * len(header))
    for r in cpu_raster["rows"]:
        cells = " ".join(f"{r[k + '_ms']:>6.2f}/{r[k + '_min_ms']:<6.2f}" for k in ("cpu_depth", "cpu_roi", "gl_depth"))
        print(f"{r['scene']:<18} {r['faces']:>7} {r['pixels']:>6} {cells} {r['silhouette_px_differing_from_gl']:>8} "
              f"{r['max_abs_depth_diff_vs_gl_mm']:>8.4f}")

    report = {
        "benchmark": "render",
        "gl_renderer": ctx.renderer,
        "gl_version": ctx.version,
        "software_rasteriser": ctx.is_software,
        "cpu": platform.processor() or platform.machine(),
        "n_cpu": os.cpu_count(),
        "image_size": [W, H],
        "repeats": args.repeats,
        "context_creation_ms": 1000 * t_context,
        "add_object_can_ms": 1000 * t_add_can,
        "rows": rows,
        "gt_info_6_objects_ms": {c: {"wall_ms": w, "cpu_ms": c_ms} for c, (w, c_ms) in gt_info.items()},
        "cpu_raster": cpu_raster,
        "load_average_1min": os.getloadavg()[0],
        "pybullet_meshes": [{"obj_id": o, "file": n, "faces": f} for o, n, f in others],
        "environment": environment(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(args.out) as handle:
        json.dump(report, handle, indent=1, allow_nan=False)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
