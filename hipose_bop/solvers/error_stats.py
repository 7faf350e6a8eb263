"""Error statistics of a network's per-point outputs against GT, and the simulator fitted to them.

Per point of a prediction record with a GT pose: the GT code is the code of the encoding vertex
nearest to the inverse-transformed observed point, and the point is on the object when that vertex
is within ``visible_tol_mm`` (15 mm, BOP's visibility delta) — the definitions of
``hipose_bop.solvers.simulate``, so a fitted simulator is measured by the same rule it is fitted by.

Measured (``measure_error_statistics``):
- bit accuracy / flip rate per level over object points, the first-error hazard per level and the
  flip rate of the bits after a first error;
- the per-instance bias of each level's hazard towards one bit value: per instance, the hazard of
  the at-risk points whose GT bit is 0 minus that of those whose GT bit is 1, its magnitude corrected
  for binomial noise (sqrt(max(d^2 - var, 0))), averaged and divided by twice the hazard; for the
  simulator's b = +-beta this estimates beta;
- histograms of the bit confidence max(p, 1 - p) of right and wrong bits, per level;
- spatial coherence: the indicator "first wrong bit <= level c" (c the first level where at least
  20 % of the points are wrong) correlated over point pairs by distance on the object, converted to
  the correlation of a thresholded Gaussian field (bivariate normal orthant probabilities) and fitted
  with exp(-r^2 / (2 l^2)); plus the fraction of wrong points whose nearest object neighbour is wrong,
  and how often nearest neighbours with the same first wrong bit j agree on the predicted bits
  j+1 .. j+4 (0.5 for independent sub-codes, near 1 when a wrong region is one consistent code);
- mask false negatives (object points predicted background) and false positives (background points
  predicted foreground) by the lateral distance to the object boundary, and the spread of the mask
  recall over instances (a Beta law fitted by moments to instances with >= 20 object points);
- the residuals of the foreground correspondences (code point minus observed point, model frame):
  per instance the length of their mean (a systematic offset that pulls every solver the same way)
  and their RMS, medians over instances (diagnostics: the simulator has no parameter for the offset).

``fit_simulation_config`` turns these into the simulator's measured error model (no search: each
field is the corresponding measurement); ``scale_to_precision`` derives a preset that hits a target
first-iteration precision by scaling it (``calibrate_error_scale`` logic over many instances).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from scipy.special import ndtri, owens_t

from hipose_bop.encoding.labels import codes_to_bits
from hipose_bop.solvers.bisection import bisect_decreasing
from hipose_bop.solvers.hierarchical import hard_codes_from_probs
from hipose_bop.solvers.prediction import Prediction
from hipose_bop.solvers.result import N_BITS
from hipose_bop.solvers.simulate import (
    SimulationConfig,
    SimulationObject,
    boundary_distance_mm,
    first_error_cdf,
    input_precision,
    points_to_object_mask,
    simulate_prediction,
)

__all__ = [
    "CONF_BIN_EDGES",
    "BOUNDARY_EDGES_MM",
    "PointTruth",
    "ErrorStatistics",
    "point_truth",
    "bit_accuracy_per_level",
    "measure_error_statistics",
    "fit_simulation_config",
    "fit_per_object",
    "simulate_like",
    "scale_to_precision",
]

CONF_BIN_EDGES: tuple[float, ...] = tuple(float(v) for v in np.linspace(0.5, 1.0, 11))
BOUNDARY_EDGES_MM: tuple[float, ...] = (0.0, 2.0, 5.0, 10.0, 20.0, 40.0, 1e9)
COHERENCE_EDGES_MM: tuple[float, ...] = (0.0, 2.5, 5.0, 7.5, 10.0, 15.0, 20.0, 30.0, 40.0)


@dataclass(frozen=True)
class PointTruth:
    """GT of one prediction's points: gt_codes (N,) int64 (-1 off the object), is_object (N,) bool,
    xyz_mm (N, 3) camera frame, boundary_mm (N,) lateral distance to the other class."""

    gt_codes: NDArray[np.int64]
    is_object: NDArray[np.bool_]
    xyz_mm: NDArray[np.float64]
    boundary_mm: NDArray[np.float64]


def point_truth(prediction: Prediction, obj: SimulationObject, visible_tol_mm: float = 15.0) -> PointTruth:
    """GT codes and object membership of a prediction's points (it must carry a GT pose)."""
    R_gt, t_gt_mm = prediction.R_gt, prediction.t_gt_mm
    if R_gt is None or t_gt_mm is None:  # not has_gt
        raise ValueError(f"point_truth: prediction (obj {prediction.obj_id}, scene {prediction.scene_id}, "
                         f"im {prediction.im_id}) has no GT pose")
    xyz = 1000.0 * np.asarray(prediction.xyz_m, dtype=np.float64)
    on_obj = points_to_object_mask(xyz, R_gt, t_gt_mm, obj, visible_tol_mm)
    codes = np.full(xyz.shape[0], -1, dtype=np.int64)
    if on_obj.any():
        _, nearest = obj.tree.query((xyz[on_obj] - t_gt_mm) @ R_gt)
        codes[on_obj] = obj.vertex_codes[nearest]
    return PointTruth(codes, on_obj, xyz, boundary_distance_mm(xyz, on_obj))


