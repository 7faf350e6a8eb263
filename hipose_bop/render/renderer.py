"""Headless, exact renderer for BOP: metric depth, instance and face-id images, lit colour.

Route (why not plain ``pyrender.OffscreenRenderer``): pyrender draws into a 4x MSAA framebuffer and
resolves it by a blit, which blends edge pixels (wrong silhouettes, non-integer face ids); it also
linearises depth from a 24-bit z-buffer with fixed near/far. We keep pyrender for what it does well,
the EGL context and device selection (:mod:`hipose_bop.render.context`), and draw with raw OpenGL 4.1
through PyOpenGL into our own *single-sample* framebuffer:

- attachment 0: RGBA8 lit colour; attachment 1: R32F camera Z in mm (perspective-correct interpolation,
  so depth error is float32 rounding, ~1e-4 mm at 1 m, far below BOP's 0.01 mm); attachment 2: RG32I
  (instance index, ``gl_PrimitiveID`` = face index). A 32-bit float z-buffer resolves occlusion:
  reversed-Z with an infinite far plane (glClipControl) by default, so precision does not depend on the
  near plane; else classic, between near/far planes fitted to the objects' bbox corners (as
  bop_toolkit's vispy renderer does). The near plane is always fitted to the bbox corners.
- The clip matrix maps OpenCV pixels straight to window coordinates, so pixel (i, j) is covered iff
  (i + 0.5, j + 0.5) is inside a projected triangle: the BOP convention (docs/bop_rules.md §5.2).
- Culling and blending are off; there is no gamma and no MSAA, so face ids and instances are exact.

Units: vertices in mm, poses map model -> camera (``x_c = R x_m + t_mm``, OpenCV camera), depth in mm
(float32, background 0). Images are (H, W[, C]), RGB.
"""

from __future__ import annotations

import ctypes
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from OpenGL import GL

from hipose_bop.render import shaders
from hipose_bop.render.context import GLContext, get_shared_context
from hipose_bop.render.projection import (
    MeshLike,
    bbox_corners_mm,
    corners_to_near_far_mm,
    intrinsics_to_clip_matrix,
    intrinsics_to_reversed_z_clip_matrix,
    pose_to_model_view,
    validate_K,
    validate_mesh,
)

__all__ = [
    "DirectionalLight",
    "PointLight",
    "Lighting",
    "RenderOutput",
    "Renderer",
    "RENDER_MODES",
]

RENDER_MODES = ("depth", "rgb", "instance", "face_ids")
_SHADING = {"smooth": 0, "flat": 1, "unlit": 2}


@dataclass(frozen=True)
class DirectionalLight:
    """A light at infinity; ``direction`` (3,) is the direction light travels, in the OpenCV camera frame."""

    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 1.0


@dataclass(frozen=True)
class PointLight:
    """A point light at ``position_mm`` (3,) in the OpenCV camera frame (no distance attenuation)."""

    position_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 1.0


@dataclass(frozen=True)
class Lighting:
    """Ambient term plus up to 8 lights; colour = base * (ambient + sum_l max(n.l, 0) c_l) + specular."""

    ambient: tuple[float, float, float] = (0.4, 0.4, 0.4)
    lights: tuple[DirectionalLight | PointLight, ...] = (DirectionalLight((0.3, 0.4, 1.0), intensity=0.7),)
    specular: float = 0.0
    shininess: float = 32.0

    def __post_init__(self) -> None:
        if len(self.lights) > shaders.MAX_LIGHTS:
            raise ValueError(f"Lighting: at most {shaders.MAX_LIGHTS} lights; got {len(self.lights)}")
        for light in self.lights:
            if not isinstance(light, DirectionalLight | PointLight):
                raise ValueError(f"Lighting.lights must hold DirectionalLight/PointLight; got {type(light)}")
            if isinstance(light, DirectionalLight) and not np.linalg.norm(light.direction) > 0:
                raise ValueError("DirectionalLight.direction must be a non-zero 3-vector")


