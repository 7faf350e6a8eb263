"""File I/O for BOP datasets: JSON in the BOP toolkit's layout, 16-bit depth PNGs, atomic writes.

Every writer goes through :mod:`hipose_bop.atomic` (temp file in the same folder + rename, cleanup on
failure) so an interrupted job never leaves a half-written file behind; the file gets the mode any
file the user creates gets (0666 minus the umask), not mkstemp's 0600. ``atomic_write``,
``default_file_mode`` and ``dumps_strict`` are re-exported here for the modules that import them from
the data layer.

Readers (:func:`read_bytes`, :func:`read_text`, :func:`load_json`, :func:`load_image`), the
:class:`BopFormatError` they raise naming the file and :func:`file_sha256` live in
:mod:`hipose_bop.file_io` (floor 0, so that ``detections`` and ``results`` read through them too) and
are re-exported here under their old names; the BOP-specific checks (depth images) stay here.

JSON output is strict (RFC 8259, ``allow_nan=False``), one rule for the whole package
(:func:`hipose_bop.atomic.dumps_strict`): a non-finite float (NaN, +-inf) is written as ``null`` by
default, or refused with ``nonfinite="error"`` (the message names the file and key).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import numpy as np
from numpy.typing import NDArray

from hipose_bop.atomic import (
    NonFinite,
    atomic_write,
    default_file_mode,
    dumps_strict,
    write_png_atomic,
    write_text_atomic,
)
from hipose_bop.file_io import (
    BopFormatError,
    file_sha256,
    load_image,
    load_json,
    read_bytes,
    read_text,
)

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


def save_json_atomic(path: str | os.PathLike[str], content: Any, nonfinite: NonFinite = "null") -> None:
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