def _bit_errors(prediction: Prediction, truth: PointTruth) -> NDArray[np.bool_]:
    """(M, 16) wrong bits of the object points."""
    pred = prediction.code_prob[truth.is_object] > 0.5
    return pred != codes_to_bits(truth.gt_codes[truth.is_object]).astype(bool)


def _first_error(wrong: NDArray[np.bool_]) -> NDArray[np.int64]:
    """(M,) index of the first wrong bit, 16 when all are right."""
    return np.where(wrong.any(axis=1), wrong.argmax(axis=1), N_BITS)


def bit_accuracy_per_level(
    predictions: Sequence[Prediction], objects: Mapping[int, SimulationObject], visible_tol_mm: float = 15.0
) -> NDArray[np.float64]:
    """(16,) fraction of object points whose predicted bit j (p > 0.5) equals the GT code's, pooled
    over the predictions (held-out bit accuracy of a network)."""
    right, total = np.zeros(N_BITS), 0
    for p in predictions:
        truth = point_truth(p, objects[p.obj_id], visible_tol_mm)
        wrong = _bit_errors(p, truth)
        right += (~wrong).sum(axis=0)
        total += wrong.shape[0]
    return right / total if total else np.full(N_BITS, np.nan)


@dataclass(frozen=True)
class ErrorStatistics:
    """What ``measure_error_statistics`` measured (fractions, mm); arrays as tuples for JSON.

    bit_accuracy, flip_rate, bit_hazard, after_flip_rate: (16,). correct_conf_hist, wrong_conf_hist:
    (16, B) counts over ``conf_bin_edges``. coherence_*: the level c, its error rate, the bin edges
    (mm), pair counts, indicator correlations, the implied latent correlations and the fitted length.
    mask_fn_by_boundary (object points) / mask_fp_by_boundary (background points) per bin of
    ``boundary_edges_mm`` with their point counts.
    """

    n_instances: int
    n_object_points: int
    n_background_points: int
    median_points: int
    bit_accuracy: tuple[float, ...]
    flip_rate: tuple[float, ...]
    bit_hazard: tuple[float, ...]
    after_flip_rate: tuple[float, ...]
    bit_bias: tuple[float, ...]
    conf_bin_edges: tuple[float, ...]
    correct_conf_hist: tuple[tuple[float, ...], ...]
    wrong_conf_hist: tuple[tuple[float, ...], ...]
    coherence_level: int
    coherence_error_rate: float
    coherence_edges_mm: tuple[float, ...]
    coherence_pairs: tuple[int, ...]
    coherence_indicator_corr: tuple[float, ...]
    coherence_latent_corr: tuple[float, ...]
    coherence_mm: float
    neighbour_wrong_fraction: float
    after_neighbour_agreement: float
    boundary_edges_mm: tuple[float, ...]
    mask_fn_by_boundary: tuple[float, ...]
    mask_fp_by_boundary: tuple[float, ...]
    mask_object_counts: tuple[int, ...]
    mask_background_counts: tuple[int, ...]
    mask_fn_rate: float
    mask_fp_rate: float
    mask_conf_ab: tuple[float, float]
    instance_mask_recall: tuple[float, ...]
    instance_mask_recall_ab: tuple[float, float]
    input_precision: float
    residual_bias_mm: float
    residual_rms_mm: float

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def _latent_correlation(joint: NDArray[np.float64], p: float) -> NDArray[np.float64]:
    """Correlation rho of a standard bivariate normal with P(X < tau, Y < tau) = joint, tau = Phi^-1(p)
    (Owen's T: P = Phi(tau) - 2 T(tau, sqrt((1 - rho) / (1 + rho)))), by vectorised bisection."""
    tau = float(ndtri(p))
    lo, hi = np.full(joint.shape, -0.999), np.full(joint.shape, 0.9999)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        value = p - 2.0 * owens_t(tau, np.sqrt((1.0 - mid) / (1.0 + mid)))
        lo, hi = np.where(value < joint, mid, lo), np.where(value < joint, hi, mid)
    return 0.5 * (lo + hi)


