"""File I/O for BOP datasets: JSON in the BOP toolkit's layout, 16-bit depth PNGs, atomic writes.

Every writer goes through :mod:`hipose_bop.atomic` (temp file in the same folder + rename, cleanup on
failure) so an interrupted job never leaves a half-written file behind; the file gets the mode any
file the user creates gets (0666 minus the umask), not mkstemp's 0600. ``atomic_write`` and
``default_file_mode`` are re-exported here for the modules that import them from the data layer.

Readers (:func:`read_bytes`, :func:`read_text`, :func:`load_json`, :func:`load_image`) are the one
layer that turns every way a file can be unreadable (missing, a folder, no permission, truncated or
fake gzip, not UTF-8, not JSON, not an image) into a :class:`BopFormatError` naming the file.

JSON output is strict (RFC 8259, ``allow_nan=False``): a non-finite float (NaN, +-inf) is written
as ``null`` by default, or refused with ``nonfinite="error"`` (the message names the file and key).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import numpy as np
from numpy.typing import NDArray

from hipose_bop.atomic import atomic_write, default_file_mode, write_png_atomic, write_text_atomic
from hipose_bop.bounded_read import read_input_bytes

__all__ = [
    "BopFormatError",
    "atomic_write",
    "default_file_mode",
    "file_sha256",
    "ensure_writable_dir",
    "read_bytes",
    "read_text",
    "load_json",
    "dumps_strict",
    "save_json_atomic",
    "load_image",
    "check_depth_image",
    "load_depth_png",
    "save_depth_png_atomic",
    "save_png_atomic",
    "save_jpg_atomic",
]


class BopFormatError(ValueError):
    """A BOP file is missing, unreadable or malformed; the message names file, key and expected form."""


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB chunks (the one helper: encodings, checkpoints,
    backbone weights, detection files and cache keys use it)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def ensure_writable_dir(path: str | os.PathLike[str], what: str = "output folder") -> Path:
    """Prove that ``path`` (a folder, existing or to be created) can be written, before any long
    computation, without creating it: a probe file is made and removed in ``path`` or, when it does
    not exist yet, in its nearest existing ancestor. Raises BopFormatError naming the folder."""
    path = Path(path)
    probe_dir = path
    while not probe_dir.exists() and probe_dir != probe_dir.parent:
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir():
        raise BopFormatError(f"{path}: {what} cannot be created: {probe_dir} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-probe.", dir=probe_dir)
        os.close(fd)
        os.unlink(probe)
    except OSError as error:
        raise BopFormatError(f"{path}: {what} is not writable ({error.strerror or error} in {probe_dir})") from None
    return path


# ------------------------------------------------------------------------------------ readers


def _check_file(path: Path, what: str) -> Path:
    if path.is_dir():
        raise BopFormatError(f"{path}: is a folder; expected a {what}")
    if not path.is_file():
        raise BopFormatError(f"{path}: {what} not found")
    return path


def read_bytes(path: str | os.PathLike[str], what: str = "file") -> bytes:
    """Bytes of a file, gunzipped when it is gzip (``.gz`` name or gzip magic), at most
    ``HIPOSE_BOP_MAX_INPUT_MB`` once decompressed (:mod:`hipose_bop.bounded_read`: a gzip bomb is refused
    without being inflated into memory).

    Every failure is a BopFormatError naming the file: missing, a folder, unreadable, too large, a
    truncated gzip stream or a ``.gz`` whose body is not gzip.
    """
    path = _check_file(Path(path), what)
    return read_input_bytes(path, what, error=BopFormatError)


def read_text(path: str | os.PathLike[str], what: str = "file") -> str:
    """UTF-8 text of a file (a leading BOM is kept; callers decide); decode errors name file and byte."""
    raw = read_bytes(path, what)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as error:
        raise BopFormatError(
            f"{path}: byte {error.start} is not UTF-8 ({raw[error.start:error.start + 1]!r}); expected UTF-8 text"
        ) from None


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


def load_json(path: str | os.PathLike[str], keys_to_int: bool = False) -> Any:
    """Load a JSON file (plain or gzip); with ``keys_to_int`` top-level keys that look like ints become ints.

    Raises BopFormatError naming the file (and line:column for syntax errors).
    """
    path = Path(path)
    text = read_text(path, "JSON file")
    try:
        data = json.loads(text[1:] if text.startswith("\ufeff") else text)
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


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    raise TypeError(f"cannot serialise {type(value).__name__} to JSON")


def _strict(value: Any, nonfinite: str, where: str) -> Any:
    """Plain-JSON copy of ``value``: numpy types to Python, non-finite floats to None (or an error)."""
    if isinstance(value, dict):
        return {k: _strict(v, nonfinite, f"{where}/{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(v, nonfinite, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, np.ndarray):
        return _strict(value.tolist(), nonfinite, where)
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        if not math.isfinite(value):
            if nonfinite == "error":
                raise ValueError(f"{where}: non-finite number {value} cannot be written as strict JSON")
            return None
    return value


def dumps_strict(content: Any, nonfinite: str = "null", where: str = "<json>", **kwargs: Any) -> str:
    """``json.dumps`` that always gives strict JSON: non-finite floats -> ``null`` (``nonfinite="null"``)
    or ValueError naming ``where`` and the key (``nonfinite="error"``)."""
    if nonfinite not in ("null", "error"):
        raise ValueError(f"dumps_strict: nonfinite must be 'null' or 'error'; got {nonfinite!r}")
    kwargs.setdefault("default", _json_default)
    return json.dumps(_strict(content, nonfinite, where), allow_nan=False, **kwargs)


def save_json_atomic(path: str | os.PathLike[str], content: Any, nonfinite: str = "null") -> None:
    """Write JSON like bop_toolkit ``inout.save_json``: one top-level entry per line, keys sorted.

    Always strict JSON: non-finite floats become ``null`` (or raise with ``nonfinite="error"``).
    """
    where = str(path)

    def dump(value: Any, key: str) -> str:
        return dumps_strict(value, nonfinite, f"{where}:{key}", sort_keys=True)

    if isinstance(content, dict):
        items = sorted(content.items(), key=lambda kv: (isinstance(kv[0], str), kv[0]))
        lines = [f'"{key}": {dump(value, str(key))}' for key, value in items]
        text = "{\n" + ",\n".join(lines) + "\n}" if lines else "{}"
    elif isinstance(content, list):
        lines = [dump(value, f"[{i}]") for i, value in enumerate(content)]
        text = "[\n" + ",\n".join(lines) + "\n]" if lines else "[]"
    else:
        text = dump(content, "")
    write_text_atomic(path, text, newline=None)


def load_image(path: str | os.PathLike[str]) -> NDArray[Any]:
    """Load an image as stored (uint8 RGB (H,W,3), gray (H,W), or uint16 (H,W))."""
    path = _check_file(Path(path), "image file")
    try:
        return np.asarray(imageio.imread(path))
    except Exception as error:  # imageio raises many types for corrupt files
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise BopFormatError(f"{path}: cannot read image ({reason}); expected a PNG/JPEG/TIFF image") from None


# BOP depth images are "saved as 16-bit unsigned short" (bop_toolkit docs/bop_datasets_format.md); the
# toolkit's inout.load_depth casts whatever it decodes to float32, so an 8-bit PNG would be scored as depth
# units 0..255 without a word. A TIFF (ITODD, XYZ-IBD) may also hold float32 depth, which that cast keeps.
_DEPTH_DTYPES: dict[str, tuple[type[np.generic], ...]] = {".tif": (np.uint16, np.float32),
                                                          ".tiff": (np.uint16, np.float32)}


def check_depth_image(raw: NDArray[Any], where: str | os.PathLike[str], suffix: str) -> None:
    """Refuse a decoded depth image that breaks the BOP rules: one channel, and uint16 (a ``.tif`` may also
    be float32); ``suffix`` is the file's (``.png``), ``where`` what the message names."""
    if raw.ndim != 2:
        raise BopFormatError(f"{where}: depth image must be single-channel; got shape {raw.shape}")
    allowed = _DEPTH_DTYPES.get(suffix.lower(), (np.uint16,))
    if raw.dtype.type not in allowed:
        form = "a 16-bit (uint16) or float32 TIFF" if len(allowed) > 1 else "a 16-bit (uint16) PNG"
        raise BopFormatError(f"{where}: depth image is {raw.dtype}; expected {form} (BOP depth images are 16-bit "
                             "unsigned: raw depth x depth_scale = mm)")


