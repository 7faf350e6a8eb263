"""One headless OpenGL context per process, created through pyrender's EGL platform.

pyrender's ``EGLPlatform`` does the EGL device enumeration (``EGL_DEVICE_ID`` picks the device, as in
``pyrender.OffscreenRenderer``): on a CPU machine it is Mesa llvmpipe, on a GPU machine with the vendor's
EGL library it is the GPU. Creating a context costs ~0.1-0.5 s, so every :class:`~hipose_bop.render.Renderer`
of the process shares this one; it is destroyed at interpreter exit (or by :func:`close_shared_context`).
"""

from __future__ import annotations

import atexit
import contextlib
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# pyrender/mesh.py uses np.infty, removed in NumPy 2 (docs/install.md §5.3); the shim must precede the import.
if not hasattr(np, "infty"):
    setattr(np, "infty", np.inf)  # noqa: B010  (attribute name spelled out for grep)
# Without it PyOpenGL/pyrender try X11 via pyglet and fail on a headless machine (docs/install.md §5.1).
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

__all__ = ["GLContext", "get_shared_context", "close_shared_context"]


@dataclass
class GLContext:
    """A current EGL/OpenGL 4.1 core context plus the per-context caches (compiled programs)."""

    platform: Any
    vendor: str
    renderer: str
    version: str
    programs: dict[str, int] = field(default_factory=dict)
    alive: bool = True
    pid: int = field(default_factory=os.getpid)

    def make_current(self) -> None:
        if not self.alive:
            raise RuntimeError("the shared GL context was closed; create a new Renderer")
        self.platform.make_current()

    @property
    def is_software(self) -> bool:
        """True for Mesa's CPU rasterisers (llvmpipe, softpipe)."""
        name = self.renderer.lower()
        return "llvmpipe" in name or "softpipe" in name


_SHARED: GLContext | None = None


def _create_context() -> GLContext:
    if os.environ.get("PYOPENGL_PLATFORM") != "egl":
        raise RuntimeError(
            f"hipose_bop.render needs PYOPENGL_PLATFORM=egl (got {os.environ.get('PYOPENGL_PLATFORM')!r}); "
            "set it before importing OpenGL or pyrender"
        )
    # torchvision's compiled ops segfault at import when they load after Mesa's EGL/llvmpipe
    # context exists in the process (seen with torch 2.x + Mesa 22.3); loading them first is safe.
    with contextlib.suppress(ImportError):
        import torchvision.ops  # noqa: F401

    # here, not at module top: after torchvision (above), and EGL loads only when a context is made
    from OpenGL import GL
    from pyrender.platforms import egl

    device = egl.get_device_by_index(int(os.environ.get("EGL_DEVICE_ID", "0")))
    platform = egl.EGLPlatform(1, 1, device=device)
    platform.init_context()
    platform.make_current()

    def _text(name: int) -> str:
        value = GL.glGetString(name)
        return value.decode() if isinstance(value, bytes) else str(value)

    return GLContext(platform, _text(GL.GL_VENDOR), _text(GL.GL_RENDERER), _text(GL.GL_VERSION))


def get_shared_context() -> GLContext:
    """The process-wide GL context, created on first use and made current."""
    global _SHARED
    if _SHARED is not None and _SHARED.pid != os.getpid():
        # EGL/llvmpipe state (display, worker threads) does not survive fork(); using it hangs.
        raise RuntimeError(
            "hipose_bop.render: this process was forked after its parent created a GL context; "
            "use the 'spawn' start method (e.g. DataLoader(multiprocessing_context='spawn')) to render in workers"
        )
    if _SHARED is None or not _SHARED.alive:
        _SHARED = _create_context()
    _SHARED.make_current()
    return _SHARED


def close_shared_context() -> None:
    """Destroy the shared context (every Renderer becomes unusable). Safe to call twice."""
    global _SHARED
    if _SHARED is not None and _SHARED.alive and _SHARED.pid == os.getpid():
        try:
            _SHARED.platform.delete_context()
        finally:
            _SHARED.alive = False
            _SHARED = None


atexit.register(close_shared_context)