def _fit_length(centres_mm: NDArray[np.float64], rho: NDArray[np.float64]) -> float:
    """Least-squares l of rho(r) = exp(-r^2 / (2 l^2)) through the bins with 0.02 < rho < 0.98."""
    ok = np.isfinite(rho) & (rho > 0.02) & (rho < 0.98)
    if not ok.any():
        return 0.0 if np.nanmax(np.append(rho, -1.0)) <= 0.02 else float(2.0 * centres_mm[-1])
    y, x2 = -2.0 * np.log(rho[ok]), centres_mm[ok] ** 2
    return float(np.sqrt((x2 * x2).sum() / (x2 * y).sum()))


def _beta_moments(u: NDArray[np.float64]) -> tuple[float, float]:
    """Beta(a, b) parameters matching the mean and variance of u in (0, 1)."""
    m, v = float(u.mean()), float(u.var())
    if v <= 0 or v >= m * (1 - m):
        return (50.0, 1.0) if m > 0.5 else (1.0, 1.0)
    k = m * (1 - m) / v - 1
    return (m * k, (1 - m) * k)


@dataclass(frozen=True)
class _Sample:
    """One prediction as the accumulators see it: its GT, the (M, 16) wrong bits and (M,) first wrong
    bit of its object points, their (M, 16) GT bits, and (N,) the points predicted foreground."""

    prediction: Prediction
    obj: SimulationObject
    truth: PointTruth
    wrong: NDArray[np.bool_]
    first: NDArray[np.int64]
    gt_bits: NDArray[np.bool_]
    fg: NDArray[np.bool_]


def _sample(prediction: Prediction, objects: Mapping[int, SimulationObject], visible_tol_mm: float) -> _Sample:
    if prediction.obj_id not in objects:
        raise ValueError(f"measure_error_statistics: no encoding for obj_id {prediction.obj_id}")
    obj = objects[prediction.obj_id]
    truth = point_truth(prediction, obj, visible_tol_mm)
    wrong = _bit_errors(prediction, truth)
    gt_bits = codes_to_bits(truth.gt_codes[truth.is_object]).astype(bool)
    return _Sample(prediction, obj, truth, wrong, _first_error(wrong), gt_bits, prediction.mask_prob > 0.5)


class _Accumulator(Protocol):
    """One statistic (or the few read off the same data): fed every instance in order, then asked
    for the ``ErrorStatistics`` fields it owns."""

    def add(self, sample: _Sample) -> None: ...

    def result(self) -> dict[str, Any]: ...


class _InstanceCounts:
    """n_instances and median_points (points per record)."""

    def __init__(self) -> None:
        self.n_points: list[int] = []

    def add(self, sample: _Sample) -> None:
        self.n_points.append(sample.prediction.xyz_m.shape[0])

    def result(self) -> dict[str, Any]:
        return {"n_instances": len(self.n_points), "median_points": int(np.median(self.n_points))}


class _BitErrors:
    """Bit accuracy, flip rate, first-error hazard and the flip rate after a first error, per level,
    pooled over the object points; its pooled arrays also feed the bias, confidence and coherence."""

    def __init__(self) -> None:
        self._wrong: list[NDArray[np.bool_]] = []
        self._first: list[NDArray[np.int64]] = []

    def add(self, sample: _Sample) -> None:
        self._wrong.append(sample.wrong)
        self._first.append(sample.first)

    @property
    def n_object_points(self) -> int:
        return sum(w.shape[0] for w in self._wrong)

    def pooled(self) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
        """(M, 16) wrong bits and (M,) first wrong bit of every object point, in instance order."""
        return np.concatenate(self._wrong), np.concatenate(self._first)

    def hazard(self) -> NDArray[np.float64]:
        """(16,) P(bit j wrong | bits < j right)."""
        _, first = self.pooled()
        levels = np.arange(N_BITS)
        at_risk = (first[:, None] >= levels).sum(axis=0)  # bits < j right
        hits = (first[:, None] == levels).sum(axis=0)
        return np.divide(hits, at_risk, out=np.zeros(N_BITS), where=at_risk > 0)

    def result(self) -> dict[str, Any]:
        wrong, first = self.pooled()
        after_first = first[:, None] < np.arange(N_BITS)
        after_n = after_first.sum(axis=0)
        after = np.divide((wrong & after_first).sum(axis=0), after_n, out=np.full(N_BITS, 0.5), where=after_n > 0)
        return {
            "n_object_points": int(wrong.shape[0]),
            "bit_accuracy": tuple(float(v) for v in 1.0 - wrong.mean(axis=0)),
            "flip_rate": tuple(float(v) for v in wrong.mean(axis=0)),
            "bit_hazard": tuple(float(v) for v in self.hazard()),
            "after_flip_rate": tuple(float(v) for v in after),
        }


