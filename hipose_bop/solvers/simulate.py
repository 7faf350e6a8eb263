"""Correspondence simulator: plausible network outputs from a GT pose, for studies and tests.

Error model (every draw comes from one ``numpy.random.Generator`` seeded by the caller):

1. Depth dropout: each observed point is removed with probability ``dropout_rate``; then up to
   ``n_points`` points are sampled without replacement (the network samples 2730 crop pixels).
2. GT code of an object point = the code of the model vertex nearest to the inverse-transformed
   (noise-free) observed point. Background points have no GT code.
3. Depth noise: each point moves along its camera ray by N(0, ``depth_noise_mm``).
4. Mask: object points are predicted foreground except with probability ``mask_fn_rate``;
   background points are predicted foreground with probability ``mask_fp_rate`` (false positives).
   Foreground probability = 0.5 + 0.5 u, background = 0.5 - 0.5 u, u ~ Beta(``mask_conf_ab``).
5. Codes of object points: bit j (0 = MSB) flips with probability
   ``flip_max / (1 + exp(-(j - flip_mid) / flip_scale))`` (logistic, rising with depth); with
   probability ``gross_outlier_rate`` the whole code is replaced by the code of a random vertex.
   False positives get the code of a random vertex too. Spatially coherent errors (a network
   mistaking one part for another): the object points are grouped into cubes of ``patch_size_mm``
   (model frame); each cube, with probability ``patch_error_rate``, shifts all its points by one
   random vector of length ``patch_shift_mm`` before the nearest-vertex code lookup.
6. Bit confidence c = max(p, 1 - p) = 0.5 + 0.5 u with u ~ Beta(``correct_conf_ab``) for a bit that
   matches the GT code and u ~ Beta(``flipped_conf_ab``) for a flipped bit; gross outliers and false
   positives are confidently wrong (correct-bit distribution). p = c for a predicted 1, 1 - c for a 0.

Measured error model (all fields below default to None / 0, so the presets above are unchanged; it is
what ``hipose_bop.solvers.error_stats.fit_simulation_config`` fills from a network's outputs):

5'. Codes: instead of independent logistic flips, bit j is the *first* wrong bit of a point with
   probability ``bit_hazard[j]`` given bits < j are right; once a bit is wrong, each later bit k is
   wrong with probability ``after_flip_rate[k]`` (a wrong region's sub-codes are unrelated to the GT
   ones). With ``coherence_mm`` > 0 the first-error level is drawn through a smooth Gaussian field on
   the model surface (random Fourier features, squared-exponential correlation of length
   ``coherence_mm``), so wrong codes cluster as a network's do; with ``after_coherent`` the bits
   after the first error come from smooth fields too (one per bit, same length), so neighbouring
   wrong points share the same wrong sub-code, as a network's do. With ``bit_bias`` each instance
   draws b_j = +-bit_bias[j] (random sign) and bit j's hazard becomes h_j (1 + b_j) where the GT
   bit is 0 and h_j (1 - b_j) where it is 1: the instance leans to one value of the bit, so its wrong
   codes pile up on one side (a systematic offset, as an under-trained network's).
6'. Bit confidences from per-bit histograms (``conf_bin_edges``, ``correct_conf_hist``,
   ``wrong_conf_hist``; uniform inside a bin) instead of the two Beta laws.
4'. Mask errors by the lateral distance to the object boundary (``boundary_distance_mm``):
   ``mask_fn_by_boundary`` / ``mask_fp_by_boundary`` per bin of ``boundary_edges_mm`` (instead of
   ``mask_fn_rate`` / ``mask_fp_rate``). With
   ``instance_mask_recall_ab`` each instance first draws its mask recall r ~ Beta(a, b) and its FN
   rates are rescaled to a mean of 1 - r (a network misses some objects' masks almost entirely).
``error_scale`` also multiplies ``bit_hazard`` and ``mask_fp_by_boundary``.

Preset ``paper_lmo`` is calibrated (``calibrate_error_scale``) so that on the real LM-O can frame
(tests/fixtures/lmo_real_frame, scene 2 image 3) 66.1 % of the foreground correspondences with a defined
code lie within 10 mm of GT before pruning: the paper's Tab. 2 first-iteration precision.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree
from scipy.special import ndtr

from hipose_bop.config_loading import load_dataclass
from hipose_bop.deprecation import deprecated_alias
from hipose_bop.encoding.labels import codes_to_bits
from hipose_bop.solvers.bisection import bisect_decreasing
from hipose_bop.solvers.hierarchical import gt_inliers_from_codes, hard_codes_from_probs
from hipose_bop.solvers.prediction import Prediction
from hipose_bop.solvers.result import N_BITS

__all__ = [
    "SimulationConfig",
    "SimulationObject",
    "SimulatedPrediction",
    "SIMULATION_PRESETS",
    "get_preset",
    "preset_provenance",
    "simulation_object_from_arrays",
    "simulate_prediction",
    "input_precision",
    "calibrate_error_scale",
    "boundary_distance_mm",
    "config_to_dict",
    "config_from_dict",
    "first_error_cdf",
    "depth_to_box_points",
    "points_to_object_mask",
    "model_to_box_xywh",
]


@dataclass(frozen=True)
class SimulationConfig:
    """Parameters of the error model (see the module docstring); ``error_scale`` multiplies
    ``flip_max``, ``gross_outlier_rate``, ``mask_fp_rate`` and ``patch_error_rate`` (the calibration knob)."""

    name: str = "custom"
    n_points: int = 2730
    dropout_rate: float = 0.0
    depth_noise_mm: float = 0.0
    mask_fn_rate: float = 0.0
    mask_fp_rate: float = 0.0
    mask_conf_ab: tuple[float, float] = (4.0, 1.0)
    flip_max: float = 0.0
    flip_mid: float = 11.0
    flip_scale: float = 1.5
    gross_outlier_rate: float = 0.0
    correct_conf_ab: tuple[float, float] = (5.0, 1.0)
    flipped_conf_ab: tuple[float, float] = (1.0, 3.0)
    patch_error_rate: float = 0.0
    patch_size_mm: float = 20.0
    patch_shift_mm: float = 25.0
    error_scale: float = 1.0
    # Measured error model (5', 6', 4' of the module docstring); None keeps the parametric one.
    bit_hazard: tuple[float, ...] | None = None
    after_flip_rate: tuple[float, ...] | None = None
    coherence_mm: float = 0.0
    after_coherent: bool = False
    bit_bias: tuple[float, ...] | None = None
    conf_bin_edges: tuple[float, ...] | None = None
    correct_conf_hist: tuple[tuple[float, ...], ...] | None = None
    wrong_conf_hist: tuple[tuple[float, ...], ...] | None = None
    boundary_edges_mm: tuple[float, ...] | None = None
    mask_fn_by_boundary: tuple[float, ...] | None = None
    mask_fp_by_boundary: tuple[float, ...] | None = None
    instance_mask_recall_ab: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        rates = ("dropout_rate", "mask_fn_rate", "mask_fp_rate", "flip_max", "gross_outlier_rate", "patch_error_rate")
        for name in rates:
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"SimulationConfig.{name} must be in [0, 1]; got {value}")
        if self.n_points < 1 or self.depth_noise_mm < 0 or self.flip_scale <= 0 or self.error_scale < 0:
            raise ValueError("SimulationConfig: n_points >= 1, depth_noise_mm >= 0, flip_scale > 0, error_scale >= 0")
        _check_measured_fields(self)

    def flip_probability(self) -> NDArray[np.float64]:
        """(16,) per-bit flip probability after ``error_scale``."""
        j = np.arange(N_BITS)
        p = self.flip_max / (1.0 + np.exp(-(j - self.flip_mid) / self.flip_scale))
        return np.clip(p * self.error_scale, 0.0, 1.0)

    @classmethod
    def preset(cls, preset_name: str, /) -> SimulationConfig:
        """A preset by name: clean, mild, paper_lmo, heavy, a fitted one shipped as
        ``hipose_bop/assets/sim_<name>.json``, or a ``.json`` file written from :meth:`to_dict`
        (e.g. the simulator fitted by ``hipose-bop solver-study --fit-predictions``)."""
        fitted = _fitted_preset_files()
        if preset_name.endswith(".json") or (preset_name not in SIMULATION_PRESETS and preset_name in fitted):
            path = Path(preset_name) if preset_name.endswith(".json") else fitted[preset_name]
            if not path.is_file():
                raise ValueError(f"{path}: simulation config file not found")
            try:
                data = json.loads(path.read_text())
                return cls.from_dict(data.get("config", data))
            except (json.JSONDecodeError, TypeError, AttributeError, ValueError) as error:
                raise ValueError(f"{path}: not a simulation config ({error})") from None
        if preset_name not in SIMULATION_PRESETS:
            raise ValueError(f"unknown simulation preset {preset_name!r}; expected one of {cls.preset_names()} "
                             "or a .json file")
        return SIMULATION_PRESETS[preset_name]

    @staticmethod
    def preset_names() -> list[str]:
        """The parametric presets, then the fitted ones shipped in ``hipose_bop/assets`` (each sorted)."""
        return sorted(SIMULATION_PRESETS) + sorted(_fitted_preset_files())

    def to_dict(self) -> dict[str, object]:
        """Dict of the fields, ready for ``json.dump`` (which writes the tuples as lists)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, object], source: str = "simulation config") -> SimulationConfig:
        """Inverse of :meth:`to_dict` through :func:`hipose_bop.config_loading.load_dataclass`: an
        unknown key or a wrongly typed value raises a one-line ValueError naming it."""
        return load_dataclass(cls, data, source=source)


