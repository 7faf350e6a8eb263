"""Numba's on-disk cache when the package is installed read-only: every module that compiles
(``metrics/nearest.py``, ``render/raster.py``) takes :func:`njit` from here, which settles the cache
folder before numba is imported.

Numba caches ``cache=True`` functions in ``__pycache__`` next to their source. When the package
folder cannot be written (site-packages owned by root, a read-only image), every process would
compile again (several seconds per evaluation worker). Then, and only then, ``NUMBA_CACHE_DIR`` is set
to ``$XDG_CACHE_HOME/hipose-bop/numba`` (``~/.cache`` without XDG_CACHE_HOME); a NUMBA_CACHE_DIR set
by the user is never changed. Spawned workers inherit the variable.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["configure_numba_cache", "njit", "user_cache_dir"]

_PACKAGE = Path(__file__).resolve().parent
_COMPILING = ("metrics", "render")  # the sub-packages with cache=True functions


def user_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/hipose-bop/numba`` (``~/.cache/hipose-bop/numba`` by default)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "hipose-bop" / "numba"


def _writable(folder: Path) -> bool:
    """Whether numba could write its index into ``folder`` (created if missing), tried as numba does:
    a real file, since permission bits do not tell (root, read-only mounts)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
        return True
    except OSError:
        return False


def configure_numba_cache(package_dir: str | os.PathLike[str] | None = None) -> Path | None:
    """Point numba at the user cache when the package's ``__pycache__`` folders are not writable.
    Returns the folder it set, or None (in-tree cache usable, or NUMBA_CACHE_DIR already set)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    pkg = Path(package_dir) if package_dir is not None else _PACKAGE
    if all(_writable(pkg / sub / "__pycache__") for sub in _COMPILING):
        return None
    cache = user_cache_dir()
    if not _writable(cache):
        return None  # nowhere to write: numba compiles in memory, as before
    os.environ["NUMBA_CACHE_DIR"] = str(cache)
    config: Any = sys.modules.get("numba.core.config")  # a module: its settings are plain attributes
    if config is not None:  # numba imported already: its config read the environment at import
        config.CACHE_DIR = str(cache)
    return cache


def njit(*args: Any, **kwargs: Any) -> Any:
    """``numba.njit`` with the cache folder settled first (use it instead of importing numba)."""
    configure_numba_cache()
    import numba  # here: numba reads NUMBA_CACHE_DIR when first imported, so the folder is settled first

    return numba.njit(*args, **kwargs)
