"""Camera models of BOP scene cameras: the pinhole ``cam_K`` and the BOP-H3 ``cam_model`` (HOT3D fisheyes).

A BOP ``scene_camera[_{stream}].json`` record gives either ``cam_K`` (a 3x3 pinhole matrix, BOP19) or
``cam_model`` (BOP24 / BOP-H3, e.g. HOT3D)::

    {"cam_model": {"image_width": 1408, "image_height": 1408,
                   "projection_model_type": "CameraModelType.FISHEYE624",
                   "projection_params": [f, cx, cy, k1, ..., k6, p1, p2, s1, ..., s4]}, ...}

Reference (the oracle the tests are checked against): the BOP toolkit builds the camera with
``bop_toolkit_lib.pose_error_htt.create_camera_model`` and projects model points for MSPD with the Hand
Tracking Toolkit's ``CameraModel.eye_to_window`` (github.com/thodan/bop_toolkit,
github.com/facebookresearch/hand_tracking_toolkit ``camera.py`` / ``camera_distortion.py``). This module is
an independent vectorised float64 implementation of the same definitions, equal to it within 1e-6 px
(1.2e-9 px measured) wherever the pixel lies within 1e6 px, and to 1e-14 relative beyond (behind-camera
points whose polynomials blow up to ~1e24 px; ``tests/fixtures/htt_projection/``):

- projection: ``PinholePlane``, ``OpenCV`` and ``Rational`` are perspective, ``(u, v) = (x, y) / z``;
  the ``OculusVisionFishEye*`` / ``CameraModelType.FISHEYE624`` models are arctan (equidistant),
  ``(u, v) = theta * (x, y) / r`` with ``r = |(x, y)|`` and ``theta = atan2(r, z)`` the angle to +Z;
- distortion of ``(u, v)`` by the model's polynomial (coefficient order as in the toolkit, see
  ``N_COEFFS`` and the ``distort_*`` functions);
- window pixels ``(fx * u' + cx, fy * v' + cy)``, OpenCV convention (pixel centres on integers).

``projection_params`` is ``fx, fy, cx, cy`` then the coefficients, except for the toolkit's "Aria data
hack": ``CameraModelType.FISHEYE624`` with 15 numbers is ``f, cx, cy`` then 12 coefficients (fx = fy = f).

Nothing is masked, as in the toolkit: a pinhole point behind the camera (z < 0) projects through the
centre to the mirrored pixel and z = 0 gives inf/nan; a fisheye point keeps going past 90 degrees up to
theta = 180 degrees (the polynomials are then far outside their fitted range and the pixels can be
huge), and a point exactly on the optical axis, in front of or straight behind the camera, lands on
``(cx, cy)``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "CameraModelError",
    "CameraModel",
    "camera_model_from_bop",
    "MODEL_KINDS",
    "N_COEFFS",
    "perspective_project",
    "arctan_project",
    "distort_opencv",
    "distort_rational",
    "distort_fisheye44",
    "distort_fisheye62",
    "distort_fisheye624",
]


class CameraModelError(ValueError):
    """A scene camera record (or a camera's parameters) that does not describe a supported camera."""


# ``projection_model_type`` names the toolkit accepts (hand_tracking_toolkit ``camera.model_by_name``)
# -> our kind. ``cam_K`` records are "pinhole".
MODEL_KINDS: dict[str, str] = {
    "PinholePlane": "pinhole",
    "OpenCV": "opencv",
    "Rational": "rational",
    "OculusVisionFishEye": "fisheye44",
    "OculusVisionFishEye62": "fisheye62",
    "OculusVisionFishEye624": "fisheye624",
    "CameraModelType.FISHEYE624": "fisheye624",
}
# Distortion coefficients per kind, in the order of ``projection_params`` after fx, fy, cx, cy.
N_COEFFS: dict[str, int] = {"pinhole": 0, "opencv": 5, "rational": 8, "fisheye44": 8, "fisheye62": 8, "fisheye624": 12}
_COEFF_NAMES: dict[str, str] = {
    "pinhole": "no coefficients",
    "opencv": "k1, k2, k3, p1, p2",
    "rational": "k1, k2, k3, p1, p2, k4, k5, k6",
    "fisheye44": "k1, k2, k3, k4, p1, p2, p3, p4",
    "fisheye62": "k1, k2, k3, k4, p1, p2, k5, k6",
    "fisheye624": "k1, ..., k6, p1, p2, s1, ..., s4",
}
_ARIA_HACK_MODEL = "CameraModelType.FISHEYE624"
# Below this |(x, y)| the arctan scale theta / r is taken as theta / _R_EPS (the toolkit's 2**-128): a
# point on the optical axis goes to (0, 0), also straight behind the camera (theta = pi, x = y = 0).
_R_EPS = 2.0**-128
_MAX_REPR = 80


# ---------------------------------------------------------------------------------------------------
# Projections: eye-space points (..., 3) -> undistorted (u, v) (..., 2)
# ---------------------------------------------------------------------------------------------------


def perspective_project(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Perspective projection ``(x / z, y / z)`` of eye points ``v`` (..., 3) -> (..., 2).

    Points behind the camera are not masked (they mirror through the centre); z = 0 gives inf or nan
    (silently, as the toolkit's result).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        return v[..., :2] / v[..., 2:3]


def arctan_project(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Arctan (equidistant fisheye) projection of eye points ``v`` (..., 3) -> (..., 2).

    ``(u, v) = theta * (x, y) / r`` with ``r = |(x, y)|`` and ``theta = atan2(r, z)`` in [0, pi]: ``|(u, v)|``
    is the angle (radians) between the ray and +Z, defined for every direction (theta > pi/2 behind the
    camera). On the axis (r below 2**-128) the result is (0, 0), whichever side of the camera.
    """
    x = v[..., 0]
    y = v[..., 1]
    r = np.hypot(x, y)
    scale = np.arctan2(r, v[..., 2]) / np.maximum(r, _R_EPS)
    return np.stack((x * scale, y * scale), axis=-1)


# ---------------------------------------------------------------------------------------------------
# Distortions: undistorted (u, v) (..., 2) -> distorted (..., 2); coefficients in the toolkit's order
# ---------------------------------------------------------------------------------------------------


def _radial(r2: NDArray[np.float64], ks: tuple[float, ...]) -> NDArray[np.float64]:
    """``1 + k1 r^2 + k2 r^4 + ...`` for ``ks = (k1, k2, ...)``, from the squared radius ``r2``."""
    total = np.ones_like(r2)
    power = np.ones_like(r2)
    for k in ks:
        power = power * r2
        total = total + k * power
    return total


def distort_opencv(p: NDArray[np.float64], coeffs: tuple[float, ...]) -> NDArray[np.float64]:
    """Brown-Conrady distortion of ``p`` (..., 2), ``coeffs = (k1, k2, k3, p1, p2)`` (the toolkit's order).

    ``x' = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)``,
    ``y' = y (1 + ...) + 2 p2 x y + p1 (r^2 + 2 y^2)``, with ``r^2 = x^2 + y^2``.
    """
    k1, k2, k3, p1, p2 = coeffs
    x, y = p[..., 0], p[..., 1]
    r2 = x * x + y * y
    radial = _radial(r2, (k1, k2, k3))
    return _tangential_opencv(x * radial, y * radial, x, y, r2, p1, p2)


def distort_rational(p: NDArray[np.float64], coeffs: tuple[float, ...]) -> NDArray[np.float64]:
    """OpenCV rational distortion of ``p`` (..., 2), ``coeffs = (k1, k2, k3, p1, p2, k4, k5, k6)``.

    As :func:`distort_opencv` with the radial factor ``(1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4
    + k6 r^6)``.
    """
    k1, k2, k3, p1, p2, k4, k5, k6 = coeffs
    x, y = p[..., 0], p[..., 1]
    r2 = x * x + y * y
    radial = _radial(r2, (k1, k2, k3)) / _radial(r2, (k4, k5, k6))
    return _tangential_opencv(x * radial, y * radial, x, y, r2, p1, p2)


def _tangential_opencv(
    xr: NDArray[np.float64], yr: NDArray[np.float64], x: NDArray[np.float64], y: NDArray[np.float64],
    r2: NDArray[np.float64], p1: float, p2: float,
) -> NDArray[np.float64]:
    """Radially scaled ``(xr, yr)`` plus the tangential terms of the undistorted ``(x, y)``."""
    xy2 = 2.0 * x * y
    out_x = xr + p1 * xy2 + p2 * (r2 + 2.0 * x * x)
    out_y = yr + p2 * xy2 + p1 * (r2 + 2.0 * y * y)
    return np.stack((out_x, out_y), axis=-1)


def distort_fisheye44(p: NDArray[np.float64], coeffs: tuple[float, ...]) -> NDArray[np.float64]:
    """OculusVisionFishEye distortion of ``p`` (..., 2), ``coeffs = (k1, k2, k3, k4, p1, p2, p3, p4)``.

    ``q = p (1 + k1 r^2 + ... + k4 r^8)`` (``r = |p|``), then with ``s^2 = |q|^2`` and
    ``m = 1 + p3 s^2 + p4 s^4``: ``qx += m (2 p1 qx qy + p2 (s^2 + 2 qx^2))``,
    ``qy += m (2 p2 qx qy + p1 (s^2 + 2 qy^2))``.
    """
    k1, k2, k3, k4, p1, p2, p3, p4 = coeffs
    r2 = p[..., 0] * p[..., 0] + p[..., 1] * p[..., 1]
    radial = _radial(r2, (k1, k2, k3, k4))
    qx, qy = p[..., 0] * radial, p[..., 1] * radial
    s2 = qx * qx + qy * qy
    m = 1.0 + p3 * s2 + p4 * (s2 * s2)
    xy2 = 2.0 * qx * qy
    out_x = qx + (p1 * xy2 + p2 * (s2 + 2.0 * qx * qx)) * m
    out_y = qy + (p2 * xy2 + p1 * (s2 + 2.0 * qy * qy)) * m
    return np.stack((out_x, out_y), axis=-1)


def _fisheye6_radial(p: NDArray[np.float64], ks: tuple[float, ...]) -> tuple[NDArray[np.float64], ...]:
    """``p (1 + k1 r^2 + ... + k6 r^12)`` with ``r^2 = |p|^2`` capped at pi^2 (as the toolkit; |p| <= pi)."""
    r2 = np.minimum(p[..., 0] * p[..., 0] + p[..., 1] * p[..., 1], math.pi**2)
    radial = _radial(r2, ks)
    return p[..., 0] * radial, p[..., 1] * radial


def _tangential_fisheye(
    qx: NDArray[np.float64], qy: NDArray[np.float64], p1: float, p2: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Tangential terms of the Oculus 62/624 models on the radially distorted ``(qx, qy)``.

    Note the order: ``qx += 2 p2 qx qy + p1 (s^2 + 2 qx^2)``, ``qy += 2 p1 qx qy + p2 (s^2 + 2 qy^2)``
    (p1 and p2 swap roles against OpenCV). Returns the new ``qx``, ``qy`` and ``s^2 = |q|^2`` (before).
    """
    s2 = qx * qx + qy * qy
    xy2 = 2.0 * qx * qy
    out_x = qx + p2 * xy2 + p1 * (s2 + 2.0 * qx * qx)
    out_y = qy + p1 * xy2 + p2 * (s2 + 2.0 * qy * qy)
    return out_x, out_y, s2


def distort_fisheye62(p: NDArray[np.float64], coeffs: tuple[float, ...]) -> NDArray[np.float64]:
    """OculusVisionFishEye62 distortion of ``p`` (..., 2), ``coeffs = (k1, k2, k3, k4, p1, p2, k5, k6)``.

    Radial ``q = p (1 + k1 r^2 + ... + k6 r^12)``, then the tangential terms of :func:`_tangential_fisheye`.
    """
    k1, k2, k3, k4, p1, p2, k5, k6 = coeffs
    qx, qy = _fisheye6_radial(p, (k1, k2, k3, k4, k5, k6))
    out_x, out_y, _ = _tangential_fisheye(qx, qy, p1, p2)
    return np.stack((out_x, out_y), axis=-1)


def distort_fisheye624(p: NDArray[np.float64], coeffs: tuple[float, ...]) -> NDArray[np.float64]:
    """FISHEYE624 distortion of ``p`` (..., 2), ``coeffs = (k1, ..., k6, p1, p2, s1, s2, s3, s4)``.

    As :func:`distort_fisheye62` (radial k1..k6, tangential p1, p2), then thin prism on ``s^2``, the squared
    radius after the radial step: ``qx += s1 s^2 + s2 s^4``, ``qy += s3 s^2 + s4 s^4``.
    """
    k1, k2, k3, k4, k5, k6, p1, p2, s1, s2, s3, s4 = coeffs
    qx, qy = _fisheye6_radial(p, (k1, k2, k3, k4, k5, k6))
    out_x, out_y, rho2 = _tangential_fisheye(qx, qy, p1, p2)
    rho4 = rho2 * rho2
    return np.stack((out_x + (s1 * rho2 + s2 * rho4), out_y + (s3 * rho2 + s4 * rho4)), axis=-1)


_DISTORT = {
    "opencv": distort_opencv,
    "rational": distort_rational,
    "fisheye44": distort_fisheye44,
    "fisheye62": distort_fisheye62,
    "fisheye624": distort_fisheye624,
}


# ---------------------------------------------------------------------------------------------------
# The camera
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraModel:
    """One camera's intrinsics: ``kind`` (a value of ``MODEL_KINDS``), focal lengths and centre in pixels,
    distortion ``coeffs`` (``N_COEFFS[kind]`` of them, the toolkit's order), the image size (None for a
    ``cam_K`` record, which has none) and ``name``, the file's ``projection_model_type`` ("PinholePlane"
    for ``cam_K``).
    """

    kind: str
    fx: float
    fy: float
    cx: float
    cy: float
    coeffs: tuple[float, ...] = ()
    width: int | None = None
    height: int | None = None
    name: str = "PinholePlane"

    def __post_init__(self) -> None:
        if self.kind not in N_COEFFS:
            raise CameraModelError(f"camera kind must be one of {sorted(N_COEFFS)}; got {_short(self.kind)}")
        if len(self.coeffs) != N_COEFFS[self.kind]:
            raise CameraModelError(
                f"a {self.kind} camera needs {N_COEFFS[self.kind]} coefficients ({_COEFF_NAMES[self.kind]}); "
                f"got {len(self.coeffs)}"
            )
        values = (self.fx, self.fy, self.cx, self.cy, *self.coeffs)
        if not all(_is_number(v) and math.isfinite(v) for v in values):
            raise CameraModelError(f"camera parameters must be finite numbers; got {_short(values)}")
        if not (self.fx > 0 and self.fy > 0):
            raise CameraModelError(f"camera focal lengths must be positive; got fx={self.fx}, fy={self.fy}")
        for side in (self.width, self.height):
            if side is not None and not (_is_int(side) and side > 0):
                raise CameraModelError(f"camera image size must be positive integers; got {self.width}x{self.height}")
        # Plain floats, so that equality, hashing and repr do not depend on the caller's number types.
        object.__setattr__(self, "fx", float(self.fx))
        object.__setattr__(self, "fy", float(self.fy))
        object.__setattr__(self, "cx", float(self.cx))
        object.__setattr__(self, "cy", float(self.cy))
        object.__setattr__(self, "coeffs", tuple(float(c) for c in self.coeffs))

    @property
    def is_pinhole(self) -> bool:
        """True for an undistorted perspective camera (``cam_K`` or ``PinholePlane``): :attr:`K` applies."""
        return self.kind == "pinhole"

    @property
    def is_fisheye(self) -> bool:
        """True for the arctan-projection (Oculus / FISHEYE624) models."""
        return self.kind.startswith("fisheye")

    @property
    def K(self) -> NDArray[np.float64] | None:
        """The (3, 3) pinhole matrix for a pinhole camera (a new array each call); None otherwise."""
        if not self.is_pinhole:
            return None
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points_mm: ArrayLike) -> NDArray[np.float64]:
        """Pixel coordinates (..., 2) of camera-frame points ``points_mm`` (..., 3), float64.

        Equal to the toolkit's ``eye_to_window`` (see the module docstring for points behind the camera).
        The unit of the points does not matter (only their directions do).
        """
        v = np.asarray(points_mm, dtype=np.float64)
        if v.ndim < 1 or v.shape[-1] != 3:
            raise CameraModelError(f"points_mm must have shape (..., 3); got {v.shape}")
        p = arctan_project(v) if self.is_fisheye else perspective_project(v)
        q = p if self.kind == "pinhole" else _DISTORT[self.kind](p, self.coeffs)
        out = np.empty(q.shape, dtype=np.float64)
        out[..., 0] = q[..., 0] * self.fx + self.cx
        out[..., 1] = q[..., 1] * self.fy + self.cy
        return out


# ---------------------------------------------------------------------------------------------------
# Reading a scene_camera record
# ---------------------------------------------------------------------------------------------------


def _short(value: Any) -> str:
    """``repr(value)`` on one line, cut to about 80 characters."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    text = " ".join(repr(value).split())
    return text if len(text) <= _MAX_REPR else text[: _MAX_REPR - 3] + "..."


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


def _numbers(value: Any) -> NDArray[np.float64] | None:
    """``value`` as a float64 array if it is a (nested) list/tuple/array of finite real numbers, else None."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            return None
        array = value.astype(np.float64)
    elif isinstance(value, (list, tuple)):
        stack: list[Any] = [value]
        while stack:
            item = stack.pop()
            if isinstance(item, (list, tuple, np.ndarray)):
                stack.extend(item)
            elif not _is_number(item):
                return None
        try:
            array = np.asarray(value, dtype=np.float64)
        except ValueError:  # ragged
            return None
    else:
        return None
    return array if bool(np.isfinite(array).all()) else None


def _params_form(model: str, kind: str) -> str:
    n = N_COEFFS[kind]
    form = f"{4 + n} numbers (fx, fy, cx, cy, then {_COEFF_NAMES[kind]})"
    if model == _ARIA_HACK_MODEL:
        form = f"15 numbers (f, cx, cy, then {_COEFF_NAMES[kind]}) or {form}"
    return f"a list of {form} for projection_model_type {model!r}"


def _from_cam_k(value: Any, where: str) -> CameraModel:
    key = "key 'cam_K' must be 9 numbers (a row-major 3x3 pinhole matrix)"
    array = _numbers(value)
    if array is None or array.shape not in ((9,), (3, 3)):
        raise CameraModelError(f"{where}: {key}; got {_short(value)}")
    K = array.reshape(3, 3)
    if K[0, 1] != 0.0 or K[1, 0] != 0.0 or K[2, 0] != 0.0 or K[2, 1] != 0.0 or K[2, 2] != 1.0:
        raise CameraModelError(
            f"{where}: {key} of the form [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no skew); got {_short(value)}"
        )
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise CameraModelError(f"{where}: {key} with positive focal lengths fx, fy; got {_short(value)}")
    return CameraModel("pinhole", K[0, 0], K[1, 1], K[0, 2], K[1, 2])


def _from_cam_model(calib: Any, where: str) -> CameraModel:
    if not isinstance(calib, Mapping):
        raise CameraModelError(
            f"{where}: key 'cam_model' must be an object with image_width, image_height, projection_model_type "
            f"and projection_params; got {_short(calib)}"
        )
    for name in ("projection_model_type", "image_width", "image_height", "projection_params"):
        if name not in calib:
            keys = _short(sorted(map(str, calib)))
            raise CameraModelError(f"{where}: key 'cam_model/{name}' is missing; got keys {keys}")
    model = calib["projection_model_type"]
    if not isinstance(model, str) or model not in MODEL_KINDS:
        raise CameraModelError(
            f"{where}: key 'cam_model/projection_model_type' must be one of {sorted(MODEL_KINDS)}; got {_short(model)}"
        )
    kind = MODEL_KINDS[model]
    width, height = calib["image_width"], calib["image_height"]
    for name, side in (("image_width", width), ("image_height", height)):
        if not (_is_int(side) and side > 0):
            raise CameraModelError(f"{where}: key 'cam_model/{name}' must be a positive integer; got {_short(side)}")
    raw = calib["projection_params"]
    params = _numbers(raw)
    n = N_COEFFS[kind]
    counts = (3 + n, 4 + n) if model == _ARIA_HACK_MODEL else (4 + n,)
    if params is None or params.ndim != 1 or params.size not in counts:
        got = _short(raw) if params is None or params.ndim != 1 else f"{params.size} numbers {_short(raw)}"
        raise CameraModelError(
            f"{where}: key 'cam_model/projection_params' must be {_params_form(model, kind)}; got {got}"
        )
    values = [float(x) for x in params]
    if params.size == 3 + n:  # the toolkit's "Aria data hack": one focal length
        fx = fy = values[0]
        cx, cy = values[1], values[2]
        coeffs = tuple(values[3:])
    else:
        fx, fy, cx, cy = values[:4]
        coeffs = tuple(values[4:])
    if not (fx > 0 and fy > 0):
        raise CameraModelError(
            f"{where}: key 'cam_model/projection_params' must have positive focal lengths; got {_short(raw)}"
        )
    return CameraModel(kind, fx, fy, cx, cy, coeffs, int(width), int(height), model)


def camera_model_from_bop(record: Mapping[str, Any], where: str) -> CameraModel:
    """The camera of one ``scene_camera`` record: ``cam_K`` (pinhole) or ``cam_model`` (BOP-H3), not both.

    ``record`` is one image's entry as read from JSON (lists) or with numpy arrays (as the BOP toolkit's
    ``inout.load_scene_camera`` leaves it); other keys (``cam_R_w2c``, ``depth_scale``, ...) are ignored.
    ``where`` starts every error message (e.g. ``"test/000001/scene_camera_rgb.json: image 12"``).

    Raises :class:`CameraModelError` naming the key and the expected form.
    """
    if not isinstance(record, Mapping):
        raise CameraModelError(f"{where}: a scene camera record must be an object; got {_short(record)}")
    has_k, has_model = "cam_K" in record, "cam_model" in record
    if has_k and has_model:
        raise CameraModelError(f"{where}: keys 'cam_K' and 'cam_model' must not both be present (give one)")
    if has_k:
        return _from_cam_k(record["cam_K"], where)
    if has_model:
        return _from_cam_model(record["cam_model"], where)
    keys = _short(sorted(map(str, record)))
    raise CameraModelError(f"{where}: key 'cam_K' or 'cam_model' is missing; got keys {keys}")
