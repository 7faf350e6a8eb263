"""The error types of the BOP evaluations, in one table (docs/bop_rules.md §4): name -> the error measured
for every (estimate, GT) pair (its function, its columns in the error table), the config field holding its
thresholds with their default, and how its errors are normalised before thresholding (bop_toolkit
``eval_calc_scores.py``: ``normalized_by_diameter`` / ``normalized_by_im_width``).

BOP'19 scores ``vsd``, ``mssd`` and ``mspd``; BOP'24 ``mssd``, ``mssd_mm`` and ``mspd``. Two error types
may read one measurement (``mssd`` and ``mssd_mm`` both threshold the MSSD in mm), so the workers measure
each :class:`Measurement` once. A new metric is a :class:`Measurement` (when it measures something new)
plus one :data:`ERROR_TYPES` entry here, and its scoring rule in the engine that scores it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from hipose_bop.metrics.batch import mspd_batch, mssd_batch
from hipose_bop.metrics.pose_error import PointModel, mspd, mssd, overlapping_sphere_projections, vsd_from_depths

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "ERROR_TYPES",
    "MEASUREMENTS",
    "ErrorConfig",
    "ErrorType",
    "Measurement",
    "Pair",
    "measurements_of",
    "mspd_scale",
    "normalised_errors",
    "threshold_grid",
]


def threshold_grid(start: float, stop: float, step: float) -> tuple[float, ...]:
    """``np.arange(start, stop, step)`` as floats: bop_toolkit's raw threshold values (0.15000000000000002, ...)."""
    return tuple(float(v) for v in np.arange(start, stop, step))


# ------------------------------------------------------------------------------ what a measurement reads


class ErrorConfig(Protocol):
    """The evaluation parameters the measurements and their workers read (``Bop19Config`` has them)."""

    @property
    def vsd_taus(self) -> tuple[float, ...]: ...  # misalignment tolerances: one VSD column each

    @property
    def vsd_normalized_by_diameter(self) -> bool: ...  # taus are fractions of the diameter

    @property
    def vsd_cost(self) -> str: ...  # "step" or "tlinear"

    @property
    def max_sym_disc_step(self) -> float: ...  # discretisation of continuous symmetries (MSSD, MSPD)

    @property
    def vsd_renderer(self) -> str: ...  # "cpu" (rasteriser) or "gl" (OpenGL) depth renders


class Pair(Protocol):
    """One (estimate, GT) pair as a measurement sees it. The depth maps are made on first use and shared
    by every pair of the image that needs them (the worker caches them: 2 renders per estimate and GT)."""

    R_est: NDArray[np.float64]  # (3, 3)
    t_est_mm: NDArray[np.float64]  # (3,)
    R_gt: NDArray[np.float64]  # (3, 3)
    t_gt_mm: NDArray[np.float64]  # (3,)
    K: NDArray[np.float64]  # (3, 3)
    camera_model: Any  # a fisheye CameraModel (HOT3D) or None for cam_K pinholes
    diameter_mm: float
    points: PointModel  # the eval model's vertices, indexed for nearest-point queries
    syms: tuple[NDArray[np.float64], NDArray[np.float64]]  # symmetries: R (S, 3, 3), t (S, 3) mm
    device: str | None  # None = numpy; "cpu" / "cuda" = the torch brute force (same values)
    config: ErrorConfig
    vsd_delta_mm: float

    def image_depth_mm(self) -> NDArray[np.float64]: ...  # the test image's depth (H, W)

    def est_depth_mm(self) -> NDArray[np.float64]: ...  # the estimate's rendered depth (H, W)

    def gt_depth_mm(self) -> NDArray[np.float64]: ...  # the GT's rendered depth (H, W)


# --------------------------------------------------------------------------------- the error functions


def vsd_errors(pair: Pair) -> list[float]:
    """VSD, one value per tau (bop_toolkit ``pose_error.vsd``), with the toolkit's shortcut: spheres of
    radius d/2 around the two centres whose projections cannot overlap give 1 without rendering."""
    cfg = pair.config
    if not overlapping_sphere_projections(0.5 * pair.diameter_mm, pair.t_est_mm, pair.t_gt_mm):
        return [1.0] * len(cfg.vsd_taus)
    depth_test = pair.image_depth_mm()
    return vsd_from_depths(pair.est_depth_mm(), pair.gt_depth_mm(), depth_test, pair.K, pair.vsd_delta_mm,
                           cfg.vsd_taus, cfg.vsd_normalized_by_diameter, pair.diameter_mm, cfg.vsd_cost)


def mssd_error(pair: Pair) -> list[float]:
    """MSSD in mm, with the toolkit's shortcut: centres a diameter or more apart give inf."""
    if np.linalg.norm(pair.t_est_mm - pair.t_gt_mm) >= pair.diameter_mm:
        return [float("inf")]
    R_e, t_e, R_g, t_g = pair.R_est, pair.t_est_mm, pair.R_gt, pair.t_gt_mm
    if pair.device is None:
        return [mssd(R_e, t_e, R_g, t_g, pair.points, pair.syms)]
    return [float(mssd_batch(R_e[None], t_e[None], R_g[None], t_g[None], pair.points, pair.syms, pair.device)[0])]


def mspd_error(pair: Pair) -> list[float]:
    """MSPD in px (no shortcut). A fisheye camera (HOT3D) projects through its model on the CPU, as the
    toolkit's ``pose_error_htt.mspd``."""
    R_e, t_e, R_g, t_g, K = pair.R_est, pair.t_est_mm, pair.R_gt, pair.t_gt_mm, pair.K
    if pair.camera_model is not None:
        return [mspd(R_e, t_e, R_g, t_g, K, pair.points, pair.syms, project=pair.camera_model.project)]
    if pair.device is None:
        return [mspd(R_e, t_e, R_g, t_g, K, pair.points, pair.syms)]
    return [float(mspd_batch(R_e[None], t_e[None], R_g[None], t_g[None], K, pair.points, pair.syms,
                             pair.device)[0])]


