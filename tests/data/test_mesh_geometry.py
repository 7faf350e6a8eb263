"""The evaluation's geometry-only mesh loader equals the full loader (vertices and faces, in order)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hipose_bop.data.bop import load_mesh, load_mesh_geometry
from hipose_bop.data.io import BopFormatError

REPO = Path(__file__).resolve().parents[2]
MODELS = [REPO / "hipose_bop" / "assets" / "lmo_obj_000005_can.ply",
          *sorted((REPO / "tests" / "fixtures" / "oracle" / "bop19" / "inputs" / "datasets" / "demo" / "models_eval")
                  .glob("*.ply"))]


@pytest.mark.parametrize("path", MODELS, ids=lambda p: p.name)
def test_binary_ply_geometry_equals_load_mesh(path: Path) -> None:
    fast, full = load_mesh_geometry(path), load_mesh(path)
    assert fast.vertices_mm.dtype == np.float64 and fast.faces.dtype == np.int64
    assert np.array_equal(fast.vertices_mm, full.vertices_mm) and np.array_equal(fast.faces, full.faces)
    assert fast.normals is None and fast.colors is None


def test_other_files_fall_back_to_load_mesh(tmp_path: Path) -> None:
    ascii_ply = tmp_path / "quad.ply"  # ASCII, one quad: the fallback reads and triangulates it
    ascii_ply.write_text("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
                         "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                         "0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n")
    mesh = load_mesh_geometry(ascii_ply)
    full = load_mesh(ascii_ply)
    assert np.array_equal(mesh.faces, full.faces) and len(mesh.faces) == 2
    truncated = tmp_path / "cut.ply"
    truncated.write_bytes(MODELS[1].read_bytes()[:-20])
    with pytest.raises(BopFormatError):
        load_mesh_geometry(truncated)
    with pytest.raises(BopFormatError, match="not found"):
        load_mesh_geometry(tmp_path / "missing.ply")