class _BitBias:
    """bit_bias: the mean over instances of the noise-corrected |h0 - h1| per level over twice the
    hazard (module docstring); levels where an instance has < 10 points on a side do not count."""

    def __init__(self, bits: _BitErrors) -> None:
        self.bits = bits
        self._d2: list[NDArray[np.float64]] = []
        self._var: list[NDArray[np.float64]] = []

    def add(self, sample: _Sample) -> None:
        d2, var = _hazard_split(sample.first, sample.gt_bits)
        self._d2.append(d2)
        self._var.append(var)

    def result(self) -> dict[str, Any]:
        hazard = self.bits.hazard()
        d2, var = np.stack(self._d2), np.stack(self._var)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # levels without data: NaN, treated as no bias
            spread = np.nanmean(np.sqrt(np.maximum(d2 - var, 0.0)), axis=0)
        bias = np.clip(np.divide(np.nan_to_num(spread), 2 * hazard, out=np.zeros(N_BITS), where=hazard > 0), 0.0, 1.0)
        return {"bit_bias": tuple(float(v) for v in bias)}


def _confidence_histogram(conf: NDArray[np.float64], select: NDArray[np.bool_],
                          edges: NDArray[np.float64]) -> tuple[tuple[float, ...], ...]:
    """(16, B) counts of the confidences conf[:, j] where select[:, j], over ``edges``."""
    rows = []
    for j in range(N_BITS):
        counts, _ = np.histogram(np.clip(conf[select[:, j], j], 0.5, 1.0), bins=edges)
        rows.append(tuple(float(c) for c in counts))
    return tuple(rows)


class _ConfidenceHistograms:
    """conf_bin_edges and the histograms of max(p, 1 - p) of the right and of the wrong bits."""

    def __init__(self, bits: _BitErrors, edges: NDArray[np.float64]) -> None:
        self.bits, self.edges = bits, edges
        self._conf: list[NDArray[np.floating]] = []

    def add(self, sample: _Sample) -> None:
        code_prob = sample.prediction.code_prob[sample.truth.is_object]
        self._conf.append(np.maximum(code_prob, 1.0 - code_prob))

    def result(self) -> dict[str, Any]:
        wrong, _ = self.bits.pooled()
        conf = np.concatenate(self._conf).astype(np.float64)
        return {
            "conf_bin_edges": tuple(float(v) for v in self.edges),
            "correct_conf_hist": _confidence_histogram(conf, ~wrong, self.edges),
            "wrong_conf_hist": _confidence_histogram(conf, wrong, self.edges),
        }


@dataclass(frozen=True)
class _CoherenceCounts:
    """Pair counts per distance bin, pairs with both points wrong, nearest neighbours that are
    wrong (of the wrong points), and sub-code bits that agree after a shared first error."""

    pairs: NDArray[np.int64]
    both: NDArray[np.float64]
    nn_wrong: int = 0
    nn_total: int = 0
    agree: int = 0
    agree_total: int = 0

    def __add__(self, other: _CoherenceCounts) -> _CoherenceCounts:
        return _CoherenceCounts(self.pairs + other.pairs, self.both + other.both, self.nn_wrong + other.nn_wrong,
                                self.nn_total + other.nn_total, self.agree + other.agree,
                                self.agree_total + other.agree_total)


def _coherence_level(first: NDArray[np.int64]) -> tuple[int, float]:
    """The first level where >= 20 % of the points are wrong (else the last level) and that rate."""
    cdf = np.array([(first <= j).mean() for j in range(N_BITS)])
    level = int(np.argmax(cdf >= 0.2)) if (cdf >= 0.2).any() else N_BITS - 1
    return level, float(cdf[level])


