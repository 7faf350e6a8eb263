"""Fixtures for the encoding tests: the real LM-O can, encoded once per session (16 bits)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from hipose_bop.data import BopDataset
from hipose_bop.encoding import SurfaceEncoding, mesh_to_encoding

FIXTURE_ROOT = Path(__file__).resolve().parents[1] / "fixtures" / "lmo_real_frame"


@pytest.fixture(scope="session")
def lmo_dataset() -> BopDataset:
    return BopDataset(FIXTURE_ROOT, "lmo")


@pytest.fixture(scope="session")
def can_encoding(lmo_dataset: BopDataset) -> SurfaceEncoding:
    """The LM-O can (obj 5) upsampled to >= 2^16 vertices and encoded with 16 bits, seed 0."""
    mesh = lmo_dataset.load_model(5, "eval")
    return mesh_to_encoding(mesh.vertices_mm, mesh.faces, n_bits=16, seed=0, obj_id=5, source_kind="eval")


@pytest.fixture()
def lmo_copy(tmp_path: Path) -> BopDataset:
    """A writable copy of the LM-O fixture dataset."""
    shutil.copytree(FIXTURE_ROOT / "lmo", tmp_path / "lmo")
    return BopDataset(tmp_path, "lmo")