def _check_measured_fields(config: SimulationConfig) -> None:
    """Shapes and ranges of the measured error model's fields (one-line ValueErrors)."""
    if (config.bit_hazard is None) != (config.after_flip_rate is None):
        raise ValueError("SimulationConfig: give both bit_hazard and after_flip_rate or neither")
    if config.bit_bias is not None and config.bit_hazard is None:
        raise ValueError("SimulationConfig.bit_bias needs bit_hazard")
    for name in ("bit_hazard", "after_flip_rate", "bit_bias"):
        value = getattr(config, name)
        if value is not None and (len(value) != N_BITS or not all(0.0 <= v <= 1.0 for v in value)):
            raise ValueError(f"SimulationConfig.{name} must be {N_BITS} rates in [0, 1]")
    if config.coherence_mm < 0:
        raise ValueError(f"SimulationConfig.coherence_mm must be >= 0; got {config.coherence_mm}")
    hists = (config.conf_bin_edges, config.correct_conf_hist, config.wrong_conf_hist)
    if any(h is not None for h in hists):
        if any(h is None for h in hists):
            raise ValueError("SimulationConfig: give conf_bin_edges, correct_conf_hist and wrong_conf_hist together")
        edges = np.asarray(config.conf_bin_edges, dtype=np.float64)
        if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0) or edges[0] < 0.5 or edges[-1] > 1.0:
            raise ValueError("SimulationConfig.conf_bin_edges must increase inside [0.5, 1]")
        for name in ("correct_conf_hist", "wrong_conf_hist"):
            h = np.asarray(getattr(config, name), dtype=np.float64)
            if h.shape != (N_BITS, edges.size - 1) or np.any(h < 0) or np.any(h.sum(axis=1) <= 0):
                raise ValueError(f"SimulationConfig.{name} must be ({N_BITS}, {edges.size - 1}) non-negative weights")
    masks = (config.boundary_edges_mm, config.mask_fn_by_boundary, config.mask_fp_by_boundary)
    if any(m is not None for m in masks):
        if any(m is None for m in masks):
            raise ValueError("SimulationConfig: give boundary_edges_mm, mask_fn_by_boundary and mask_fp_by_boundary "
                             "together")
        edges = np.asarray(config.boundary_edges_mm, dtype=np.float64)
        if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0) or edges[0] != 0.0:
            raise ValueError("SimulationConfig.boundary_edges_mm must increase from 0")
        for name in ("mask_fn_by_boundary", "mask_fp_by_boundary"):
            rates = np.asarray(getattr(config, name), dtype=np.float64)
            if rates.shape != (edges.size - 1,) or np.any(rates < 0) or np.any(rates > 1):
                raise ValueError(f"SimulationConfig.{name} must be {edges.size - 1} rates in [0, 1]")
    ab = config.instance_mask_recall_ab
    if ab is not None and (len(ab) != 2 or min(ab) <= 0):
        raise ValueError(f"SimulationConfig.instance_mask_recall_ab must be two positive Beta parameters; got {ab}")


