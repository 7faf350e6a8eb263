"""Fixtures of the fuzz and fault suite: one session-wide tiny demo dataset, copies of the real LM-O
frame, the CLI run in-process, and on-disk snapshots to prove that a refused command changed nothing."""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from hipose_bop.cli import main
from hipose_bop.results import load_bop19_csv, save_bop19_csv_atomic

TEST_DATA = Path(__file__).resolve().parents[1] / "fixtures"


@dataclass(frozen=True)
class CliResult:
    """Exit code and captured streams of one in-process ``hipose-bop`` call."""

    rc: int
    out: str
    err: str


def snapshot(root: Path) -> dict[str, tuple[str, int]]:
    """{relative path: (sha256, mode)} of every file under ``root`` (folders as ('<dir>', mode))."""
    out: dict[str, tuple[str, int]] = {}
    for path in sorted(root.rglob("*")):
        rel = str(path.relative_to(root))
        mode = stat.S_IMODE(path.lstat().st_mode)
        if path.is_dir():
            out[rel] = ("<dir>", mode)
        else:
            out[rel] = (hashlib.sha256(path.read_bytes()).hexdigest(), mode)
    return out


def changed(before: dict[str, tuple[str, int]], after: dict[str, tuple[str, int]]) -> list[str]:
    """Paths added, removed or modified between two snapshots."""
    return sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))


@pytest.fixture()
def cli(capsys: pytest.CaptureFixture) -> Callable[..., CliResult]:
    """Run ``hipose-bop ARGS`` in this process and return (rc, stdout, stderr)."""

    def run(*args: str | os.PathLike[str]) -> CliResult:
        capsys.readouterr()
        rc = main([str(a) for a in args])
        captured = capsys.readouterr()
        return CliResult(rc, captured.out, captured.err)

    return run


@pytest.fixture(scope="session")
def demo_root_ro(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny generated demo dataset (6 objects, 1 test scene of 2 images), made once per session.
    Read-only by convention: tests that modify it take :func:`demo_root` (a copy)."""
    from hipose_bop.synth import DemoConfig, generate_demo_dataset

    root = tmp_path_factory.mktemp("reliability_demo")
    generate_demo_dataset(root, DemoConfig.preset("tiny", seed=7, instances_per_object=(1, 2)), progress=False)
    return root


@pytest.fixture()
def demo_root(demo_root_ro: Path, tmp_path: Path) -> Path:
    """A private copy of the session demo dataset (datasets root holding ``demo/``)."""
    root = tmp_path / "demo_root"
    shutil.copytree(demo_root_ro, root)
    return root


@pytest.fixture()
def lmo_root(tmp_path: Path) -> Path:
    """A private copy of the real LM-O frame (datasets root holding ``lmo/``: scene 2, image 3, the can)."""
    root = tmp_path / "lmo_root"
    shutil.copytree(TEST_DATA / "lmo_real_frame", root)
    return root


@pytest.fixture()
def gt_csv(tmp_path: Path) -> Path:
    """GT poses of the real frame as a results CSV ``gt_lmo-test.csv`` (AR 1 on ``lmo_root``)."""
    rows = [e for e in load_bop19_csv(TEST_DATA / "lmo_test_gt_bop19.csv") if (e.scene_id, e.im_id) == (2, 3)]
    return save_bop19_csv_atomic(tmp_path / "csv" / "gt_lmo-test.csv", rows)