def _instance_coherence(xyz: NDArray[np.float64], first: NDArray[np.int64], bits: NDArray[np.bool_], level: int,
                        edges: NDArray[np.float64]) -> _CoherenceCounts:
    """Coherence counts of one instance's object points (>= 2): xyz (M, 3) mm, first (M,) first
    wrong bit, bits (M, 16) predicted bits; "wrong" means first wrong bit <= level."""
    e = first <= level
    pairs_n = np.zeros(edges.size - 1, dtype=np.int64)
    both = np.zeros(edges.size - 1)
    tree = cKDTree(xyz)
    pairs = tree.query_pairs(float(edges[-1]), output_type="ndarray")
    if pairs.size:
        b = np.searchsorted(edges, np.linalg.norm(xyz[pairs[:, 0]] - xyz[pairs[:, 1]], axis=1), side="right") - 1
        ok = (b >= 0) & (b < edges.size - 1)
        np.add.at(pairs_n, b[ok], 1)
        np.add.at(both, b[ok], (e[pairs[:, 0]] & e[pairs[:, 1]])[ok])
    nn = np.asarray(tree.query(xyz, k=2)[1])[:, 1]  # each point's nearest other point
    # Sub-code agreement after a shared first error (bits j+1 .. j+4), vectorised by a window mask.
    same = (first == first[nn]) & (first < N_BITS - 1)
    levels = np.arange(N_BITS)
    window = (levels > first[same, None]) & (levels <= first[same, None] + 4)
    return _CoherenceCounts(pairs_n, both, int((e & e[nn]).sum()), int(e.sum()),
                            int(((bits[same] == bits[nn[same]]) & window).sum()), int(window.sum()))


class _SpatialCoherence:
    """coherence_* (indicator and latent correlations by distance, fitted length),
    neighbour_wrong_fraction and after_neighbour_agreement (module docstring)."""

    def __init__(self, bits: _BitErrors, edges: NDArray[np.float64]) -> None:
        self.bits, self.edges = bits, edges
        self._instances: list[tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_]]] = []

    def add(self, sample: _Sample) -> None:
        on = sample.truth.is_object
        self._instances.append((sample.truth.xyz_mm[on], sample.first, sample.prediction.code_prob[on] > 0.5))

    def result(self) -> dict[str, Any]:
        level, rate = _coherence_level(self.bits.pooled()[1])  # the level needs every instance first
        counts = _CoherenceCounts(np.zeros(self.edges.size - 1, dtype=np.int64), np.zeros(self.edges.size - 1))
        for xyz, first, bits in self._instances:
            if xyz.shape[0] >= 2:
                counts = counts + _instance_coherence(xyz, first, bits, level, self.edges)
        joint = np.divide(counts.both, counts.pairs, out=np.full(counts.both.shape, np.nan), where=counts.pairs > 0)
        if 0.0 < rate < 1.0:
            indicator = (joint - rate**2) / (rate * (1 - rate))
            latent = _latent_correlation(np.nan_to_num(joint, nan=rate**2), rate)
            latent[counts.pairs == 0] = np.nan
        else:
            indicator = latent = np.full(joint.shape, np.nan)
        centres = 0.5 * (self.edges[:-1] + self.edges[1:])
        return {
            "coherence_level": level,
            "coherence_error_rate": rate,
            "coherence_edges_mm": tuple(float(v) for v in self.edges),
            "coherence_pairs": tuple(int(v) for v in counts.pairs),
            "coherence_indicator_corr": tuple(float(v) for v in indicator),
            "coherence_latent_corr": tuple(float(v) for v in latent),
            "coherence_mm": _fit_length(centres, latent) if 0.0 < rate < 1.0 else 0.0,
            "neighbour_wrong_fraction": counts.nn_wrong / counts.nn_total if counts.nn_total else float("nan"),
            "after_neighbour_agreement": counts.agree / counts.agree_total if counts.agree_total else float("nan"),
        }


