"""Atomic file writes, the one implementation every writer of the package uses (floor 0: stdlib only,
so that the floor-1 modules ``results`` and ``detections`` can use it too).

A file is written to a uniquely named temp file beside its destination and renamed onto it only when
the whole content is written; on any failure (exception, signal) the temp file is removed and the old
file, if any, stays as it was. The final file gets the mode any file of the user gets
(``0o666 & ~umask``), not mkstemp's 0600.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["atomic_write", "default_file_mode"]


def default_file_mode() -> int:
    """Mode of a file the user creates: 0o666 minus the process umask (read without changing it)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return 0o666 & ~int(line.split()[1], 8)
    mask = os.umask(0o022)  # no /proc: read by setting and restoring
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "w", **open_kwargs: Any) -> Iterator[Any]:
    """Open a temporary file beside ``path`` and move it onto ``path`` only if the block succeeds.

    ``mode`` and ``open_kwargs`` (e.g. ``encoding``, ``newline``) are passed to :func:`os.fdopen`.
    The temp name is unique (mkstemp); the final file gets :func:`default_file_mode`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, default_file_mode())
        with os.fdopen(fd, mode, **open_kwargs) as handle:
            yield handle
        os.replace(tmp_name, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise
