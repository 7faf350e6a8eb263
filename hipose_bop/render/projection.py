"""Pure camera maths for the renderer: OpenCV intrinsics to an OpenGL clip matrix, z-range from bboxes.

The clip matrix maps OpenCV camera coordinates (X right, Y down, Z forward, mm) straight to clip space
with ``w = Z``, so that window coordinates equal OpenCV pixel coordinates (u, v) and image row 0 is GL
window row 0 (no flips). OpenGL covers a pixel iff its centre (i + 0.5, j + 0.5) lies inside the
triangle, which is exactly the BOP convention (docs/bop_rules.md §5.2).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "MeshLike",
    "validate_mesh",
    "intrinsics_to_clip_matrix",
    "intrinsics_to_reversed_z_clip_matrix",
    "pose_to_model_view",
    "bbox_corners_mm",
    "corners_to_near_far_mm",
    "validate_K",
]


class MeshLike(Protocol):
    """What ``add_mesh`` reads from a mesh record (e.g. :class:`hipose_bop.data.Mesh`)."""

    @property
    def vertices_mm(self) -> ArrayLike: ...  # (V, 3) mm

    @property
    def faces(self) -> ArrayLike: ...  # (F, 3) vertex indices


def validate_mesh(obj_id: int, vertices_mm: ArrayLike, faces: ArrayLike) -> tuple[NDArray[np.float64], NDArray]:
    """(vertices (V, 3) float64 mm, faces (F, 3) integer) of a mesh to add, or a ValueError naming
    the object and the expected form (finite vertices, V >= 3, F >= 1, indices inside [0, V))."""
    v = np.asarray(vertices_mm, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 3 or not np.all(np.isfinite(v)):
        raise ValueError(f"add_object({obj_id}): vertices_mm must be finite (V>=3, 3); got {v.shape}")
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0 or not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"add_object({obj_id}): faces must be integer (F>=1, 3); got {f.shape} {f.dtype}")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise ValueError(f"add_object({obj_id}): face indices must lie in [0, {v.shape[0]})")
    return v, f


def validate_K(K: ArrayLike, name: str = "K") -> NDArray[np.float64]:
    """Check a pinhole matrix (3, 3) (finite, fx, fy > 0, last row [0, 0, 1]) and return it as float64."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ValueError(f"{name} must be a finite (3, 3) intrinsics matrix; got shape {K.shape}")
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0:
        raise ValueError(f"{name} must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0; got {K.tolist()}")
    return K


def intrinsics_to_clip_matrix(
    K: ArrayLike, width: int, height: int, near_mm: float, far_mm: float
) -> NDArray[np.float64]:
    """Clip matrix (4, 4) for OpenCV camera points in mm.

    x_ndc = 2 u / W - 1 and y_ndc = 2 v / H - 1 with (u, v) the OpenCV projection (skew kept);
    z_ndc runs from -1 at ``near_mm`` to +1 at ``far_mm`` (standard perspective depth).
    """
    K = validate_K(K)
    if not (0 < near_mm < far_mm):
        raise ValueError(f"need 0 < near_mm < far_mm; got near={near_mm}, far={far_mm}")
    fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    n, f = float(near_mm), float(far_mm)
    return np.array(
        [
            [2 * fx / width, 2 * s / width, 2 * cx / width - 1, 0.0],
            [0.0, 2 * fy / height, 2 * cy / height - 1, 0.0],
            [0.0, 0.0, (f + n) / (f - n), -2 * f * n / (f - n)],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )


def intrinsics_to_reversed_z_clip_matrix(
    K: ArrayLike, width: int, height: int, near_mm: float
) -> NDArray[np.float64]:
    """Reversed-Z clip matrix (4, 4) with an infinite far plane, for ``glClipControl(.., GL_ZERO_TO_ONE)``.

    x and y as :func:`intrinsics_to_clip_matrix`; window depth = near / Z (1 at the near plane, -> 0 at
    infinity). With a float32 z-buffer this keeps a *relative* depth resolution of ~1e-7 at every
    distance, whatever the near plane (a ground plane reaching behind the camera no longer costs
    occlusion precision between objects).
    """
    P = intrinsics_to_clip_matrix(K, width, height, near_mm, 2.0 * near_mm)
    P[2] = [0.0, 0.0, 0.0, float(near_mm)]
    return P


def pose_to_model_view(R: ArrayLike, t_mm: ArrayLike) -> NDArray[np.float64]:
    """Homogeneous model->camera matrix (4, 4) from R (3, 3) and t_mm (3,) (validated, finite)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t_mm, dtype=np.float64).reshape(-1)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"R must be a finite (3, 3) rotation; got shape {R.shape}")
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise ValueError(f"t_mm must be a finite (3,) translation in mm; got shape {np.shape(t_mm)}")
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def bbox_corners_mm(vertices_mm: ArrayLike) -> NDArray[np.float64]:
    """The 8 corners (8, 3) of the axis-aligned bounding box of vertices (V, 3), as bop_toolkit keeps them."""
    v = np.asarray(vertices_mm, dtype=np.float64)
    lo, hi = v.min(0), v.max(0)
    sel = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=bool)
    return np.where(sel, hi, lo)


def corners_to_near_far_mm(corners_cam_mm: ArrayLike) -> tuple[float, float] | None:
    """Near/far planes (mm) tightly around camera-frame bbox corners (..., 3), like bop_toolkit's renderer.

    A small relative margin keeps the extreme corners inside the clip volume despite float32 rounding;
    ``near`` is kept > 0 (geometry behind it is clipped, as it is behind the camera). Returns None when
    everything lies behind the camera.
    """
    z = np.asarray(corners_cam_mm, dtype=np.float64)[..., 2].reshape(-1)
    z_min, z_max = float(z.min()), float(z.max())
    if z_max <= 0:
        return None
    margin = 1e-4 * max(z_max - z_min, 1.0) + 1e-3
    far = z_max + margin
    near = max(z_min - margin, 1e-5 * far, 1e-3)
    return near, far
