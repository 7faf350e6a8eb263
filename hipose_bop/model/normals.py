"""Surface normals from a depth crop: a vectorised numpy port of normalSpeed's estimator.

The original (normalSpeed `normal.cpp`, called by HiPose/FFB6D as
``depth_normal(uint16 depth_mm, fx', fy', 5, 2000, 20, False)``, docs/method.md §8) loops over
pixels in C++. Here every step is the same integer arithmetic on whole arrays:

1. for pixels (y, x) in [offset, H - offset - 2] x [offset, W - offset - 2] with d0 < max_depth,
   the 8 neighbours at (dx, dy) in {-offset, 0, offset}^2 \\ {(0, 0)} contribute when
   |d_nb - d0| < diff_threshold: A00 += dx^2, A01 += dx*dy, A11 += dy^2, b0 += dx*delta,
   b1 += dy*delta (int64);
2. det = A00*A11 - A01^2, ddx = A11*b0 - A01*b1, ddy = A00*b1 - A01*b0;
3. n = (fx*ddx, fy*ddy, -det*d0), normalised; 0 where its norm is 0 or d0 >= max_depth;
4. a per-channel 3x3 median blur (cv2.medianBlur), without re-normalisation.

Deviation: none intended in the arithmetic. The only known difference is float rounding order in
the final normalisation (float64 here, the C++ uses float), i.e. below 1e-6 on unit vectors.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["depth_mm_to_normals"]


def depth_mm_to_normals(
    depth_mm: NDArray,
    fx: float,
    fy: float,
    offset: int = 5,
    max_depth_mm: int = 2000,
    diff_threshold_mm: int = 20,
    median_blur: bool = True,
) -> NDArray[np.float32]:
    """Estimate normals (H, W, 3) float32 from a depth image (H, W) in millimetres.

    ``depth_mm`` is truncated to integers like the original's ``uint16(1000 * depth_m)`` input.
    ``fx``, ``fy`` are the (crop) focal lengths in pixels. Border pixels and invalid depth give 0.
    Normals are not oriented (no flip towards the camera), as in the original.
    """
    depth = np.asarray(depth_mm)
    if depth.ndim != 2:
        raise ValueError(f"depth_mm must have shape (H, W); got {depth.shape}")
    if offset < 1:
        raise ValueError(f"offset must be >= 1; got {offset}")
    h, w = depth.shape
    if h < 2 * offset + 2 or w < 2 * offset + 2:
        raise ValueError(f"depth_mm of shape {depth.shape} is too small for offset {offset}")
    # uint16 truncation as the original's input cast; negative or NaN depth is invalid (0).
    d = np.nan_to_num(depth.astype(np.float64), nan=0.0)
    d = np.clip(np.trunc(d), 0, 65535).astype(np.int64)

    # Interior region where the C++ loop runs: y, x in [offset, H - offset - 2] inclusive.
    y0, y1 = offset, h - offset - 1
    x0, x1 = offset, w - offset - 1
    d0 = d[y0:y1, x0:x1]
    a00 = np.zeros_like(d0)
    a01 = np.zeros_like(d0)
    a11 = np.zeros_like(d0)
    b0 = np.zeros_like(d0)
    b1 = np.zeros_like(d0)
    # 8 shifted views (a loop over neighbours, not over pixels).
    for dy in (-offset, 0, offset):
        for dx in (-offset, 0, offset):
            if dx == 0 and dy == 0:
                continue
            nb = d[y0 + dy : y1 + dy, x0 + dx : x1 + dx]
            delta = nb - d0
            f = (np.abs(delta) < diff_threshold_mm).astype(np.int64)
            a00 += f * dx * dx
            a01 += f * dx * dy
            a11 += f * dy * dy
            b0 += f * dx * delta
            b1 += f * dy * delta
    det = a00 * a11 - a01 * a01
    ddx = a11 * b0 - a01 * b1
    ddy = a00 * b1 - a01 * b0
    n = np.stack([fx * ddx, fy * ddy, -(det * d0).astype(np.float64)], axis=-1)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    valid = (norm[..., 0] > 0) & (d0 < max_depth_mm)
    n = np.where(valid[..., None], n / np.where(norm > 0, norm, 1.0), 0.0)

    out = np.zeros((h, w, 3), dtype=np.float32)
    out[y0:y1, x0:x1] = n.astype(np.float32)
    if median_blur:
        # cv2.medianBlur supports float32 for ksize 3, channel by channel, like the original.
        out = np.asarray(cv2.medianBlur(out, 3), dtype=np.float32)  # cv2 keeps float32
    return out
