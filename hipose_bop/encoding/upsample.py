"""Deterministic mesh densification to at least 2^d vertices (docs/method.md §2.1).

The original upsampled by hand in MeshLab ("Subdivision Surfaces: Midpoint" for reconstructed
meshes, "Uniform Mesh Resampling" for CAD meshes). Here both are automatic and deterministic:

- ``midpoint``: whole-mesh midpoint subdivision (trimesh.remesh.subdivide), repeated until the
  vertex count suffices; original vertices keep their indices, new ones are edge midpoints.
- ``uniform``: edge-length-bounded midpoint subdivision (trimesh.remesh.subdivide_to_size) with a
  maximum edge derived from the surface area, tightened until the count suffices, then
  duplicate vertices merged. It spreads vertices evenly over CAD meshes with few large
  triangles, which matters because the balanced split equalises *vertex* counts.
- ``auto``: ``uniform`` when edge lengths vary a lot (CAD-like), else ``midpoint``.

Both keep the model's units and frame (only new points on the existing surface are added).
"""

from __future__ import annotations

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

__all__ = ["mesh_to_upsampled", "edge_length_spread"]

_AUTO_SPREAD = 4.0  # size spread above which a mesh counts as CAD-like (LM-O can: 1.7)


def edge_length_spread(vertices_mm: NDArray[np.float64], faces: NDArray[np.int64]) -> float:
    """Unevenness of a triangulation: max of (p99 / median edge length) and (p95 / p5 face area);
    about 1-2 for reconstructed scans, large for CAD meshes with a few big triangles."""
    mesh = trimesh.Trimesh(vertices_mm, faces, process=False)
    lengths = mesh.edges_unique_length
    areas = mesh.area_faces
    median = float(np.median(lengths))
    p5 = float(np.percentile(areas, 5))
    if median <= 0 or p5 <= 0:
        return float("inf")
    return max(float(np.percentile(lengths, 99) / median), float(np.percentile(areas, 95) / p5))


def _midpoint(vertices: NDArray[np.float64], faces: NDArray[np.int64], min_vertices: int, max_rounds: int):
    for _ in range(max_rounds):
        if vertices.shape[0] >= min_vertices:
            break
        vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    return vertices, faces


def _uniform(vertices: NDArray[np.float64], faces: NDArray[np.int64], min_vertices: int, max_rounds: int):
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    # Equilateral triangulation with ~2N faces over area A has edge sqrt(2A / (sqrt(3) N)).
    max_edge = float(np.sqrt(2.0 * mesh.area / (np.sqrt(3.0) * min_vertices)))
    out_v, out_f = vertices, faces
    for _ in range(max_rounds):
        v, f = trimesh.remesh.subdivide_to_size(vertices, faces, max_edge=max_edge, max_iter=64)
        merged = trimesh.Trimesh(v, f, process=False)
        merged.merge_vertices(merge_tex=True, merge_norm=True)  # subdivide_to_size returns a soup
        out_v, out_f = np.asarray(merged.vertices), np.asarray(merged.faces, dtype=np.int64)
        if out_v.shape[0] >= min_vertices:
            break
        max_edge *= 0.8
    return out_v, out_f


def mesh_to_upsampled(
    vertices_mm: ArrayLike,
    faces: ArrayLike,
    min_vertices: int = 1 << 16,
    method: str = "auto",
    max_rounds: int = 12,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Densify a triangle mesh (vertices (V, 3) mm, faces (F, 3)) to >= ``min_vertices`` vertices.

    Returns (vertices_mm (V', 3) float64, faces (F', 3) int64). A mesh that already has enough
    vertices is returned unchanged (the original did the same: more vertices cost nothing).
    """
    vertices = np.asarray(vertices_mm, dtype=np.float64)
    faces_arr = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or vertices.shape[0] < 3:
        raise ValueError(f"mesh_to_upsampled: vertices_mm must be (V, 3) with V >= 3; got {vertices.shape}")
    if faces_arr.ndim != 2 or faces_arr.shape[1] != 3 or faces_arr.shape[0] < 1:
        raise ValueError(f"mesh_to_upsampled: faces must be (F, 3) triangles with F >= 1; got {faces_arr.shape}")
    if not np.issubdtype(faces_arr.dtype, np.integer):
        raise ValueError(f"mesh_to_upsampled: faces must be integer indices; got dtype {faces_arr.dtype}")
    faces_arr = faces_arr.astype(np.int64)
    if faces_arr.min() < 0 or faces_arr.max() >= vertices.shape[0]:
        raise ValueError("mesh_to_upsampled: faces index outside [0, V)")
    if method not in ("auto", "midpoint", "uniform"):
        raise ValueError(f"mesh_to_upsampled: method must be 'auto', 'midpoint' or 'uniform'; got {method!r}")
    if vertices.shape[0] >= min_vertices:
        return vertices, faces_arr
    if method == "auto":
        method = "uniform" if edge_length_spread(vertices, faces_arr) > _AUTO_SPREAD else "midpoint"
    fn = _uniform if method == "uniform" else _midpoint
    out_v, out_f = fn(vertices, faces_arr, int(min_vertices), max_rounds)
    if out_v.shape[0] < min_vertices:
        raise ValueError(
            f"mesh_to_upsampled: reached only {out_v.shape[0]} < {min_vertices} vertices after "
            f"{max_rounds} rounds ({method})"
        )
    return np.asarray(out_v, dtype=np.float64), np.asarray(out_f, dtype=np.int64)
