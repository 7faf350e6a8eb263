"""Shared fixtures of the benchmark scripts (imported as ``common`` when a script runs from this folder)."""

from __future__ import annotations


def prism_mesh(target_vertices: int = 30000):  # -> trimesh.Trimesh
    """The docs/bop_rules.md §13.1 model: a 16-gon prism (radius 45 mm, height 100 mm) subdivided to about
    ``target_vertices`` vertices."""
    import trimesh

    mesh = trimesh.creation.cylinder(radius=45.0, height=100.0, sections=16)
    while len(mesh.vertices) < target_vertices:
        v, f = trimesh.remesh.subdivide(mesh.vertices, mesh.faces)
        mesh = trimesh.Trimesh(v, f, process=False)
    return mesh