def load_depth_png(path: str | os.PathLike[str], depth_scale: float = 1.0) -> NDArray[np.float32]:
    """Depth in mm as float32 (H, W): raw uint16 × depth_scale computed in float32 as bop_toolkit does.
    A depth image that is not single-channel uint16 (float32 also for a TIFF) is refused naming the file."""
    raw = load_image(path)
    check_depth_image(raw, path, Path(path).suffix)
    return raw.astype(np.float32) * np.float32(depth_scale)


def save_depth_png_atomic(path: str | os.PathLike[str], depth_mm: NDArray[Any], depth_scale: float = 1.0) -> None:
    """Save depth (H, W) in mm as a 16-bit PNG holding round(depth_mm / depth_scale)."""
    raw = np.round(np.asarray(depth_mm, dtype=np.float64) / depth_scale)
    if raw.min(initial=0) < 0 or raw.max(initial=0) > 65535:
        raise ValueError(f"{path}: depth / depth_scale out of the uint16 range")
    save_png_atomic(path, raw.astype(np.uint16))


def save_png_atomic(path: str | os.PathLike[str], image: NDArray[Any]) -> None:
    """Save uint8/uint16 (H,W) or uint8 (H,W,3) as PNG, atomically (:func:`hipose_bop.atomic.write_png_atomic`)."""
    write_png_atomic(path, image)


def save_jpg_atomic(path: str | os.PathLike[str], image: NDArray[np.uint8], quality: int = 95) -> None:
    """Save uint8 (H,W,3) RGB as JPEG (BOP PBR images are JPEG), atomically."""
    with atomic_write(path, "wb") as handle:
        imageio.imwrite(handle, np.asarray(image), format="jpeg", quality=quality)