# Deprecated spellings (one release): SimulationConfig.to_dict / from_dict / preset.
config_to_dict = deprecated_alias(SimulationConfig.to_dict, "hipose_bop.solvers.simulate.config_to_dict",
                                  "SimulationConfig.to_dict")
config_from_dict = deprecated_alias(SimulationConfig.from_dict, "hipose_bop.solvers.simulate.config_from_dict",
                                    "SimulationConfig.from_dict")


# ``paper_lmo``: error_scale found by calibrate_error_scale on the real LM-O can frame (seeds 0-7,
# encoding hipose_bop.encoding.mesh_to_encoding(seed=0)); see tests/solvers/test_simulate.py.
PAPER_LMO_ERROR_SCALE = 0.71

SIMULATION_PRESETS: dict[str, SimulationConfig] = {
    "clean": SimulationConfig(name="clean", correct_conf_ab=(50.0, 1.0)),
    "mild": SimulationConfig(
        name="mild", depth_noise_mm=1.0, mask_fn_rate=0.05, mask_fp_rate=0.02, flip_max=0.2,
        flip_mid=12.0, gross_outlier_rate=0.05,
    ),
    "paper_lmo": SimulationConfig(
        name="paper_lmo", mask_fn_rate=0.05, mask_fp_rate=0.05, flip_max=0.5, flip_mid=11.0, flip_scale=1.5,
        gross_outlier_rate=0.05, patch_error_rate=0.3, patch_size_mm=20.0, patch_shift_mm=25.0,
        error_scale=PAPER_LMO_ERROR_SCALE,
    ),
    "heavy": SimulationConfig(
        name="heavy", depth_noise_mm=2.0, dropout_rate=0.2, mask_fn_rate=0.1, mask_fp_rate=0.15,
        flip_max=0.5, flip_mid=10.0, gross_outlier_rate=0.4,
    ),
}


