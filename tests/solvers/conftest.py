"""Fixtures of the solver tests: one synthetic encoding per session (about 0.5 s).

The helper modules beside this file are put on sys.path under unique names because the project
runs pytest with --import-mode=importlib (test folders are not packages).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from solvers_synthetic import synthetic_encoding  # noqa: E402

from hipose_bop.encoding.regions import build_region_tables  # noqa: E402


@pytest.fixture(scope="session")
def encoding():
    return synthetic_encoding(seed=0)


@pytest.fixture(scope="session")
def code_points(encoding):
    return encoding[2]


@pytest.fixture(scope="session")
def tables(code_points):
    return build_region_tables(code_points)


@pytest.fixture(scope="session")
def can_encoding(lmo_frame_root):
    """The real LM-O can (obj 5) encoded once per session by hipose_bop.encoding (seed 0)."""
    from hipose_bop.data import BopDataset
    from hipose_bop.encoding.surface import file_sha256, mesh_to_encoding

    ds = BopDataset(lmo_frame_root, "lmo")
    mesh = ds.load_model(5)
    sha = file_sha256(ds.model_path(5))
    return mesh_to_encoding(mesh.vertices_mm, mesh.faces, seed=0, source_sha256=sha, obj_id=5, source_kind="eval")


@pytest.fixture(scope="session")
def lmo_frame_with_codes(tmp_path_factory, lmo_frame_root, can_encoding):
    """A copy of the real LM-O frame dataset with models_codes/obj_000005.npz written."""
    import shutil

    from hipose_bop.encoding.surface import encoding_path, save_encoding

    root = tmp_path_factory.mktemp("lmo_codes")
    shutil.copytree(lmo_frame_root / "lmo", root / "lmo")
    save_encoding(encoding_path(root / "lmo", 5), can_encoding)
    return root
