"""Numba's cache with the package installed read-only: compiled once into the user cache folder
(``$XDG_CACHE_HOME/hipose-bop/numba``), loaded from there by the next process."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from hipose_bop import _numba_cache

PACKAGE = Path(__file__).resolve().parents[1] / "hipose_bop"

_PROBE = """
import json, os
import numpy as np
from hipose_bop.metrics import nearest
out = nearest._grow(np.zeros(3), 5)
print(json.dumps({"dir": os.environ.get("NUMBA_CACHE_DIR"), "hits": sum(nearest._grow.stats.cache_hits.values()),
                  "misses": sum(nearest._grow.stats.cache_misses.values()), "file": nearest.__file__}))
"""


def _read_only_copy(tmp_path: Path) -> Path:
    site = tmp_path / "site"
    shutil.copytree(PACKAGE, site / "hipose_bop", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for sub in ("metrics", "render"):
        (site / "hipose_bop" / sub / "__pycache__").write_text("")  # a file: no cache can be written there
    if os.geteuid() != 0:  # permission bits bind only non-root users
        for path in site.rglob("*"):
            path.chmod(path.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    return site


def _probe(site: Path, xdg: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(PYTHONPATH=str(site), XDG_CACHE_HOME=str(xdg), PYTHONDONTWRITEBYTECODE="1")
    proc = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=300,
                          cwd=site)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow  # two fresh interpreters (imports + one compile): ~20 s on 2 loaded cores
def test_read_only_package_caches_in_the_user_folder(tmp_path: Path) -> None:
    site = _read_only_copy(tmp_path)
    xdg = tmp_path / "xdg"
    first = _probe(site, xdg)
    assert first["file"].startswith(str(site))
    assert first["dir"] == str(xdg / "hipose-bop" / "numba")
    assert first["misses"] == 1 and first["hits"] == 0
    assert list((xdg / "hipose-bop" / "numba").rglob("*.nbi"))  # numba's index was written there
    second = _probe(site, xdg)
    assert second["hits"] == 1 and second["misses"] == 0  # loaded, not compiled again


def test_writable_package_or_user_setting_is_left_alone(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    writable = tmp_path / "pkg"
    (writable / "metrics").mkdir(parents=True)
    (writable / "render").mkdir()
    assert _numba_cache.configure_numba_cache(writable) is None
    assert "NUMBA_CACHE_DIR" not in os.environ
    shutil.rmtree(writable / "render" / "__pycache__")  # made by the check
    (writable / "render" / "__pycache__").write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert _numba_cache.configure_numba_cache(writable) == tmp_path / "xdg" / "hipose-bop" / "numba"
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "xdg" / "hipose-bop" / "numba")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert _numba_cache.configure_numba_cache(writable) is None
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "mine")
