"""Reading untrusted files with bounded memory: a size cap on what a file holds once decompressed.

Every reader of a file the user hands in (detection files, COCO results, the results CSV, the BOP
JSON reader) reads through this module, so a gzip bomb (1 MiB on disk, gigabytes once inflated), a
gzip whose size field lies, or a file larger than anything the package reads is refused with ONE line
naming the file, instead of taking the machine's memory or ending in a MemoryError.

The cap is ``HIPOSE_BOP_MAX_INPUT_MB`` MiB (default 256 MiB: the largest BOP detection and results
files are well below it), raised by setting that variable. A gzip stream is inflated twice: first
counted and thrown away chunk by chunk (nothing kept, so a bomb costs CPU up to the cap and no
memory), then into a buffer of exactly the counted size. Floor 0: standard library only.
"""

from __future__ import annotations

import gzip
import io
import math
import os
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = ["MAX_INPUT_ENV", "DEFAULT_MAX_INPUT_MB", "InputTooLargeError", "max_input_bytes", "read_input_bytes",
           "iter_input_lines"]

MAX_INPUT_ENV = "HIPOSE_BOP_MAX_INPUT_MB"
DEFAULT_MAX_INPUT_MB = 256
_CHUNK = 1 << 20
_GZIP_MAGIC = b"\x1f\x8b"

ErrorType = Callable[[str], Exception]


class InputTooLargeError(ValueError):
    """An input file is (or decompresses to) more than the cap; the message names the file and the variable."""


def max_input_bytes() -> int:
    """The cap in bytes: ``$HIPOSE_BOP_MAX_INPUT_MB`` MiB (a positive number, fractions allowed), else 256 MiB."""
    text = os.environ.get(MAX_INPUT_ENV, "").strip()
    if not text:
        return DEFAULT_MAX_INPUT_MB << 20
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{MAX_INPUT_ENV}={text!r}: expected a positive number of MiB (default "
                         f"{DEFAULT_MAX_INPUT_MB})")
    return max(1, int(value * (1 << 20)))


def _mib(n_bytes: int) -> str:
    return f"{n_bytes / (1 << 20):g} MiB"


def _too_large(path: Path, what: str, limit: int, how: str, error: ErrorType) -> Exception:
    message = (f"{path}: {what} {how} more than the {_mib(limit)} allowed for an input file; if the file is "
               f"genuine, set {MAX_INPUT_ENV} to a larger number of MiB")
    return InputTooLargeError(message) if error is ValueError else error(message)


def _open(path: Path, what: str, error: ErrorType) -> io.BufferedReader:
    try:
        return open(path, "rb")
    except IsADirectoryError:
        raise error(f"{path}: is a folder; expected a {what}") from None
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None


def _size_on_disk(handle: io.BufferedReader) -> int:
    try:
        return os.fstat(handle.fileno()).st_size
    except OSError:
        return 0  # the reads below still count every byte


def _inflate(handle: io.BufferedReader, path: Path, what: str, limit: int, error: ErrorType,
             sink: Callable[[bytes], object] | None) -> int:
    """Inflate the gzip stream of ``handle`` chunk by chunk, refusing at ``limit`` bytes; returns the size."""
    handle.seek(0)
    total = 0
    try:
        with gzip.GzipFile(fileobj=handle, mode="rb") as stream:
            while chunk := stream.read(_CHUNK):
                total += len(chunk)
                if total > limit:
                    raise _too_large(path, what, limit, "decompresses to", error)
                if sink is not None:
                    sink(chunk)
    except (OSError, EOFError, zlib.error) as exc:
        raise error(f"{path}: truncated or corrupt gzip stream ({exc})") from None
    return total


def read_input_bytes(path: str | os.PathLike[str], what: str = "file", error: ErrorType = ValueError,
                     limit: int | None = None) -> bytes:
    """Bytes of an untrusted file, gunzipped when it is gzip (gzip magic, whatever the name says), at
    most ``limit`` bytes (default :func:`max_input_bytes`) once decompressed.

    Every failure is one ``error(message)`` naming the file (``InputTooLargeError`` for the cap when
    ``error`` is ValueError): a folder, unreadable, more than the cap on disk or once decompressed, a
    truncated or corrupt gzip stream, a ``.gz`` name on a body that is not gzip. A missing file is the
    caller's to report (each reader has its own wording), else it is ``error`` too.
    """
    path = Path(path)
    limit = max_input_bytes() if limit is None else limit
    with _open(path, what, error) as handle:
        if _size_on_disk(handle) > limit:
            raise _too_large(path, what, limit, "is", error)
        try:
            head = handle.read(2)
        except OSError as exc:
            raise error(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
        is_gzip = head == _GZIP_MAGIC
        if path.suffix == ".gz" and not is_gzip:
            raise error(f"{path}: name ends in .gz but the content is not gzip (expected a gzip stream)")
        if not is_gzip:
            try:
                rest = handle.read(limit + 1 - len(head))
            except OSError as exc:
                raise error(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
            if len(head) + len(rest) > limit:  # grew since fstat, or not a regular file
                raise _too_large(path, what, limit, "is", error)
            return head + rest
        size = _inflate(handle, path, what, limit, error, None)  # count only: a bomb stops at the cap
        buffer = io.BytesIO()
        if size:
            buffer.seek(size - 1)
            buffer.write(b"\0")  # one allocation of the counted size, filled in place
            buffer.seek(0)
        _inflate(handle, path, what, limit, error, buffer.write)
        return buffer.getvalue()


def iter_input_lines(path: str | os.PathLike[str], what: str = "file", error: ErrorType = ValueError,
                     limit: int | None = None) -> Iterator[tuple[int, bytes]]:
    """(byte offset, line without its ``\\n``) of an untrusted uncompressed text file, streamed: lines are
    split on ``\\n`` only and a final newline makes no empty line, as iterating a file does. At most
    ``limit`` bytes in all (default :func:`max_input_bytes`), so a file without newlines cannot make
    one line take the memory either. Failures as :func:`read_input_bytes`."""
    path = Path(path)
    limit = max_input_bytes() if limit is None else limit
    with _open(path, what, error) as handle:
        if _size_on_disk(handle) > limit:
            raise _too_large(path, what, limit, "is", error)
        offset = 0
        while True:
            try:
                line = handle.readline(limit + 1 - offset)
            except OSError as exc:
                raise error(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
            if not line:
                return
            if offset + len(line) > limit:
                raise _too_large(path, what, limit, "is", error)
            yield offset, line[:-1] if line.endswith(b"\n") else line
            offset += len(line)