def _fitted_preset_files() -> dict[str, Path]:
    """Fitted presets shipped as ``hipose_bop/assets/sim_<name>.json`` (e.g. ``demo_network``)."""
    assets = Path(__file__).resolve().parents[1] / "assets"
    return {f.stem[4:]: f for f in sorted(assets.glob("sim_*.json"))}


get_preset = deprecated_alias(SimulationConfig.preset, "hipose_bop.solvers.simulate.get_preset",
                              "SimulationConfig.preset")  # deprecated spelling, one release


def preset_provenance(name: str) -> str:
    """How a preset's error model was made, for the tables that use it: the ``how_fitted`` text of a
    fitted preset file (``{"config": ..., "how_fitted": ...}``), else a parametric preset's origin."""
    fitted = _fitted_preset_files()
    if name.endswith(".json") or (name not in SIMULATION_PRESETS and name in fitted):
        path = Path(name) if name.endswith(".json") else fitted[name]
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            data = {}
        how = data.get("how_fitted") if isinstance(data, dict) else None
        return str(how) if how else f"error model read from {path.name}"
    if name == "paper_lmo":
        return ("parametric error model, error_scale calibrated on the real LM-O can frame to the paper's 66.1 % "
                "first-iteration precision (calibrate_error_scale)")
    return "parametric error model (hand-set)"


@dataclass(frozen=True)
class SimulationObject:
    """An object's encoding for the simulator: vertices (V, 3) mm, their codes (V,), the (2^16, 3)
    code-point table and a KD-tree over the vertices (built once)."""

    vertices_mm: NDArray[np.float64]
    vertex_codes: NDArray[np.int64]
    code_points_mm: NDArray[np.float64]
    tree: cKDTree = field(repr=False)


