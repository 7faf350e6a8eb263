"""Seeded miniatures of every BOP dataset of the registry, in that dataset's exact layout (floor 4).

:func:`write_miniature` writes ``<datasets_root>/<entry.dataset_folder>/`` for a registry name: tiny
models of every object id, the dataset camera file, one test scene (HOT3D: one Quest3 and one Aria scene)
with a few images at the true size, extension and folder of the evaluation stream, its annotations
(``scene_camera``, ``scene_gt``, ``scene_gt_info`` and the masks, with the stream's suffix) and the test
targets. :func:`write_perturbed_results` writes a seeded BOP19 CSV and a seeded BOP'22 COCO results file
for a miniature. Every dataset fact (object and symmetric ids, scene ids, sensors, sizes, extensions,
folders, suffixes, the BOP24 estimate cap) is read from :mod:`hipose_bop.dataset_registry`; nothing here
names a dataset. The oracle ``scripts/oracle/run_bop_toolkit_datasets.py`` scores the miniatures with the
BOP toolkit's own scripts; ``tests/eval/test_oracle_datasets.py`` compares our evaluation with it.

What a miniature holds:

- ``models/``, ``models_eval/`` (and ``models_<full_model_type>/``): one binary little-endian PLY triangle
  mesh per object id, 100-300 vertices (frustum, cylinder, box, n-gon prism for the registry's symmetric
  objects, with their ``symmetries_continuous`` / ``symmetries_discrete`` in ``models_info.json``; bumpy
  ellipsoids and irregular prisms for the others), 50-220 mm across. ``diameter`` is the largest distance
  between two vertices of the mesh as stored (float32), ``min_*`` / ``size_*`` its bounding box;
- the camera file ``entry.camera_filename()`` (the evaluation stream's intrinsics), where the dataset has one;
- ``<entry.test_split>/<scene>/``: per stream (the evaluation stream and, for multi-sensor datasets, one
  other: the sensor with the fewest pixels; HOT3D: another modality of the same headset) the images
  ``<folder>/<im_id:06d><ext>`` of every modality of the stream at the stream's true size (low-entropy
  seeded content with the visible objects painted in), depth as 16-bit PNG or TIF (``depth_scale`` 0.1
  or 1), ``scene_camera<suffix>.json``, ``scene_gt<suffix>.json``, ``scene_gt_info<suffix>.json``,
  ``mask<suffix>/`` and ``mask_visib<suffix>/``. The objects of a scene rest on a table (z = 0, seen from
  20-45 degrees of elevation, so they occlude each other); each image is another camera pose; the other
  stream is a rigidly attached second camera (its own intrinsics and size, a 6-15 cm baseline);
- ``test_targets_bop19.json`` (``enumerate_test_targets.py``: per image and object the number of GT with
  visib_fract >= 0.1) and ``test_targets_bop24.json`` (one ``{im_id, scene_id}`` per image with a target);
  where the toolkit reads them from another folder than the data (HB-S: ``hbs/`` beside ``hb/``, see
  :func:`targets_folder`), a copy goes there too.

Rendering: :class:`hipose_bop.render.raster.CpuDepthRenderer` (deterministic, exact BOP pixel
conventions), one object at a time on its window, composited with an analytic table; sensor depth gets
Gaussian noise (0.5 mm), 0.5 % missing pixels and the depth_scale quantisation, and the GT info is computed
from the depth as a reader loads it (raw x depth_scale in float32), with ``calc_gt_info.py``'s rules
(:func:`hipose_bop.data.gt_info.estimate_visib_mask_gt`, ``bop19`` mode, delta 15 mm, integer-pixel distance
images, boxes without +1, both boxes -1 when nothing is visible). Every object lies wholly inside every
image (so the 3W x 3H canvas of ``calc_gt_info.py`` equals the image window). Streams without depth use
the noise-free rendered depth for visibility.

HOT3D: the cameras are ``cam_model`` records (``CameraModelType.FISHEYE624``; Aria 15 parameters ``f, cx,
cy`` + 12 coefficients, Quest3 16 ``fx, fy, cx, cy`` + 12) with ``cam_R_w2c`` / ``cam_t_w2c``, no depth
files. Masks and visibility are rendered through the *pinhole approximation* (fx, fy, cx, cy) of the
fisheye, since the rasteriser is pinhole: they approximate what the fisheye sees (within a few pixels near
the centre); the BOP toolkit only reads these files (MSPD projects through the fisheye itself).

Byte-identical output for the same (name, seed, sizes) with the same libraries: every random draw comes from
a generator seeded by SHA-256 of (name, seed, purpose), JSON through
:func:`hipose_bop.data.io.save_json_atomic`, PNG / JPEG through imageio, TIF through the small baseline
writer below (uncompressed, one strip). The dataset folder is built beside the target and swapped in whole.
"""

from __future__ import annotations

import hashlib
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipose_bop.atomic import atomic_folder, atomic_write, write_bytes_atomic
from hipose_bop.data.gt_coco import binary_mask_to_rle
from hipose_bop.data.gt_info import calc_2d_bbox, estimate_visib_mask_gt
from hipose_bop.data.io import load_image, load_json, save_json_atomic, save_png_atomic
from hipose_bop.dataset_registry import DatasetEntry, dataset_entry, known_dataset_names
from hipose_bop.results import PoseEstimate, save_bop19_csv_atomic

__all__ = [
    "GT_VISIB_DELTA_MM",
    "RESULTS_METHOD",
    "UNKNOWN_OBJ_ID_OFFSET",
    "MiniatureStream",
    "miniature_entry",
    "miniature_streams",
    "write_miniature",
    "write_perturbed_results",
    "results_filenames",
    "write_tiff",
    "targets_folder",
    "IMAGE_EXTS",
    "image_content_digest",
]

GT_VISIB_DELTA_MM = 15.0  # calc_gt_info.py's default delta
RESULTS_METHOD = "gtpert"  # the method part of the results file names (no "_": inout.parse_result_filename)
UNKNOWN_OBJ_ID_OFFSET = 1000  # the unknown object of the results files: max(obj_ids) + this
DEPTH_NOISE_MM = 0.5
DEPTH_DROPOUT = 0.005
_TABLE_FAR_MM = 4000.0
_MARGIN_PX = 2.0
_DEFAULT_DISTANCE_MM = (450.0, 1000.0)  # camera-to-cluster distances where the registry has no depth range
# HOT3D's cameras are not in the registry (it has no camera-model fact): real HOT3D files give the Aria
# cameras as FISHEYE624 with one focal length (15 parameters, the toolkit's "Aria data hack") and the Quest3
# cameras with fx, fy (16 parameters). Sensors named here get 15, the others of a per-modality (BOP-H3) layout 16.
_SINGLE_FOCAL_FISHEYE_SENSORS = ("aria",)


