"""Fixtures for the renderer tests: the real LM-O can model (obj 5)."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def lmo_can_mesh(lmo_frame_root: Path):
    from hipose_bop.data import load_mesh

    return load_mesh(lmo_frame_root / "lmo" / "models_eval" / "obj_000005.ply")
