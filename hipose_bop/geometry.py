"""Rigid-transform and rotation maths shared by every layer (numpy, float64 by default).

Conventions (BOP): a pose maps model points to the camera frame, ``x_c = R @ x_m + t``, with
``t`` in millimetres unless a name says otherwise; the camera follows OpenCV (X right, Y down,
Z forward); ``K`` is the 3x3 pinhole matrix.

The Kabsch fit is written here rather than taken from roma because the solvers call it on
tiny numpy arrays thousands of times per image: a numpy 3x3 SVD costs a few microseconds,
a torch round trip costs more than the whole fit (``benchmarks/bench_roma.py``: roma's
``rigid_points_registration`` is 3-30x slower per call and differs in the last bits, ~5e-15).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "KabschResult",
    "as_rotation",
    "kabsch",
    "rt_to_matrix",
    "matrix_to_rt",
    "transform_points",
    "project_points",
    "axis_angle_to_matrix",
    "rotation_angle_deg",
    "random_rotations",
]


def _as_array(name: str, value: ArrayLike, shape_tail: tuple[int, ...]) -> NDArray[np.float64]:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim < len(shape_tail) or array.shape[array.ndim - len(shape_tail) :] != shape_tail:
        raise ValueError(f"{name} must have shape (..., {', '.join(map(str, shape_tail))}); got {array.shape}")
    return array


def as_rotation(R: ArrayLike, name: str = "R") -> NDArray[np.float64]:
    """Validate a rotation array of shape (..., 3, 3) (finite; orthonormality is not enforced
    because real BOP ground truth is slightly non-orthonormal)."""
    array = _as_array(name, R, (3, 3))
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains non-finite values")
    return array


def rt_to_matrix(R: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
    """Stack R (..., 3, 3) and t (..., 3) into homogeneous matrices (..., 4, 4)."""
    R = _as_array("R", R, (3, 3))
    t = _as_array("t", t, (3,))
    batch = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    out = np.zeros(batch + (4, 4))
    out[..., :3, :3] = R
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def matrix_to_rt(T: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Split homogeneous matrices (..., 4, 4) into R (..., 3, 3) and t (..., 3)."""
    T = _as_array("T", T, (4, 4))
    return T[..., :3, :3].copy(), T[..., :3, 3].copy()


def transform_points(points: ArrayLike, R: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
    """Apply ``R @ p + t`` to points (..., N, 3) with R (..., 3, 3) and t (..., 3)."""
    points = _as_array("points", points, (3,))
    R = _as_array("R", R, (3, 3))
    t = _as_array("t", t, (3,))
    return points @ np.swapaxes(R, -1, -2) + t[..., None, :]


def project_points(points_c: ArrayLike, K: ArrayLike) -> NDArray[np.float64]:
    """Project camera-frame points (..., N, 3) with K (3, 3) to pixel coordinates (..., N, 2).

    Uses the OpenCV convention: pixel (i, j) has its centre at (i + 0.5, j + 0.5) in these
    continuous coordinates only when K follows that convention; BOP's K does (see docs/bop_rules.md §5.2).
    """
    points_c = _as_array("points_c", points_c, (3,))
    K = _as_array("K", K, (3, 3))
    z = points_c[..., 2:3]
    if np.any(z <= 0):
        raise ValueError("project_points: every point must have z > 0 (in front of the camera)")
    uvw = points_c @ K.T
    return uvw[..., :2] / uvw[..., 2:3]


def axis_angle_to_matrix(axis_angle: ArrayLike) -> NDArray[np.float64]:
    """Rodrigues: rotation vectors (..., 3) (angle = norm, radians) to matrices (..., 3, 3)."""
    rotvec = _as_array("axis_angle", axis_angle, (3,))
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    safe = np.where(angle > 0, angle, 1.0)
    k = rotvec / safe
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    Kx = np.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero], axis=-1).reshape(k.shape[:-1] + (3, 3))
    s = np.sin(angle)[..., None]
    c = np.cos(angle)[..., None]
    eye = np.broadcast_to(np.eye(3), Kx.shape)
    return eye + s * Kx + (1 - c) * (Kx @ Kx)


def rotation_angle_deg(R_a: ArrayLike, R_b: ArrayLike) -> NDArray[np.float64]:
    """Angle in degrees of the relative rotation between R_a and R_b, both (..., 3, 3).

    Same formula as bop_toolkit ``pose_error.re``: arccos of (trace(R_a R_b^-1) - 1) / 2 clipped
    to [-1, 1]; R_b^-1 is taken as the transpose for batches (exact for rotations).
    """
    R_a = as_rotation(R_a, "R_a")
    R_b = as_rotation(R_b, "R_b")
    trace = np.einsum("...ij,...ij->...", R_a, R_b)
    cos = np.clip(0.5 * (trace - 1.0), -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def random_rotations(count: int, seed: int | np.random.Generator) -> NDArray[np.float64]:
    """Uniformly random rotations (count, 3, 3) from a seed (unit quaternions, Shoemake)."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    q = rng.normal(size=(count, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        axis=1,
    ).reshape(count, 3, 3)


@dataclass(frozen=True)
class KabschResult:
    """A least-squares rigid fit ``dst ≈ R @ src + t``; ``success`` is False when degenerate."""

    R: NDArray[np.float64]
    t: NDArray[np.float64]
    success: bool


_IDENTITY = np.eye(3)


def kabsch(
    src: ArrayLike,
    dst: ArrayLike,
    weights: ArrayLike | None = None,
    min_points: int = 3,
    rank_tol: float = 1e-9,
) -> KabschResult:
    """Weighted Kabsch/Umeyama (no scale): the rotation and translation minimising
    ``sum w_i |R src_i + t - dst_i|^2`` for src, dst of shape (N, 3) and weights (N,).

    Reflections are corrected with the sign of det(V U^T). Returns ``success=False`` with the
    identity pose (never NaN) for fewer than ``min_points`` usable points or when the points
    are collinear (second singular value below ``rank_tol`` times the first).
    """
    src = _as_array("src", src, (3,))
    dst = _as_array("dst", dst, (3,))
    if src.ndim != 2 or src.shape != dst.shape:
        raise ValueError(f"kabsch: src and dst must both be (N, 3); got {src.shape} and {dst.shape}")
    if weights is None:
        w = np.ones(src.shape[0])
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (src.shape[0],):
            raise ValueError(f"kabsch: weights must be ({src.shape[0]},); got {w.shape}")
    usable = np.isfinite(src).all(1) & np.isfinite(dst).all(1) & (w > 0)
    if usable.sum() < min_points:
        return KabschResult(_IDENTITY.copy(), np.zeros(3), False)
    src, dst, w = src[usable], dst[usable], w[usable]
    w_sum = w.sum()
    src_mean = (w @ src) / w_sum
    dst_mean = (w @ dst) / w_sum
    src_c = src - src_mean
    dst_c = dst - dst_mean
    H = (src_c * w[:, None]).T @ dst_c
    U, S, Vt = np.linalg.svd(H)
    if S[0] <= 0 or S[1] <= rank_tol * S[0]:
        return KabschResult(_IDENTITY.copy(), np.zeros(3), False)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    D = np.diag([1.0, 1.0, d if d != 0 else 1.0])
    R = Vt.T @ D @ U.T
    t = dst_mean - R @ src_mean
    return KabschResult(R, t, True)