class _MaskByBoundary:
    """Mask false negatives (object points) and false positives (background points) per bin of the
    boundary distance, their point counts and the overall rates."""

    def __init__(self, edges: NDArray[np.float64]) -> None:
        self.edges = edges
        self.fn, self.obj = np.zeros(edges.size - 1), np.zeros(edges.size - 1)
        self.fp, self.bg = np.zeros(edges.size - 1), np.zeros(edges.size - 1)

    def add(self, sample: _Sample) -> None:
        on, fg = sample.truth.is_object, sample.fg
        b = np.clip(np.searchsorted(self.edges, sample.truth.boundary_mm, side="right") - 1, 0, self.edges.size - 2)
        np.add.at(self.obj, b[on], 1)
        np.add.at(self.fn, b[on & ~fg], 1)
        np.add.at(self.bg, b[~on], 1)
        np.add.at(self.fp, b[~on & fg], 1)

    def result(self) -> dict[str, Any]:
        fn_rate = np.divide(self.fn, self.obj, out=np.zeros_like(self.fn), where=self.obj > 0)
        fp_rate = np.divide(self.fp, self.bg, out=np.zeros_like(self.fp), where=self.bg > 0)
        return {
            "n_background_points": int(self.bg.sum()),
            "boundary_edges_mm": tuple(float(v) for v in self.edges),
            "mask_fn_by_boundary": tuple(float(v) for v in fn_rate),
            "mask_fp_by_boundary": tuple(float(v) for v in fp_rate),
            "mask_object_counts": tuple(int(v) for v in self.obj),
            "mask_background_counts": tuple(int(v) for v in self.bg),
            "mask_fn_rate": float(self.fn.sum() / max(self.obj.sum(), 1)),
            "mask_fp_rate": float(self.fp.sum() / max(self.bg.sum(), 1)),
        }


class _MaskConfidence:
    """mask_conf_ab: Beta law of |2 mask_prob - 1| over every point."""

    def __init__(self) -> None:
        self._u: list[NDArray[np.float64]] = []

    def add(self, sample: _Sample) -> None:
        self._u.append(np.abs(2.0 * np.asarray(sample.prediction.mask_prob, dtype=np.float64) - 1.0))

    def result(self) -> dict[str, Any]:
        return {"mask_conf_ab": _beta_moments(np.clip(np.concatenate(self._u), 1e-6, 1 - 1e-6))}


class _InstanceMaskRecall:
    """Mask recall of each instance with >= 20 object points and its Beta law (50, 1 below two)."""

    def __init__(self) -> None:
        self._recalls: list[float] = []

    def add(self, sample: _Sample) -> None:
        if sample.truth.is_object.sum() >= 20:
            self._recalls.append(float(sample.fg[sample.truth.is_object].mean()))

    def result(self) -> dict[str, Any]:
        recalls = self._recalls
        ab = _beta_moments(np.clip(np.asarray(recalls), 1e-3, 1 - 1e-3)) if len(recalls) >= 2 else (50.0, 1.0)
        return {"instance_mask_recall": tuple(recalls), "instance_mask_recall_ab": ab}


class _InputPrecision:
    """input_precision: mean first-iteration precision over the instances that have one."""

    def __init__(self) -> None:
        self._values: list[float] = []

    def add(self, sample: _Sample) -> None:
        self._values.append(input_precision(sample.prediction, sample.obj.code_points_mm))

    def result(self) -> dict[str, Any]:
        finite = np.isfinite(self._values).any()
        return {"input_precision": float(np.nanmean(self._values)) if finite else float("nan")}


class _ResidualOffsets:
    """residual_bias_mm / residual_rms_mm: medians over instances of |mean| and RMS of the residuals."""

    def __init__(self) -> None:
        self._values: list[tuple[float, float]] = []

    def add(self, sample: _Sample) -> None:
        self._values.append(_residual_bias_rms(sample.prediction, sample.obj))

    def result(self) -> dict[str, Any]:
        if not self._values:
            return {"residual_bias_mm": float("nan"), "residual_rms_mm": float("nan")}
        return {"residual_bias_mm": float(np.nanmedian([r[0] for r in self._values])),
                "residual_rms_mm": float(np.nanmedian([r[1] for r in self._values]))}


def _accumulators(conf_edges: NDArray[np.float64], boundary_edges_mm: NDArray[np.float64],
                  coherence_edges_mm: NDArray[np.float64]) -> tuple[_BitErrors, tuple[_Accumulator, ...]]:
    """The table of statistics: each accumulator owns some ``ErrorStatistics`` fields, together all
    of them. The bit errors come first and are shared: bias, confidences and coherence read them."""
    bits = _BitErrors()
    return bits, (
        _InstanceCounts(),
        bits,
        _BitBias(bits),
        _ConfidenceHistograms(bits, conf_edges),
        _SpatialCoherence(bits, coherence_edges_mm),
        _MaskByBoundary(boundary_edges_mm),
        _MaskConfidence(),
        _InstanceMaskRecall(),
        _InputPrecision(),
        _ResidualOffsets(),
    )


