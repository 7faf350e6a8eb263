"""Object meshes of the generated demo dataset: loading, scaling, centring, colouring, models_info.

The targets are the real LM-O can (package asset, CC BY-SA 4.0) and meshes that ship inside the
``pybullet`` wheel (``pybullet_data``), loaded with trimesh at generation time. Every mesh is scaled
to a realistic size in mm, centred at its 3D bounding-box centre (BOP convention) and given
per-vertex colours (textures are baked by sampling the texture at each vertex's UV). Vertices are
rounded to float32 *before* ``models_info`` is computed, so the diameter, the box and the symmetry
checks hold for exactly what the PLY stores.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
import trimesh
from numpy.typing import NDArray
from plyfile import PlyData, PlyElement
from scipy.spatial import ConvexHull, cKDTree
from scipy.spatial.distance import pdist
from trimesh.triangles import closest_point

from hipose_bop.atomic import atomic_write
from hipose_bop.data.bop import ContinuousSymmetry, ModelInfo
from hipose_bop.geometry import transform_points

__all__ = [
    "DemoObjectSpec",
    "DemoModel",
    "DEMO_OBJECTS",
    "PYBULLET_ORIGIN",
    "pybullet_data_dir",
    "asset_path",
    "spec_to_model",
    "vertices_to_diameter_mm",
    "model_to_info",
    "model_to_ply",
    "model_to_stable_poses",
    "distractor_to_model",
    "symmetry_residual_mm",
    "procedural_colors",
    "model_to_procedural_texture",
]


@dataclass(frozen=True)
class DemoObjectSpec:
    """How to build one demo object.

    ``source`` is ``"asset:<file>"`` (in ``hipose_bop/assets``) or ``"pybullet:<path>"`` (under
    ``pybullet_data``). The mesh is centred, its axes permuted by ``axes`` (a cyclic permutation, so
    it stays a rotation), then scaled per axis to ``size_mm`` (extents) or uniformly so that its
    largest extent is ``max_extent_mm``, or by ``scale`` alone. ``color_rgb`` paints it uniformly;
    ``None`` keeps the file's vertex colours or bakes its texture. ``symmetry`` is ``"none"``,
    ``"box"`` (three 180° turns about x, y, z) or ``"revolution_z"`` (continuous about z plus a 180°
    flip about x).
    """

    name: str
    source: str
    origin: str
    licence: str
    scale: float = 1.0
    size_mm: tuple[float, float, float] | None = None
    max_extent_mm: float | None = None
    axes: tuple[int, int, int] = (0, 1, 2)
    color_rgb: tuple[int, int, int] | None = None
    symmetry: str = "none"


@dataclass(frozen=True)
class DemoModel:
    """A built mesh in mm (float32-exact float64 values): vertices (V, 3), faces (F, 3) int64,
    normals (V, 3) unit, colours (V, 3) uint8, and its ``models_info`` record."""

    obj_id: int
    name: str
    vertices_mm: NDArray[np.float64]
    faces: NDArray[np.int64]
    normals: NDArray[np.float64]
    colors: NDArray[np.uint8]
    info: ModelInfo


def _pybullet_version() -> str:
    try:
        return version("pybullet")
    except PackageNotFoundError:  # pragma: no cover - pybullet is a declared dependency
        return "unknown"


PYBULLET_ORIGIN = f"pybullet {_pybullet_version()} wheel (PyPI), pybullet_data/"
_PYBULLET_LICENCE = "zlib (pybullet LICENSE)"

# Object ids are positions in this tuple + 1.
DEMO_OBJECTS: tuple[DemoObjectSpec, ...] = (
    DemoObjectSpec(
        name="lmo_can",
        source="asset:lmo_obj_000005_can.ply",
        origin="BOP LM-O object 5 (can), via github.com/JiehongLin/SAM-6D "
        "@1c2543b3b6faa1f1d81b3c7291f8b371d71e50c2 SAM-6D/Data/Example/obj_000005.ply",
        licence="CC BY-SA 4.0 (BOP LM-O)",
    ),
    DemoObjectSpec(
        name="duck",
        source="pybullet:duck.obj",
        origin=PYBULLET_ORIGIN + "duck.obj (+duck.mtl, duckCM.png), texture baked to vertex colours",
        licence="SCEA Shared Source License 1.0 (Copyright 2006 Sony Computer Entertainment Inc.), "
        "shipped in pybullet_data (zlib wheel)",
        max_extent_mm=110.0,
    ),
    DemoObjectSpec(
        name="mug",
        source="pybullet:objects/mug.obj",
        origin=PYBULLET_ORIGIN + "objects/mug.obj (colour from mug.urdf)",
        licence=_PYBULLET_LICENCE,
        scale=1000.0,  # the file is in metres at real size
        color_rgb=(230, 51, 51),
    ),
    DemoObjectSpec(
        name="lego",
        source="pybullet:lego/lego.obj",
        origin=PYBULLET_ORIGIN + "lego/lego.obj (colour from lego.urdf)",
        licence=_PYBULLET_LICENCE,
        max_extent_mm=80.0,
        color_rgb=(240, 220, 90),
    ),
    DemoObjectSpec(
        name="jenga_block",
        source="pybullet:jenga/jenga.obj",
        origin=PYBULLET_ORIGIN + "jenga/jenga.obj (size and colour from jenga.urdf)",
        licence=_PYBULLET_LICENCE,
        size_mm=(150.0, 50.0, 30.0),
        color_rgb=(128, 128, 255),
        symmetry="box",
    ),
    DemoObjectSpec(
        name="cylinder",
        source="pybullet:toys/cylinder.obj",
        origin=PYBULLET_ORIGIN + "toys/cylinder.obj, rescaled to a circular section, axis moved to z",
        licence=_PYBULLET_LICENCE,
        axes=(1, 2, 0),  # the file's cylinder axis is x; BOP-style models put it on z
        size_mm=(64.0, 64.0, 96.0),
        color_rgb=(60, 170, 90),
        symmetry="revolution_z",
    ),
)


def pybullet_data_dir() -> Path:
    """Folder of the meshes shipped in the pybullet wheel (``pybullet_data.getDataPath()``)."""
    try:  # lazy, so that a missing wheel gives this one-line message rather than an import error
        import pybullet_data
    except ImportError as error:  # pragma: no cover - pybullet is a declared dependency
        raise ValueError("the demo objects need the 'pybullet' package (pip install pybullet)") from error
    return Path(pybullet_data.getDataPath())


def asset_path(name: str) -> Path:
    """Path of a file in the ``hipose_bop/assets`` package folder."""
    path = Path(str(resources.files("hipose_bop") / "assets" / name))
    if not path.is_file():
        raise ValueError(f"package asset {path} not found (expected a file in hipose_bop/assets/)")
    return path


def _source_to_path(source: str) -> Path:
    kind, _, rel = source.partition(":")
    if kind == "asset":
        return asset_path(rel)
    if kind == "pybullet":
        path = pybullet_data_dir() / rel
        if not path.is_file():
            raise ValueError(f"{path}: mesh not found in pybullet_data (source {source!r})")
        return path
    raise ValueError(f"object source {source!r}: expected 'asset:<file>' or 'pybullet:<path>'")


def _trimesh_to_colors(mesh: trimesh.Trimesh, fallback_rgb: tuple[int, int, int]) -> NDArray[np.uint8]:
    """Per-vertex RGB (V, 3) uint8: the file's vertex colours, or the texture sampled at the UVs."""
    visual = getattr(mesh, "visual", None)
    n = len(mesh.vertices)
    if visual is not None and visual.kind == "texture":
        material = getattr(visual, "material", None)
        if visual.uv is not None and getattr(material, "image", None) is not None:
            return np.asarray(visual.to_color().vertex_colors)[:, :3].astype(np.uint8)
    if visual is not None and visual.kind == "vertex":
        return np.asarray(visual.vertex_colors)[:, :3].astype(np.uint8)
    return np.broadcast_to(np.asarray(fallback_rgb, dtype=np.uint8), (n, 3)).copy()


