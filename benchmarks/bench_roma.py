"""Should roma replace our own rigid fit and rotation conversions? Exactness and speed on our shapes.

Issue #15 asks to use ``roma`` where it beats our code "if it is exact and as fast". Compared, on
CPU in float64 (the solvers' precision), one thread for numpy's BLAS and torch:

- weighted Kabsch/Umeyama: ``hipose_bop.geometry.kabsch`` (A0/A1 and RANSAC refits) and the
  original ``best_fit_transform`` ``hipose_bop.solvers.hierarchical.kabsch_reference`` (hierarchical
  solver) against ``roma.rigid_points_registration``, one instance at a time as the solvers call
  them, with M correspondences per call (M = 16: a pruning level's few region centres; 256; 2200:
  the foreground of the LM-O can frame in benchmarks/bench_solvers.py), and also B instances at
  once (roma batched vs our per-instance loop);
- rotation vector -> matrix: ``geometry.axis_angle_to_matrix`` vs ``roma.rotvec_to_rotmat``;
- rotation error: ``geometry.rotation_angle_deg`` (the BOP toolkit's ``pose_error.re`` formula) vs
  ``roma.rotmat_geodesic_distance``;
- nearest rotation of a GT matrix (``solvers/compare.py: _nearest_rotation``) vs ``roma.special_procrustes``.

Exactness is the max abs difference over the random cases (R entries; t in mm; angles in degrees)
and the fraction of cases that agree bit for bit. Speed is the median per-call time in
microseconds; roma "from numpy" includes the numpy <-> torch conversion our numpy callers would pay.
roma is not a dependency of hipose-bop (the outcome of this comparison): ``pip install roma`` first.
Usage: ``python -m benchmarks.bench_roma [--repeats 30] [--out reports/bench_roma.json]``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core, before numpy loads BLAS

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

try:
    import roma  # not a dependency of hipose-bop (this benchmark is why): `pip install roma` to rerun it
except ModuleNotFoundError:
    # Skipped, not failed: `make bench` runs every script, and roma is deliberately not a dependency.
    print("bench_roma.py: skipped (roma is not installed; `pip install roma` to rerun this comparison; the last "
          "measurement is in reports/bench_roma.json)")
    raise SystemExit(0) from None
from numpy.typing import NDArray  # noqa: E402

from benchmarks.common import environment  # noqa: E402
from hipose_bop.atomic import write_json_atomic  # noqa: E402
from hipose_bop.geometry import axis_angle_to_matrix, kabsch, random_rotations, rotation_angle_deg  # noqa: E402
from hipose_bop.solvers.hierarchical import kabsch_reference  # noqa: E402

torch.set_num_threads(1)


def _median_us(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up (first-call dispatch, allocator)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times) * 1e6)


def correspondences(count: int, n_points: int, seed: int) -> tuple[NDArray[np.float64], ...]:
    """``count`` noisy rigid correspondence sets: src (count, M, 3) model mm, dst (count, M, 3) camera mm,
    weights (count, M) in (0, 1]; 10 % of the points are gross outliers, as after a pruning level."""
    rng = np.random.default_rng(seed)
    src = rng.uniform(-60.0, 60.0, size=(count, n_points, 3))
    R = random_rotations(count, rng)
    t = np.stack([rng.uniform(-100, 100, count), rng.uniform(-100, 100, count), rng.uniform(500, 1200, count)], 1)
    dst = np.einsum("bij,bmj->bmi", R, src) + t[:, None, :] + rng.normal(0.0, 2.0, size=src.shape)
    outlier = rng.random((count, n_points)) < 0.1
    dst[outlier] += rng.normal(0.0, 50.0, size=(int(outlier.sum()), 3))
    weights = rng.uniform(0.05, 1.0, size=(count, n_points))
    return src, dst, weights


def _diff_stats(ours: NDArray[np.float64], theirs: NDArray[np.float64]) -> dict[str, float]:
    flat_o = ours.reshape(ours.shape[0], -1)
    flat_t = theirs.reshape(theirs.shape[0], -1)
    return {"max_abs_diff": float(np.max(np.abs(flat_o - flat_t))),
            "bit_identical_fraction": float(np.mean(np.all(flat_o == flat_t, axis=1)))}


def bench_kabsch(n_points: int, n_cases: int, repeats: int) -> dict[str, Any]:
    src, dst, w = correspondences(n_cases, n_points, seed=n_points)
    ours_w = [kabsch(s, d, ww) for s, d, ww in zip(src, dst, w)]
    ours_ref = [kabsch_reference(s, d) for s, d in zip(src, dst)]
    R_w, t_w = roma.rigid_points_registration(torch.from_numpy(src), torch.from_numpy(dst), torch.from_numpy(w))
    R_u, t_u = roma.rigid_points_registration(torch.from_numpy(src), torch.from_numpy(dst))
    s0, d0, w0 = src[0], dst[0], w[0]
    s0_t, d0_t, w0_t = torch.from_numpy(s0), torch.from_numpy(d0), torch.from_numpy(w0)

    def roma_from_numpy() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        R, t = roma.rigid_points_registration(torch.from_numpy(s0), torch.from_numpy(d0), torch.from_numpy(w0))
        return R.numpy(), t.numpy()

    return {
        "n_points": n_points,
        "n_cases": n_cases,
        "weighted_vs_geometry_kabsch": {
            "R": _diff_stats(np.stack([f.R for f in ours_w]), R_w.numpy()),
            "t_mm": _diff_stats(np.stack([f.t for f in ours_w]), t_w.numpy()),
        },
        "unweighted_vs_kabsch_reference": {
            "R": _diff_stats(np.stack([r[0] for r in ours_ref]), R_u.numpy()),
            "t_mm": _diff_stats(np.stack([r[1] for r in ours_ref]), t_u.numpy()),
        },
        "time_us": {
            "geometry.kabsch (weighted)": _median_us(lambda: kabsch(s0, d0, w0), repeats),
            "kabsch_reference": _median_us(lambda: kabsch_reference(s0, d0), repeats),
            "roma weighted, tensors": _median_us(lambda: roma.rigid_points_registration(s0_t, d0_t, w0_t), repeats),
            "roma weighted, from numpy": _median_us(roma_from_numpy, repeats),
        },
    }


def bench_kabsch_batched(n_points: int, batch: int, repeats: int) -> dict[str, Any]:
    src, dst, w = correspondences(batch, n_points, seed=1000 + n_points)
    src_t, dst_t, w_t = torch.from_numpy(src), torch.from_numpy(dst), torch.from_numpy(w)
    loop_us = _median_us(lambda: [kabsch(s, d, ww) for s, d, ww in zip(src, dst, w)], repeats)
    roma_us = _median_us(lambda: roma.rigid_points_registration(src_t, dst_t, w_t), repeats)
    return {"n_points": n_points, "batch": batch,
            "time_us": {"geometry.kabsch loop": loop_us, "roma batched, tensors": roma_us}}


def bench_rotations(n: int, repeats: int) -> dict[str, Any]:
    rng = np.random.default_rng(n)
    rotvec = rng.normal(size=(n, 3)) * rng.uniform(0.0, np.pi / np.sqrt(3), size=(n, 1))
    rotvec_t = torch.from_numpy(rotvec)
    R_a = random_rotations(n, rng)
    R_b = np.einsum("bij,bjk->bik", axis_angle_to_matrix(rng.normal(size=(n, 3)) * 0.3), R_a)
    R_a_t, R_b_t = torch.from_numpy(R_a), torch.from_numpy(R_b)
    ours_deg = rotation_angle_deg(R_a, R_b)
    roma_deg = np.degrees(roma.rotmat_geodesic_distance(R_a_t, R_b_t).numpy())
    return {
        "n": n,
        "rotvec_to_matrix": {
            "R": _diff_stats(axis_angle_to_matrix(rotvec), roma.rotvec_to_rotmat(rotvec_t).numpy()),
            "time_us": {"geometry.axis_angle_to_matrix": _median_us(lambda: axis_angle_to_matrix(rotvec), repeats),
                        "roma.rotvec_to_rotmat, tensors": _median_us(lambda: roma.rotvec_to_rotmat(rotvec_t), repeats)},
        },
        "rotation_error_deg": {
            "deg": _diff_stats(ours_deg[:, None], roma_deg[:, None]),
            "time_us": {"geometry.rotation_angle_deg": _median_us(lambda: rotation_angle_deg(R_a, R_b), repeats),
                        "roma.rotmat_geodesic_distance, tensors":
                            _median_us(lambda: roma.rotmat_geodesic_distance(R_a_t, R_b_t), repeats)},
        },
    }


def _nearest_rotation(R: NDArray[np.float64]) -> NDArray[np.float64]:
    # The formula of hipose_bop/solvers/compare.py: _nearest_rotation (private there), for one (3, 3) matrix.
    U, _, Vt = np.linalg.svd(R)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def bench_nearest_rotation(n_cases: int, repeats: int) -> dict[str, Any]:
    rng = np.random.default_rng(7)
    gt = random_rotations(n_cases, rng) * rng.uniform(0.997, 1.003, size=(n_cases, 1, 1))  # BOP GT: det up to 1.003
    ours = np.stack([_nearest_rotation(m) for m in gt])
    theirs = roma.special_procrustes(torch.from_numpy(gt)).numpy()
    m0, m0_t = gt[0], torch.from_numpy(gt[0])
    return {"n_cases": n_cases, "R": _diff_stats(ours, theirs),
            "time_us": {"compare._nearest_rotation": _median_us(lambda: _nearest_rotation(m0), repeats),
                        "roma.special_procrustes, tensors": _median_us(lambda: roma.special_procrustes(m0_t), repeats)}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--cases", type=int, default=200, help="random cases per exactness check")
    parser.add_argument("--out", type=Path, default=Path("reports/bench_roma.json"))
    args = parser.parse_args()
    report = {
        "what": "roma vs hipose-bop's own rigid fit and rotation conversions (float64, CPU, 1 thread)",
        "note": "timings on a shared, loaded machine (2 cores, other jobs running): compare ratios, not absolutes",
        "machine": {"python": platform.python_version(), "numpy": np.__version__, "torch": torch.__version__,
                    "roma": roma.__version__, "processor": platform.processor() or platform.machine(),
                    "torch_threads": torch.get_num_threads()},
        "environment": environment(),
        "kabsch_per_instance": [bench_kabsch(m, args.cases, args.repeats) for m in (16, 256, 2200)],
        "kabsch_batched": [bench_kabsch_batched(256, 64, max(5, args.repeats // 3))],
        "rotations": [bench_rotations(n, args.repeats) for n in (1, 1000, 100_000)],
        "nearest_rotation": bench_nearest_rotation(args.cases, args.repeats),
    }
    write_json_atomic(args.out, report, nonfinite="error", indent=1)
    for row in report["kabsch_per_instance"]:
        diffs = row["weighted_vs_geometry_kabsch"]["R"], row["unweighted_vs_kabsch_reference"]["R"]
        times = ", ".join(f"{k} {v:.1f}" for k, v in row["time_us"].items())
        print(f"kabsch M={row['n_points']}: max|dR| weighted {diffs[0]['max_abs_diff']:.1e} "
              f"(bit-identical {diffs[0]['bit_identical_fraction']:.0%}), reference {diffs[1]['max_abs_diff']:.1e} "
              f"(bit-identical {diffs[1]['bit_identical_fraction']:.0%}); us: {times}")
    for row in report["kabsch_batched"]:
        print(f"kabsch batch {row['batch']}x{row['n_points']}: " +
              ", ".join(f"{k} {v:.0f} us" for k, v in row["time_us"].items()))
    for row in report["rotations"]:
        for name in ("rotvec_to_matrix", "rotation_error_deg"):
            d = row[name]
            key = "R" if "R" in d else "deg"
            print(f"{name} n={row['n']}: max diff {d[key]['max_abs_diff']:.1e}; us: " +
                  ", ".join(f"{k} {v:.1f}" for k, v in d["time_us"].items()))
    nr = report["nearest_rotation"]
    print(f"nearest rotation: max|dR| {nr['R']['max_abs_diff']:.1e}; us: " +
          ", ".join(f"{k} {v:.1f}" for k, v in nr["time_us"].items()))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