# ----------------------------------------------------------------------------------------------- seeding
def _rng(name: str, seed: int, *purpose: object) -> np.random.Generator:
    """A generator seeded by SHA-256 of (name, seed, purpose): independent streams, stable across runs."""
    text = "|".join(str(p) for p in (name, seed, *purpose))
    return np.random.default_rng(int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little"))


def miniature_entry(name: str) -> DatasetEntry:
    entry = dataset_entry(name)
    if entry is None:
        raise ValueError(f"unknown BOP dataset {name!r}; the registry knows {', '.join(known_dataset_names())}")
    return entry


# ----------------------------------------------------------------------------------------------- streams
@dataclass(frozen=True)
class MiniatureStream:
    """One (sensor, modality set) of a scene: where its files go and what its camera is like.

    ``suffix`` is the annotation suffix (``""`` classic, ``_photoneo``, ``_gray1``); ``folders`` maps each
    written modality to its image folder and extension; ``fisheye`` marks HOT3D's ``cam_model`` cameras
    (``n_fisheye_params`` 15 for Aria, 16 for Quest3)."""

    sensor: str | None
    modality: str  # the evaluation modality of the stream (its image for masks and COCO)
    suffix: str
    size: tuple[int, int]  # (W, H)
    folders: tuple[tuple[str, str, str], ...]  # (modality, folder, ext)
    has_depth: bool
    is_eval: bool
    fisheye: bool = False
    n_fisheye_params: int = 0


def _classic_stream(entry: DatasetEntry, split: str, split_type: str | None, scene_id: int) -> MiniatureStream:
    folders = tuple((m, entry.image_folder(split, split_type, scene_id, m), entry.image_ext(m, split_type))
                    for m in entry.modalities)
    image_modality = next(m for m in entry.modalities if m != "depth")
    return MiniatureStream(None, image_modality, "", entry.eval_im_size(split, split_type, scene_id), folders,
                           "depth" in entry.modalities, True)


def _sensor_stream(entry: DatasetEntry, sensor: str, modality: str, is_eval: bool) -> MiniatureStream:
    spec = entry.sensor(sensor)
    modalities: tuple[str, ...]
    if spec.separate_annotations:  # HOT3D: one annotation set per modality, images in {modality}/
        modalities = (modality,)
    else:
        modalities = spec.modalities
    folders = tuple((m, spec.image_folder(m, entry.flat_image_folders), spec.exts[m]) for m in modalities)
    fisheye = spec.separate_annotations  # the BOP-H3 layout (HOT3D): cam_model fisheye cameras
    size = spec.im_size[modality]
    n_params = (15 if sensor in _SINGLE_FOCAL_FISHEYE_SENSORS else 16) if fisheye else 0
    return MiniatureStream(sensor, modality, spec.annotation_suffix(modality), (int(size[0]), int(size[1])), folders,
                           "depth" in modalities, is_eval, fisheye=fisheye, n_fisheye_params=n_params)


def miniature_streams(entry: DatasetEntry, scene_id: int) -> list[MiniatureStream]:
    """The streams a miniature writes in a test scene: the evaluation stream first, then (multi-sensor
    datasets) one other. The other is the sensor with the fewest pixels among the others (ties: the first
    in the registry); for per-modality annotations (HOT3D) another modality of the evaluation sensor."""
    split, split_type = "test", entry.test_split_type
    stream = entry.eval_stream(split, split_type, scene_id)
    if stream is None:
        return [_classic_stream(entry, split, split_type, scene_id)]
    sensor, modality = stream
    spec = entry.sensor(sensor)
    out = [_sensor_stream(entry, sensor, modality, True)]
    if spec.separate_annotations:
        other_modality = next(m for m in spec.modalities if m != modality)
        out.append(_sensor_stream(entry, sensor, other_modality, False))
    else:
        others = [s for s in entry.sensors if s.name != sensor]
        if others:
            best = min(others, key=lambda s: min(w * h for w, h in s.im_size.values()))
            best_modality = next(m for m in best.modalities if m != "depth")
            out.append(_sensor_stream(entry, best.name, best_modality, False))
    return out


def _test_scene_ids(entry: DatasetEntry, seed: int, n_scenes: int) -> list[int]:
    """n_scenes seeded test scene ids per evaluation stream (HOT3D: per headset)."""
    ids = entry.split_scene_ids("test", entry.test_split_type)
    if ids is None:
        raise ValueError(f"dataset {entry.name}: the registry lists no test scene ids")
    rng = _rng(entry.name, seed, "scenes")
    if entry.eval_streams:
        groups = [[s for s in ids if s in stream.scene_ids.get("test", ())] for stream in entry.eval_streams]
    else:
        groups = [list(ids)]
    chosen: list[int] = []
    for group in groups:
        k = min(n_scenes, len(group))
        chosen += [int(v) for v in rng.choice(group, size=k, replace=False)]
    return sorted(chosen)


# ----------------------------------------------------------------------------------------------- models
@dataclass(frozen=True)
class _Model:
    obj_id: int
    kind: str
    vertices_mm: NDArray[np.float64]  # (V, 3), float32-representable
    faces: NDArray[np.int64]  # (F, 3)
    info: dict[str, Any]  # models_info.json record

    @property
    def diameter_mm(self) -> float:
        return float(self.info["diameter"])


_SYMMETRIC_KINDS = ("frustum", "box", "cylinder", "prism")
_PLAIN_KINDS = ("blob", "irregular")


def _rot(axis: Sequence[float] | NDArray[np.float64], angle: float) -> NDArray[np.float64]:
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def _weld(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Merge bitwise-equal vertices (seams of a parametric surface) and drop degenerate faces."""
    uniq, inverse = np.unique(vertices, axis=0, return_inverse=True)
    faces = inverse.reshape(-1)[faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    return uniq, faces[keep]


def _revolve(profile: NDArray[np.float64], n_seg: int,
             n_sides: int | None = None) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """A closed surface of revolution about z: profile (P, 2) of (radius, z) from bottom to top, the caps
    closed by centre vertices; ``n_sides`` makes a regular prism (n_seg angles on a polygon)."""
    angles = np.linspace(0.0, 2.0 * math.pi, n_seg, endpoint=False)
    if n_sides is None:
        ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    else:  # points on a regular n-gon of circumradius 1, n_seg // n_sides per side
        corners = np.stack([np.cos(np.arange(n_sides + 1) * 2 * math.pi / n_sides),
                            np.sin(np.arange(n_sides + 1) * 2 * math.pi / n_sides)], axis=1)
        per_side = n_seg // n_sides
        ring = np.concatenate([corners[k] + (corners[k + 1] - corners[k]) * (np.arange(per_side) / per_side)[:, None]
                               for k in range(n_sides)])
        n_seg = len(ring)
    verts = [np.array([0.0, 0.0, profile[0, 1]])]
    for r, z in profile:
        verts += [np.array([r * c, r * s, z]) for c, s in ring]
    verts.append(np.array([0.0, 0.0, profile[-1, 1]]))
    V = np.array(verts)
    faces = []
    P = len(profile)
    for j in range(n_seg):
        jn = (j + 1) % n_seg
        faces.append((0, 1 + jn, 1 + j))  # bottom cap
        for i in range(P - 1):
            a, b = 1 + i * n_seg + j, 1 + i * n_seg + jn
            c, d = a + n_seg, b + n_seg
            faces += [(a, b, d), (a, d, c)]
        top = 1 + (P - 1) * n_seg
        faces.append((len(V) - 1, top + j, top + jn))
    return V, np.array(faces, dtype=np.int64)


def _box(size: NDArray[np.float64], n: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """An axis-aligned box centred at the origin, each face an n x n grid (shared seams welded)."""
    lin = [np.linspace(-s / 2.0, s / 2.0, n + 1) for s in size]
    verts: list[NDArray[np.float64]] = []
    faces: list[tuple[int, int, int]] = []
    for axis in range(3):
        u_ax, v_ax = [a for a in range(3) if a != axis]
        for side in (0, -1):
            base = len(verts)
            for i in range(n + 1):
                for j in range(n + 1):
                    p = np.zeros(3)
                    p[axis] = lin[axis][side]
                    p[u_ax], p[v_ax] = lin[u_ax][i], lin[v_ax][j]
                    verts.append(p)
            for i in range(n):
                for j in range(n):
                    a = base + i * (n + 1) + j
                    faces += [(a, a + n + 1, a + n + 2), (a, a + n + 2, a + 1)]
    return _weld(np.array(verts), np.array(faces, dtype=np.int64))


def _blob(radii: NDArray[np.float64], rng: np.random.Generator) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """A bumpy ellipsoid (no symmetry): lat-long grid, radius modulated by random low-order harmonics."""
    n_lat, n_lon = 10, 16
    theta = np.linspace(0.0, math.pi, n_lat + 1)[1:-1]
    phi = np.linspace(0.0, 2.0 * math.pi, n_lon, endpoint=False)
    coef = rng.normal(0.0, 0.08, size=(3, 3))
    verts = [np.array([0.0, 0.0, radii[2] * (1.0 + coef[0, 0])])]
    for t in theta:
        for p in phi:
            bump = 1.0 + coef[1, 0] * math.cos(p + coef[1, 1] * 7) * math.sin(2 * t) + coef[2, 0] * math.sin(
                2 * p + coef[2, 1]) * math.sin(t) + coef[0, 2] * math.cos(3 * t)
            verts.append(np.array([radii[0] * math.sin(t) * math.cos(p), radii[1] * math.sin(t) * math.sin(p),
                                   radii[2] * math.cos(t)]) * bump)
    verts.append(np.array([0.0, 0.0, -radii[2] * (1.0 - coef[0, 1])]))
    V = np.array(verts)
    faces = []
    for j in range(n_lon):
        jn = (j + 1) % n_lon
        faces.append((0, 1 + j, 1 + jn))
        for i in range(n_lat - 2):
            a, b = 1 + i * n_lon + j, 1 + i * n_lon + jn
            faces += [(a, a + n_lon, b + n_lon), (a, b + n_lon, b)]
        last = 1 + (n_lat - 2) * n_lon
        faces.append((len(V) - 1, last + jn, last + j))
    return V, np.array(faces, dtype=np.int64)


def _irregular(size: float, height: float, rng: np.random.Generator) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """An extruded irregular star polygon (no symmetry), 12 polygon points x 10 layers, slightly twisted."""
    n = 12
    angles = np.sort(rng.uniform(0.0, 2.0 * math.pi, n))
    radii = size / 2.0 * rng.uniform(0.45, 1.0, n)
    profile = np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
    layers = np.linspace(0.0, height, 10)
    twist = rng.uniform(-0.3, 0.3)
    verts = [np.array([0.0, 0.0, 0.0])]
    for k, z in enumerate(layers):
        R2 = _rot((0, 0, 1), twist * k / (len(layers) - 1))[:2, :2]
        verts += [np.array([*(R2 @ p), z]) for p in profile]
    verts.append(np.array([0.0, 0.0, height]))
    V = np.array(verts)
    faces = []
    for j in range(n):
        jn = (j + 1) % n
        faces.append((0, 1 + jn, 1 + j))
        for i in range(len(layers) - 1):
            a, b = 1 + i * n + j, 1 + i * n + jn
            faces += [(a, b, b + n), (a, b + n, a + n)]
        top = 1 + (len(layers) - 1) * n
        faces.append((len(V) - 1, top + j, top + jn))
    return V - np.array([0.0, 0.0, height / 2.0]), np.array(faces, dtype=np.int64)


def _pairwise_max(vertices: NDArray[np.float64]) -> float:
    diff = vertices[:, None, :] - vertices[None, :, :]
    return float(np.sqrt(np.max(np.einsum("ijk,ijk->ij", diff, diff))))


def _flat4(R: NDArray[np.float64], t: NDArray[np.float64]) -> list[float]:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return [float(v) for v in T.reshape(-1)]


def _make_model(entry: DatasetEntry, seed: int, obj_id: int, index: int) -> _Model:
    rng = _rng(entry.name, seed, "model", obj_id)
    symmetric = obj_id in entry.symmetric_obj_ids
    kinds = _SYMMETRIC_KINDS if symmetric else _PLAIN_KINDS
    kind = kinds[index % len(kinds)]
    extent = float(rng.uniform(50.0, 220.0))  # rough size across, mm
    sym_discrete: list[list[float]] = []
    sym_continuous: list[dict[str, list[float]]] = []
    offset = np.zeros(3)
    if kind == "frustum":  # continuous symmetry about z through an off-centre axis (offset)
        r0, r1 = extent * rng.uniform(0.2, 0.35), extent * rng.uniform(0.12, 0.3)
        height = extent * rng.uniform(0.5, 0.8)
        profile = np.array([[r0, 0.0], [0.5 * (r0 + r1) * 1.02, height / 3], [0.5 * (r0 + r1), 2 * height / 3],
                            [r1, height]])
        V, F = _revolve(profile, 32)
        offset = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), -height / 2.0]).round(1)
        V = V + offset
        sym_continuous.append({"axis": [0.0, 0.0, 1.0], "offset": [float(offset[0]), float(offset[1]), 0.0]})
    elif kind == "cylinder":  # continuous about z and a flip about x (top and bottom alike), centred
        r, height = extent * rng.uniform(0.2, 0.35), extent * rng.uniform(0.4, 0.8)
        profile = np.stack([np.full(4, r), np.linspace(-height / 2, height / 2, 4)], axis=1)
        V, F = _revolve(profile, 30)
        sym_continuous.append({"axis": [0.0, 0.0, 1.0], "offset": [0.0, 0.0, 0.0]})
        sym_discrete.append(_flat4(np.diag([1.0, -1.0, -1.0]), np.zeros(3)))
    elif kind == "box":  # three 180-degree turns; z from 0 to c, so the turns about x and y translate
        size = np.sort(extent * rng.uniform(0.35, 0.7, 3))[::-1].copy()
        V, F = _box(size, 5)
        V = V + np.array([0.0, 0.0, size[2] / 2.0])
        c = float(np.float32(V[:, 2].max()))
        sym_discrete += [_flat4(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, c])),
                         _flat4(np.diag([-1.0, 1.0, -1.0]), np.array([0.0, 0.0, c])),
                         _flat4(np.diag([-1.0, -1.0, 1.0]), np.zeros(3))]
    elif kind == "prism":  # regular n-gon prism: n - 1 turns about z
        n_sides = int(rng.choice([3, 4, 6]))
        r, height = extent * rng.uniform(0.25, 0.4), extent * rng.uniform(0.3, 0.6)
        profile = np.stack([np.full(5, r), np.linspace(-height / 2, height / 2, 5)], axis=1)
        V, F = _revolve(profile, 36, n_sides=n_sides)
        for k in range(1, n_sides):
            sym_discrete.append(_flat4(_rot((0, 0, 1), 2 * math.pi * k / n_sides), np.zeros(3)))
    elif kind == "blob":
        V, F = _blob(extent / 2.0 * rng.uniform(0.5, 1.0, 3), rng)
    else:
        V, F = _irregular(extent, extent * rng.uniform(0.3, 0.7), rng)
    V = V.astype(np.float32).astype(np.float64)  # the mesh as stored
    lo, hi = V.min(axis=0), V.max(axis=0)
    info: dict[str, Any] = {"diameter": _pairwise_max(V)}
    for k, axis in enumerate("xyz"):
        info[f"min_{axis}"] = float(lo[k])
        info[f"size_{axis}"] = float(hi[k] - lo[k])
    if sym_discrete:
        info["symmetries_discrete"] = sym_discrete
    if sym_continuous:
        info["symmetries_continuous"] = sym_continuous
    return _Model(obj_id, kind, V, F, info)


def _vertex_normals(V: NDArray[np.float64], F: NDArray[np.int64]) -> NDArray[np.float64]:
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    out = np.zeros_like(V)
    for k in range(3):
        np.add.at(out, F[:, k], n)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.where(norm > 0, norm, 1.0)


def _ply_bytes(model: _Model, with_colors: bool, comment: str) -> bytes:
    """Binary little-endian PLY: float x y z nx ny nz [uchar red green blue], faces as uchar/int lists."""
    V, F = model.vertices_mm, model.faces
    normals = _vertex_normals(V, F)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if with_colors:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vert = np.zeros(len(V), dtype=fields)
    for k, axis in enumerate("xyz"):
        vert[axis] = V[:, k]
        vert["n" + axis] = normals[:, k]
    if with_colors:
        shade = (96 + 120 * (V - V.min(0)) / np.maximum(np.ptp(V, axis=0), 1e-9)).astype(np.uint8)
        vert["red"], vert["green"], vert["blue"] = shade[:, 0], shade[:, 1], shade[:, 2]
    face = np.zeros(len(F), dtype=[("n", "u1"), ("a", "<i4"), ("b", "<i4"), ("c", "<i4")])
    face["n"] = 3
    face["a"], face["b"], face["c"] = F[:, 0], F[:, 1], F[:, 2]
    header = ["ply", "format binary_little_endian 1.0", f"comment {comment}", f"element vertex {len(V)}"]
    header += [f"property {'float' if t == '<f4' else 'uchar'} {n}" for n, t in fields]
    header += [f"element face {len(F)}", "property list uchar int vertex_indices", "end_header"]
    return ("\n".join(header) + "\n").encode("ascii") + vert.tobytes() + face.tobytes()


# ----------------------------------------------------------------------------------------------- images
def write_tiff(path: str | Path, image: NDArray[Any]) -> Path:
    """Baseline TIFF of a 2-D uint8 or uint16 image (uncompressed, one strip, little endian), atomically.

    What ``imageio`` / ``tifffile`` / Pillow read as the same array; written by hand so the bytes do not
    depend on an encoder's version."""
    arr = np.ascontiguousarray(image)
    if arr.ndim != 2 or arr.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"write_tiff: expected a 2-D uint8 or uint16 image; got {arr.dtype} {arr.shape}")
    h, w = arr.shape
    bits = 8 * arr.dtype.itemsize
    data = arr.astype(arr.dtype.newbyteorder("<")).tobytes()
    entries = [(256, 4, w), (257, 4, h), (258, 3, bits), (259, 3, 1), (262, 3, 1), (273, 4, 0),
               (277, 3, 1), (278, 4, h), (279, 4, len(data)), (284, 3, 1), (339, 3, 1)]
    ifd_offset = 8
    data_offset = ifd_offset + 2 + 12 * len(entries) + 4
    ifd = struct.pack("<H", len(entries))
    for tag, typ, value in entries:
        value = data_offset if tag == 273 else value
        packed = struct.pack("<HH", value, 0) if typ == 3 else struct.pack("<I", value)
        ifd += struct.pack("<HHI", tag, typ, 1) + packed
    blob = b"II" + struct.pack("<HI", 42, ifd_offset) + ifd + struct.pack("<I", 0) + data
    return write_bytes_atomic(path, blob)


IMAGE_EXTS = (".png", ".tif", ".tiff", ".jpg", ".jpeg")


def image_content_digest(path: str | Path) -> str:
    """SHA-256 of an image's decoded pixels (dtype, shape, bytes): equal for two encodings of one image
    (another zlib or Pillow build), so a digest check can tell a re-encoding from a generator change."""
    image = load_image(path)
    return hashlib.sha256(f"{image.dtype.str}{image.shape}".encode() + image.tobytes()).hexdigest()


def _save_image(path: Path, image: NDArray[Any]) -> None:
    ext = path.suffix.lower()
    if ext == ".png":  # zlib level 1: the sensor noise of large depth images makes level 6 slow
        import imageio.v2 as imageio  # lazy, as the data layer's writers

        with atomic_write(path, "wb") as handle:
            imageio.imwrite(handle, np.asarray(image), format="png", compress_level=1)
    elif ext in (".tif", ".tiff"):
        write_tiff(path, image)
    elif ext in (".jpg", ".jpeg"):
        import imageio.v2 as imageio  # lazy, as the data layer's writers

        with atomic_write(path, "wb") as handle:
            imageio.imwrite(handle, np.asarray(image), format="jpeg", quality=90)
    else:
        raise ValueError(f"{path}: no writer for image extension {ext!r}")


def _background(rng: np.random.Generator, width: int, height: int, channels: int) -> NDArray[np.uint8]:
    """Low-entropy content (16 px blocks of seeded grey levels): cheap to compress at any size."""
    block = 16
    small = rng.integers(40, 200, size=(height // block + 1, width // block + 1, channels), dtype=np.uint8)
    big = np.repeat(np.repeat(small, block, axis=0), block, axis=1)[:height, :width]
    return big if channels > 1 else big[:, :, 0]


# ----------------------------------------------------------------------------------------------- cameras
def _look_at(position: NDArray[np.float64], target: NDArray[np.float64], roll: float) -> NDArray[np.float64]:
    """World-to-camera rotation of an OpenCV camera (x right, y down, z forward) at ``position``."""
    z = target - position
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.array([0.0, 0.0, 1.0]))
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return _rot((0, 0, 1), roll) @ R


@dataclass(frozen=True)
class _Camera:
    K: NDArray[np.float64]  # pinhole (for HOT3D: the fisheye's pinhole part, used for rendering)
    size: tuple[int, int]
    fisheye_params: tuple[float, ...] = ()

    def record(self, R_w2c: NDArray[np.float64], t_w2c: NDArray[np.float64], depth_scale: float | None,
               n_fisheye: int) -> dict[str, Any]:
        rec: dict[str, Any]
        if self.fisheye_params:
            fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
            head = [fx, cx, cy] if n_fisheye == 15 else [fx, fy, cx, cy]
            rec = {"cam_model": {"image_height": int(self.size[1]), "image_width": int(self.size[0]),
                                 "projection_model_type": "CameraModelType.FISHEYE624",
                                 "projection_params": [float(v) for v in (*head, *self.fisheye_params)]}}
        else:
            rec = {"cam_K": [float(v) for v in self.K.reshape(-1)]}
            if depth_scale is not None:
                rec["depth_scale"] = float(depth_scale)
        rec["cam_R_w2c"] = [float(v) for v in R_w2c.reshape(-1)]
        rec["cam_t_w2c"] = [float(v) for v in t_w2c.reshape(-1)]
        return rec


def _make_camera(stream: MiniatureStream, rng: np.random.Generator) -> _Camera:
    w, h = stream.size
    if stream.fisheye:
        f = round(float(w * rng.uniform(0.42, 0.5)), 3)
        K = np.array([[f, 0.0, round(w / 2 + rng.uniform(-4, 4), 3)], [0.0, f, round(h / 2 + rng.uniform(-4, 4), 3)],
                      [0.0, 0.0, 1.0]])
        coeffs = np.concatenate([rng.uniform(-0.05, 0.05, 6), rng.uniform(-5e-4, 5e-4, 2), rng.uniform(-5e-4, 5e-4, 4)])
        return _Camera(K, stream.size, tuple(round(float(c), 7) for c in coeffs))
    fx = round(float(w * rng.uniform(0.8, 1.3)), 3)
    fy = round(fx * float(rng.uniform(0.995, 1.005)), 3)
    cx = round(float(w / 2 + rng.uniform(-0.02, 0.02) * w), 3)
    cy = round(float(h / 2 + rng.uniform(-0.02, 0.02) * h), 3)
    return _Camera(np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), stream.size)


# ----------------------------------------------------------------------------------------------- scenes
@dataclass(frozen=True)
class _Instance:
    obj_id: int
    R_m2w: NDArray[np.float64]
    t_m2w: NDArray[np.float64]


def _place_instances(entry: DatasetEntry, models: dict[int, _Model], rng: np.random.Generator) -> list[_Instance]:
    """3-5 instances resting on the table (z = 0) in a tight cluster around the origin; one object repeated."""
    n = int(rng.integers(3, 6))
    obj_ids = list(entry.obj_ids)
    n_distinct = max(1, min(len(obj_ids), n - 1))
    distinct = [int(o) for o in rng.choice(obj_ids, size=n_distinct, replace=False)]
    chosen = distinct + [distinct[int(rng.integers(0, len(distinct)))]] * (n - n_distinct)
    instances: list[_Instance] = []
    positions: list[tuple[NDArray[np.float64], float]] = []
    for obj_id in chosen:
        model = models[obj_id]
        d = model.diameter_mm
        rest = [np.eye(3), _rot((1, 0, 0), math.pi / 2), _rot((0, 1, 0), math.pi / 2)][int(rng.integers(0, 3))]
        R = _rot((0, 0, 1), float(rng.uniform(0, 2 * math.pi))) @ rest
        radius = 0.0 if not positions else 0.6 * d
        for _attempt in range(400):
            ang = rng.uniform(0, 2 * math.pi)
            p = np.array([math.cos(ang), math.sin(ang)]) * rng.uniform(0, radius)
            if all(np.linalg.norm(p - q) >= 0.45 * (d + dq) for q, dq in positions):
                break
            radius += 0.02 * d
        positions.append((p, d))
        z = -float((model.vertices_mm @ R.T)[:, 2].min())
        instances.append(_Instance(obj_id, R, np.array([p[0], p[1], z])))
    centre = np.mean([inst.t_m2w for inst in instances], axis=0)
    centre[2] = 0.0
    return [_Instance(i.obj_id, i.R_m2w, i.t_m2w - centre) for i in instances]


def _inside(models: dict[int, _Model], instances: Sequence[_Instance], R_w2c: NDArray[np.float64],
            t_w2c: NDArray[np.float64], cam: _Camera) -> bool:
    """Every instance wholly in front of the camera and inside the image (no truncation)."""
    w, h = cam.size
    for inst in instances:
        pts = (models[inst.obj_id].vertices_mm @ inst.R_m2w.T + inst.t_m2w) @ R_w2c.T + t_w2c
        if pts[:, 2].min() < 100.0:
            return False
        uv = pts @ cam.K.T
        u, v = uv[:, 0] / uv[:, 2], uv[:, 1] / uv[:, 2]
        if u.min() < _MARGIN_PX or v.min() < _MARGIN_PX or u.max() > w - _MARGIN_PX or v.max() > h - _MARGIN_PX:
            return False
    return True


def _sample_views(entry: DatasetEntry, models: dict[int, _Model], instances: Sequence[_Instance],
                  cams: Sequence[_Camera], n_images: int, rng: np.random.Generator
                  ) -> list[list[tuple[NDArray[np.float64], NDArray[np.float64]]]]:
    """Per image, the (R_w2c, t_w2c) of every stream: the first looks at the cluster from 20-45 degrees of
    elevation; the others are rigidly offset from it (a fixed rig per scene)."""
    lo, hi = entry.depth_range_mm or _DEFAULT_DISTANCE_MM
    rigs = [(np.eye(3), np.zeros(3))]
    for _ in cams[1:]:
        R_off = _rot(rng.normal(size=3), math.radians(float(rng.uniform(2, 6))))
        t_off = np.array([rng.uniform(60, 150) * rng.choice([-1, 1]), rng.uniform(-30, 30), rng.uniform(-20, 20)])
        rigs.append((R_off, t_off))
    views = []
    for _ in range(n_images):
        scale = 1.0
        for attempt in range(2000):
            if attempt and attempt % 50 == 0:
                scale *= 1.08
            dist = float(rng.uniform(lo, hi)) * scale
            az, el = rng.uniform(0, 2 * math.pi), math.radians(float(rng.uniform(20, 45)))
            target = np.array([rng.uniform(-15, 15), rng.uniform(-15, 15), rng.uniform(0, 40)])
            pos = target + dist * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
            R = _look_at(pos, target, float(rng.uniform(-0.15, 0.15)))
            t = -R @ pos
            poses = [(R_off @ R, R_off @ t + t_off) for R_off, t_off in rigs]
            if all(_inside(models, instances, Rc, tc, cam) for (Rc, tc), cam in zip(poses, cams)):
                views.append(poses)
                break
        else:
            raise RuntimeError(f"{entry.name}: no camera pose keeps every object inside the image")
    return views


def _table_depth(cam: _Camera, R_w2c: NDArray[np.float64], t_w2c: NDArray[np.float64]) -> NDArray[np.float32]:
    """Depth (H, W) in mm of the table plane z = 0 along each pixel centre's ray; 0 above the horizon and
    beyond ``_TABLE_FAR_MM``."""
    w, h = cam.size
    # camera depth Z of the plane along the ray K^-1 [u, v, 1]: Z = -c_z / (r3 . K^-1 [u, v, 1]), with c the
    # camera centre in the world and r3 the world z row of R_c2w
    centre_z = float(-(R_w2c.T @ t_w2c)[2])
    a, b, c = R_w2c.T[2] @ np.linalg.inv(cam.K)
    u = (np.arange(w, dtype=np.float32) + np.float32(0.5)) * np.float32(a)
    v = (np.arange(h, dtype=np.float32) + np.float32(0.5)) * np.float32(b) + np.float32(c)
    dz = u[None, :] + v[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.float32(-centre_z) / dz
    depth[(dz >= 0) | (depth > _TABLE_FAR_MM)] = 0.0
    return depth


def _dist(depth: NDArray[Any], K: NDArray[np.float64], x0: int, y0: int) -> NDArray[np.float64]:
    """``misc.depth_im_to_dist_im_fast`` on a window at (x0, y0): integer pixel coordinates of the image."""
    h, w = depth.shape
    xs = (np.arange(x0, x0 + w) - K[0, 2]) / K[0, 0]
    ys = (np.arange(y0, y0 + h) - K[1, 2]) / K[1, 1]
    d = depth.astype(np.float64)
    return np.sqrt((xs[None, :] * d) ** 2 + (ys[:, None] * d) ** 2 + d**2)


@dataclass
class _Rendered:
    """One image of one stream: GT poses, GT info, masks (full size) and the depth a reader loads."""

    gts: list[dict[str, Any]]
    infos: list[dict[str, Any]]
    masks: list[NDArray[np.bool_]]
    masks_visib: list[NDArray[np.bool_]]
    depth_raw: NDArray[np.uint16] | None


def _render_image(renderer: Any, models: dict[int, _Model], instances: Sequence[_Instance], cam: _Camera,
                  R_w2c: NDArray[np.float64], t_w2c: NDArray[np.float64], depth_scale: float | None,
                  rng: np.random.Generator) -> _Rendered:
    w, h = cam.size
    crops = []
    gts = []
    for inst in instances:
        R = R_w2c @ inst.R_m2w
        t = R_w2c @ inst.t_m2w + t_w2c
        crop, (x0, y0) = renderer.render_depth_roi(inst.obj_id, R, t, cam.K, im_size=(w, h))
        crops.append((crop, x0, y0))
        gts.append({"cam_R_m2c": [float(v) for v in R.reshape(-1)], "cam_t_m2c": [float(v) for v in t.reshape(-1)],
                    "obj_id": int(inst.obj_id)})
    scene = np.zeros((h, w), np.float32)
    for crop, x0, y0 in crops:
        region = scene[y0:y0 + crop.shape[0], x0:x0 + crop.shape[1]]
        closer = (crop > 0) & ((region == 0) | (crop < region))
        region[closer] = crop[closer]
    depth_raw = None
    if depth_scale is not None:  # a depth sensor: table, noise, missing pixels, quantisation
        table = _table_depth(cam, R_w2c, t_w2c)
        scene = np.where((table > 0) & ((scene == 0) | (table < scene)), table, scene)
        noisy = scene + rng.standard_normal(size=scene.shape, dtype=np.float32) * np.float32(DEPTH_NOISE_MM)
        noisy[(scene == 0) | (rng.random(size=scene.shape, dtype=np.float32) < DEPTH_DROPOUT)] = 0.0
        depth_raw = np.clip(np.round(noisy / np.float32(depth_scale)), 0, 65535).astype(np.uint16)
        loaded = depth_raw.astype(np.float32) * np.float32(depth_scale)  # as a reader loads it
    else:
        loaded = scene
    infos, masks, masks_visib = [], [], []
    for crop, x0, y0 in crops:
        ch, cw = crop.shape
        mask_roi = crop > 0
        test = loaded[y0:y0 + ch, x0:x0 + cw]
        dist_test = _dist(test, cam.K, x0, y0)
        dist_gt = _dist(crop, cam.K, x0, y0)
        visib_roi = estimate_visib_mask_gt(dist_test, dist_gt, GT_VISIB_DELTA_MM, "bop19")
        px_all = int(mask_roi.sum())
        px_valid = int((dist_test[mask_roi] > 0).sum())
        px_visib = int(visib_roi.sum())
        if px_visib > 0:
            ys, xs = np.nonzero(mask_roi)
            bbox_obj = calc_2d_bbox(xs + x0, ys + y0)
            ys, xs = np.nonzero(visib_roi)
            bbox_visib = calc_2d_bbox(xs + x0, ys + y0)
        else:
            bbox_obj = bbox_visib = (-1, -1, -1, -1)
        infos.append({"bbox_obj": [int(v) for v in bbox_obj], "bbox_visib": [int(v) for v in bbox_visib],
                      "px_count_all": px_all, "px_count_valid": px_valid, "px_count_visib": px_visib,
                      "visib_fract": px_visib / float(px_all) if px_all > 0 else 0.0})
        full = np.zeros((h, w), bool)
        full[y0:y0 + ch, x0:x0 + cw] = mask_roi
        masks.append(full)
        full_visib = np.zeros((h, w), bool)
        full_visib[y0:y0 + ch, x0:x0 + cw] = visib_roi
        masks_visib.append(full_visib)
    return _Rendered(gts, infos, masks, masks_visib, depth_raw)


def _image_content(modality: str, rendered: _Rendered, instances: Sequence[_Instance], size: tuple[int, int],
                   rng: np.random.Generator) -> NDArray[np.uint8]:
    w, h = size
    channels = 3 if modality == "rgb" else 1
    image = _background(rng, w, h, channels)
    for inst, visib in zip(instances, rendered.masks_visib):
        tone = (37 * inst.obj_id + 90) % 200 + 40
        colour = np.array([tone, (tone * 7) % 256, (tone * 13) % 256], dtype=np.uint8)[:channels]
        image[visib] = colour if channels > 1 else colour[0]
    return image


def _targets(scenes: dict[int, dict[int, _Rendered]]) -> tuple[list[dict[str, int]], list[dict[str, int]]]:
    """``enumerate_test_targets.py`` (visib_fract >= 0.1, objects in first-seen order) and the BOP24 list."""
    bop19, bop24 = [], []
    for scene_id in sorted(scenes):
        for im_id in sorted(scenes[scene_id]):
            rendered = scenes[scene_id][im_id]
            counts: dict[int, int] = {}
            for gt, info in zip(rendered.gts, rendered.infos):
                if info["visib_fract"] >= 0.1:
                    counts[gt["obj_id"]] = counts.get(gt["obj_id"], 0) + 1
            bop19 += [{"im_id": im_id, "inst_count": n, "obj_id": o, "scene_id": scene_id} for o, n in counts.items()]
            if counts:
                bop24.append({"im_id": im_id, "scene_id": scene_id})
    return bop19, bop24


# ----------------------------------------------------------------------------------------------- writer
def write_miniature(datasets_root: str | Path, name: str, seed: int = 0, n_scenes: int = 1,
                    images_per_scene: int = 2) -> Path:
    """Write the miniature of registry dataset ``name`` to ``datasets_root/<entry.dataset_folder>/``
    (replacing what is there, swapped in whole) and return that folder. See the module docstring.

    ``n_scenes``: test scenes per evaluation stream (HOT3D: per headset); ``images_per_scene``: images of
    each scene (every stream of a scene has the same image ids)."""
    from hipose_bop.render.raster import CpuDepthRenderer  # lazy: Numba loads on the first render

    entry = miniature_entry(name)
    if n_scenes < 1 or images_per_scene < 1:
        raise ValueError(f"write_miniature: n_scenes and images_per_scene must be >= 1; got {n_scenes}, "
                         f"{images_per_scene}")
    final = Path(datasets_root) / entry.dataset_folder
    models = {int(o): _make_model(entry, seed, int(o), k) for k, o in enumerate(entry.obj_ids)}
    renderer = CpuDepthRenderer(64, 64)
    for obj_id, model in models.items():
        renderer.add_object(obj_id, model.vertices_mm, model.faces)
    scene_ids = _test_scene_ids(entry, seed, n_scenes)
    depth_scale = float(_rng(entry.name, seed, "depth_scale").choice([0.1, 1.0]))
    split_dir_name = entry.test_split
    eval_scenes: dict[int, dict[int, _Rendered]] = {}
    first_camera: tuple[_Camera, MiniatureStream] | None = None
    with atomic_folder(final) as stage:
        info = {str(o): m.info for o, m in models.items()}
        model_folders = ["models", "models_eval"]
        if entry.full_model_type:
            model_folders.append(f"models_{entry.full_model_type}")
        for folder in model_folders:
            for obj_id, model in models.items():
                comment = f"hipose_bop miniature {entry.name} seed {seed} obj {obj_id} ({model.kind})"
                write_bytes_atomic(stage / folder / f"obj_{obj_id:06d}.ply",
                                   _ply_bytes(model, folder != "models_eval", comment))
            save_json_atomic(stage / folder / "models_info.json", info)
        for scene_id in scene_ids:
            rng = _rng(entry.name, seed, "scene", scene_id)
            streams = miniature_streams(entry, scene_id)
            # one camera per stream for the whole dataset, as a real sensor
            cams = [_make_camera(s, _rng(entry.name, seed, "camera", s.sensor, s.modality)) for s in streams]
            if first_camera is None:
                first_camera = (cams[0], streams[0])
            instances = _place_instances(entry, models, rng)
            im_ids = sorted(int(v) for v in rng.choice(np.arange(0, 400), size=images_per_scene, replace=False))
            views = _sample_views(entry, models, instances, cams, images_per_scene, rng)
            scene_dir = stage / split_dir_name / f"{scene_id:06d}"
            for k, (stream, cam) in enumerate(zip(streams, cams)):
                scale = depth_scale if stream.has_depth else None
                cameras, gts, gt_infos = {}, {}, {}
                for im_id, poses in zip(im_ids, views):
                    R_w2c, t_w2c = poses[k]
                    img_rng = _rng(entry.name, seed, "image", scene_id, stream.suffix, im_id)
                    rendered = _render_image(renderer, models, instances, cam, R_w2c, t_w2c, scale, img_rng)
                    cameras[im_id] = cam.record(R_w2c, t_w2c, None if stream.fisheye else depth_scale,
                                                stream.n_fisheye_params)
                    gts[im_id], gt_infos[im_id] = rendered.gts, rendered.infos
                    for modality, folder, ext in stream.folders:
                        path = scene_dir / folder / f"{im_id:06d}{ext}"
                        if modality == "depth":
                            assert rendered.depth_raw is not None
                            _save_image(path, rendered.depth_raw)
                        else:
                            _save_image(path, _image_content(modality, rendered, instances, stream.size, img_rng))
                    for gt_idx, (mask, visib) in enumerate(zip(rendered.masks, rendered.masks_visib)):
                        stem = f"{im_id:06d}_{gt_idx:06d}.png"
                        save_png_atomic(scene_dir / f"mask{stream.suffix}" / stem, mask.astype(np.uint8) * 255)
                        save_png_atomic(scene_dir / f"mask_visib{stream.suffix}" / stem, visib.astype(np.uint8) * 255)
                    if stream.is_eval:
                        eval_scenes.setdefault(scene_id, {})[im_id] = rendered
                save_json_atomic(scene_dir / f"scene_camera{stream.suffix}.json", cameras)
                save_json_atomic(scene_dir / f"scene_gt{stream.suffix}.json", gts)
                save_json_atomic(scene_dir / f"scene_gt_info{stream.suffix}.json", gt_infos)
        camera_name = entry.camera_filename(entry.test_split_type)
        if camera_name is not None and first_camera is not None:
            cam, stream = first_camera
            record = {"cx": float(cam.K[0, 2]), "cy": float(cam.K[1, 2]), "fx": float(cam.K[0, 0]),
                      "fy": float(cam.K[1, 1]), "height": int(stream.size[1]), "width": int(stream.size[0])}
            if stream.has_depth:
                record["depth_scale"] = depth_scale
            save_json_atomic(stage / camera_name, record)
        bop19, bop24 = _targets(eval_scenes)
        save_json_atomic(stage / "test_targets_bop19.json", bop19)
        save_json_atomic(stage / "test_targets_bop24.json", bop24)
    base = targets_folder(datasets_root, name)
    if base != final:  # the toolkit's base_path: <root>/<name>/, where it reads the targets (hbs)
        with atomic_folder(base) as stage:
            save_json_atomic(stage / "test_targets_bop19.json", bop19)
            save_json_atomic(stage / "test_targets_bop24.json", bop24)
    return final


def targets_folder(datasets_root: str | Path, name: str) -> Path:
    """Where the BOP toolkit reads a dataset's targets files: ``dataset_params``' ``base_path``,
    ``<root>/<name>/``, taken before the name is mapped to its folder. For every dataset but one it is the
    dataset folder; HB-S keeps its data in ``hb/`` but its targets in ``hbs/``, so a miniature writes the
    targets into both."""
    return Path(datasets_root) / miniature_entry(name).name


# ----------------------------------------------------------------------------------------------- results
def results_filenames(name: str, method: str = RESULTS_METHOD) -> tuple[str, str]:
    """(BOP19 CSV, COCO JSON) file names as ``inout.parse_result_filename`` reads them:
    ``<method>_<dataset>-test.csv`` (the toolkit adds the default split type itself)."""
    return f"{method}_{name}-test.csv", f"{method}_{name}-test.json"


@dataclass(frozen=True)
class _GtImage:
    scene_id: int
    im_id: int
    size: tuple[int, int]
    gts: list[dict[str, Any]]
    infos: list[dict[str, Any]]
    mask_visib_paths: list[Path]


def _read_eval_images(dataset_dir: Path, entry: DatasetEntry) -> list[_GtImage]:
    """The evaluation stream's GT of every image of the BOP24 targets (the files just written)."""
    targets = load_json(dataset_dir / "test_targets_bop24.json")
    split_dir = dataset_dir / entry.test_split
    cache: dict[int, tuple[Any, Any, str]] = {}
    out = []
    for record in targets:
        scene_id, im_id = int(record["scene_id"]), int(record["im_id"])
        if scene_id not in cache:
            suffix = entry.annotation_suffix("test", entry.test_split_type, scene_id)
            scene_dir = split_dir / f"{scene_id:06d}"
            cache[scene_id] = (load_json(scene_dir / f"scene_gt{suffix}.json", keys_to_int=True),
                               load_json(scene_dir / f"scene_gt_info{suffix}.json", keys_to_int=True), suffix)
        gt, info, suffix = cache[scene_id]
        size = entry.eval_im_size("test", entry.test_split_type, scene_id)
        masks = [split_dir / f"{scene_id:06d}" / f"mask_visib{suffix}" / f"{im_id:06d}_{k:06d}.png"
                 for k in range(len(gt[im_id]))]
        out.append(_GtImage(scene_id, im_id, (int(size[0]), int(size[1])), gt[im_id], info[im_id], masks))
    return out


def _perturb(R: NDArray[np.float64], t: NDArray[np.float64], diameter: float, rng: np.random.Generator
             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A GT-perturbed pose: half fine (up to 4 degrees, ~3 mm), half coarse (up to 25 degrees, up to
    0.12 diameter), so the scores spread over every threshold of MSSD (also in mm), MSPD and VSD."""
    if rng.uniform() < 0.5:
        angle, sigma = float(rng.uniform(0.0, 4.0)), float(rng.uniform(0.0, 3.0))
    else:
        angle, sigma = float(rng.uniform(0.0, 25.0)), float(rng.uniform(0.0, 0.12)) * diameter
    R_e = _rot(rng.normal(size=3), math.radians(angle)) @ R
    t_e = t + rng.normal(size=3) * sigma
    return R_e, t_e


def write_perturbed_results(datasets_root: str | Path, name: str, results_dir: str | Path, seed: int = 0,
                            method: str = RESULTS_METHOD) -> tuple[Path, Path]:
    """Write a seeded BOP19 CSV and a seeded BOP'22 COCO results file for the miniature of ``name`` in
    ``datasets_root`` (written by :func:`write_miniature`) into ``results_dir``; returns their paths.

    CSV (per image of the targets, one time per image): 1-2 GT-perturbed estimates per GT (half within 4
    degrees and ~3 mm, half up to 25 degrees and 0.12 diameter; the second one is a duplicate that becomes
    a false positive), ~10 % missed GT, an exact duplicate row, 2 random false positives of present objects, an
    object of the dataset absent from the image, an unknown object id (max id + 1000), scores with two
    decimals (ties), and in the first image ``entry.bop24_max_estimates_per_image + 5`` estimates in all
    (low, tied scores: the BOP24 cap cuts inside a tie).

    COCO (segmentation RLE + bbox): visible masks shifted by up to 3 px, some replaced by their box,
    boxes jittered (some inconsistent with the mask), ~15 % missed, ~10 % wrong category, duplicates,
    1-3 random square false positives per image (some small), compressed RLE mostly and uncompressed in
    some records."""
    from pycocotools import mask as mask_utils  # lazy: only the COCO file needs it

    entry = miniature_entry(name)
    dataset_dir = Path(datasets_root) / entry.dataset_folder
    images = _read_eval_images(dataset_dir, entry)
    info = {int(k): v for k, v in load_json(dataset_dir / "models_eval" / "models_info.json").items()}
    rng = _rng(entry.name, seed, "results")
    unknown = max(entry.obj_ids) + UNKNOWN_OBJ_ID_OFFSET
    cap = entry.bop24_max_estimates_per_image
    rows: list[PoseEstimate] = []
    for n, image in enumerate(images):
        time_s = float(np.round(rng.uniform(0.1, 1.0), 3))
        start = len(rows)
        present = sorted({int(gt["obj_id"]) for gt in image.gts})
        for g, (gt, gi) in enumerate(zip(image.gts, image.infos)):
            R, t = np.array(gt["cam_R_m2c"]).reshape(3, 3), np.array(gt["cam_t_m2c"], dtype=np.float64)
            if rng.uniform() < 0.1 and gi["visib_fract"] >= 0.1:
                continue  # a missed instance
            d = float(info[int(gt["obj_id"])]["diameter"])
            for _ in range(int(rng.integers(1, 3))):
                R_e, t_e = _perturb(R, t, d, rng)
                rows.append(PoseEstimate(image.scene_id, image.im_id, int(gt["obj_id"]),
                                         float(np.round(rng.uniform(0.05, 1.0), 2)), R_e, t_e, time_s))
            if g == 0:
                rows.append(PoseEstimate(**rows[-1].__dict__))  # an exact duplicate row
        for _ in range(2):  # false positives of present objects
            obj = int(rng.choice(present))
            gt = next(x for x in image.gts if int(x["obj_id"]) == obj)
            d = float(info[obj]["diameter"])
            t = np.array(gt["cam_t_m2c"], dtype=np.float64) + rng.normal(size=3) * d
            rows.append(PoseEstimate(image.scene_id, image.im_id, obj, float(np.round(rng.uniform(), 2)),
                                     _rot(rng.normal(size=3), float(rng.uniform(0, math.pi))), t, time_s))
        absent = [int(o) for o in entry.obj_ids if int(o) not in present]
        t_mid = np.mean([np.array(gt["cam_t_m2c"], dtype=np.float64) for gt in image.gts], axis=0)
        if absent:
            rows.append(PoseEstimate(image.scene_id, image.im_id, absent[0], 0.9, np.eye(3), t_mid, time_s))
        rows.append(PoseEstimate(image.scene_id, image.im_id, unknown, 0.95, np.eye(3), t_mid, time_s))
        if n == 0:  # more estimates than the BOP24 cap in this image, low tied scores
            gt = image.gts[0]
            R, t = np.array(gt["cam_R_m2c"]).reshape(3, 3), np.array(gt["cam_t_m2c"], dtype=np.float64)
            d = float(info[int(gt["obj_id"])]["diameter"])
            while len(rows) - start < cap + 5:
                rows.append(PoseEstimate(image.scene_id, image.im_id, int(gt["obj_id"]),
                                         float(np.round(rng.uniform(0.01, 0.2), 2)), R,
                                         t + rng.normal(size=3) * 0.3 * d, time_s))
    results_dir = Path(results_dir)
    csv_name, coco_name = results_filenames(entry.name, method)
    csv_path = save_bop19_csv_atomic(results_dir / csv_name, rows)

    records: list[dict[str, Any]] = []
    for image in images:
        time_s = float(np.round(rng.uniform(0.05, 0.5), 4))
        w, h = image.size
        for gt, path in zip(image.gts, image.mask_visib_paths):
            mask = load_image(path) > 0
            if not mask.any() or rng.random() < 0.15:
                continue  # nothing visible, or a missed detection
            shift = rng.integers(-3, 4, size=2)
            mask = np.roll(mask, (int(shift[0]), int(shift[1])), axis=(0, 1))
            if rng.random() < 0.3:  # a coarser mask: its box
                ys, xs = np.nonzero(mask)
                mask = np.zeros_like(mask)
                mask[ys.min():ys.max() + 1, xs.min():xs.max() + 1] = True
            ys, xs = np.nonzero(mask)
            box = np.array([xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1], dtype=np.float64)
            box = box + rng.normal(0, 0.04, 4) * np.r_[box[2:], box[2:]]
            box[2:] = np.maximum(box[2:], 1.0)
            if rng.random() < 0.2:
                box[2:] *= rng.uniform(0.4, 1.8)
            category = int(gt["obj_id"]) if rng.random() > 0.1 else int(rng.choice(entry.obj_ids))
            records.append({"bbox": [float(np.round(v, 2)) for v in box], "category_id": category,
                            "image_id": image.im_id, "scene_id": image.scene_id,
                            "score": float(np.round(rng.uniform(0.3, 1.0), 3)), "time": time_s,
                            "segmentation": _rle(mask_utils, mask, compressed=rng.random() > 0.2)})
            if rng.random() < 0.25:  # a duplicate: a false positive once the first is matched
                dup: dict[str, Any] = dict(records[-1])
                dup["score"] = float(np.round(dup["score"] * rng.uniform(0.3, 0.9), 3))
                dup["bbox"] = [float(np.round(v + rng.normal(0, 3), 2)) for v in dup["bbox"]]
                records.append(dup)
        for _ in range(int(rng.integers(1, 4))):  # random false positives, some small
            side = float(rng.uniform(10, 28) if rng.random() < 0.4 else rng.uniform(40, 140))
            x0, y0 = float(rng.uniform(0, w - side)), float(rng.uniform(0, h - side))
            mask = np.zeros((h, w), dtype=bool)
            mask[int(y0):int(y0 + side), int(x0):int(x0 + side)] = True
            ys, xs = np.nonzero(mask)
            records.append({"bbox": [float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1),
                                     float(ys.max() - ys.min() + 1)],
                            "category_id": int(rng.choice(entry.obj_ids)), "image_id": image.im_id,
                            "scene_id": image.scene_id, "score": float(np.round(rng.uniform(0.01, 0.6), 3)),
                            "time": time_s, "segmentation": _rle(mask_utils, mask, compressed=True)})
    coco_path = results_dir / coco_name
    save_json_atomic(coco_path, records)
    return csv_path, coco_path


def _rle(mask_utils: Any, mask: NDArray[np.bool_], compressed: bool) -> dict[str, Any]:
    """COCO RLE of a mask (H, W): compressed (pycocotools ``encode``, counts a string) or uncompressed
    (``pycoco_utils.binary_mask_to_rle``: column-major run lengths starting with a 0-run)."""
    if not compressed:
        return binary_mask_to_rle(mask)
    h, w = mask.shape
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"counts": rle["counts"].decode("ascii"), "size": [int(h), int(w)]}
