"""Headless exact renderer (layer 2): depth in mm, instance / face-id images and lit colour; plus
:class:`CpuDepthRenderer`, a depth-only CPU rasteriser for one object (VSD speed on CPU-only machines).

``context`` is imported first on purpose: it applies the NumPy-2 ``np.infty`` shim and sets
``PYOPENGL_PLATFORM=egl`` before OpenGL or pyrender are imported anywhere in the package.
"""

from hipose_bop.render.context import close_shared_context, get_shared_context  # isort: skip
from hipose_bop.render.projection import intrinsics_to_clip_matrix
from hipose_bop.render.raster import CpuDepthRenderer, NearPlaneError  # cheap: Numba loads on first render
from hipose_bop.render.renderer import (
    RENDER_MODES,
    DirectionalLight,
    Lighting,
    PointLight,
    Renderer,
    RenderOutput,
)

__all__ = [
    "Renderer",
    "CpuDepthRenderer",
    "NearPlaneError",
    "RenderOutput",
    "Lighting",
    "DirectionalLight",
    "PointLight",
    "RENDER_MODES",
    "get_shared_context",
    "close_shared_context",
    "intrinsics_to_clip_matrix",
]
