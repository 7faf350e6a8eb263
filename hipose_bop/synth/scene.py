"""Scene sampling for the demo dataset: table textures, object placement, cameras, lights, sensor noise.

Pure functions of a ``numpy.random.Generator``; the world frame has the table at z = 0 with z up,
lengths in mm. Poses follow BOP: ``x_c = R x_w + t`` for the world-to-camera transform.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull

from hipose_bop.synth.config import DemoConfig, DepthNoiseConfig
from hipose_bop.synth.objects import DemoModel, model_to_stable_poses

__all__ = [
    "SceneLight",
    "rng_to_noise_texture",
    "plane_to_mesh",
    "look_at_to_w2c",
    "rng_to_camera_w2c",
    "footprints_to_positions",
    "rng_to_lights",
    "depth_to_noisy_depth",
    "rgb_to_noisy_rgb",
    "yaw_to_matrix",
    "Placeable",
    "SceneItem",
    "model_to_placeable",
    "rng_to_scene_items",
]


@dataclass(frozen=True)
class SceneLight:
    """One light in the world frame: ``kind`` "directional" (``vector`` = direction of travel, unit)
    or "point" (``vector`` = position in mm); ``rgb`` = colour times intensity (3,)."""

    kind: str
    vector: NDArray[np.float64]
    rgb: NDArray[np.float64]


def rng_to_noise_texture(rng: np.random.Generator, size_px: int = 256, octaves: int = 5) -> NDArray[np.uint8]:
    """Procedural texture (size_px, size_px, 3) uint8: multi-octave value noise (cubic-upsampled
    random grids) mapped between two or three random colours, with optional stripes."""
    if size_px < 8 or octaves < 1:
        raise ValueError(f"rng_to_noise_texture: size_px >= 8 and octaves >= 1 required; got {size_px}, {octaves}")
    acc = np.zeros((size_px, size_px), dtype=np.float64)
    for octave in range(octaves):  # a handful of octaves, each one vectorised
        cells = 2 ** (octave + 2)
        grid = rng.random((cells, cells))
        acc += cv2.resize(grid, (size_px, size_px), interpolation=cv2.INTER_CUBIC) * 0.55**octave
    if rng.random() < 0.4:  # wood/fabric-like stripes for some tables
        freq = rng.uniform(4, 24)
        angle = rng.uniform(0, np.pi)
        yy, xx = np.mgrid[0:size_px, 0:size_px] / size_px
        acc += 0.6 * np.sin(2 * np.pi * freq * (np.cos(angle) * xx + np.sin(angle) * yy) + 3 * acc)
    acc = (acc - acc.min()) / max(acc.max() - acc.min(), 1e-9)
    n_colors = int(rng.integers(2, 4))
    colors = rng.integers(0, 256, size=(n_colors, 3)).astype(np.float64)
    stops = np.linspace(0.0, 1.0, n_colors)
    rgb = np.stack([np.interp(acc, stops, colors[:, c]) for c in range(3)], axis=-1)
    return np.clip(np.round(rgb), 0, 255).astype(np.uint8)


def plane_to_mesh(
    size_mm: float, texture_repeats: float = 1.0
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Square table at z = 0 centred on the origin: vertices (4, 3) mm, faces (2, 3), uv (4, 2)."""
    if size_mm <= 0:
        raise ValueError(f"plane_to_mesh: size_mm must be > 0; got {size_mm}")
    h = size_mm / 2
    vertices = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) * texture_repeats
    return vertices, faces, uv


def yaw_to_matrix(yaw_rad: float) -> NDArray[np.float64]:
    """Rotation (3, 3) by ``yaw_rad`` about the world z axis."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def look_at_to_w2c(
    eye_mm: NDArray[np.float64], target_mm: NDArray[np.float64], up: NDArray[np.float64] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """OpenCV camera at ``eye_mm`` (3,) looking at ``target_mm`` (3,): R_w2c (3, 3), t_w2c (3,) mm.
    Rows of R_w2c are the camera's right, down and forward axes in world coordinates."""
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    forward = np.asarray(target_mm, dtype=np.float64) - np.asarray(eye_mm, dtype=np.float64)
    norm = np.linalg.norm(forward)
    if norm < 1e-9:
        raise ValueError("look_at_to_w2c: eye and target coincide")
    forward /= norm
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-9:
        raise ValueError("look_at_to_w2c: viewing direction is parallel to up")
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    R = np.stack([right, down, forward])
    return R, -R @ np.asarray(eye_mm, dtype=np.float64)


