"""Visual check of an encoding: the object coloured by its code prefix at several levels.

Each panel is an exact render: the project renderer gives the face index per pixel (and a grey
Lambert shade for the 3D look); a pixel's colour is the palette colour of ``face_code >> (d - b)``.
Colours are drawn at random (seeded) per sub-surface so that neighbouring patches stand out at
fine levels. Without a working OpenGL context it falls back to a 3D scatter of the vertices.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hipose_bop.data.io import atomic_write
from hipose_bop.encoding.labels import encoding_to_renderer
from hipose_bop.encoding.surface import SurfaceEncoding

__all__ = ["plot_code_levels", "look_at_pose"]

# Unit directions (model frame) from the object centre to the camera, and the model "up" axis.
_VIEWS = ((1.0, -1.2, 0.8), (-1.0, 1.2, 0.5))
_UP = (0.0, 0.0, 1.0)


def look_at_pose(
    centre_mm: NDArray[np.float64], direction: Sequence[float], distance_mm: float, up: Sequence[float] = _UP
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pose (R (3, 3), t_mm (3,)) of an OpenCV camera at ``centre + distance * direction`` looking
    at ``centre`` with image-up along ``up`` (model frame)."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    eye = np.asarray(centre_mm, dtype=np.float64) + distance_mm * d
    forward = -d  # camera z points from the eye to the object
    up_v = np.asarray(up, dtype=np.float64)
    down = -(up_v - up_v.dot(forward) * forward)
    if np.linalg.norm(down) < 1e-9:  # looking along `up`: any perpendicular will do
        down = np.cross(forward, [1.0, 0.0, 0.0])
    down /= np.linalg.norm(down)
    right = np.cross(down, forward)  # x = y cross z keeps the frame right-handed
    R = np.stack([right, down, forward])
    return R, -R @ eye


def _palette(n: int, seed: int) -> NDArray[np.float64]:
    """(n, 3) colours in [0.15, 1]; level 1 uses two fixed, clearly different hues."""
    if n == 2:
        return np.array([[0.85, 0.33, 0.1], [0.12, 0.47, 0.71]])
    return np.random.default_rng(seed).uniform(0.15, 1.0, size=(n, 3))


def _render_views(encoding: SurfaceEncoding, size_px: int) -> list[tuple[NDArray[np.int64], NDArray[np.float64]]]:
    from hipose_bop.render import Renderer  # lazy: the OpenGL/EGL stack loads only where something is rendered

    xyz = encoding.vertices_mm
    centre = (xyz.max(0) + xyz.min(0)) / 2
    radius = float(np.linalg.norm(xyz - centre, axis=1).max())
    focal = size_px * 1.2
    K = np.array([[focal, 0, size_px / 2], [0, focal, size_px / 2], [0, 0, 1.0]])
    distance = radius * 2.0 * focal / (0.9 * size_px)  # object fills ~90 % of the panel
    out = []
    with Renderer(size_px, size_px) as renderer:
        key = encoding_to_renderer(renderer, encoding)
        renderer.add_object(key + 1, xyz, encoding.faces, vertex_colors=np.full((xyz.shape[0], 3), 255, np.uint8),
                            shading="flat")
        for direction in _VIEWS:
            R, t = look_at_pose(centre, direction, distance)
            face_ids = renderer.render_face_ids(key, R, t, K)
            rgb = renderer.render([(key + 1, R, t)], K, modes=("rgb",)).rgb
            assert rgb is not None  # the "rgb" mode was asked for
            shade = rgb[..., 0] / 255.0
            out.append((face_ids, shade))
    return out


def plot_code_levels(
    encoding: SurfaceEncoding,
    levels: Sequence[int] = (1, 4, 8, 16),
    path: str | Path = "code_levels.png",
    size_px: int = 360,
    seed: int = 0,
) -> Path:
    """Save a PNG: one column per level (two opposite views), sub-surfaces of that level coloured."""
    import matplotlib  # lazy: heavy (~1 s with pyplot), only for this figure

    matplotlib.use("Agg")  # headless; no display on servers
    import matplotlib.pyplot as plt

    levels = [int(b) for b in levels]
    if not levels or min(levels) < 1 or max(levels) > encoding.n_bits:
        raise ValueError(f"plot_code_levels: levels must lie in [1, {encoding.n_bits}]; got {levels}")
    try:
        views = _render_views(encoding, int(size_px))
    except Exception:  # no OpenGL here: a scatter still shows the structure
        views = None
    n_rows = len(_VIEWS) if views is not None else 1
    fig = plt.figure(figsize=(3.2 * len(levels), 3.2 * n_rows + 0.5), dpi=110)
    for k, b in enumerate(levels):
        palette = _palette(1 << b, seed + b)
        if views is None:
            ax = fig.add_subplot(1, len(levels), k + 1, projection="3d")
            pick = np.random.default_rng(seed).permutation(encoding.vertices_mm.shape[0])[:30000]
            p = encoding.vertices_mm[pick]
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=palette[encoding.vertex_codes[pick] >> (encoding.n_bits - b)],
                       s=0.6, linewidths=0)
            ax.set_axis_off()
            ax.set_title(f"level {b}: {1 << b} sub-surfaces", fontsize=10)
            continue
        lookup = np.vstack([palette[encoding.face_codes >> (encoding.n_bits - b)], np.ones((1, 3))])
        for r, (face_ids, shade) in enumerate(views):
            colour = lookup[face_ids]  # face id -1 -> the appended white row (background)
            fg = face_ids >= 0
            colour[fg] *= (0.35 + 0.65 * shade[fg])[:, None]
            ax = fig.add_subplot(n_rows, len(levels), r * len(levels) + k + 1)
            ax.imshow(np.clip(colour, 0, 1))
            ax.set_axis_off()
            if r == 0:
                ax.set_title(f"level {b}: {1 << b} sub-surfaces", fontsize=10)
    obj = f"obj {encoding.obj_id}" if encoding.obj_id >= 0 else "object"
    fig.suptitle(f"{obj}: hierarchical {encoding.n_bits}-bit surface codes ({encoding.vertices_mm.shape[0]} vertices)")
    fig.tight_layout()
    path = Path(path)
    with atomic_write(path, "wb") as handle:
        fig.savefig(handle, format="png")
    plt.close(fig)
    return path
