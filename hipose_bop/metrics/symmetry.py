"""Symmetry transformations from models_info, exactly as bop_toolkit ``misc.get_symmetry_transformations``.

Discrete: the identity plus one (R, t) per ``symmetries_discrete`` entry (row-major 4x4, t in mm).
Continuous: per axis, n = ceil(pi / max_sym_disc_step) rotations by i * 2 pi / n (i = 0..n-1) about the
unit axis (Gohlke's ``transformations.rotation_matrix``), t_i = -R_i offset + offset. With any continuous
transform, the result is every (discrete d, continuous c) pair, R = R_c R_d, t = R_c t_d + t_c, with the
discrete index outermost (docs/bop_rules.md §3).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["get_symmetry_transformations", "symmetries_to_arrays", "axis_rotation_matrices"]


def axis_rotation_matrices(angles_rad: NDArray[np.float64], axis: Sequence[float]) -> NDArray[np.float64]:
    """Rotations (N, 3, 3) by angles (N,) [rad] about ``axis`` (3,), with the same operation order as
    ``transformations.rotation_matrix`` (diag(cos) + (1 - cos) a a^T + sin [a]_x)."""
    direction = np.asarray(axis, dtype=np.float64).reshape(3)
    norm = np.sqrt(np.dot(direction, direction))
    if not norm > 0:
        raise ValueError(f"symmetries_continuous: axis must be a non-zero 3-vector; got {list(direction)}")
    direction = direction / norm
    angles = np.asarray(angles_rad, dtype=np.float64).reshape(-1)
    sina = np.sin(angles)[:, None, None]
    cosa = np.cos(angles)[:, None, None]
    R = np.eye(3)[None] * cosa
    R = R + np.outer(direction, direction)[None] * (1.0 - cosa)
    skew = np.array(
        [
            [0.0, -direction[2], direction[1]],
            [direction[2], 0.0, -direction[0]],
            [-direction[1], direction[0], 0.0],
        ]
    )
    return R + skew[None] * sina


def _field(model_info: Any, name: str) -> Any:
    if isinstance(model_info, Mapping):
        return model_info.get(name)
    return getattr(model_info, name, None)


def _discrete_list(model_info: Any) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    raw = _field(model_info, "symmetries_discrete")
    out: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = [(np.eye(3), np.zeros(3))]
    if raw is None:
        return out
    mats = np.asarray(raw, dtype=np.float64)
    if mats.size == 0:
        return out
    if mats.size % 16 != 0:
        raise ValueError(f"symmetries_discrete: each entry must hold 16 numbers (row-major 4x4); got {mats.shape}")
    for sym in mats.reshape(-1, 4, 4):
        out.append((sym[:3, :3].copy(), sym[:3, 3].copy()))
    return out


def _continuous_list(
    model_info: Any, max_sym_disc_step: float
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    raw = _field(model_info, "symmetries_continuous")
    if not raw:
        return []
    steps = int(np.ceil(np.pi / max_sym_disc_step))
    step = 2.0 * np.pi / steps
    out: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
    for sym in raw:
        if isinstance(sym, Mapping):
            axis, offset = sym.get("axis"), sym.get("offset")
        else:
            axis = getattr(sym, "axis", None)
            offset = getattr(sym, "offset_mm", getattr(sym, "offset", None))
        if axis is None or offset is None:
            raise ValueError(f"symmetries_continuous: each entry needs 'axis' and 'offset'; got {sym!r}")
        offset = np.asarray(offset, dtype=np.float64).reshape(3)
        Rs = axis_rotation_matrices(np.arange(steps, dtype=np.float64) * step, axis)
        ts = -(Rs @ offset) + offset
        out.extend(zip(Rs, ts))
    return out


def get_symmetry_transformations(
    model_info: Mapping[str, Any] | Any, max_sym_disc_step: float = 0.01
) -> list[dict[str, NDArray[np.float64]]]:
    """Symmetry transformations of one object as bop_toolkit returns them: a list of
    {"R": (3, 3), "t": (3, 1) mm}.

    model_info: a models_info.json entry (dict with optional ``symmetries_discrete`` /
    ``symmetries_continuous``) or a ``hipose_bop.data`` ModelInfo (``symmetries_discrete`` (S, 4, 4),
    ``symmetries_continuous`` with ``axis`` / ``offset_mm``). max_sym_disc_step: fraction of the
    diameter (BOP default 0.01 -> 315 steps per continuous axis).
    """
    if not max_sym_disc_step > 0:
        raise ValueError(f"max_sym_disc_step must be > 0; got {max_sym_disc_step}")
    disc = _discrete_list(model_info)
    cont = _continuous_list(model_info, max_sym_disc_step)
    if not cont:
        return [{"R": R, "t": t.reshape(3, 1)} for R, t in disc]
    trans = []
    for R_d, t_d in disc:
        for R_c, t_c in cont:
            trans.append({"R": R_c @ R_d, "t": (R_c @ t_d + t_c).reshape(3, 1)})
    return trans


def symmetries_to_arrays(
    syms: Sequence[Mapping[str, Any]] | tuple[NDArray[np.float64], NDArray[np.float64]] | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Stack bop-style symmetry dicts into R (S, 3, 3) and t (S, 3) mm; passes (R, t) arrays through;
    None means the identity only."""
    if syms is None:
        return np.eye(3)[None], np.zeros((1, 3))
    if isinstance(syms, tuple) and len(syms) == 2 and not isinstance(syms[0], Mapping):
        R = np.asarray(syms[0], dtype=np.float64).reshape(-1, 3, 3)
        t = np.asarray(syms[1], dtype=np.float64).reshape(-1, 3)
        if len(R) != len(t):
            raise ValueError(f"symmetries: R and t counts differ ({len(R)} vs {len(t)})")
        return R, t
    if len(syms) == 0:
        raise ValueError("symmetries: the list must hold at least the identity")
    R = np.stack([np.asarray(s["R"], dtype=np.float64).reshape(3, 3) for s in syms])
    t = np.stack([np.asarray(s["t"], dtype=np.float64).reshape(3) for s in syms])
    return R, t