@dataclass
class RenderOutput:
    """What :meth:`Renderer.render` produced; modes that were not asked for are None."""

    depth_mm: NDArray[np.float32] | None = None  # (H, W), 0 = background
    rgb: NDArray[np.uint8] | None = None  # (H, W, 3)
    instance: NDArray[np.int32] | None = None  # (H, W), index into the instance list, -1 = background
    face_ids: NDArray[np.int64] | None = None  # (H, W), face index of the object at the pixel, -1 = background


@dataclass
class _GpuObject:
    vao: int
    buffers: list[int]
    n_faces: int
    corners_mm: NDArray[np.float64]  # (8, 3)
    has_colors: bool
    texture: int | None
    shading: int


@dataclass
class _Framebuffer:
    fbo: int
    renderbuffers: list[int] = field(default_factory=list)


def _compile_program(vertex_src: str, fragment_src: str) -> int:
    program = GL.glCreateProgram()
    for kind, src in ((GL.GL_VERTEX_SHADER, vertex_src), (GL.GL_FRAGMENT_SHADER, fragment_src)):
        shader = GL.glCreateShader(kind)
        GL.glShaderSource(shader, src)
        GL.glCompileShader(shader)
        if not GL.glGetShaderiv(shader, GL.GL_COMPILE_STATUS):
            raise RuntimeError(f"GLSL compile error: {GL.glGetShaderInfoLog(shader).decode()}")
        GL.glAttachShader(program, shader)
        GL.glDeleteShader(shader)  # only flagged; freed with the program
    GL.glLinkProgram(program)
    if not GL.glGetProgramiv(program, GL.GL_LINK_STATUS):
        raise RuntimeError(f"GLSL link error: {GL.glGetProgramInfoLog(program).decode()}")
    return program


def _program(ctx: GLContext, name: str) -> int:
    if name not in ctx.programs:
        fragment = shaders.FRAGMENT_SHADED if name == "shaded" else shaders.FRAGMENT_GEOM
        ctx.programs[name] = _compile_program(shaders.VERTEX, fragment)
    return ctx.programs[name]


def _as_colors(vertex_colors: ArrayLike, n_vertices: int) -> NDArray[np.float32]:
    colors = np.asarray(vertex_colors)
    if colors.ndim != 2 or colors.shape[0] != n_vertices or colors.shape[1] not in (3, 4):
        raise ValueError(f"vertex_colors must be (V, 3|4) with V={n_vertices}; got {colors.shape}")
    colors = colors[:, :3]
    if colors.dtype == np.uint8:
        return (colors.astype(np.float32) / 255.0).astype(np.float32)
    colors = colors.astype(np.float32)
    if colors.min() < 0 or colors.max() > 1:
        raise ValueError("float vertex_colors must lie in [0, 1] (pass uint8 for 0..255)")
    return colors


