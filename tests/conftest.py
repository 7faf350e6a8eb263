"""Shared fixtures: paths to the real data in ../shared and the repository's test data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

REPO_ROOT = Path(__file__).resolve().parents[1]
TEST_DATA = REPO_ROOT / "tests" / "fixtures"


@pytest.fixture(scope="session")
def test_data_dir() -> Path:
    return TEST_DATA


@pytest.fixture(scope="session")
def lmo_frame_root() -> Path:
    """BOP datasets root holding `lmo/` with one real LM-O test frame (scene 2, image 3)."""
    return TEST_DATA / "lmo_real_frame"
