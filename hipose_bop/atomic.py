"""Atomic file writes, the one implementation every writer of the package uses (floor 0: stdlib only,
so that the floor-1 modules ``results`` and ``detections`` can use it too).

A file is written to a uniquely named temp file beside its destination (same folder, so the final
:func:`os.replace` is atomic) and renamed onto it only when the whole content is written; on any
failure (exception, signal turned into an exception) the temp file is removed and the old file, if
any, stays as it was. The final file gets the mode any file of the user gets (``0o666 & ~umask``),
not mkstemp's 0600.

One module for every kind the package writes:

- :func:`atomic_write` (a handle), :func:`atomic_path` (a temp *name*, for writers that want a path);
- :func:`write_text_atomic`, :func:`write_bytes_atomic`, :func:`write_gzip_atomic`,
  :func:`write_json_atomic` (strict JSON), :func:`write_png_atomic` (imageio),
  :func:`save_torch_atomic` (``torch.save``);
- folders: :func:`atomic_folder` (build a stage folder, swap it in whole), :func:`swap_in_folder`
  (the swap alone: the old folder moved aside, the stage renamed in, the old one removed),
  :func:`move_into_place` (the one rename of a finished file or folder, for multi-file commits such
  as GT-info's journal) and :func:`remove_stale_temps` (leftovers of killed processes).

Every ``OSError`` they raise names the target, never the temp file or stage folder (a full disk,
no permission, a failed rename: ``OUT.csv: No space left on device``): an error that names the temp
file, a file inside the stage, or no file at all (``write(2)`` on a full disk) is raised again as
an ``OSError`` of the same errno naming the target (the original is its ``__cause__``); an error
naming another file (an input read inside the ``with`` block) is left as it is. ``torch.save``'s
``RuntimeError`` on a failed write becomes such an ``OSError`` too.

JSON has one rule for non-finite numbers (:func:`dumps_strict`, used by every JSON writer of the
package): the output is always strict JSON (RFC 8259, no ``NaN``/``Infinity`` token); a NaN or
+-inf is written as ``null`` by default (``nonfinite="null"``: scores of an empty set, unknown times)
or refused with ``nonfinite="error"``, a ValueError naming the file and the key.

``tests/test_architecture.py`` bans ``os.replace``/``os.rename``/``shutil.move`` everywhere else.
"""

from __future__ import annotations

import contextlib
import errno
import gzip
import json
import math
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal, NoReturn

__all__ = [
    "atomic_folder",
    "atomic_path",
    "atomic_write",
    "default_file_mode",
    "dumps_strict",
    "move_into_place",
    "remove_stale_temps",
    "save_torch_atomic",
    "swap_in_folder",
    "write_bytes_atomic",
    "write_gzip_atomic",
    "write_json_atomic",
    "write_png_atomic",
    "write_text_atomic",
]

PathLike = str | os.PathLike[str]
NonFinite = Literal["null", "error"]
NONFINITE_RULES = ("null", "error")


def default_file_mode() -> int:
    """Mode of a file the user creates: 0o666 minus the process umask (read without changing it)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return 0o666 & ~int(line.split()[1], 8)
    mask = os.umask(0o022)  # no /proc: read by setting and restoring
    os.umask(mask)
    return 0o666 & ~mask


def move_into_place(src: PathLike, dst: PathLike) -> None:
    """Rename a finished file or folder ``src`` onto ``dst`` (same file system: atomic).

    A file replaces ``dst``; a folder replaces only an absent or empty ``dst`` folder (else OSError),
    which is what :func:`swap_in_folder` builds on. The one rename of the package."""
    os.replace(src, dst)


def _remove(path: Path) -> None:
    """Remove a file or folder if present (never raises for a missing one)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _naming_target(error: OSError, temp: str | None, target: Path, unnamed: bool = True) -> OSError:
    """``error`` as an OSError naming ``target`` when it names the temp file ``temp`` (or a file inside
    it, for a stage folder), a not-yet-known temp name beside the target (``temp`` None: mkstemp and
    mkdtemp), or, with ``unnamed``, no file at all (write(2) on the temp file's descriptor); otherwise
    ``error`` itself (it is about another file)."""
    name = error.filename
    if isinstance(name, bytes):
        name = os.fsdecode(name)
    if name is None or isinstance(name, int):
        if not unnamed:
            return error
        new_name = str(target)
    elif temp is None:
        if Path(name).parent != target.parent:
            return error
        new_name = str(target)
    else:
        name = os.fspath(name)
        if name == temp:
            new_name = str(target)
        elif name.startswith(temp + os.sep):
            new_name = str(target) + name[len(temp):]
        else:
            return error
    # OSError(errno, ...) gives the errno's subclass (PermissionError, ...), as the original had.
    return OSError(error.errno, error.strerror or str(error) or type(error).__name__, new_name)