def rng_to_camera_w2c(
    rng: np.random.Generator,
    distance_mm: tuple[float, float],
    elevation_deg: tuple[float, float],
    target_jitter_mm: float,
    roll_deg: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Random camera on a hemisphere around the table centre, looking at a jittered point near it,
    with a small roll: R_w2c (3, 3), t_w2c (3,) mm."""
    dist = rng.uniform(*distance_mm)
    elev = np.radians(rng.uniform(*elevation_deg))
    azim = rng.uniform(0, 2 * np.pi)
    target = np.array([*rng.uniform(-target_jitter_mm, target_jitter_mm, size=2), rng.uniform(0, 40)])
    eye = target + dist * np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
    R, t = look_at_to_w2c(eye, target)
    roll = np.radians(rng.uniform(-roll_deg, roll_deg))
    c, s = np.cos(roll), np.sin(roll)
    R_roll = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # about the optical axis
    return R_roll @ R, R_roll @ t


def footprints_to_positions(
    rng: np.random.Generator, footprints_mm: list[NDArray[np.float64]], area_radius_mm: float,
    margin_mm: float = 4.0, cell_mm: float = 2.0, max_tries: int = 100,
) -> NDArray[np.float64]:
    """Table positions (N, 2) mm for object footprints (each a (K, 2) polygon in mm around the
    object's own origin, e.g. the xy convex hull of the rested, yawed mesh) such that no two
    footprints, grown by ``margin_mm``, overlap and every origin lies in a disc of radius
    ``area_radius_mm``. Rows are NaN for objects that found no free spot.

    Rejection sampling on an occupancy grid of ``cell_mm`` cells (exact polygons, unlike circles,
    let objects stand close together, which gives realistic occlusion); larger footprints first.
    """
    if not footprints_mm or any(np.asarray(f).ndim != 2 or np.asarray(f).shape[1] != 2 for f in footprints_mm):
        raise ValueError("footprints_to_positions: footprints_mm must be a non-empty list of (K, 2) polygons")
    polys = [np.asarray(f, dtype=np.float64) for f in footprints_mm]
    reach = max(float(np.abs(p).max()) for p in polys) + margin_mm + cell_mm
    half = int(np.ceil((area_radius_mm + reach) / cell_mm))
    occupied = np.zeros((2 * half + 1, 2 * half + 1), dtype=np.uint8)
    out = np.full((len(polys), 2), np.nan)
    areas = [float(np.ptp(p[:, 0]) * np.ptp(p[:, 1])) for p in polys]
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * int(np.ceil(margin_mm / cell_mm)) + 1,) * 2)
    for i in np.argsort(-np.asarray(areas), kind="stable"):  # one loop per object
        r_cells = int(np.ceil((np.abs(polys[i]).max() + margin_mm) / cell_mm)) + 1
        local = np.zeros((2 * r_cells + 1, 2 * r_cells + 1), dtype=np.uint8)
        pix = np.round(polys[i] / cell_mm + r_cells).astype(np.int32)
        cv2.fillConvexPoly(local, cv2.convexHull(pix), 1)
        grown = np.asarray(cv2.dilate(local, kernel), dtype=np.uint8)
        r = np.sqrt(rng.random(max_tries)) * area_radius_mm
        a = rng.uniform(0, 2 * np.pi, max_tries)
        cells = np.round(np.stack([r * np.cos(a), r * np.sin(a)], axis=1) / cell_mm).astype(np.int64) + half
        for cx, cy in cells:  # first free candidate wins; each test is one small array op
            window = occupied[cy - r_cells : cy + r_cells + 1, cx - r_cells : cx + r_cells + 1]
            if not np.any(window & grown):
                window |= local
                out[i] = (np.array([cx, cy]) - half) * cell_mm
                break
    return out


def rng_to_lights(rng: np.random.Generator, max_lights: int = 3) -> tuple[list[SceneLight], NDArray[np.float64]]:
    """Random lighting: one key directional light from the upper hemisphere, 0..max_lights-1 extra
    point lights above the table, a random colour temperature; returns (lights, ambient rgb (3,))."""
    tint = np.array([1.0, rng.uniform(0.9, 1.0), rng.uniform(0.75, 1.05)])
    tint = tint[rng.permutation(3)] if rng.random() < 0.2 else tint
    elev = np.radians(rng.uniform(35, 85))
    azim = rng.uniform(0, 2 * np.pi)
    key_dir = -np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
    lights = [SceneLight("directional", key_dir, tint * rng.uniform(0.5, 1.0))]
    for _ in range(int(rng.integers(0, max_lights))):
        pos = np.array([*rng.uniform(-800, 800, size=2), rng.uniform(400, 1500)])
        lights.append(SceneLight("point", pos, tint * rng.uniform(0.2, 0.6)))
    ambient = tint * rng.uniform(0.15, 0.4)
    return lights, ambient


def depth_to_noisy_depth(
    depth_mm: NDArray[np.float32], rng: np.random.Generator, config: DepthNoiseConfig
) -> NDArray[np.float32]:
    """Simulated sensor depth (H, W) float32 mm from a clean render (H, W) (0 = no surface):
    depth-dependent Gaussian noise, holes on depth discontinuities, random blob holes and dropout,
    and a maximum range. Invalid pixels are 0."""
    depth = np.asarray(depth_mm, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth_to_noisy_depth: depth_mm must be (H, W); got {depth.shape}")
    h, w = depth.shape
    valid = depth > 0
    z_m = depth.astype(np.float64) / 1000.0
    sigma = config.sigma_base_mm + config.sigma_quad_mm * z_m**2
    noisy = depth.astype(np.float64) + rng.standard_normal((h, w)) * sigma
    # Depth jumps: structured-light sensors lose the shadowed side of every silhouette edge.
    kernel = np.ones((3, 3), np.uint8)
    big = np.where(valid, depth, np.float32(config.max_range_mm * 2))
    jump = (cv2.dilate(depth, kernel) - cv2.erode(big, kernel)) > config.edge_jump_mm
    jump = cv2.dilate(jump.astype(np.uint8), kernel).astype(bool)
    drop = jump & (rng.random((h, w)) < config.edge_drop_prob)
    # Blobs: smooth random field thresholded at the requested area fraction.
    if config.blob_hole_fraction > 0:
        field = cv2.GaussianBlur(rng.standard_normal((h // 4, w // 4)), (0, 0), sigmaX=3.0)
        field = cv2.resize(field, (w, h), interpolation=cv2.INTER_LINEAR)
        drop |= field > np.quantile(field, 1.0 - config.blob_hole_fraction)
    drop |= rng.random((h, w)) < config.dropout_prob
    out = np.where(valid & ~drop & (noisy > 0) & (noisy <= config.max_range_mm), noisy, 0.0)
    return out.astype(np.float32)


def rgb_to_noisy_rgb(rgb: NDArray[np.uint8], rng: np.random.Generator, sigma: float = 2.0) -> NDArray[np.uint8]:
    """Add Gaussian sensor noise of std ``sigma`` (8-bit levels) to an (H, W, 3) uint8 image."""
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb_to_noisy_rgb: expected (H, W, 3) uint8; got {rgb.shape} {rgb.dtype}")
    noisy = rgb.astype(np.float64) + rng.standard_normal(rgb.shape) * sigma
    return np.clip(np.round(noisy), 0, 255).astype(np.uint8)


# ------------------------------------------------------------------------------------ placement


@dataclass(frozen=True)
class Placeable:
    """A mesh with its resting poses (P, 4, 4), their probabilities (P,) and, per pose, the xy
    convex hull (K, 2) mm of the rested mesh (its footprint on the table)."""

    render_id: int
    obj_id: int  # BOP id for targets, 0 for distractors
    stable_T: NDArray[np.float64]
    stable_p: NDArray[np.float64]
    footprints_mm: tuple[NDArray[np.float64], ...]


def model_to_placeable(model: DemoModel, render_id: int, obj_id: int) -> Placeable:
    """The model's stable resting poses (:func:`model_to_stable_poses`) with, per pose, the convex
    hull of its rested xy footprint."""
    T, p = model_to_stable_poses(model)
    pts = np.einsum("pij,vj->pvi", T[:, :2, :3], model.vertices_mm) + T[:, None, :2, 3]
    hulls = tuple(xy[ConvexHull(xy).vertices] for xy in pts)
    return Placeable(render_id, obj_id, T, p, hulls)


@dataclass(frozen=True)
class SceneItem:
    """One placed mesh: renderer id, BOP obj_id (0 = distractor), world pose R (3, 3), t (3,) mm."""

    render_id: int
    obj_id: int
    R_w: NDArray[np.float64]
    t_w_mm: NDArray[np.float64]


def rng_to_scene_items(
    rng: np.random.Generator, config: DemoConfig, targets: list[Placeable], distractors: list[Placeable]
) -> list[SceneItem]:
    """One scene: ``config.instances_per_object`` instances of every target and
    ``config.n_distractors`` random distractors, each in a random stable pose and yaw, placed on
    the table without overlapping footprints (items that find no free spot are left out). Targets
    come first, ordered by obj_id, then the distractors."""
    chosen: list[Placeable] = []
    for item in targets:
        chosen.extend([item] * int(rng.integers(config.instances_per_object[0], config.instances_per_object[1] + 1)))
    if distractors:
        n = int(rng.integers(config.n_distractors[0], config.n_distractors[1] + 1))
        chosen.extend(distractors[int(k)] for k in rng.integers(0, len(distractors), size=n))
    poses = [int(rng.choice(len(c.stable_p), p=c.stable_p)) for c in chosen]
    yaws = rng.uniform(0, 2 * np.pi, size=len(chosen))
    if not chosen:
        return []
    footprints = [c.footprints_mm[p] @ yaw_to_matrix(yaw)[:2, :2].T for c, p, yaw in zip(chosen, poses, yaws)]
    xy = footprints_to_positions(rng, footprints, config.area_radius_mm, margin_mm=config.placement_margin_mm)
    items = []
    for c, p, yaw, pos in zip(chosen, poses, yaws, xy):
        if np.isnan(pos[0]):
            continue  # no free spot on the table
        Rz = yaw_to_matrix(yaw)
        T = c.stable_T[p]
        items.append(SceneItem(c.render_id, c.obj_id, Rz @ T[:3, :3], Rz @ T[:3, 3] + np.array([*pos, 0.0])))
    # Targets first, ordered by obj_id (stable), then distractors: scene_gt lists only targets.
    return sorted(items, key=lambda it: (it.obj_id == 0, it.obj_id))