def _rot_axis_pi(axis: int) -> NDArray[np.float64]:
    """4x4 rotation by 180° about coordinate axis 0, 1 or 2 (exact: entries are 0 and ±1)."""
    T = np.eye(4)
    diag = -np.ones(3)
    diag[axis] = 1.0
    T[:3, :3] = np.diag(diag)
    return T


def vertices_to_diameter_mm(vertices_mm: NDArray[np.float64]) -> float:
    """Largest vertex-vertex distance of (V, 3) points in mm, exact: the farthest pair lies on the
    convex hull, so pdist over hull vertices only (bop_toolkit calc_pts_diameter2 gives the same)."""
    pts = np.asarray(vertices_mm, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
        raise ValueError(f"vertices_to_diameter_mm: expected (V>=2, 3) points; got {pts.shape}")
    try:
        pts = pts[ConvexHull(pts).vertices]
    except Exception:  # flat or degenerate point sets: brute force over all points
        pass
    return float(pdist(pts).max())


def model_to_info(
    obj_id: int, vertices_mm: NDArray[np.float64], symmetry: str = "none"
) -> ModelInfo:
    """``models_info.json`` record for vertices (V, 3) in mm centred at the bbox centre."""
    vertices_mm = np.asarray(vertices_mm, dtype=np.float64)
    lo = vertices_mm.min(axis=0)
    size = vertices_mm.max(axis=0) - lo
    discrete = np.zeros((0, 4, 4))
    continuous: tuple[ContinuousSymmetry, ...] = ()
    if symmetry == "box":
        discrete = np.stack([_rot_axis_pi(a) for a in range(3)])
    elif symmetry == "revolution_z":
        discrete = _rot_axis_pi(0)[None]
        continuous = (ContinuousSymmetry(axis=np.array([0.0, 0.0, 1.0]), offset_mm=np.zeros(3)),)
    elif symmetry != "none":
        raise ValueError(f"symmetry {symmetry!r}: expected 'none', 'box' or 'revolution_z'")
    return ModelInfo(
        obj_id=obj_id,
        diameter_mm=round(vertices_to_diameter_mm(vertices_mm), 6),
        min_xyz_mm=np.round(lo, 6),
        size_xyz_mm=np.round(size, 6),
        symmetries_discrete=discrete,
        symmetries_continuous=continuous,
    )


def symmetry_residual_mm(
    vertices_mm: NDArray[np.float64], T: NDArray[np.float64], faces: NDArray[np.int64] | None = None, k: int = 8
) -> float:
    """Largest distance from a vertex mapped by the 4x4 symmetry T (t in mm) to the model: 0 when T
    maps the vertex set (V, 3) onto itself. With ``faces`` (F, 3), the distance to the surface is
    used where smaller (an upper bound from the ``k`` faces with the nearest centroids), so a
    symmetric surface sampled by non-symmetric vertices (a subdivided mesh) also passes."""
    vertices_mm = np.asarray(vertices_mm, dtype=np.float64)
    mapped = transform_points(vertices_mm, T[:3, :3], T[:3, 3])
    dist_raw, _ = cKDTree(vertices_mm).query(mapped)
    dist = np.asarray(dist_raw, dtype=np.float64)
    if faces is not None and len(faces):
        triangles = vertices_mm[np.asarray(faces, dtype=np.int64)]
        kk = min(k, len(triangles))
        _, near = cKDTree(triangles.mean(axis=1)).query(mapped, k=kk)
        near = near.reshape(len(mapped), kk)
        points = np.repeat(mapped, kk, axis=0)
        closest = closest_point(triangles[near.reshape(-1)], points)
        surface = np.linalg.norm(closest - points, axis=1).reshape(len(mapped), kk).min(axis=1)
        dist = np.minimum(dist, surface)
    return float(dist.max())


def spec_to_model(obj_id: int, spec: DemoObjectSpec) -> DemoModel:
    """Load, centre, scale and colour one object; returns the built model with its models_info."""
    path = _source_to_path(spec.source)
    mesh = trimesh.load(path, process=False, force="mesh")
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"{path}: not a triangle mesh (trimesh read a {type(mesh).__name__})")
    if len(mesh.faces) == 0:
        raise ValueError(f"{path}: mesh has no faces")
    fallback = spec.color_rgb if spec.color_rgb is not None else (180, 180, 180)
    colors = _trimesh_to_colors(mesh, fallback)
    if spec.color_rgb is not None:
        colors = np.broadcast_to(np.asarray(spec.color_rgb, dtype=np.uint8), colors.shape).copy()
    if sorted(spec.axes) != [0, 1, 2] or spec.axes not in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        raise ValueError(f"object {spec.name}: axes {spec.axes} must be a cyclic permutation of (0, 1, 2)")
    v = np.asarray(mesh.vertices, dtype=np.float64)
    v = v - 0.5 * (v.min(axis=0) + v.max(axis=0))
    v = v[:, list(spec.axes)] * spec.scale
    extents = v.max(axis=0) - v.min(axis=0)
    if spec.size_mm is not None:
        v = v * (np.asarray(spec.size_mm) / extents)
    elif spec.max_extent_mm is not None:
        v = v * (spec.max_extent_mm / extents.max())
    # Re-centre after scaling, then round to float32 (what the PLY stores) and re-centre again
    # on the float32 values so min/max and symmetries are exact for the stored file.
    v = v - 0.5 * (v.min(axis=0) + v.max(axis=0))
    v = v.astype(np.float32).astype(np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    normals = np.asarray(trimesh.Trimesh(v, faces, process=False).vertex_normals, dtype=np.float64)
    normals = normals.astype(np.float32).astype(np.float64)
    return DemoModel(
        obj_id=obj_id,
        name=spec.name,
        vertices_mm=v,
        faces=faces,
        normals=normals,
        colors=colors,
        info=model_to_info(obj_id, v, spec.symmetry),
    )


def _symmetry_invariant_coords(p: NDArray[np.float64], symmetry: str) -> NDArray[np.float64]:
    """Coordinates (V, D) that every symmetry of ``symmetry`` leaves unchanged, so a colour field
    built on them keeps the object's declared (visual) symmetries true."""
    if symmetry == "revolution_z":  # continuous about z + 180° about x: radius and |z|
        return np.stack([np.hypot(p[:, 0], p[:, 1]), np.abs(p[:, 2])], axis=1)
    if symmetry == "box":  # 180° about x, y and z: |x|, |y|, |z|
        return np.abs(p)
    if symmetry != "none":
        raise ValueError(f"symmetry {symmetry!r}: expected 'none', 'box' or 'revolution_z'")
    return p


def procedural_colors(
    vertices_mm: NDArray[np.float64], symmetry: str = "none", seed: int = 0, n_waves: int = 3
) -> NDArray[np.uint8]:
    """A smooth random colour field on the model surface: (V, 3) uint8 for vertices (V, 3) mm.

    Each channel is a sum of ``n_waves`` plane waves of about one period across the object (model
    frame, scaled by half the largest extent), so every surface region gets its own hue, as on a
    printed product (YCB-V style) instead of a flat paint. Built on symmetry-invariant coordinates,
    so symmetric objects stay visually symmetric. Deterministic in ``seed``."""
    v = np.asarray(vertices_mm, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ValueError(f"vertices_mm must be a non-empty (V, 3) array; got shape {v.shape}")
    half = 0.5 * float(np.max(v.max(axis=0) - v.min(axis=0)))
    f = _symmetry_invariant_coords(v / max(half, 1e-9), symmetry)
    rng = np.random.default_rng([int(seed), 7001])
    dirs = rng.normal(size=(3, n_waves, f.shape[1]))
    dirs /= np.linalg.norm(dirs, axis=2, keepdims=True)
    freq = rng.uniform(2.0, 4.0, size=(3, n_waves, 1))  # rad per half-extent: ~0.5-1 period across
    phase = rng.uniform(0.0, 2 * np.pi, size=(3, n_waves))
    waves = np.sin(np.einsum("cwd,vd->vcw", dirs * freq, f) + phase[None])
    level = 0.5 + 0.5 * np.clip(waves.sum(axis=2) / np.sqrt(n_waves), -1.0, 1.0)
    return np.round(25.0 + 205.0 * level).astype(np.uint8)


def model_to_procedural_texture(model: DemoModel, symmetry: str, seed: int, max_edge_mm: float = 5.0) -> DemoModel:
    """The model subdivided until no edge is longer than ``max_edge_mm`` (so vertex colours can
    carry the pattern; midpoints only, so the bounding box and diameter are unchanged) and painted
    with :func:`procedural_colors`. ``models_info`` is recomputed for the new vertices."""
    if not max_edge_mm > 0:
        raise ValueError(f"max_edge_mm must be > 0; got {max_edge_mm}")
    v, f = trimesh.remesh.subdivide_to_size(model.vertices_mm, model.faces, max_edge=max_edge_mm, max_iter=12)
    v = np.asarray(v, dtype=np.float32).astype(np.float64)
    f = np.asarray(f, dtype=np.int64)
    normals = np.asarray(trimesh.Trimesh(v, f, process=False).vertex_normals, dtype=np.float64)
    return DemoModel(
        obj_id=model.obj_id,
        name=model.name,
        vertices_mm=v,
        faces=f,
        normals=normals.astype(np.float32).astype(np.float64),
        colors=procedural_colors(v, symmetry, seed),
        info=model_to_info(model.obj_id, v, symmetry),
    )


def distractor_to_model(index: int, max_extent_mm: float, color_rgb: NDArray[np.uint8]) -> DemoModel:
    """A non-target distractor: ``random_urdfs/NNN/NNN.obj`` from pybullet_data (procedural blob),
    centred, scaled to ``max_extent_mm`` and painted ``color_rgb`` (3,) uint8. ``obj_id`` is
    ``-1 - index`` so it can never collide with a target id."""
    name = f"{index:03d}"
    spec = DemoObjectSpec(
        name=f"random_urdf_{name}",
        source=f"pybullet:random_urdfs/{name}/{name}.obj",
        origin=PYBULLET_ORIGIN + f"random_urdfs/{name}/{name}.obj",
        licence=_PYBULLET_LICENCE,
        max_extent_mm=max_extent_mm,
        color_rgb=(int(color_rgb[0]), int(color_rgb[1]), int(color_rgb[2])),
    )
    return spec_to_model(-1 - index, spec)


def model_to_stable_poses(
    model: DemoModel, min_probability: float = 0.01
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Resting poses on a table (z = 0, z up): transforms (P, 4, 4) model -> table frame with the
    object touching z = 0 and its footprint centred at x = y = 0, and probabilities (P,) summing to 1.

    Computed on the convex hull (trimesh.poses.compute_stable_poses, deterministic with
    ``n_samples=1``): a mesh rests on its hull, and many demo meshes are not watertight, so the hull
    also gives a sane centre of mass.
    """
    hull = trimesh.Trimesh(model.vertices_mm, model.faces, process=False).convex_hull
    transforms, probs = trimesh.poses.compute_stable_poses(hull, center_mass=hull.center_mass, n_samples=1)
    transforms = np.asarray(transforms, dtype=np.float64)
    probs = np.asarray(probs, dtype=np.float64)
    keep = probs >= min_probability
    if not np.any(keep):
        keep = probs == probs.max()
    transforms, probs = transforms[keep], probs[keep]
    # Snap each pose so the object touches z = 0 and is centred on its footprint.
    pts = np.einsum("pij,vj->pvi", transforms[:, :3, :3], model.vertices_mm) + transforms[:, None, :3, 3]
    lo, hi = pts.min(axis=1), pts.max(axis=1)
    transforms[:, 0, 3] -= 0.5 * (lo[:, 0] + hi[:, 0])
    transforms[:, 1, 3] -= 0.5 * (lo[:, 1] + hi[:, 1])
    transforms[:, 2, 3] -= lo[:, 2]
    return transforms, probs / probs.sum()


def model_to_ply(model: DemoModel, path: str | Path) -> None:
    """Write the model as a binary little-endian PLY in mm (float x y z nx ny nz, uchar red green
    blue; faces as ``list uchar int vertex_indices``), the layout of the LM-O asset, atomically."""
    n = len(model.vertices_mm)
    vertex = np.empty(
        n,
        dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"),
               ("red", "u1"), ("green", "u1"), ("blue", "u1")],
    )
    for i, key in enumerate("xyz"):
        vertex[key] = model.vertices_mm[:, i]
        vertex["n" + key] = model.normals[:, i]
    for i, key in enumerate(("red", "green", "blue")):
        vertex[key] = model.colors[:, i]
    face = np.empty(len(model.faces), dtype=[("vertex_indices", "<i4", (3,))])
    face["vertex_indices"] = model.faces
    ply = PlyData(
        [
            PlyElement.describe(vertex, "vertex"),
            PlyElement.describe(face, "face", len_types={"vertex_indices": "u1"}),
        ],
        text=False,
        byte_order="<",
    )
    with atomic_write(path, "wb") as handle:
        ply.write(handle)