def measure_error_statistics(
    predictions: Sequence[Prediction],
    objects: Mapping[int, SimulationObject],
    visible_tol_mm: float = 15.0,
    conf_bin_edges: Sequence[float] = CONF_BIN_EDGES,
    boundary_edges_mm: Sequence[float] = BOUNDARY_EDGES_MM,
    coherence_edges_mm: Sequence[float] = COHERENCE_EDGES_MM,
) -> ErrorStatistics:
    """Pool the error statistics (module docstring) over predictions that carry GT poses.

    ``objects`` maps obj_id to the encoding the codes refer to (``objects_from_dataset``'s second map).
    """
    if not predictions:
        raise ValueError("measure_error_statistics: no predictions")
    bits, table = _accumulators(np.asarray(conf_bin_edges, dtype=np.float64),
                                np.asarray(boundary_edges_mm, dtype=np.float64),
                                np.asarray(coherence_edges_mm, dtype=np.float64))
    for prediction in predictions:
        sample = _sample(prediction, objects, visible_tol_mm)
        for accumulator in table:
            accumulator.add(sample)
    if bits.n_object_points == 0:
        raise ValueError("measure_error_statistics: no prediction point lies on its object")
    fields: dict[str, Any] = {}
    for accumulator in table:
        fields.update(accumulator.result())
    return ErrorStatistics(**fields)


def _hazard_split(first: NDArray[np.int64], gt_bits: NDArray[np.bool_], min_points: int = 10):
    """Per level (16,): (h0 - h1)^2 and its binomial variance, h_v = hazard of the at-risk points
    (first wrong bit >= j) whose GT bit j is v; NaN where either side has fewer than ``min_points``."""
    levels = np.arange(N_BITS)
    at_risk = first[:, None] >= levels
    hit = first[:, None] == levels
    n1 = (at_risk & gt_bits).sum(axis=0)
    n0 = (at_risk & ~gt_bits).sum(axis=0)
    ok = (n0 >= min_points) & (n1 >= min_points)
    h1 = np.divide((hit & gt_bits).sum(axis=0), n1, out=np.zeros(N_BITS), where=n1 > 0)
    h0 = np.divide((hit & ~gt_bits).sum(axis=0), n0, out=np.zeros(N_BITS), where=n0 > 0)
    var = np.divide(h0 * (1 - h0), n0, out=np.zeros(N_BITS), where=n0 > 0) + np.divide(
        h1 * (1 - h1), n1, out=np.zeros(N_BITS), where=n1 > 0)
    return np.where(ok, (h0 - h1) ** 2, np.nan), np.where(ok, var, np.nan)


def _residual_bias_rms(prediction: Prediction, obj: SimulationObject) -> tuple[float, float]:
    """(|mean|, RMS) in mm of code point minus observed point (model frame) over the foreground
    points with a defined code; NaN below 5 such points."""
    R_gt, t_gt_mm = prediction.R_gt, prediction.t_gt_mm
    assert R_gt is not None and t_gt_mm is not None  # callers pass predictions with a GT pose
    fg = prediction.mask_prob > 0.5
    points = obj.code_points_mm[hard_codes_from_probs(prediction.code_prob[fg])]
    ok = ~np.isnan(points[:, 0])
    if ok.sum() < 5:
        return float("nan"), float("nan")
    observed = (1000.0 * prediction.xyz_m[fg][ok].astype(np.float64) - t_gt_mm) @ R_gt
    d = points[ok] - observed
    return float(np.linalg.norm(d.mean(axis=0))), float(np.sqrt((d**2).sum(axis=1).mean()))


def fit_simulation_config(stats: ErrorStatistics, name: str = "demo_network") -> SimulationConfig:
    """The simulator's measured error model from measured statistics (each field is its measurement;
    empty confidence histograms become uniform). Deterministic: the same stats give the same config."""

    def weights(rows: tuple[tuple[float, ...], ...]) -> tuple[tuple[float, ...], ...]:
        return tuple(tuple(r) if sum(r) > 0 else tuple(1.0 for _ in r) for r in rows)

    return SimulationConfig(
        name=name,
        n_points=max(int(stats.median_points), 1),
        mask_conf_ab=(float(stats.mask_conf_ab[0]), float(stats.mask_conf_ab[1])),
        bit_hazard=tuple(float(np.clip(v, 0.0, 1.0)) for v in stats.bit_hazard),
        after_flip_rate=tuple(float(np.clip(v, 0.0, 1.0)) for v in stats.after_flip_rate),
        bit_bias=tuple(float(np.clip(v, 0.0, 1.0)) for v in stats.bit_bias),
        coherence_mm=float(stats.coherence_mm),
        # Coherent sub-codes when neighbours agree clearly more than independent bits would (0.5).
        after_coherent=bool(stats.after_neighbour_agreement > 0.75),
        conf_bin_edges=stats.conf_bin_edges,
        correct_conf_hist=weights(stats.correct_conf_hist),
        wrong_conf_hist=weights(stats.wrong_conf_hist),
        boundary_edges_mm=stats.boundary_edges_mm,
        mask_fn_by_boundary=stats.mask_fn_by_boundary,
        mask_fp_by_boundary=stats.mask_fp_by_boundary,
        instance_mask_recall_ab=(float(stats.instance_mask_recall_ab[0]), float(stats.instance_mask_recall_ab[1])),
    )


