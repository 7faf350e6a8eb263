"""Mesh upsampling: counts, frame and units kept, determinism, CAD-like meshes, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hipose_bop.encoding import edge_length_spread, mesh_to_upsampled


def test_can_midpoint_keeps_frame(lmo_dataset) -> None:
    mesh = lmo_dataset.load_model(5, "eval")
    v, f = mesh_to_upsampled(mesh.vertices_mm, mesh.faces, 1 << 16)
    assert v.shape[0] >= 1 << 16 and f.dtype == np.int64 and v.dtype == np.float64
    n = mesh.vertices_mm.shape[0]
    assert np.array_equal(v[:n], mesh.vertices_mm)  # original vertices first, unchanged (mm, model frame)
    assert np.allclose(v.min(0), mesh.vertices_mm.min(0)) and np.allclose(v.max(0), mesh.vertices_mm.max(0))
    # Midpoint subdivision: the surface area is unchanged.
    area = trimesh.Trimesh(v, f, process=False).area
    assert area == pytest.approx(trimesh.Trimesh(mesh.vertices_mm, mesh.faces, process=False).area, rel=1e-9)
    v2, f2 = mesh_to_upsampled(mesh.vertices_mm, mesh.faces, 1 << 16)
    assert np.array_equal(v, v2) and np.array_equal(f, f2)


def test_enough_vertices_is_identity() -> None:
    box = trimesh.creation.box(extents=(10, 20, 30))
    v, f = mesh_to_upsampled(box.vertices, box.faces, min_vertices=8)
    assert np.array_equal(v, box.vertices) and np.array_equal(f, box.faces)


def test_cad_box_uniform_spreads_vertices() -> None:
    box = trimesh.creation.box(extents=(400.0, 50.0, 20.0))  # few large, very unequal faces
    assert edge_length_spread(np.asarray(box.vertices), np.asarray(box.faces)) > 4.0
    v, f = mesh_to_upsampled(box.vertices, box.faces, min_vertices=4000)  # auto -> uniform
    out = trimesh.Trimesh(v, f, process=False)
    assert v.shape[0] >= 4000
    assert np.allclose(out.bounds, box.bounds) and out.area == pytest.approx(box.area, rel=1e-9)
    # Vertex density per unit area stays within a small factor between the large and the small
    # faces (edge-bounded subdivision, not isotropic remeshing); plain midpoint is 8x off.
    assert 0.25 < _density_ratio(v) < 4.0
    vm, _ = mesh_to_upsampled(box.vertices, box.faces, min_vertices=4000, method="midpoint")
    assert vm.shape[0] >= 4000 and _density_ratio(vm) < 0.2


def _density_ratio(v: np.ndarray) -> float:
    """Vertices per mm^2 on the 400 x 20 faces over those on the 50 x 20 faces of the box."""
    on_big = np.abs(np.abs(v[:, 1]) - 25.0) < 1e-6
    on_small = np.abs(np.abs(v[:, 0]) - 200.0) < 1e-6
    return float((on_big.sum() / (2 * 400 * 20)) / (on_small.sum() / (2 * 50 * 20)))


def test_float32_input() -> None:
    box = trimesh.creation.icosphere(subdivisions=1, radius=50.0)
    v, f = mesh_to_upsampled(np.asarray(box.vertices, np.float32), np.asarray(box.faces, np.int32), 500)
    assert v.dtype == np.float64 and f.dtype == np.int64 and v.shape[0] >= 500


@pytest.mark.parametrize(
    "vertices, faces, method, match",
    [
        (np.zeros((4, 2)), np.array([[0, 1, 2]]), "auto", "vertices_mm"),
        (np.eye(3), np.array([[0, 1, 3]]), "auto", "outside"),
        (np.eye(3), np.array([[0.0, 1.0, 2.0]]), "auto", "integer"),
        (np.eye(3), np.array([[0, 1, 2]]), "loop", "method"),
    ],
)
def test_bad_input(vertices, faces, method, match) -> None:
    with pytest.raises(ValueError, match=match):
        mesh_to_upsampled(vertices, faces, 100, method=method)
