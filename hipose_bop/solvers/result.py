"""Result records shared by every solver, and the validation of raw network outputs."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["LevelStats", "SolverResult", "failure_result", "validate_network_arrays", "N_BITS"]

N_BITS = 16


@dataclass(frozen=True)
class LevelStats:
    """Per-level diagnostics of the hierarchical solver (one entry per pruning level).

    Attributes:
        prefix_bits: (L,) int, the smallest prefix length used at each level.
        n_fit: (L,) int, correspondences fed into each level's Kabsch.
        n_kept: (L,) int, points with distance below the level threshold.
        n_survivors: (L,) int, points never marked as outliers up to and including this level.
        threshold_mm: (L,) float, the level's inlier threshold in mm.
        precision_fit: (L,) float, fraction of the fitted correspondences within 10 mm of GT
            (NaN without GT); the paper's Tab. 2 iteration i+1.
    """

    prefix_bits: NDArray[np.int64]
    n_fit: NDArray[np.int64]
    n_kept: NDArray[np.int64]
    n_survivors: NDArray[np.int64]
    threshold_mm: NDArray[np.float64]
    precision_fit: NDArray[np.float64]


@dataclass(frozen=True)
class SolverResult:
    """A pose x_c = R x_m + t_mm, or an explicit failure (success False, identity, zeros; never NaN).

    Attributes:
        R: (3, 3) float64 rotation, model -> camera.
        t_mm: (3,) float64 translation in mm.
        success: False for too few usable points, degenerate points or everything pruned.
        inlier_mask: (N,) bool over the input points: the correspondences of the final fit.
        diagnostics: free-form per-solver numbers (counts, precisions, the failure reason).
        levels: per-level statistics for the hierarchical solvers, None for the others.
    """

    R: NDArray[np.float64]
    t_mm: NDArray[np.float64]
    success: bool
    inlier_mask: NDArray[np.bool_]
    diagnostics: dict[str, float | int | str] = field(default_factory=dict)
    levels: LevelStats | None = None


def failure_result(n_points: int, reason: str, **diagnostics: float | int | str) -> SolverResult:
    """The explicit failure: identity rotation, zero translation, empty inlier mask."""
    return SolverResult(
        R=np.eye(3),
        t_mm=np.zeros(3),
        success=False,
        inlier_mask=np.zeros(n_points, dtype=bool),
        diagnostics={"failure": reason, **diagnostics},
    )


def validate_network_arrays(
    xyz_m: ArrayLike, mask_prob: ArrayLike, code_prob: ArrayLike, where: str = "solver input"
) -> tuple[NDArray[np.floating], NDArray[np.floating], NDArray[np.floating]]:
    """Check shapes of the per-point network outputs and return them as float arrays.

    xyz_m (N, 3) observed points in metres (camera frame), mask_prob (N,), code_prob (N, 16) with
    bit 0 = MSB. The dtypes are kept (float32 stays float32) because the 0.5 and trust-band
    comparisons of the original run in the network's float32.
    """
    xyz = np.asarray(xyz_m)
    mask = np.asarray(mask_prob)
    code = np.asarray(code_prob)
    n = xyz.shape[0] if xyz.ndim == 2 else -1
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"{where}: xyz_m must have shape (N, 3) in metres; got {xyz.shape}")
    if mask.shape != (n,):
        raise ValueError(f"{where}: mask_prob must have shape ({n},); got {mask.shape}")
    if code.shape != (n, N_BITS):
        raise ValueError(f"{where}: code_prob must have shape ({n}, {N_BITS}) (bit 0 = MSB); got {code.shape}")
    for name, array in (("xyz_m", xyz), ("mask_prob", mask), ("code_prob", code)):
        if not np.issubdtype(array.dtype, np.floating):
            array = array.astype(np.float64)
        if not np.isfinite(array).all():
            raise ValueError(f"{where}: {name} contains NaN or inf")
    for name, array in (("mask_prob", mask), ("code_prob", code)):
        if array.size and (array.min() < 0 or array.max() > 1):
            raise ValueError(f"{where}: {name} must be probabilities in [0, 1] (apply the sigmoid first)")
    as_float = lambda a: a if np.issubdtype(a.dtype, np.floating) else a.astype(np.float64)
    return as_float(xyz), as_float(mask), as_float(code)
