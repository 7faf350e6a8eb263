"""BOP visibility: distance images and visible masks exactly as bop_toolkit computes them.

The one home of ``misc.depth_im_to_dist_im_fast`` and ``visibility.estimate_visib_mask_gt`` /
``estimate_visib_mask_est`` (docs/bop_rules.md §5.2, §5.4): GT-info and the ``mask_visib`` images
(``data.gt_info``, the synthetic miniature) and VSD (``metrics.pose_error``) use the same functions, so
the visible masks they compute agree to the bit.

- Pixel rays use the *integer* pixel indices, (x - cx) / fx, not the pixel centres, as the toolkit does;
  distances are float64, and 0 depth stays 0.
- Visibility compares the depth difference in float32 (the toolkit casts both images to float32 before
  subtracting) with ``delta_mm`` rounded to float32.

Floor 1 (ARCHITECTURE.md): numpy only. The functions take whole images (H, W) or the flat pixels of
one (N,): VSD evaluates them only on the pixels where a rendered depth is non-zero.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "VISIB_MODES",
    "pixel_rays",
    "ray_dist_mm",
    "depth_to_dist_mm",
    "estimate_visib_mask_gt",
    "estimate_visib_mask_est",
]

VISIB_MODES = ("bop19", "bop18")


def _camera_matrix(name: str, K: ArrayLike) -> NDArray[np.float64]:
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"{name}: K must be (3, 3); got {K.shape}")
    return K


def pixel_rays(xs: NDArray[np.int64], ys: NDArray[np.int64],
               K: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(X / Z, Y / Z) of the integer pixels (xs, ys) for the camera K (3, 3), float64, any (broadcastable)
    shapes: ``(x - cx) / fx`` and ``(y - cy) / fy`` as bop_toolkit ``misc.Precomputer``."""
    return (xs - K[0, 2]) / np.float64(K[0, 0]), (ys - K[1, 2]) / np.float64(K[1, 1])


def ray_dist_mm(ray_x: NDArray[np.float64], ray_y: NDArray[np.float64], depth_mm: NDArray) -> NDArray[np.float64]:
    """Distance from the camera centre, float64 mm: sqrt((X/Z Z)^2 + (Y/Z Z)^2 + Z^2) for the rays of
    :func:`pixel_rays` and the depth Z of their pixels (shapes broadcast)."""
    return np.sqrt(np.multiply(ray_x, depth_mm) ** 2 + np.multiply(ray_y, depth_mm) ** 2
                   + depth_mm.astype(np.float64) ** 2)


def depth_to_dist_mm(depth_mm: ArrayLike, K: ArrayLike) -> NDArray[np.float64]:
    """Distance from the camera centre (H, W) float64 mm for a depth image (H, W) mm and K (3, 3).

    Same as bop_toolkit ``misc.depth_im_to_dist_im_fast``: pixel coordinates are the *integer* indices
    (x - cx) / fx, not the centres (docs/bop_rules.md §5.2); 0 stays 0.
    """
    depth = np.asarray(depth_mm)
    if depth.ndim != 2:
        raise ValueError(f"depth_to_dist_mm: depth_mm must be (H, W); got {depth.shape}")
    K = _camera_matrix("depth_to_dist_mm", K)
    height, width = depth.shape
    ray_x, ray_y = pixel_rays(np.arange(width)[None, :], np.arange(height)[:, None], K)
    return ray_dist_mm(ray_x, ray_y, depth)


def _check_pair(name: str, test: NDArray, model: NDArray, delta_mm: float, visib_mode: str) -> None:
    if test.shape != model.shape:
        raise ValueError(f"{name}: images must both be of one shape ((H, W) or (N,) pixels); got {test.shape} "
                         f"and {model.shape}")
    if visib_mode not in VISIB_MODES:
        raise ValueError(f"{name}: visib_mode must be one of {VISIB_MODES}; got {visib_mode!r}")
    if not delta_mm >= 0:
        raise ValueError(f"{name}: delta_mm must be >= 0; got {delta_mm}")


def _visible(test: NDArray, model: NDArray, delta_mm: float, visib_mode: str) -> NDArray[np.bool_]:
    diff = model.astype(np.float32) - test.astype(np.float32)
    if visib_mode == "bop19":
        return ((diff <= np.float32(delta_mm)) | (test == 0)) & (model > 0)
    return (diff <= np.float32(delta_mm)) & (test > 0) & (model > 0)


def estimate_visib_mask_gt(
    depth_test_mm: ArrayLike, depth_gt_mm: ArrayLike, delta_mm: float, visib_mode: str = "bop19"
) -> NDArray[np.bool_]:
    """Visible part of a rendered GT object, bop_toolkit ``visibility.estimate_visib_mask_gt``: bool, the
    shape of the images ((H, W), or (N,) pixels of one).

    bop_toolkit calls it with *distance* images (see :func:`depth_to_dist_mm`); any consistent pair of
    images in mm works. Differences are taken in float32 as bop_toolkit does.
    ``bop19``: (gt > 0) & ((gt - test <= delta) | (test == 0)) — missing test depth counts as visible.
    ``bop18``: (gt > 0) & (test > 0) & (gt - test <= delta).
    """
    d_test, d_gt = np.asarray(depth_test_mm), np.asarray(depth_gt_mm)
    _check_pair("estimate_visib_mask_gt", d_test, d_gt, delta_mm, visib_mode)
    return _visible(d_test, d_gt, delta_mm, visib_mode)


def estimate_visib_mask_est(
    depth_test_mm: ArrayLike, depth_est_mm: ArrayLike, visib_gt: ArrayLike, delta_mm: float,
    visib_mode: str = "bop19",
) -> NDArray[np.bool_]:
    """Visible part of a rendered estimate, bop_toolkit ``visibility.estimate_visib_mask_est``: the rule of
    :func:`estimate_visib_mask_gt`, OR-ed with ``visib_gt & (est > 0)`` (a pixel visible in the GT and
    covered by the estimate is visible)."""
    d_test, d_est = np.asarray(depth_test_mm), np.asarray(depth_est_mm)
    _check_pair("estimate_visib_mask_est", d_test, d_est, delta_mm, visib_mode)
    return np.logical_or(_visible(d_test, d_est, delta_mm, visib_mode), np.logical_and(visib_gt, d_est > 0))