@dataclass(frozen=True)
class Measurement:
    """An error measured for every (estimate, GT) pair by the error-stage workers."""

    name: str
    column: str  # its column in the error table; for a per-tau measurement the prefix (vsd -> vsd_0, vsd_1, ...)
    measure: Callable[[Pair], Sequence[float]]  # one value per column
    per_tau: bool = False  # one column per VSD misalignment tolerance

    def columns(self, vsd_taus: Sequence[float]) -> tuple[tuple[str, str], ...]:
        """(column, recall label prefix) of each of its columns for the VSD taus ``vsd_taus``."""
        if not self.per_tau:
            return ((self.column, ""),)
        return tuple((f"{self.column}_{k}", f"tau={tau}_") for k, tau in enumerate(vsd_taus))


# Order = column order of the error tables (and of the cached parquet files).
MEASUREMENTS: dict[str, Measurement] = {m.name: m for m in (
    Measurement("vsd", "vsd", vsd_errors, per_tau=True),
    Measurement("mssd", "mssd_mm", mssd_error),
    Measurement("mspd", "mspd_px", mspd_error),
)}


# ------------------------------------------------------------------------------------- normalisations


def _unnormalised(values: NDArray[np.float64], errors: pd.DataFrame, meta: Mapping[str, Any]) -> NDArray[np.float64]:
    return values


def _by_diameter(values: NDArray[np.float64], errors: pd.DataFrame, meta: Mapping[str, Any]) -> NDArray[np.float64]:
    """error / diameter of the row's object (a division, as eval_calc_scores: not times 1/d)."""
    diam = errors["obj_id"].map(meta["diameters"]).to_numpy(dtype=np.float64) if len(errors) else np.zeros(0)
    return values / diam


def _by_image_width(values: NDArray[np.float64], errors: pd.DataFrame,
                    meta: Mapping[str, Any]) -> NDArray[np.float64]:
    """(640 / W of the row's scene) * error: MSPD thresholds are px of a 640-wide image."""
    return mspd_scale(meta, errors["scene_id"] if len(errors) else []) * values


def mspd_scale(meta: Mapping[str, Any], scene_ids: Any) -> NDArray[np.float64]:
    """640 / W per row of ``scene_ids`` (eval_calc_scores: MSPD thresholds scale with the image width)."""
    scenes = np.asarray(scene_ids, dtype=np.int64)
    widths = meta.get("im_widths") or {}
    if not widths:
        return np.full(len(scenes), 640.0 / float(meta["im_width"]))
    items = sorted((int(k), 640.0 / float(v)) for k, v in widths.items())  # one per scene, not per row
    known = np.array([k for k, _ in items], dtype=np.int64)
    factor = np.array([f for _, f in items], dtype=np.float64)
    pos = np.clip(np.searchsorted(known, scenes), 0, len(known) - 1)  # vectorised lookup: one per row
    return np.where(known[pos] == scenes, factor[pos], 640.0 / float(meta["im_width"]))


Normalisation = Callable[[NDArray[np.float64], "pd.DataFrame", Mapping[str, Any]], NDArray[np.float64]]

NORMALISATIONS: dict[str, Normalisation] = {
    "none": _unnormalised,
    "diameter": _by_diameter,
    "image_width": _by_image_width,
}


# ---------------------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class ErrorType:
    """An error type as a score reads it: which measurement, which config field holds its thresholds
    (and their default), and how the errors are normalised before ``error < threshold``."""

    name: str  # key of the recalls / APs and of the scores' names
    measurement: Measurement
    thresholds_field: str  # the engine config's field (Bop19Config / Bop24Config)
    default_thresholds: tuple[float, ...]
    normalisation: str  # NORMALISATIONS key

    def columns(self, vsd_taus: Sequence[float] = ()) -> tuple[tuple[str, str], ...]:
        """(column, recall label prefix) of each error column scored on its own (VSD: one per tau)."""
        return self.measurement.columns(vsd_taus)

    def thresholds(self, config: Any) -> tuple[float, ...]:
        """This type's thresholds in an engine config."""
        return tuple(getattr(config, self.thresholds_field))


ERROR_TYPES: dict[str, ErrorType] = {t.name: t for t in (
    ErrorType("vsd", MEASUREMENTS["vsd"], "vsd_ths", threshold_grid(0.05, 0.51, 0.05), "none"),
    ErrorType("mssd", MEASUREMENTS["mssd"], "mssd_ths", threshold_grid(0.05, 0.51, 0.05), "diameter"),
    ErrorType("mssd_mm", MEASUREMENTS["mssd"], "mssd_mm_ths", tuple(float(th) for th in range(2, 21, 2)), "none"),
    ErrorType("mspd", MEASUREMENTS["mspd"], "mspd_ths", threshold_grid(5, 51, 5), "image_width"),
)}


def measurements_of(type_names: Iterable[str]) -> tuple[str, ...]:
    """Names of the measurements the error types ``type_names`` read, each once, in table order."""
    wanted = {ERROR_TYPES[name].measurement.name for name in type_names}
    return tuple(name for name in MEASUREMENTS if name in wanted)


def normalised_errors(error_type: ErrorType, column: str, errors: pd.DataFrame,
                      meta: Mapping[str, Any]) -> NDArray[np.float64]:
    """The ``column`` of an error table (one value per row) normalised as ``error_type`` says."""
    values = errors[column].to_numpy(dtype=np.float64) if len(errors) else np.zeros(0)
    return NORMALISATIONS[error_type.normalisation](values, errors, meta)