def _raise_naming_target(error: OSError, temp: str | None, target: Path, unnamed: bool = True) -> NoReturn:
    """Raise ``error`` again, as an OSError naming ``target`` where :func:`_naming_target` says so."""
    renamed = _naming_target(error, temp, target, unnamed)
    if renamed is error:
        raise error
    raise renamed from error


def _temp_file(path: Path) -> tuple[int, str]:
    """A unique temp file ``.<name>.<random>.tmp`` beside ``path``, with the user's file mode."""
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as error:
        _raise_naming_target(error, None, path)
    try:
        os.fchmod(fd, default_file_mode())
    except BaseException as error:
        os.close(fd)
        os.unlink(tmp_name)
        if isinstance(error, OSError):
            _raise_naming_target(error, tmp_name, path)
        raise
    return fd, tmp_name


@contextlib.contextmanager
def atomic_write(path: PathLike, mode: str = "w", **open_kwargs: Any) -> Iterator[Any]:
    """Open a temporary file beside ``path`` and move it onto ``path`` only if the block succeeds.

    ``mode`` and ``open_kwargs`` (e.g. ``encoding``, ``newline``) are passed to :func:`os.fdopen`.
    The temp name is unique (mkstemp); the final file gets :func:`default_file_mode`.
    """
    path = Path(path)
    fd, tmp_name = _temp_file(path)
    try:
        with os.fdopen(fd, mode, **open_kwargs) as handle:
            yield handle
        move_into_place(tmp_name, path)
    except OSError as error:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        _raise_naming_target(error, tmp_name, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise


@contextlib.contextmanager
def atomic_path(path: PathLike) -> Iterator[Path]:
    """Yield the name of a unique, empty temp file beside ``path`` for a writer that wants a file
    name (``torch.save``, ``DataFrame.to_parquet``); moved onto ``path`` if the block succeeds,
    removed otherwise. The name ends in ``.tmp``, so pass the format explicitly where a writer
    would guess it from the suffix."""
    path = Path(path)
    fd, tmp_name = _temp_file(path)
    os.close(fd)
    try:
        yield Path(tmp_name)
        move_into_place(tmp_name, path)
    except OSError as error:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        _raise_naming_target(error, tmp_name, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise


def write_text_atomic(path: PathLike, text: str, encoding: str = "utf-8", newline: str | None = "") -> Path:
    """Write ``text`` (UTF-8, line endings as given: ``newline=""`` translates nothing)."""
    with atomic_write(path, "w", encoding=encoding, newline=newline) as handle:
        handle.write(text)
    return Path(path)


def write_bytes_atomic(path: PathLike, data: bytes) -> Path:
    """Write ``data`` as is."""
    with atomic_write(path, "wb") as handle:
        handle.write(data)
    return Path(path)


def write_gzip_atomic(path: PathLike, data: bytes) -> Path:
    """Write ``data`` gzip-compressed (``gzip.compress``, default level: the bytes the package always wrote)."""
    return write_bytes_atomic(path, gzip.compress(data))


def _strict(value: Any, nonfinite: str, where: str, np: Any) -> Any:
    """Plain-JSON copy of ``value``: numpy types to Python, non-finite floats to None (or an error).
    ``np`` is the numpy module when it is loaded (a value can only be a numpy one if it is), else None."""
    if isinstance(value, dict):
        return {k: _strict(v, nonfinite, f"{where}/{k}", np) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(v, nonfinite, f"{where}[{i}]", np) for i, v in enumerate(value)]
    if np is not None:
        if isinstance(value, np.ndarray):
            return _strict(value.tolist(), nonfinite, where, np)
        if isinstance(value, np.bool_):
            return bool(value)
        if isinstance(value, np.integer):
            return int(value)
    if isinstance(value, bool):
        return value
    if isinstance(value, float) or (np is not None and isinstance(value, np.floating)):
        value = float(value)
        if not math.isfinite(value):
            if nonfinite == "error":
                raise ValueError(f"{where}: non-finite number {value} cannot be written as strict JSON")
            return None
    return value


def _json_default(value: Any) -> Any:
    raise TypeError(f"cannot serialise {type(value).__name__} to JSON")


def dumps_strict(content: Any, nonfinite: NonFinite = "null", where: str = "<json>", **kwargs: Any) -> str:
    """``json.dumps`` that always gives strict JSON (numpy arrays and scalars as Python values):
    non-finite floats -> ``null`` (``nonfinite="null"``, the default) or a ValueError naming ``where``
    and the key (``nonfinite="error"``)."""
    if nonfinite not in NONFINITE_RULES:
        raise ValueError(f"dumps_strict: nonfinite must be 'null' or 'error'; got {nonfinite!r}")
    kwargs.setdefault("default", _json_default)
    return json.dumps(_strict(content, nonfinite, where, sys.modules.get("numpy")), allow_nan=False, **kwargs)


def write_json_atomic(path: PathLike, content: Any, nonfinite: NonFinite = "null", **dumps_kwargs: Any) -> Path:
    """Write :func:`dumps_strict` ``(content, nonfinite, **dumps_kwargs)``: strict JSON (RFC 8259), a
    non-finite float written as ``null`` or, with ``nonfinite="error"``, a ValueError naming the file
    and key before anything is written. For the BOP toolkit's one-entry-per-line layout use
    ``hipose_bop.data.io.save_json_atomic``."""
    if "allow_nan" in dumps_kwargs:
        raise ValueError("write_json_atomic always writes strict JSON; allow_nan cannot be set")
    return write_text_atomic(path, dumps_strict(content, nonfinite, f"{path}:", **dumps_kwargs))


def write_png_atomic(path: PathLike, image: Any) -> Path:
    """Save a uint8/uint16 (H, W) or uint8 (H, W, 3) array as PNG with imageio (the writer the
    package has always used for masks and depth)."""
    import imageio.v2 as imageio  # lazy: floor 0 imports only the stdlib; imageio is needed only here
    import numpy as np  # lazy, as above

    with atomic_write(path, "wb") as handle:
        imageio.imwrite(handle, np.asarray(image), format="png")
    return Path(path)


def save_torch_atomic(path: PathLike, payload: Any) -> Path:
    """``torch.save(payload, <temp file>)``, then moved onto ``path`` (checkpoints, final models)."""
    import torch  # lazy: floor 0 imports only the stdlib, and torch is heavy

    with atomic_path(path) as tmp:
        try:
            torch.save(payload, tmp)
        except RuntimeError as error:
            # torch's C++ writer reports a failed write (a full disk: "basic_ios::clear: iostream
            # error") as RuntimeError, without errno or file: an OSError naming the target instead.
            if not any(word in str(error) for word in _TORCH_WRITE_ERRORS):
                raise
            raise OSError(_write_errno(Path(path).parent), f"cannot write the file ({error})", str(path)) from error
    return Path(path)


# Words of torch.save's RuntimeErrors that mean the write itself failed (PyTorchStreamWriter, iostream).
_TORCH_WRITE_ERRORS = ("iostream error", "failed writing", "cannot be opened", "unexpected pos", "write failed")


def _write_errno(folder: Path) -> int:
    """ENOSPC when ``folder``'s file system has no space left, else EIO (for writers that lose errno)."""
    with contextlib.suppress(OSError):
        stat = os.statvfs(folder)
        if stat.f_bavail == 0 or stat.f_favail == 0:
            return errno.ENOSPC
    return errno.EIO


def _stage_folder(final: Path) -> Path:
    """A unique, empty stage folder ``.<name>.tmp<PID>.<random>`` beside ``final`` (the PID lets
    :func:`remove_stale_temps` tell a killed writer's leftovers from a live one's)."""
    final.parent.mkdir(parents=True, exist_ok=True)
    try:
        return Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp{os.getpid()}.", dir=final.parent))
    except OSError as error:
        _raise_naming_target(error, None, final)


def swap_in_folder(staged: PathLike, final: PathLike, aside: PathLike | None = None) -> Path:
    """Replace the folder ``final`` by the finished folder ``staged`` (same parent folder).

    The old ``final`` (if any) is renamed to ``aside`` (default ``.<name>.old``), ``staged`` is
    renamed to ``final`` and ``aside`` is removed. Readers see the old or the new folder, never a
    mix; only between the two renames is ``final`` briefly absent. Safe to repeat after a crash at
    any point (a leftover ``aside`` is removed first)."""
    staged, final = Path(staged), Path(final)
    aside = final.with_name(f".{final.name}.old") if aside is None else Path(aside)
    _remove(aside)
    if final.exists():
        move_into_place(final, aside)
    move_into_place(staged, final)
    _remove(aside)
    return final


@contextlib.contextmanager
def atomic_folder(final: PathLike, if_exists: Literal["replace", "keep"] = "replace") -> Iterator[Path]:
    """Yield a fresh stage folder beside ``final``; when the block succeeds it becomes ``final``.

    ``if_exists="replace"`` swaps it in over an existing ``final`` (:func:`swap_in_folder`);
    ``"keep"`` keeps an existing ``final`` (e.g. a cache entry another process wrote first) and
    drops the stage. On any failure the stage is removed and ``final`` is untouched."""
    final = Path(final)
    stage = _stage_folder(final)
    try:
        yield stage
        if if_exists == "replace":
            swap_in_folder(stage, final, aside=stage.with_name(stage.name + ".old"))
        elif not final.exists():
            try:
                move_into_place(stage, final)
            except OSError:
                if not final.exists():
                    raise
                _remove(stage)  # lost a race with another writer: theirs stays
        else:
            _remove(stage)
    except OSError as error:
        _remove(stage)
        # A file written inside the stage is named as it will be in ``final``. An error naming no
        # file comes from the caller's block, not from a write of ours: it is left as it is.
        _raise_naming_target(error, str(stage), final, unnamed=False)
    except BaseException:
        _remove(stage)
        raise


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # alive, another user's
    return True


def remove_stale_temps(folder: PathLike, pattern: str = "*", include_own: bool = False) -> list[Path]:
    """Remove temp folders/files ``<pattern>.tmp<PID>[.<random>]`` in ``folder`` (hidden or not)
    whose writer process no longer lives; a live writer's are kept, and so are this process's own
    unless ``include_own`` (the caller knows it is not writing any now). Returns what was removed."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    for tmp in sorted({*folder.glob(f"{pattern}.tmp*"), *folder.glob(f".{pattern}.tmp*")}):
        pid_text = tmp.name.rsplit(".tmp", 1)[-1].split(".", 1)[0]
        if not pid_text.isdigit():
            continue
        pid = int(pid_text)
        if (pid != os.getpid() and _pid_alive(pid)) or (pid == os.getpid() and not include_own):
            continue
        _remove(tmp)
        removed.append(tmp)
    return removed
