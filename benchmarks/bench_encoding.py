"""Encoding speed on one core: the real LM-O can upsampled to >= 2^16 vertices, 16-bit codes.

Steps timed (median of ``--repeats`` runs): upsampling, the balanced hierarchical 2-means on the
upsampled can (91,330 vertices) and on exactly 2^16 of its vertices, face labels + correspondence
points, npz save/load (with its consistency check), the region tables of every level
(``hipose_bop.encoding.regions.build_region_tables``, when present) and one 640x480 code image.
Prints a table and writes reports/bench_encoding.json (atomically).
Usage: ``python -m benchmarks.bench_encoding [--repeats 3]``.
"""

from __future__ import annotations

import os

# One core: the goal (< 10 s per 2^16 model) is stated for a single core.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

from benchmarks.common import environment  # noqa: E402
from hipose_bop.data import BopDataset  # noqa: E402
from hipose_bop.data.io import atomic_write  # noqa: E402
from hipose_bop.encoding import (  # noqa: E402
    face_codes_to_code_points,
    load_encoding,
    mesh_to_encoding,
    mesh_to_upsampled,
    save_encoding,
    vertex_codes_to_face_codes,
    vertices_to_codes,
)

ROOT = REPO / "tests/fixtures/lmo_real_frame"


def _timed(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=str(REPO / "reports" / "bench_encoding.json"))
    args = parser.parse_args()
    ds = BopDataset(ROOT, "lmo")
    mesh = ds.load_model(5, "eval")
    rows: list[tuple[str, float, str]] = []

    t, (v, f) = _timed(lambda: mesh_to_upsampled(mesh.vertices_mm, mesh.faces, 1 << 16), args.repeats)
    rows.append(("upsample can (midpoint)", t, f"{mesh.vertices_mm.shape[0]} -> {v.shape[0]} vertices"))
    t, codes = _timed(lambda: vertices_to_codes(v, 16, seed=0), args.repeats)
    rows.append(("2-means codes, upsampled can", t, f"{v.shape[0]} vertices, 16 levels"))
    exact = v[np.random.default_rng(0).permutation(v.shape[0])[: 1 << 16]]
    t, exact_codes = _timed(lambda: vertices_to_codes(exact, 16, seed=0), args.repeats)
    rows.append(("2-means codes, 2^16 vertices", t, f"unique leaves {np.unique(exact_codes).size}"))

    def _points():
        fc = vertex_codes_to_face_codes(codes, f)
        return face_codes_to_code_points(fc, f, v, 16)

    t, points = _timed(_points, args.repeats)
    rows.append(("face labels + corres points", t, f"{int(np.isnan(points[:, 0]).sum())} empty codes"))
    t, enc = _timed(lambda: mesh_to_encoding(mesh.vertices_mm, mesh.faces, 16, 0, obj_id=5), args.repeats)
    rows.append(("encode end to end", t, "upsample + codes + points"))

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "obj_000005.npz"
        t, _ = _timed(lambda: save_encoding(path, enc), args.repeats)
        rows.append(("save npz (compressed, atomic)", t, f"{path.stat().st_size / 1e6:.1f} MB"))
        t, _ = _timed(lambda: load_encoding(path), args.repeats)
        rows.append(("load npz + consistency check", t, ""))

    try:
        from hipose_bop.encoding.regions import build_region_tables
    except ImportError:
        rows.append(("region tables (all levels)", float("nan"), "tables.py not present"))
    else:
        t, _ = _timed(lambda: build_region_tables(enc.code_points_mm, 16), args.repeats)
        rows.append(("region tables (all levels)", t, "build_region_tables, 16 levels"))

    try:
        from hipose_bop.encoding.labels import render_code_image
        from hipose_bop.render import Renderer

        cam = ds.camera("test", 2, 3)
        gt = next(g for g in ds.gt("test", 2, 3) if g.obj_id == 5)
        with Renderer(cam.width, cam.height) as renderer:
            render_code_image(renderer, enc, gt.R, gt.t_mm, cam.K)  # upload + warm-up
            t, _ = _timed(lambda: render_code_image(renderer, enc, gt.R, gt.t_mm, cam.K), max(args.repeats, 5))
            rows.append(("code image 640x480", t, renderer.gl_renderer))
    except Exception as error:  # no GL here: report rather than fail the benchmark
        rows.append(("code image 640x480", float("nan"), f"unavailable: {error}"))

    print(f"{'step':34s} {'time [s]':>10s}  note")
    for name, sec, note in rows:
        print(f"{name:34s} {sec:10.3f}  {note}")
    report = {
        "benchmark": "bench_encoding",
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "cpu_count": os.cpu_count(), "threads": os.environ.get("OMP_NUM_THREADS")},
        "environment": environment(),
        "repeats": args.repeats,
        "model": "LM-O obj 5 (can), tests/fixtures/lmo_real_frame",
        "rows": [{"step": n, "seconds": (None if np.isnan(s) else round(s, 4)), "note": note} for n, s, note in rows],
    }
    out = Path(args.out)
    with atomic_write(out) as handle:
        json.dump(report, handle, indent=1, allow_nan=False)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
