"""Depth-only CPU rasteriser for one object at a time, exact under the BOP conventions (layer 2).

Why hand-written: VSD (and GT-info, CUS) render one object alone, depth only, twice per estimate. Through
Mesa llvmpipe every draw costs 10-40 ms for a 30k-vertex model, almost all of it per-triangle setup
(even a 16x16 viewport costs ~3 ms). Here a 30k-vertex model covering ~6k pixels costs ~1.8 ms (LM-O can
and 30k prism, one core; benchmarks/bench_render.py), against 12-15 ms through llvmpipe: one
vectorised NumPy transform/projection of the vertices, then one Numba loop over the faces that rejects
sub-pixel triangles by their bounding box and tests the few remaining pixel centres exactly (float64).

Conventions (identical to :class:`hipose_bop.render.Renderer`, docs/bop_rules.md §5.2):

- OpenCV camera, model -> camera pose ``x_c = R x_m + t_mm``, K (3, 3) with optional skew, points in mm.
- Pixel (i = column, j = row) is covered iff the OpenCV point (u, v) = (i + 0.5, j + 0.5) lies inside a
  projected triangle; its depth is the camera Z of the triangle's plane along that pixel's ray
  (perspective-correct: 1/Z is interpolated linearly in the image, which is exact for a plane; computed
  in float64, stored float32); the nearest surface wins (strict ``<``, so the first face drawn keeps a
  tie, as in the GL renderer's ``GL_GREATER`` reversed-Z test). Background is 0. No culling.
- Tie rule for pixel centres exactly on an edge: the top-left rule in image coordinates (v down), the
  rule Mesa llvmpipe applies in the GL renderer's framebuffer (measured): a centre on an edge is covered
  iff the triangle's interior lies below that edge (a "top" edge) or, for a vertical edge, to its right
  (a "left" edge). The edge function of edge (q, r) at p is the cross product (q - p) x (r - p), which is
  exactly antisymmetric in floating point, so the two triangles sharing an edge get exactly opposite
  values: a pixel centre on a shared edge is covered once, never twice, never by none (for meshes whose
  shared edges share vertices or bitwise-equal vertex copies). Zero-area (edge-on) projected triangles
  cover nothing, as in GL.
- No clipping: every vertex must lie in front of the near limit, ``Z > max(NEAR_MM, 1e-5 * far)``, with
  ``far`` the GL renderer's far plane (bbox corners). Where that holds the GL renderer clips nothing
  either, so both give the same image; an object wholly at or behind the camera plane gives an empty
  image (as in GL); anything in between makes :meth:`CpuDepthRenderer.render_depth` raise
  :class:`NearPlaneError`, or hand over to the ``fallback`` renderer (e.g. the GL
  :class:`~hipose_bop.render.Renderer`, which clips); :meth:`CpuDepthRenderer.can_rasterize` tells
  beforehand.
- Where it differs from the GL renderer: GL snaps vertices to a 1/256-pixel grid and interpolates in
  float32, so pixel centres within ~1/256 px of an edge may flip, and GL's depth at grazing faces is off
  by up to ~0.1 mm (measured on the LM-O can); this rasteriser matches float64 ray casting (<1e-6 mm).

Importing this module is cheap: Numba is imported and the kernel compiled (or loaded from its on-disk
cache) on the first render only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hipose_bop._numba_cache import njit  # numba.njit, with a user cache when the package is read-only
from hipose_bop.render.projection import (
    MeshLike,
    bbox_corners_mm,
    corners_to_near_far_mm,
    pose_to_model_view,
    validate_K,
    validate_mesh,
)

__all__ = ["CpuDepthRenderer", "NearPlaneError", "NEAR_MM"]

NEAR_MM = 1.0  # vertices must have camera Z above this (mm); BOP objects are never this close


class NearPlaneError(ValueError):
    """The object reaches the camera plane (some vertex has Z <= the near limit): it cannot be projected
    without clipping, which this rasteriser does not do. Render it with the GL renderer instead."""


class _DepthRenderer(Protocol):
    def render_depth(self, obj_id: int, R: Any, t_mm: Any, K: Any,
                     im_size: tuple[int, int] | None = None) -> NDArray[np.float32]: ...


@dataclass(frozen=True)
class _CpuObject:
    xyz: NDArray[np.float64]  # (3, V) model vertices in mm (only those used by faces), rows contiguous
    faces: NDArray[np.int32]  # (F, 3) indices into xyz's columns
    corners_mm: NDArray[np.float64]  # (8, 3) model bbox corners


# ---------------------------------------------------------------------------------------------- kernel
def _rasterize_py(u: NDArray[np.float64], v: NDArray[np.float64], iz: NDArray[np.float64], faces: NDArray[np.int32],
                  x0: int, y0: int, w: int, h: int) -> NDArray[np.float32]:
    """Z-buffer rasterisation of ``faces`` (F, 3) over vertices at pixel coordinates ``u``, ``v`` (V,) with
    inverse camera depth ``iz`` (V,) = 1/Z (1/mm), restricted to the window of pixels [x0, x0 + w) x
    [y0, y0 + h); returns its depth (h, w) float32 in mm, 0 = background. Plain Python (slow, but it is the
    reference); :func:`_kernel` compiles it with Numba.

    The pixel loop is branch-free (a tested pixel always computes its depth and stores a ``min``): the
    faces of a fine mesh cover ~1 pixel each, so mispredicted branches, not arithmetic, set the cost.
    """
    zbuf = np.full((h, w), np.inf)
    lo_i, hi_i = float(x0), float(x0 + w - 1)
    lo_j, hi_j = float(y0), float(y0 + h - 1)
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        ua, va, ub, vb, uc, vc = u[a], v[a], u[b], v[b], u[c], v[c]
        # Pixel centres i + 0.5 in [min u, max u]: i in [ceil(min u - 0.5), floor(max u - 0.5)], clipped to the
        # window (floats until clipped: no int overflow). Conservative under rounding; the edge tests decide.
        fi0 = max(np.ceil(min(ua, ub, uc) - 0.5), lo_i)
        fi1 = min(np.floor(max(ua, ub, uc) - 0.5), hi_i)
        fj0 = max(np.ceil(min(va, vb, vc) - 0.5), lo_j)
        fj1 = min(np.floor(max(va, vb, vc) - 0.5), hi_j)
        area = (ub - ua) * (vc - va) - (vb - va) * (uc - ua)
        if (fi0 > fi1) | (fj0 > fj1) | (area == 0.0):
            continue  # no pixel centre in the box, or edge-on (zero area covers nothing, as in GL)
        iza, izb, izc = iz[a], iz[b], iz[c]
        if area < 0.0:  # make the orientation positive (swapping b, c negates every edge value exactly)
            ub, vb, uc, vc, izb, izc = uc, vc, ub, vb, izc, izb
        # Edge k is opposite vertex k: bc, ca, ab. Its value at p is the cross product (q - p) x (r - p) of its
        # endpoints q, r relative to p: swapping q and r negates it exactly (IEEE products commute), so the two
        # faces sharing an edge see exactly opposite values. Inside iff all three are > 0; a centre exactly
        # on an edge (value 0) is covered iff the edge is top-left: interior normal (-dy, dx) pointing down
        # (+v), or right (+u) for a vertical edge. (Bitwise &, | keep the pixel loop branch-free.)
        dx0, dy0 = uc - ub, vc - vb
        dx1, dy1 = ua - uc, va - vc
        dx2, dy2 = ub - ua, vb - va
        t0 = (dx0 > 0.0) | ((dx0 == 0.0) & (dy0 < 0.0))
        t1 = (dx1 > 0.0) | ((dx1 == 0.0) & (dy1 < 0.0))
        t2 = (dx2 > 0.0) | ((dx2 == 0.0) & (dy2 < 0.0))
        i0, i1 = int(fi0), int(fi1) + 1
        for j in range(int(fj0), int(fj1) + 1):
            py = j + 0.5
            dya, dyb, dyc = va - py, vb - py, vc - py
            row = j - y0
            for i in range(i0, i1):
                px = i + 0.5
                dxa, dxb, dxc = ua - px, ub - px, uc - px
                e0 = dxb * dyc - dyb * dxc
                e1 = dxc * dya - dyc * dxa
                e2 = dxa * dyb - dya * dxb
                inside = (((e0 > 0.0) | ((e0 == 0.0) & t0)) & ((e1 > 0.0) | ((e1 == 0.0) & t1))
                          & ((e2 > 0.0) | ((e2 == 0.0) & t2)))
                # Barycentrics are e_k / sum(e); 1/Z is affine in (u, v) on a plane, so this Z is exact.
                z = (e0 + e1 + e2) / (e0 * iza + e1 * izb + e2 * izc)
                col = i - x0
                zbuf[row, col] = min(z if inside else np.inf, zbuf[row, col])
    out = np.zeros((h, w), np.float32)
    for j in range(h):
        for i in range(w):
            if zbuf[j, i] < np.inf:
                out[j, i] = zbuf[j, i]
    return out


_KERNEL: Callable[..., NDArray[np.float32]] | None = None


def _kernel() -> Callable[..., NDArray[np.float32]]:
    """The compiled rasteriser: Numba is imported and the kernel compiled, or loaded from Numba's on-disk
    cache, on the first call. No fastmath (the tie rule relies on IEEE arithmetic), serial, GIL released
    (threads can render concurrently); NumPy's error model: a tested pixel outside the face may divide by
    zero (on the plane's horizon), which must give inf/nan, then be discarded, not raise."""
    global _KERNEL
    if _KERNEL is None:
        _KERNEL = njit(cache=True, nogil=True, error_model="numpy")(_rasterize_py)
    return _KERNEL


# ---------------------------------------------------------------------------------------------- renderer
class CpuDepthRenderer:
    """Depth-only renderer of one mesh (mm) at a pose (R, t_mm) with OpenCV intrinsics K, on the CPU.

    Same ``render_depth`` signature and output as :meth:`hipose_bop.render.Renderer.render_depth`, so it
    serves wherever a ``DepthRenderer`` is expected (VSD, CUS, GT-info). ``CpuDepthRenderer(width,
    height)`` fixes the default image size; ``im_size=(W, H)`` overrides it per call. ``fallback``
    (optional, anything with ``render_depth``, holding the same object ids) renders the poses this
    rasteriser refuses (an object reaching the camera plane); without it those raise
    :class:`NearPlaneError`. Each render runs on one core; threads may render concurrently (no shared
    buffers; the kernel releases the GIL). ``subpixel_bits`` (optional): snap the projected vertices to
    1/2^bits px before rasterising, as GL rasterisers do (8 bits: Mesa llvmpipe and D3D-class GPUs), so
    that silhouettes equal GL's also for pixel centres within 1/512 px of an edge (the BOP toolkit's
    vispy renderer); None (default) keeps the exact geometry of the reference ray caster.
    """

    def __init__(self, width: int, height: int, fallback: _DepthRenderer | None = None,
                 subpixel_bits: int | None = None) -> None:
        if int(width) != width or int(height) != height or width <= 0 or height <= 0:
            raise ValueError(f"CpuDepthRenderer: width and height must be positive integers; got {width}x{height}")
        if fallback is not None and not callable(getattr(fallback, "render_depth", None)):
            raise ValueError("CpuDepthRenderer: fallback must have a render_depth(obj_id, R, t_mm, K, im_size) method")
        if subpixel_bits is not None and not (isinstance(subpixel_bits, int) and 0 <= subpixel_bits <= 16):
            raise ValueError(f"CpuDepthRenderer: subpixel_bits must be None or an int in 0..16; got {subpixel_bits!r}")
        self.width, self.height = int(width), int(height)
        self.fallback = fallback
        self.subpixel_bits = subpixel_bits
        self._objects: dict[int, _CpuObject] = {}

    # ------------------------------------------------------------------ meshes
    @property
    def object_ids(self) -> list[int]:
        return sorted(self._objects)

    def has_object(self, obj_id: int) -> bool:
        return int(obj_id) in self._objects

    def add_object(self, obj_id: int, vertices_mm: ArrayLike, faces: ArrayLike) -> None:
        """Keep a triangle mesh: vertices_mm (V, 3) finite, in mm; faces (F, 3) integer indices into them.
        Replaces an object with the same id. Vertices no face uses are dropped (they are never drawn)."""
        obj_id = int(obj_id)
        v, f = validate_mesh(obj_id, vertices_mm, faces)
        used, remapped = np.unique(f, return_inverse=True)
        self._objects[obj_id] = _CpuObject(
            xyz=np.ascontiguousarray(v[used].T),
            faces=np.ascontiguousarray(remapped.reshape(f.shape), dtype=np.int32),
            corners_mm=bbox_corners_mm(v),
        )

    def add_mesh(self, obj_id: int, mesh: MeshLike) -> None:
        """Keep a record with ``vertices_mm`` and ``faces`` attributes (e.g. :class:`hipose_bop.data.Mesh`)."""
        self.add_object(obj_id, mesh.vertices_mm, mesh.faces)

    def remove_object(self, obj_id: int) -> None:
        if int(obj_id) not in self._objects:
            raise KeyError(f"CpuDepthRenderer: object {obj_id} was never added")
        del self._objects[int(obj_id)]

    def bbox_corners_mm(self, obj_id: int) -> NDArray[np.float64]:
        """The 8 model-frame corners (8, 3) in mm of an added object's axis-aligned bounding box."""
        return self._object(obj_id).corners_mm.copy()

    def _object(self, obj_id: int) -> _CpuObject:
        if int(obj_id) not in self._objects:
            raise KeyError(f"CpuDepthRenderer: object {obj_id} was not added (have {self.object_ids})")
        return self._objects[int(obj_id)]

    # ------------------------------------------------------------------ projection
    def _size(self, im_size: tuple[int, int] | None) -> tuple[int, int]:
        if im_size is None:
            return self.width, self.height
        if len(im_size) != 2 or int(im_size[0]) != im_size[0] or int(im_size[1]) != im_size[1]:
            raise ValueError(f"render_depth: im_size must be two integers (W, H); got {im_size}")
        width, height = int(im_size[0]), int(im_size[1])
        if width <= 0 or height <= 0:
            raise ValueError(f"render_depth: im_size must be positive (W, H); got {im_size}")
        return width, height

    @staticmethod
    def _camera_xyz(obj: _CpuObject, T: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """Camera-frame coordinates (3 arrays (V,)) of the object's vertices; element-wise, so equal model
        vertices (a mesh's duplicated seams) get bitwise equal coordinates and shared edges stay shared."""
        X, Y, Z = obj.xyz
        return tuple(T[k, 0] * X + T[k, 1] * Y + T[k, 2] * Z + T[k, 3] for k in range(3))

    @staticmethod
    def _projectable(obj: _CpuObject, T: NDArray[np.float64], z: NDArray[np.float64]) -> bool | None:
        """True: every vertex is in front of the near limit; None: every vertex is at or behind the camera
        plane (nothing to draw: an empty image, as the GL renderer gives); False: it reaches the camera plane."""
        if float(z.max()) <= 0.0:
            return None
        far = corners_to_near_far_mm(obj.corners_mm @ T[:3, :3].T + T[:3, 3])
        return far is not None and float(z.min()) > max(NEAR_MM, 1e-5 * far[1])

    def can_rasterize(self, obj_id: int, R: ArrayLike, t_mm: ArrayLike) -> bool:
        """True iff :meth:`render_depth` renders this pose itself (neither raises :class:`NearPlaneError` nor
        uses ``fallback``): every vertex lies in front of the near limit (camera Z > NEAR_MM, and > 1e-5 x
        the GL renderer's far plane), or every vertex lies at or behind the camera plane (an empty image)."""
        obj = self._object(obj_id)
        T = pose_to_model_view(R, t_mm)
        return self._projectable(obj, T, self._camera_xyz(obj, T)[2]) is not False

    def _rasterize(self, obj_id: int, R: ArrayLike, t_mm: ArrayLike, K: ArrayLike,
                   im_size: tuple[int, int] | None) -> tuple[NDArray[np.float32], tuple[int, int]] | None:
        """(depth crop (h, w), (x0, y0)) over the projected vertex bbox clipped to the image (empty when the
        object misses the image or lies wholly behind the camera); None when the near limit forbids it."""
        obj = self._object(obj_id)
        K = validate_K(K)
        T = pose_to_model_view(R, t_mm)
        width, height = self._size(im_size)
        x, y, z = self._camera_xyz(obj, T)
        projectable = self._projectable(obj, T, z)
        if projectable is None:
            return np.zeros((0, 0), np.float32), (0, 0)
        if not projectable:
            return None
        fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
        u = (fx * x + s * y) / z + cx
        v = (fy * y) / z + cy
        if self.subpixel_bits is not None:  # GL's fixed-point vertex snap; edge tests stay exact on the grid
            scale = float(1 << self.subpixel_bits)
            u, v = np.round(u * scale) / scale, np.round(v * scale) / scale
        # Window of pixels whose centres can be covered: [ceil(min u - 0.5), floor(max u - 0.5)], clipped.
        x0 = int(max(np.ceil(u.min() - 0.5), 0.0))
        x1 = int(min(np.floor(u.max() - 0.5), width - 1.0))
        y0 = int(max(np.ceil(v.min() - 0.5), 0.0))
        y1 = int(min(np.floor(v.max() - 0.5), height - 1.0))
        if x1 < x0 or y1 < y0:
            return np.zeros((0, 0), np.float32), (0, 0)
        crop = _kernel()(u, v, 1.0 / z, obj.faces, x0, y0, x1 - x0 + 1, y1 - y0 + 1)
        return crop, (x0, y0)

    # ------------------------------------------------------------------ rendering
    def render_depth(self, obj_id: int, R: ArrayLike, t_mm: ArrayLike, K: ArrayLike,
                     im_size: tuple[int, int] | None = None) -> NDArray[np.float32]:
        """Depth (H, W) float32 in mm of one object alone, 0 = background, as the GL renderer's; R (3, 3),
        t_mm (3,), K (3, 3), im_size (W, H) (default: the renderer's). Raises :class:`NearPlaneError`
        (or uses ``fallback``) where :meth:`can_rasterize` is False, KeyError for an unknown object."""
        width, height = self._size(im_size)
        result = self._rasterize(obj_id, R, t_mm, K, im_size)
        if result is None:
            return self._fall_back(obj_id, R, t_mm, K, im_size)
        crop, (x0, y0) = result
        depth = np.zeros((height, width), np.float32)
        depth[y0:y0 + crop.shape[0], x0:x0 + crop.shape[1]] = crop
        return depth

    def render_depth_roi(self, obj_id: int, R: ArrayLike, t_mm: ArrayLike, K: ArrayLike,
                         im_size: tuple[int, int] | None = None) -> tuple[NDArray[np.float32], tuple[int, int]]:
        """Like :meth:`render_depth`, but only the window that can hold the object: ``(depth_crop (h, w)
        float32 mm, (x0, y0))`` with ``full[y0:y0 + h, x0:x0 + w] == depth_crop`` and zeros elsewhere.
        The window is the projected vertex bbox clipped to the image ((0, 0) and an empty crop when the
        object misses it); through ``fallback`` it is the bbox of the nonzero pixels."""
        result = self._rasterize(obj_id, R, t_mm, K, im_size)
        if result is not None:
            return result
        depth = self._fall_back(obj_id, R, t_mm, K, im_size)
        rows, cols = np.flatnonzero(depth.any(1)), np.flatnonzero(depth.any(0))
        if rows.size == 0:
            return np.zeros((0, 0), np.float32), (0, 0)
        y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        return np.ascontiguousarray(depth[y0:y1, x0:x1]), (int(x0), int(y0))

    def _fall_back(self, obj_id: int, R: ArrayLike, t_mm: ArrayLike, K: ArrayLike,
                   im_size: tuple[int, int] | None) -> NDArray[np.float32]:
        if self.fallback is None:
            raise NearPlaneError(
                f"CpuDepthRenderer: object {obj_id} reaches the camera plane (some vertex has Z <= "
                f"max({NEAR_MM} mm, 1e-5 far)); it cannot be rasterised without clipping. Check can_rasterize() "
                "first or pass fallback=<GL Renderer> (which clips)"
            )
        width, height = self._size(im_size)
        return self.fallback.render_depth(obj_id, R, t_mm, K, im_size=(width, height))