class Renderer:
    """Exact headless renderer of meshes (mm) at poses (R, t_mm) with OpenCV intrinsics K.

    ``Renderer(width, height)`` fixes the default image size; every render call may pass
    ``im_size=(W, H)`` to render another size (e.g. the 3W x 3H GT-info canvas) without re-uploading
    meshes. All renderers of a process share one GL context; :meth:`close` frees this renderer's
    meshes and framebuffers. Not thread-safe (OpenGL contexts are per thread). ``reversed_z`` (default:
    on when glClipControl exists) resolves occlusion with a reversed, infinite-far float32 z-buffer,
    precise at any near plane; off, it uses the classic z-buffer between bbox-fitted near/far planes
    as bop_toolkit. Either way the returned depth is the interpolated camera Z.
    """

    def __init__(self, width: int, height: int, reversed_z: bool | None = None) -> None:
        if int(width) != width or int(height) != height or width <= 0 or height <= 0:
            raise ValueError(f"Renderer: width and height must be positive integers; got {width}x{height}")
        self.width, self.height = int(width), int(height)
        self._ctx = get_shared_context()
        self._objects: dict[int, _GpuObject] = {}
        self._framebuffers: dict[tuple[int, int], _Framebuffer] = {}
        self._closed = False
        # Reversed-Z needs glClipControl (GL 4.5 / ARB_clip_control; Mesa llvmpipe and NVIDIA have it).
        has_clip_control = bool(GL.glClipControl)
        if reversed_z and not has_clip_control:
            raise RuntimeError(f"Renderer: reversed_z needs glClipControl, missing in {self._ctx.version}")
        self._reversed_z = has_clip_control if reversed_z is None else bool(reversed_z)

    # ------------------------------------------------------------------ info / lifetime
    @property
    def gl_renderer(self) -> str:
        """The GL renderer string, e.g. 'llvmpipe (LLVM 15.0.6, 256 bits)' or an NVIDIA GPU name."""
        return self._ctx.renderer

    @property
    def object_ids(self) -> list[int]:
        return sorted(self._objects)

    def has_object(self, obj_id: int) -> bool:
        return int(obj_id) in self._objects

    def bbox_corners_mm(self, obj_id: int) -> NDArray[np.float64]:
        """The 8 model-frame corners (8, 3) in mm of an added object's axis-aligned bounding box."""
        if int(obj_id) not in self._objects:
            raise KeyError(f"Renderer: object {obj_id} was never added")
        return self._objects[int(obj_id)].corners_mm.copy()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _current(self) -> None:
        if self._closed:
            raise RuntimeError("Renderer is closed")
        self._ctx.make_current()

    def close(self) -> None:
        """Free GPU resources of this renderer (the shared context stays for other renderers)."""
        if self._closed:
            return
        self._closed = True
        if not self._ctx.alive:
            return
        self._ctx.make_current()
        for obj_id in list(self._objects):
            self._free_object(obj_id)
        for fb in self._framebuffers.values():
            GL.glDeleteRenderbuffers(len(fb.renderbuffers), fb.renderbuffers)
            GL.glDeleteFramebuffers(1, [fb.fbo])
        self._framebuffers.clear()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: GL may already be gone
            pass

    # ------------------------------------------------------------------ meshes
    def add_object(
        self,
        obj_id: int,
        vertices_mm: ArrayLike,
        faces: ArrayLike,
        vertex_colors: ArrayLike | None = None,
        uv: ArrayLike | None = None,
        texture: ArrayLike | None = None,
        normals: ArrayLike | None = None,
        shading: str = "smooth",
    ) -> None:
        """Upload a triangle mesh: vertices_mm (V, 3), faces (F, 3) int; optional vertex_colors (V, 3|4)
        (uint8 or float in [0, 1]), uv (V, 2) with v up (OpenGL/PLY convention) and texture (h, w, 3|4)
        uint8 RGB(A), normals (V, 3) (computed by trimesh when omitted). ``shading`` in
        {"smooth", "flat", "unlit"} affects colour renders only. Replaces an object with the same id.
        """
        self._current()
        obj_id = int(obj_id)
        v, f = validate_mesh(obj_id, vertices_mm, faces)
        if shading not in _SHADING:
            raise ValueError(f"add_object({obj_id}): shading must be one of {sorted(_SHADING)}; got {shading!r}")
        if (uv is None) != (texture is None):
            raise ValueError(f"add_object({obj_id}): uv and texture must be given together")
        if normals is None:
            import trimesh  # lazy: heavy (~2 s); depth, mask and face-id renders need no normals

            normals = trimesh.Trimesh(v, f, process=False).vertex_normals
        n = np.asarray(normals, dtype=np.float32)
        if n.shape != v.shape:
            raise ValueError(f"add_object({obj_id}): normals must be (V, 3) like vertices; got {n.shape}")
        colors = None if vertex_colors is None else _as_colors(vertex_colors, v.shape[0])
        uv_arr = None
        if uv is not None:
            uv_arr = np.asarray(uv, dtype=np.float32)
            if uv_arr.shape != (v.shape[0], 2):
                raise ValueError(f"add_object({obj_id}): uv must be (V, 2); got {uv_arr.shape}")
            tex = np.asarray(texture)
            if tex.dtype != np.uint8 or tex.ndim != 3 or tex.shape[2] not in (3, 4):
                raise ValueError(f"add_object({obj_id}): texture must be uint8 (h, w, 3|4); got {tex.shape}")

        if obj_id in self._objects:
            self._free_object(obj_id)
        vao = GL.glGenVertexArrays(1)
        GL.glBindVertexArray(vao)
        buffers: list[int] = []
        attributes = [(0, v.astype(np.float32)), (1, n)]
        if colors is not None:
            attributes.append((2, colors))
        if uv_arr is not None:
            attributes.append((3, uv_arr))
        for location, data in attributes:
            vbo = GL.glGenBuffers(1)
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, vbo)
            data = np.ascontiguousarray(data, dtype=np.float32)
            GL.glBufferData(GL.GL_ARRAY_BUFFER, data.nbytes, data, GL.GL_STATIC_DRAW)
            GL.glEnableVertexAttribArray(location)
            GL.glVertexAttribPointer(location, data.shape[1], GL.GL_FLOAT, GL.GL_FALSE, 0, ctypes.c_void_p(0))
            buffers.append(int(vbo))
        ebo = GL.glGenBuffers(1)
        GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, ebo)
        idx = np.ascontiguousarray(f, dtype=np.uint32)
        GL.glBufferData(GL.GL_ELEMENT_ARRAY_BUFFER, idx.nbytes, idx, GL.GL_STATIC_DRAW)
        buffers.append(int(ebo))
        GL.glBindVertexArray(0)

        tex_id = None
        if texture is not None:
            # PLY/OpenGL uv has v up: image row 0 is the top, so upload flipped (row 0 at t = 1).
            img = np.ascontiguousarray(np.flipud(np.asarray(texture)))
            fmt = GL.GL_RGB if img.shape[2] == 3 else GL.GL_RGBA
            tex_id = int(GL.glGenTextures(1))
            GL.glBindTexture(GL.GL_TEXTURE_2D, tex_id)
            GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)
            GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_RGBA8, img.shape[1], img.shape[0], 0, fmt,
                            GL.GL_UNSIGNED_BYTE, img)
            GL.glGenerateMipmap(GL.GL_TEXTURE_2D)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MIN_FILTER, GL.GL_LINEAR_MIPMAP_LINEAR)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MAG_FILTER, GL.GL_LINEAR)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_WRAP_S, GL.GL_REPEAT)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_WRAP_T, GL.GL_REPEAT)
            GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
        self._objects[obj_id] = _GpuObject(
            vao=int(vao), buffers=buffers, n_faces=int(f.shape[0]), corners_mm=bbox_corners_mm(v),
            has_colors=colors is not None, texture=tex_id, shading=_SHADING[shading],
        )

    def add_mesh(self, obj_id: int, mesh: MeshLike, shading: str = "smooth") -> None:
        """Upload a record with ``vertices_mm``, ``faces`` and optional ``normals``/``colors`` attributes
        (e.g. :class:`hipose_bop.data.Mesh`)."""
        self.add_object(
            obj_id, mesh.vertices_mm, mesh.faces,
            vertex_colors=getattr(mesh, "colors", None), normals=getattr(mesh, "normals", None),
            shading=shading,
        )

    def add_trimesh(self, obj_id: int, mesh: object, scale_to_mm: float = 1.0, shading: str = "smooth") -> None:
        """Upload a ``trimesh.Trimesh`` with its appearance: a UV texture (``visual.uv`` +
        ``material.image`` or PBR ``baseColorTexture``), else vertex/face colours (face colours are
        averaged onto vertices by trimesh), else plain grey. Vertices are multiplied by ``scale_to_mm``.
        """
        import trimesh  # lazy: heavy (~2 s), as in add_object

        if not isinstance(mesh, trimesh.Trimesh):
            raise ValueError(f"add_trimesh({obj_id}): expected a trimesh.Trimesh; got {type(mesh).__name__}")
        vertices = np.asarray(mesh.vertices, dtype=np.float64) * float(scale_to_mm)
        visual: Any = mesh.visual  # read by its ``kind``: texture, colour or vertex-colour visuals alike
        uv, texture, colors = None, None, None
        if getattr(visual, "kind", None) == "texture" and getattr(visual, "uv", None) is not None:
            material = visual.material
            image = getattr(material, "image", None) or getattr(material, "baseColorTexture", None)
            if image is not None and len(visual.uv) == len(vertices):
                uv, texture = np.asarray(visual.uv, dtype=np.float64), np.asarray(image.convert("RGBA"))
        elif getattr(visual, "kind", None) in ("vertex", "face"):
            colors = np.asarray(visual.vertex_colors)[:, :3].astype(np.uint8)
        self.add_object(obj_id, vertices, np.asarray(mesh.faces), vertex_colors=colors, uv=uv, texture=texture,
                        shading=shading)

    def remove_object(self, obj_id: int) -> None:
        self._current()
        if int(obj_id) not in self._objects:
            raise KeyError(f"Renderer: object {obj_id} was never added")
        self._free_object(int(obj_id))

    def _free_object(self, obj_id: int) -> None:
        obj = self._objects.pop(obj_id)
        GL.glDeleteBuffers(len(obj.buffers), obj.buffers)
        GL.glDeleteVertexArrays(1, [obj.vao])
        if obj.texture is not None:
            GL.glDeleteTextures(1, [obj.texture])

    # ------------------------------------------------------------------ framebuffers
    def _framebuffer(self, width: int, height: int) -> _Framebuffer:
        key = (width, height)
        if key in self._framebuffers:
            return self._framebuffers[key]
        fbo = int(GL.glGenFramebuffers(1))
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, fbo)
        fb = _Framebuffer(fbo)
        layout = [
            (GL.GL_COLOR_ATTACHMENT0, GL.GL_RGBA8),
            (GL.GL_COLOR_ATTACHMENT1, GL.GL_R32F),
            (GL.GL_COLOR_ATTACHMENT2, GL.GL_RG32I),
            (GL.GL_DEPTH_ATTACHMENT, GL.GL_DEPTH_COMPONENT32F),
        ]
        for attachment, internal in layout:
            rb = int(GL.glGenRenderbuffers(1))
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
            # Single-sample storage on purpose: MSAA would blend silhouettes and ids.
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, internal, width, height)
            GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, attachment, GL.GL_RENDERBUFFER, rb)
            fb.renderbuffers.append(rb)
        status = GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER)
        if status != GL.GL_FRAMEBUFFER_COMPLETE:
            raise RuntimeError(f"Renderer: framebuffer {width}x{height} incomplete (status {status:#x})")
        self._framebuffers[key] = fb
        return fb

    # ------------------------------------------------------------------ rendering
    def render(
        self,
        instances: Iterable[tuple[int, ArrayLike, ArrayLike]],
        K: ArrayLike,
        modes: Sequence[str] = ("depth", "rgb", "instance"),
        lights: Lighting | None = None,
        im_size: tuple[int, int] | None = None,
        background_rgb: tuple[int, int, int] = (0, 0, 0),
    ) -> RenderOutput:
        """Render objects ``[(obj_id, R (3, 3), t_mm (3,)), ...]`` with intrinsics K (3, 3) into one
        image of size ``im_size`` (W, H) (default: the renderer's). Occlusion between instances is
        resolved by the z-buffer. ``modes`` picks outputs among RENDER_MODES; ``lights`` (default
        :class:`Lighting`) and ``background_rgb`` only affect "rgb".
        """
        self._current()
        modes = tuple(modes)
        unknown = set(modes) - set(RENDER_MODES)
        if unknown or not modes:
            raise ValueError(f"render: modes must be a non-empty subset of {RENDER_MODES}; got {modes}")
        K = validate_K(K)
        width, height = (self.width, self.height) if im_size is None else (int(im_size[0]), int(im_size[1]))
        if width <= 0 or height <= 0:
            raise ValueError(f"render: im_size must be positive (W, H); got {im_size}")
        lights = Lighting() if lights is None else lights
        bg = np.asarray(background_rgb, dtype=np.float32).reshape(-1)
        if bg.shape != (3,) or bg.min() < 0 or bg.max() > 255:
            raise ValueError(f"render: background_rgb must be 3 values in 0..255; got {background_rgb}")

        draws = []
        for k, item in enumerate(instances):
            if len(item) != 3:
                raise ValueError(f"render: instance {k} must be (obj_id, R, t_mm); got {len(item)} items")
            obj_id, R, t = item
            if int(obj_id) not in self._objects:
                raise KeyError(f"render: object {obj_id} was not added (have {self.object_ids})")
            draws.append((k, self._objects[int(obj_id)], pose_to_model_view(R, t)))

        fb = self._framebuffer(width, height)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, fb.fbo)
        GL.glViewport(0, 0, width, height)
        all_buffers = [GL.GL_COLOR_ATTACHMENT0, GL.GL_COLOR_ATTACHMENT1, GL.GL_COLOR_ATTACHMENT2]
        GL.glDrawBuffers(3, all_buffers)
        GL.glClearBufferfv(GL.GL_COLOR, 0, np.append(bg / 255.0, 1.0).astype(np.float32))
        GL.glClearBufferfv(GL.GL_COLOR, 1, np.zeros(4, np.float32))
        GL.glClearBufferiv(GL.GL_COLOR, 2, np.array([-1, -1, 0, 0], np.int32))
        reversed_z = self._reversed_z
        GL.glClearBufferfv(GL.GL_DEPTH, 0, np.array([0.0 if reversed_z else 1.0], np.float32))

        corners = [(T[:3, :3] @ obj.corners_mm.T).T + T[:3, 3] for _, obj, T in draws]
        near_far = corners_to_near_far_mm(np.concatenate(corners)) if corners else None
        if near_far is not None:
            self._draw(draws, K, width, height, near_far, modes, lights)
        return self._read(fb, modes, width, height)

    def _draw(
        self,
        draws: list[tuple[int, _GpuObject, NDArray[np.float64]]],
        K: NDArray[np.float64],
        width: int,
        height: int,
        near_far: tuple[float, float],
        modes: tuple[str, ...],
        lights: Lighting,
    ) -> None:
        shaded = "rgb" in modes
        program = _program(self._ctx, "shaded" if shaded else "geom")
        GL.glUseProgram(program)
        # Write only the attachments that will be read back (saves fill rate on llvmpipe).
        wanted = [
            GL.GL_COLOR_ATTACHMENT0 if shaded else GL.GL_NONE,
            GL.GL_COLOR_ATTACHMENT1 if "depth" in modes else GL.GL_NONE,
            GL.GL_COLOR_ATTACHMENT2 if {"instance", "face_ids"} & set(modes) else GL.GL_NONE,
        ]
        GL.glDrawBuffers(3, wanted)
        GL.glEnable(GL.GL_DEPTH_TEST)
        if self._reversed_z:
            GL.glClipControl(GL.GL_LOWER_LEFT, GL.GL_ZERO_TO_ONE)
            GL.glDepthFunc(GL.GL_GREATER)
            proj = intrinsics_to_reversed_z_clip_matrix(K, width, height, near_far[0])
        else:
            if bool(GL.glClipControl):  # clip control is context state, shared with reversed-Z renderers
                GL.glClipControl(GL.GL_LOWER_LEFT, GL.GL_NEGATIVE_ONE_TO_ONE)
            GL.glDepthFunc(GL.GL_LESS)
            proj = intrinsics_to_clip_matrix(K, width, height, *near_far)
        GL.glDepthMask(GL.GL_TRUE)
        GL.glDisable(GL.GL_CULL_FACE)
        GL.glDisable(GL.GL_BLEND)
        GL.glDisable(GL.GL_MULTISAMPLE)
        loc = lambda name: GL.glGetUniformLocation(program, name)
        GL.glUniformMatrix4fv(loc("u_proj"), 1, GL.GL_TRUE, proj.astype(np.float32))
        if shaded:
            self._set_lights(program, lights)
            GL.glUniform1i(loc("u_texture"), 0)
            GL.glActiveTexture(GL.GL_TEXTURE0)
        loc_mv, loc_inst = loc("u_model_view"), loc("u_instance")
        loc_shading, loc_tex = loc("u_shading"), loc("u_use_texture")
        for k, obj, T in draws:
            GL.glUniformMatrix4fv(loc_mv, 1, GL.GL_TRUE, T.astype(np.float32))
            GL.glUniform1i(loc_inst, k)
            if shaded:
                GL.glUniform1i(loc_shading, obj.shading)
                GL.glUniform1i(loc_tex, int(obj.texture is not None))
                GL.glBindTexture(GL.GL_TEXTURE_2D, obj.texture or 0)
            GL.glBindVertexArray(obj.vao)
            if not obj.has_colors:
                # A constant attribute (context state, not VAO state): white under a texture, else grey.
                grey = 1.0 if obj.texture is not None else 0.7
                GL.glVertexAttrib3f(2, grey, grey, grey)
            if obj.texture is None:
                GL.glVertexAttrib2f(3, 0.0, 0.0)
            GL.glDrawElements(GL.GL_TRIANGLES, 3 * obj.n_faces, GL.GL_UNSIGNED_INT, ctypes.c_void_p(0))
        GL.glBindVertexArray(0)

    @staticmethod
    def _set_lights(program: int, lights: Lighting) -> None:
        loc = lambda name: GL.glGetUniformLocation(program, name)
        pos = np.zeros((shaders.MAX_LIGHTS, 4), np.float32)
        rgb = np.zeros((shaders.MAX_LIGHTS, 3), np.float32)
        for i, light in enumerate(lights.lights):
            if isinstance(light, DirectionalLight):
                pos[i, :3], pos[i, 3] = light.direction, 0.0
            else:
                pos[i, :3], pos[i, 3] = light.position_mm, 1.0
            rgb[i] = np.asarray(light.color, np.float32) * light.intensity
        ambient = np.broadcast_to(np.asarray(lights.ambient, np.float32), (3,))
        GL.glUniform3f(loc("u_ambient"), *ambient.tolist())
        GL.glUniform1i(loc("u_n_lights"), len(lights.lights))
        GL.glUniform4fv(loc("u_light_pos"), shaders.MAX_LIGHTS, pos)
        GL.glUniform3fv(loc("u_light_rgb"), shaders.MAX_LIGHTS, rgb)
        GL.glUniform1f(loc("u_specular"), float(lights.specular))
        GL.glUniform1f(loc("u_shininess"), float(lights.shininess))

    @staticmethod
    def _read(fb: _Framebuffer, modes: tuple[str, ...], width: int, height: int) -> RenderOutput:
        # Window row 0 is image row 0 with our clip matrix, so no vertical flip is needed.
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, fb.fbo)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        out = RenderOutput()
        if "rgb" in modes:
            rgb = np.empty((height, width, 3), np.uint8)
            GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)
            GL.glReadPixels(0, 0, width, height, GL.GL_RGB, GL.GL_UNSIGNED_BYTE, rgb.ctypes.data)
            out.rgb = rgb
        if "depth" in modes:
            depth = np.empty((height, width), np.float32)
            GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT1)
            GL.glReadPixels(0, 0, width, height, GL.GL_RED, GL.GL_FLOAT, depth.ctypes.data)
            out.depth_mm = depth
        if "instance" in modes or "face_ids" in modes:
            ids = np.empty((height, width, 2), np.int32)
            GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT2)
            GL.glReadPixels(0, 0, width, height, GL.GL_RG_INTEGER, GL.GL_INT, ids.ctypes.data)
            if "instance" in modes:
                out.instance = np.ascontiguousarray(ids[..., 0])
            if "face_ids" in modes:
                out.face_ids = ids[..., 1].astype(np.int64)
        return out

    def render_depth(
        self, obj_id: int, R: ArrayLike, t_mm: ArrayLike, K: ArrayLike, im_size: tuple[int, int] | None = None
    ) -> NDArray[np.float32]:
        """Depth (H, W) float32 in mm of one object alone, 0 = background (VSD, GT-info)."""
        depth = self.render([(obj_id, R, t_mm)], K, modes=("depth",), im_size=im_size).depth_mm
        assert depth is not None
        return depth

    def render_face_ids(
        self, obj_id: int, R: ArrayLike, t_mm: ArrayLike, K: ArrayLike, im_size: tuple[int, int] | None = None
    ) -> NDArray[np.int64]:
        """Face index (H, W) int64 of one object alone (row of its ``faces``), -1 = background."""
        face_ids = self.render([(obj_id, R, t_mm)], K, modes=("face_ids",), im_size=im_size).face_ids
        assert face_ids is not None
        return face_ids
