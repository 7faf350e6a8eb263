"""Reading files that a user hands us, and hashing them: the one home of the readers that name the
file on every failure, of :class:`BopFormatError` and of the file digests that cache keys use.

Every way a file can be unreadable (missing, a folder, no permission, larger than the input cap,
truncated or fake gzip, not UTF-8, not JSON, not an image) becomes ONE exception whose message names
the file. The readers take the exception to raise (``error``, default :class:`BopFormatError`) so that
the floor-1 formats keep their own (``detections.DetectionFormatError``, the ``ValueError`` of
``results``), and ``missing_error`` for a file that does not exist (default ``error``; the detection
reader raises ``FileNotFoundError``).

Floor 0 (ARCHITECTURE.md): standard library only at import time; bytes are read through
:mod:`hipose_bop.bounded_read` (the size cap, gzip bombs refused), the one same-floor import this
module makes. :func:`load_image` imports imageio and numpy inside the function.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hipose_bop.bounded_read import iter_input_lines, read_input_bytes

if TYPE_CHECKING:  # annotations only: numpy is imported inside load_image
    from numpy.typing import NDArray

__all__ = [
    "BopFormatError",
    "ErrorType",
    "check_file",
    "read_bytes",
    "read_text",
    "read_json_text",
    "iter_text_lines",
    "load_json",
    "load_image",
    "file_sha256",
    "portable_path",
    "hash_file_into",
]

_CHUNK_BYTES = 1 << 20
_BOM = "\ufeff"

ErrorType = Callable[[str], Exception]
PathLike = str | os.PathLike[str]


class BopFormatError(ValueError):
    """A BOP file is missing, unreadable or malformed; the message names file, key and expected form."""


# ------------------------------------------------------------------------------------ readers


def check_file(path: PathLike, what: str = "file", error: ErrorType = BopFormatError,
               missing_error: ErrorType | None = None) -> Path:
    """``path`` as a Path when it is a file; a folder is ``error``, a missing path ``missing_error``
    (default ``error``), each naming the path and ``what`` was expected there."""
    path = Path(path)
    if path.is_dir():
        raise error(f"{path}: is a folder; expected a {what}")
    if not path.is_file():
        raise (missing_error or error)(f"{path}: {what} not found")
    return path


def read_bytes(path: PathLike, what: str = "file", error: ErrorType = BopFormatError,
               missing_error: ErrorType | None = None) -> bytes:
    """Bytes of a file, gunzipped when it is gzip (``.gz`` name or gzip magic), at most
    ``HIPOSE_BOP_MAX_INPUT_MB`` once decompressed (:mod:`hipose_bop.bounded_read`: a gzip bomb is refused
    without being inflated into memory).

    Every failure is one ``error`` naming the file (``missing_error`` for a missing one): a folder,
    unreadable, too large, a truncated gzip stream or a ``.gz`` whose body is not gzip.
    """
    path = check_file(path, what, error, missing_error)
    return read_input_bytes(path, what, error=error)


def _not_utf8(where: str, raw: bytes, start: int, error: ErrorType, offset: int = 0) -> Exception:
    """The error for ``raw[start]``, not UTF-8; the message counts bytes from the file's start
    (``offset`` = where ``raw`` begins in the file)."""
    return error(f"{where}: byte {offset + start} is not UTF-8 ({raw[start:start + 1]!r}); expected UTF-8 text")


def read_text(path: PathLike, what: str = "file", error: ErrorType = BopFormatError,
              missing_error: ErrorType | None = None) -> str:
    """UTF-8 text of a file as :func:`read_bytes` reads it (a leading BOM is kept; callers decide);
    a decode error names the file and the byte."""
    raw = read_bytes(path, what, error, missing_error)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _not_utf8(str(path), raw, exc.start, error) from None


def read_json_text(path: PathLike, what: str = "JSON file", error: ErrorType = BopFormatError,
                   missing_error: ErrorType | None = None) -> str:
    """The text of a JSON document (:func:`read_text`) without its leading BOM, which ``json.loads``
    refuses but editors on Windows write."""
    text = read_text(path, what, error, missing_error)
    return text[1:] if text.startswith(_BOM) else text


def iter_text_lines(path: PathLike, what: str = "file", error: ErrorType = BopFormatError,
                    missing_error: ErrorType | None = None) -> Iterator[str]:
    """The UTF-8 lines of an uncompressed text file, streamed under the input size cap
    (:func:`hipose_bop.bounded_read.iter_input_lines`): split on ``\\n`` only, ``\\n`` removed, a final
    newline makes no empty line. The file is checked on the first ``next``; a byte that is not UTF-8
    names ``file:line`` and its offset in the file."""
    path = check_file(path, what, error, missing_error)
    for line_no, (offset, raw) in enumerate(iter_input_lines(path, what=what, error=error), start=1):
        try:
            yield raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise _not_utf8(f"{path}:{line_no}", raw, exc.start, error, offset) from None


def _int_keys(obj: Any) -> Any:
    # BOP JSON files key images and objects by str(int); convert those back (bop_toolkit keys_to_int).
    if isinstance(obj, dict):
        out = {}
        for key, value in obj.items():
            try:
                out[int(key)] = value
            except (TypeError, ValueError):
                out[key] = value
        return out
    return obj


def load_json(path: PathLike, keys_to_int: bool = False) -> Any:
    """Load a JSON file (plain or gzip); with ``keys_to_int`` top-level keys that look like ints become ints.

    Raises BopFormatError naming the file (and line:column for syntax errors).
    """
    path = Path(path)
    text = read_json_text(path, "JSON file")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as error:
        raise BopFormatError(
            f"{path}:{error.lineno}:{error.colno}: not valid JSON ({error.msg}); expected a JSON document"
        ) from None
    except RecursionError:
        raise BopFormatError(f"{path}: JSON nested too deeply") from None
    except ValueError as error:  # Python's integer-length limit (a number of more than 4300 digits)
        raise BopFormatError(f"{path}: a number with too many digits ({str(error).split(';')[0]}); "
                             "expected BOP numbers") from None
    return _int_keys(data) if keys_to_int else data


def load_image(path: PathLike) -> NDArray[Any]:
    """Load an image as stored: a numpy array, uint8 RGB (H,W,3), gray (H,W), or uint16 (H,W).

    Raises BopFormatError naming the file when it is missing, a folder or not a readable image."""
    import imageio.v2 as imageio  # lazy: floor 0 imports only the standard library
    import numpy as np

    path = check_file(path, "image file")
    try:
        return np.asarray(imageio.imread(path))
    except Exception as error:  # imageio raises many types for corrupt files
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise BopFormatError(f"{path}: cannot read image ({reason}); expected a PNG/JPEG/TIFF image") from None


# ------------------------------------------------------------------------------------ digests


def file_sha256(path: PathLike) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB chunks (the one helper: encodings, checkpoints,
    backbone weights, detection files and cache keys use it)."""
    digest = hashlib.sha256()
    hash_file_into(digest, path, with_name=False)
    return digest.hexdigest()


def hash_file_into(digest: Any, path: PathLike, *, with_name: bool = True) -> None:
    """Feed a file's content (and, ``with_name``, its name first; an absent file as ``<absent>``)
    into a running hashlib ``digest``, in 1 MiB chunks: a cache key over several files."""
    path = Path(path)
    if with_name:
        digest.update(path.name.encode() + b"\0")
        if not path.is_file():
            digest.update(b"<absent>")
            return
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(_CHUNK_BYTES), b""):
            digest.update(block)


def portable_path(path: str | os.PathLike[str], root: str | os.PathLike[str]) -> str:
    """``path`` as a committed report records it: relative to ``root`` (the repository) when inside it,
    else only its last two parts after ``.../``, so that no folder of the measuring machine is recorded."""
    resolved, base = Path(path).resolve(), Path(root).resolve()
    try:
        return resolved.relative_to(base).as_posix()
    except ValueError:
        return ".../" + "/".join(resolved.parts[-2:])