def fit_per_object(
    predictions: Sequence[Prediction],
    objects: Mapping[int, SimulationObject],
    name: str = "demo_network",
    min_instances: int = 5,
) -> dict[int, SimulationConfig]:
    """One fitted config per object (a network is better on some objects than on others); objects
    with fewer than ``min_instances`` records get the config fitted on all records."""
    pooled = fit_simulation_config(measure_error_statistics(predictions, objects), name)
    out: dict[int, SimulationConfig] = {}
    for obj_id in sorted({p.obj_id for p in predictions}):
        subset = [p for p in predictions if p.obj_id == obj_id]
        out[obj_id] = (fit_simulation_config(measure_error_statistics(subset, objects), f"{name}_obj{obj_id}")
                       if len(subset) >= min_instances else pooled)
    return out


def simulate_like(
    predictions: Sequence[Prediction],
    objects: Mapping[int, SimulationObject],
    config: SimulationConfig | Mapping[int, SimulationConfig],
    seed: int = 0,
    visible_tol_mm: float = 15.0,
) -> list[Prediction]:
    """Simulated outputs on exactly the points the network saw (same crops, same GT poses), so a
    comparison with the network isolates the error model. ``config`` is one config or one per obj_id
    (``fit_per_object``). Instance i draws from SeedSequence([seed, i]); every point is kept
    (``n_points`` is set to the record's size)."""
    out = []
    for i, p in enumerate(predictions):
        truth = point_truth(p, objects[p.obj_id], visible_tol_mm)
        assert p.R_gt is not None and p.t_gt_mm is not None  # point_truth checked the GT pose
        base = config if isinstance(config, SimulationConfig) else config[p.obj_id]
        cfg = replace(base, n_points=truth.xyz_mm.shape[0], dropout_rate=0.0)
        rng = np.random.default_rng(np.random.SeedSequence([seed, i]))
        sim = simulate_prediction(truth.xyz_mm, truth.is_object, p.R_gt, p.t_gt_mm, objects[p.obj_id], cfg, rng,
                                  p.obj_id, p.scene_id, p.im_id)
        out.append(replace(sim.prediction, xyz_m=p.xyz_m, box_xywh=p.box_xywh, score=p.score))
    return out


def scale_to_precision(
    predictions: Sequence[Prediction],
    objects: Mapping[int, SimulationObject],
    config: SimulationConfig,
    target_precision: float = 0.661,
    seed: int = 0,
    iterations: int = 14,
    max_scale: float = 4.0,
) -> tuple[SimulationConfig, float]:
    """Bisect ``error_scale`` so the mean first-iteration precision (``input_precision``) of
    ``simulate_like(predictions)`` hits the target; returns (scaled config, achieved precision).

    Raises ValueError when the target is outside what scales 0 .. max_scale reach.
    """

    def precision_at(scale: float) -> float:
        cfg = replace(config, error_scale=scale)
        sims = simulate_like(predictions, objects, cfg, seed)
        return float(np.nanmean([input_precision(s, objects[s.obj_id].code_points_mm) for s in sims]))

    p_lo, p_hi = precision_at(0.0), precision_at(max_scale)
    if not p_hi <= target_precision <= p_lo:
        raise ValueError(f"scale_to_precision: target {target_precision} outside [{p_hi:.3f}, {p_lo:.3f}] reached by "
                         f"error_scale 0 .. {max_scale}")
    scale = round(bisect_decreasing(precision_at, target_precision, 0.0, max_scale, iterations), 4)
    return replace(config, error_scale=scale), precision_at(scale)


def first_error_distribution(stats: ErrorStatistics) -> NDArray[np.float64]:
    """(16,) P(first wrong bit <= j) implied by the measured hazards."""
    return first_error_cdf(stats.bit_hazard)
