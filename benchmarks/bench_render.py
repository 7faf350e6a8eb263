"""Render time per 640x480 frame: the real LM-O can (45,666 faces) and a 6-object scene.

Modes: depth only, colour + depth (+ instance), face ids; plus the GT-info cost per object (one depth
render on the 3W x 3H canvas, as calc_gt_info.py does). Prints a table and writes
reports/bench_render.json (atomically). Usage: ``python benchmarks/bench_render.py [--repeats 20]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from hipose_bop.data import load_mesh  # noqa: E402
from hipose_bop.data.gt_info import compute_gt_info_for_image  # noqa: E402
from hipose_bop.data.io import atomic_write  # noqa: E402
from hipose_bop.geometry import axis_angle_to_matrix  # noqa: E402
from hipose_bop.render import Lighting, PointLight, Renderer, get_shared_context  # noqa: E402

W, H = 640, 480
K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
CAN = REPO / "tests/data/lmo_real_frame/lmo/models_eval/obj_000005.ply"
# pybullet_data meshes (environment.md §10.1); scaled so that the largest extent is `size_mm`.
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
        "load_average_1min": os.getloadavg()[0],
        "pybullet_meshes": [{"obj_id": o, "file": n, "faces": f} for o, n, f in others],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(args.out) as handle:
        json.dump(report, handle, indent=1)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