def simulation_object_from_arrays(
    vertices_mm: ArrayLike, vertex_codes: ArrayLike, code_points_mm: ArrayLike
) -> SimulationObject:
    """Validate the encoding arrays and build the vertex KD-tree."""
    v = np.asarray(vertices_mm, dtype=np.float64)
    c = np.asarray(vertex_codes, dtype=np.int64)
    cp = np.asarray(code_points_mm, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 1:
        raise ValueError(f"simulation object: vertices_mm must be (V, 3); got {v.shape}")
    if c.shape != (v.shape[0],) or c.min() < 0 or c.max() >= 1 << N_BITS:
        raise ValueError(f"simulation object: vertex_codes must be ({v.shape[0]},) in [0, 65536); got {c.shape}")
    if cp.shape != (1 << N_BITS, 3):
        raise ValueError(f"simulation object: code_points_mm must be (65536, 3); got {cp.shape}")
    return SimulationObject(v, c, cp, cKDTree(v))


@dataclass(frozen=True)
class SimulatedPrediction:
    """A simulated ``Prediction`` plus the truth behind it.

    gt_codes (N,) int64 (-1 for background), is_object (N,) bool, outlier (N,) bool (gross outlier,
    false positive or shifted patch).
    """

    prediction: Prediction
    gt_codes: NDArray[np.int64]
    is_object: NDArray[np.bool_]
    outlier: NDArray[np.bool_]


def _confidence(rng: np.random.Generator, ab: tuple[float, float], shape: tuple[int, ...]) -> NDArray[np.float64]:
    # Keep p strictly inside (0, 1) so downstream logs stay finite.
    return np.clip(0.5 + 0.5 * rng.beta(ab[0], ab[1], size=shape), 0.5, 1.0 - 1e-6)


def simulate_prediction(
    points_mm: ArrayLike,
    is_object: ArrayLike,
    R_gt: ArrayLike,
    t_gt_mm: ArrayLike,
    obj: SimulationObject,
    config: SimulationConfig,
    seed: int | np.random.Generator,
    obj_id: int = -1,
    scene_id: int = -1,
    im_id: int = -1,
) -> SimulatedPrediction:
    """Simulate the network output for one instance.

    Args:
        points_mm: (N, 3) observed camera-frame points (back-projected crop depth, or model points
            transformed by the GT pose), mm.
        is_object: (N,) bool, True for points on the object's visible surface (others = background).
        R_gt, t_gt_mm: GT pose (3, 3), (3,) mm.
        obj: the object's encoding (``simulation_object_from_arrays``).
        config: error model; seed: the only source of randomness.

    The steps below are the module docstring's 1-6, each drawing from ``rng`` in this order (the
    order is part of the seeded output).
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    pts, on_obj, R, t = _simulation_inputs(points_mm, is_object, R_gt, t_gt_mm)
    pts, on_obj = _observed_subset(rng, config, pts, on_obj)
    model_pts = (pts[on_obj] - t) @ R  # inverse transform: R^T (x - t)
    gt_codes = _gt_codes(obj, model_pts, on_obj)
    patch_codes, patch_hit = _patch_codes(rng, config, obj, model_pts, on_obj, gt_codes)
    noisy = _depth_noise(rng, config, pts)
    mask_prob = _mask_probabilities(rng, config, pts, on_obj)
    code_prob, outlier = _code_probabilities(rng, config, obj, (pts - t) @ R, on_obj, patch_codes)
    prediction = Prediction(
        xyz_m=(noisy / 1000.0).astype(np.float32),
        mask_prob=mask_prob.astype(np.float32),
        code_prob=code_prob.astype(np.float32),
        obj_id=int(obj_id),
        scene_id=int(scene_id),
        im_id=int(im_id),
        R_gt=R.copy(),
        t_gt_mm=t.copy(),
    )
    return SimulatedPrediction(prediction, gt_codes, on_obj, outlier | patch_hit)


def _simulation_inputs(
    points_mm: ArrayLike, is_object: ArrayLike, R_gt: ArrayLike, t_gt_mm: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
    """The inputs of ``simulate_prediction`` as float64 points (N, 3), bool mask (N,), R (3, 3), t (3,)."""
    pts = np.asarray(points_mm, dtype=np.float64)
    on_obj = np.asarray(is_object, dtype=bool)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"simulate_prediction: points_mm must be (N, 3); got {pts.shape}")
    if on_obj.shape != (pts.shape[0],):
        raise ValueError(f"simulate_prediction: is_object must be ({pts.shape[0]},); got {on_obj.shape}")
    R = np.asarray(R_gt, dtype=np.float64).reshape(3, 3)
    t = np.asarray(t_gt_mm, dtype=np.float64).reshape(3)
    return pts, on_obj, R, t


def _observed_subset(rng: np.random.Generator, config: SimulationConfig, pts: NDArray[np.float64],
                     on_obj: NDArray[np.bool_]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Step 1: depth dropout, then at most ``n_points`` points without replacement (input order kept)."""
    kept = np.flatnonzero(rng.random(pts.shape[0]) >= config.dropout_rate)
    if kept.size > config.n_points:
        kept = np.sort(rng.choice(kept, config.n_points, replace=False))
    if kept.size == 0:
        raise ValueError("simulate_prediction: no observed point left after dropout")
    return pts[kept], on_obj[kept]


def _gt_codes(obj: SimulationObject, model_pts: NDArray[np.float64], on_obj: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Step 2: (N,) code of the vertex nearest to each object point (model frame), -1 on background."""
    gt_codes = np.full(on_obj.shape[0], -1, dtype=np.int64)
    _, nearest = obj.tree.query(model_pts)
    gt_codes[on_obj] = obj.vertex_codes[nearest]
    return gt_codes


def _patch_codes(rng: np.random.Generator, config: SimulationConfig, obj: SimulationObject,
                 model_pts: NDArray[np.float64], on_obj: NDArray[np.bool_],
                 gt_codes: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Step 5's coherent errors: codes after shifting the bad cubes of ``patch_size_mm`` by
    ``patch_shift_mm``, and (N,) which points such a shift hit."""
    patch_codes = gt_codes.copy()
    patch_hit = np.zeros(on_obj.shape[0], dtype=bool)
    if config.patch_error_rate <= 0 or model_pts.shape[0] == 0:
        return patch_codes, patch_hit
    cells = np.floor(model_pts / config.patch_size_mm).astype(np.int64)
    _, cell_id = np.unique(cells, axis=0, return_inverse=True)
    cell_id = cell_id.reshape(-1)
    n_cells = int(cell_id.max()) + 1
    bad_cell = rng.random(n_cells) < min(config.patch_error_rate * config.error_scale, 1.0)
    direction = rng.normal(size=(n_cells, 3))
    shift = config.patch_shift_mm * direction / np.linalg.norm(direction, axis=1, keepdims=True)
    moved = model_pts + np.where(bad_cell[cell_id, None], shift[cell_id], 0.0)
    _, nearest_moved = obj.tree.query(moved)
    patch_codes[on_obj] = obj.vertex_codes[nearest_moved]
    patch_hit[np.flatnonzero(on_obj)[bad_cell[cell_id]]] = True
    return patch_codes, patch_hit


def _depth_noise(rng: np.random.Generator, config: SimulationConfig, pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """Step 3: each point moved along its camera ray by N(0, ``depth_noise_mm``) (no draw at 0)."""
    if config.depth_noise_mm <= 0:
        return pts
    ray = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    return pts + ray * rng.normal(0.0, config.depth_noise_mm, size=(pts.shape[0], 1))


def _mask_probabilities(rng: np.random.Generator, config: SimulationConfig, pts: NDArray[np.float64],
                        on_obj: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Step 4 (or 4'): (N,) foreground probabilities, strictly inside (0, 1)."""
    n = pts.shape[0]
    if config.mask_fn_by_boundary is None:
        fn_draw = rng.random(n)  # drawn before the FP draw: the seeded order
        fg_pred = np.where(on_obj, fn_draw >= config.mask_fn_rate,
                           rng.random(n) < min(config.mask_fp_rate * config.error_scale, 1.0))
    else:
        fg_pred = _boundary_mask(rng, config, pts, on_obj)
    u = rng.beta(config.mask_conf_ab[0], config.mask_conf_ab[1], size=n)
    mask_prob = np.where(fg_pred, 0.5 + 0.5 * u, 0.5 - 0.5 * u)
    return np.clip(mask_prob, 1e-6, 1.0 - 1e-6)


def _code_probabilities(rng: np.random.Generator, config: SimulationConfig, obj: SimulationObject,
                        model_pts_all: NDArray[np.float64], on_obj: NDArray[np.bool_],
                        patch_codes: NDArray[np.int64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Steps 5 and 6 (or 5', 6'): (N, 16) bit probabilities and (N,) outliers (gross or background).
    model_pts_all: every point in the model frame (the measured model's smooth fields live there)."""
    n = on_obj.shape[0]
    random_codes = obj.vertex_codes[rng.integers(0, obj.vertices_mm.shape[0], size=n)]
    gross = on_obj & (rng.random(n) < min(config.gross_outlier_rate * config.error_scale, 1.0))
    outlier = gross | (~on_obj)
    bits = codes_to_bits(np.where(outlier, random_codes, patch_codes)).astype(bool)  # vertex codes: never -1
    if config.bit_hazard is None:
        flips = (rng.random((n, N_BITS)) < config.flip_probability()) & ~outlier[:, None]
    else:
        flips = _hazard_flips(rng, config, model_pts_all, bits) & ~outlier[:, None]
    if config.conf_bin_edges is None:
        conf_flipped = _confidence(rng, config.flipped_conf_ab, (n, N_BITS))
        conf_correct = _confidence(rng, config.correct_conf_ab, (n, N_BITS))
        conf = np.where(flips, conf_flipped, conf_correct)
    else:
        conf = _histogram_confidence(rng, config, flips)
    return np.where(bits ^ flips, conf, 1.0 - conf), outlier


def first_error_cdf(bit_hazard: ArrayLike) -> NDArray[np.float64]:
    """(16,) P(first wrong bit <= j) from per-bit hazards h_j = P(bit j wrong | bits < j right)."""
    h = np.clip(np.asarray(bit_hazard, dtype=np.float64), 0.0, 1.0)
    survive_before = np.concatenate([[1.0], np.cumprod(1.0 - h)[:-1]])
    return np.cumsum(h * survive_before)


def _smooth_uniform_field(rng: np.random.Generator, model_pts_mm: NDArray[np.float64], length_mm: float,
                          n_features: int = 128) -> NDArray[np.float64]:
    """(N,) values ~U(0, 1) whose normal scores form a Gaussian field with correlation
    exp(-r^2 / (2 length^2)) (random Fourier features; one field per call)."""
    w = rng.normal(size=(n_features, 3)) / length_mm
    b = rng.uniform(0.0, 2.0 * np.pi, size=n_features)
    g = np.sqrt(2.0 / n_features) * np.cos(model_pts_mm @ w.T + b).sum(axis=1)
    return ndtr(g)


def _hazard_flips(rng: np.random.Generator, config: SimulationConfig, model_pts_mm: NDArray[np.float64],
                  gt_bits: NDArray[np.bool_]):
    """(N, 16) bool flips of the measured model 5': first wrong bit from the hazards (optionally
    through a smooth field and with a per-instance bias towards one bit value), later bits wrong
    with ``after_flip_rate``. gt_bits (N, 16) are the codes the flips apply to."""
    assert config.bit_hazard is not None and config.after_flip_rate is not None
    n = int(model_pts_mm.shape[0])
    hazard = np.clip(np.asarray(config.bit_hazard) * config.error_scale, 0.0, 1.0)
    u = (_smooth_uniform_field(rng, model_pts_mm, config.coherence_mm) if config.coherence_mm > 0
         else rng.random(n))
    if config.bit_bias is None:
        first = np.searchsorted(first_error_cdf(hazard), u, side="right")  # 16 = no wrong bit
    else:
        # This instance prefers one value of bit j: hazard h (1 + b_j) where the GT bit is 0, h (1 - b_j) where 1.
        b = rng.choice([-1.0, 1.0], N_BITS) * np.asarray(config.bit_bias, dtype=np.float64)
        h = np.clip(hazard * (1.0 + b * np.where(gt_bits, -1.0, 1.0)), 0.0, 1.0)
        cdf = 1.0 - np.cumprod(1.0 - h, axis=1)
        first = (cdf <= u[:, None]).sum(axis=1)
    k = np.arange(N_BITS)
    rates = np.asarray(config.after_flip_rate, dtype=np.float64)
    if config.after_coherent and config.coherence_mm > 0:
        after = np.stack([_smooth_uniform_field(rng, model_pts_mm, config.coherence_mm) < rates[j]
                          for j in range(N_BITS)], axis=1)
    else:
        after = rng.random((n, N_BITS)) < rates
    return (k == first[:, None]) | ((k > first[:, None]) & after)


def _histogram_confidence(rng: np.random.Generator, config: SimulationConfig, flips: NDArray[np.bool_]):
    """(N, 16) confidences max(p, 1 - p) drawn per bit from the right / wrong histograms."""
    edges = np.asarray(config.conf_bin_edges, dtype=np.float64)
    u_bin, u_in = rng.random(flips.shape), rng.random(flips.shape)
    conf = np.empty(flips.shape)
    for table, wrong in ((config.correct_conf_hist, False), (config.wrong_conf_hist, True)):
        w = np.asarray(table, dtype=np.float64)
        cdf = np.cumsum(w, axis=1) / w.sum(axis=1, keepdims=True)
        for j in range(N_BITS):  # 16 bits, vectorised over points
            rows = flips[:, j] == wrong
            b = np.minimum(np.searchsorted(cdf[j], u_bin[rows, j], side="right"), edges.size - 2)
            conf[rows, j] = edges[b] + (edges[b + 1] - edges[b]) * u_in[rows, j]
    return np.clip(conf, 0.5, 1.0 - 1e-6)


def boundary_distance_mm(points_mm: ArrayLike, is_object: ArrayLike) -> NDArray[np.float64]:
    """(N,) lateral distance (mm, at the point's depth) of each point to the nearest point of the other
    class (object vs background), measured in the normalised image plane (x/z, y/z) times z, so a
    table behind the object still borders it. Infinite when the other class is empty."""
    pts = np.asarray(points_mm, dtype=np.float64)
    on_obj = np.asarray(is_object, dtype=bool)
    plane = pts[:, :2] / pts[:, 2:3]
    out = np.full(pts.shape[0], np.inf)
    for mine, other in ((on_obj, ~on_obj), (~on_obj, on_obj)):
        if mine.any() and other.any():
            dist, _ = cKDTree(plane[other]).query(plane[mine])
            out[mine] = dist * pts[mine, 2]
    return out


def _boundary_mask(rng: np.random.Generator, config: SimulationConfig, pts: NDArray[np.float64],
                   on_obj: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """(N,) predicted foreground of model 4': FN / FP rates by the boundary-distance bin."""
    edges = np.asarray(config.boundary_edges_mm, dtype=np.float64)
    dist = boundary_distance_mm(pts, on_obj)
    b = np.clip(np.searchsorted(edges, dist, side="right") - 1, 0, edges.size - 2)
    fn = np.asarray(config.mask_fn_by_boundary, dtype=np.float64)[b]
    if config.instance_mask_recall_ab is not None and on_obj.any():
        recall = rng.beta(*config.instance_mask_recall_ab)
        base = float(fn[on_obj].mean())
        fn = np.clip(fn * (1.0 - recall) / base, 0.0, 1.0) if base > 0 else np.full_like(fn, 1.0 - recall)
    fp = np.clip(np.asarray(config.mask_fp_by_boundary, dtype=np.float64)[b] * config.error_scale, 0.0, 1.0)
    u = rng.random(pts.shape[0])
    return np.where(on_obj, u >= fn, u < fp)


def input_precision(prediction: Prediction, code_points_mm: NDArray[np.float64], tolerance_mm: float = 10.0) -> float:
    """Fraction of foreground points with a defined code whose code point, under the GT pose, is
    within tolerance of the observed point: the solver's first-iteration precision (paper Tab. 2)."""
    if prediction.R_gt is None or prediction.t_gt_mm is None:  # has_gt, spelled out for the type checker
        raise ValueError("input_precision: the prediction has no GT pose")
    fg = prediction.mask_prob > 0.5
    codes = hard_codes_from_probs(prediction.code_prob[fg])
    ok = ~np.isnan(code_points_mm[codes, 0])
    X = 1000.0 * prediction.xyz_m[fg][ok].astype(np.float64)
    if X.shape[0] == 0:
        return float("nan")
    hits = gt_inliers_from_codes(X, codes[ok], code_points_mm, prediction.R_gt, prediction.t_gt_mm, tolerance_mm)
    return float(hits.mean())


def calibrate_error_scale(
    points_mm: ArrayLike,
    is_object: ArrayLike,
    R_gt: ArrayLike,
    t_gt_mm: ArrayLike,
    obj: SimulationObject,
    config: SimulationConfig,
    target_precision: float = 0.661,
    seeds: tuple[int, ...] = (0, 1, 2, 3),
    iterations: int = 20,
) -> tuple[float, float]:
    """Bisect ``error_scale`` in [0, 4] so that the mean ``input_precision`` over ``seeds`` hits the
    target (precision falls monotonically with the scale, up to sampling noise).

    Returns (error_scale, achieved precision). Raises ValueError when even scale 0 is below target
    (the depth itself is too far from the model).
    """

    def precision_at(scale: float) -> float:
        cfg = replace(config, error_scale=scale)
        values = []
        for s in seeds:
            sim = simulate_prediction(points_mm, is_object, R_gt, t_gt_mm, obj, cfg, s)
            values.append(input_precision(sim.prediction, obj.code_points_mm))
        return float(np.mean(values))

    best = precision_at(0.0)
    if best < target_precision:
        raise ValueError(
            f"calibrate_error_scale: precision without code errors is {best:.3f} < target {target_precision}"
        )
    scale = bisect_decreasing(precision_at, target_precision, 0.0, 4.0, iterations)
    return scale, precision_at(scale)


def depth_to_box_points(
    depth_mm: ArrayLike, K: ArrayLike, box_xywh: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Back-project the valid depth pixels (> 0) of a box to camera-frame points (M, 3) mm.

    Pixel (u, v) is taken at its centre (u + 0.5, v + 0.5), the BOP/OpenCV convention. Returns the
    points and their pixel coordinates (M, 2) as (u, v).
    """
    depth = np.asarray(depth_mm, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    if depth.ndim != 2 or K.shape != (3, 3):
        raise ValueError(f"depth_to_box_points: depth must be (H, W) and K (3, 3); got {depth.shape}, {K.shape}")
    x, y, w, h = np.asarray(box_xywh, dtype=np.float64).reshape(4)
    H, W = depth.shape
    u0, v0 = int(np.clip(np.floor(x), 0, W)), int(np.clip(np.floor(y), 0, H))
    u1, v1 = int(np.clip(np.ceil(x + w), 0, W)), int(np.clip(np.ceil(y + h), 0, H))
    vv, uu = np.mgrid[v0:v1, u0:u1]
    z = depth[v0:v1, u0:u1]
    valid = z > 0
    uu, vv, z = uu[valid], vv[valid], z[valid]
    X = (uu + 0.5 - K[0, 2]) * z / K[0, 0]
    Y = (vv + 0.5 - K[1, 2]) * z / K[1, 1]
    return np.stack([X, Y, z], axis=1), np.stack([uu, vv], axis=1).astype(np.int64)


def points_to_object_mask(
    points_mm: ArrayLike, R_gt: ArrayLike, t_gt_mm: ArrayLike, obj: SimulationObject, tolerance_mm: float = 15.0
) -> NDArray[np.bool_]:
    """(M,) bool: points within ``tolerance_mm`` of the GT-posed model (nearest encoding vertex).

    A render-free visible mask: occluders and background are farther from the model surface.
    The default 15 mm is BOP's visibility delta.
    """
    pts = np.asarray(points_mm, dtype=np.float64)
    R = np.asarray(R_gt, dtype=np.float64).reshape(3, 3)
    t = np.asarray(t_gt_mm, dtype=np.float64).reshape(3)
    dist, _ = obj.tree.query((pts - t) @ R, distance_upper_bound=tolerance_mm)
    return np.isfinite(dist)


def model_to_box_xywh(vertices_mm: ArrayLike, R: ArrayLike, t_mm: ArrayLike, K: ArrayLike, width: int, height: int):
    """Tight box (x, y, w, h) in pixels of the projected model, clipped to the image."""
    v = np.asarray(vertices_mm, dtype=np.float64) @ np.asarray(R, dtype=np.float64).T + np.asarray(t_mm).reshape(3)
    uvw = v @ np.asarray(K, dtype=np.float64).T
    uv = uvw[:, :2] / uvw[:, 2:3]
    lo = np.clip(uv.min(axis=0), 0, [width, height])
    hi = np.clip(uv.max(axis=0), 0, [width, height])
    return np.array([lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1]])
