"""File I/O for BOP datasets: JSON in the BOP toolkit's layout, 16-bit depth PNGs, atomic writes.

Every writer goes through :func:`atomic_write` (temp file in the same folder + ``os.replace``) so an
interrupted job never leaves a half-written file behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "BopFormatError",
    "atomic_write",
    "load_json",
    "save_json_atomic",
    "load_image",
    "load_depth_png",
    "save_depth_png_atomic",
    "save_png_atomic",
    "save_jpg_atomic",
]


class BopFormatError(ValueError):
    """A BOP file is missing, unreadable or malformed; the message names file, key and expected form."""


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "w") -> Iterator[Any]:
    """Open a temporary file beside ``path`` and move it onto ``path`` only if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as handle:
            yield handle
        os.replace(tmp_name, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise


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
    """Load a JSON file; with ``keys_to_int`` top-level keys that look like ints become ints."""
    path = Path(path)
    if not path.is_file():
        raise BopFormatError(f"{path}: file not found")
    try:
        with open(path) as handle:
            data = json.load(handle)
    except json.JSONDecodeError as error:
        raise BopFormatError(f"{path}: not valid JSON ({error})") from error
    return _int_keys(data) if keys_to_int else data


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    raise TypeError(f"cannot serialise {type(value).__name__} to JSON")


def save_json_atomic(path: str | os.PathLike[str], content: Any) -> None:
    """Write JSON like bop_toolkit ``inout.save_json``: one top-level entry per line, keys sorted."""
    if isinstance(content, dict):
        items = sorted(content.items(), key=lambda kv: (isinstance(kv[0], str), kv[0]))
        lines = [
            f'"{key}": {json.dumps(value, sort_keys=True, default=_json_default)}' for key, value in items
        ]
        text = "{\n" + ",\n".join(lines) + "\n}" if lines else "{}"
    elif isinstance(content, list):
        lines = [json.dumps(value, sort_keys=True, default=_json_default) for value in content]
        text = "[\n" + ",\n".join(lines) + "\n]" if lines else "[]"
    else:
        text = json.dumps(content, sort_keys=True, default=_json_default)
    with atomic_write(path) as handle:
        handle.write(text)


def load_image(path: str | os.PathLike[str]) -> NDArray[Any]:
    """Load an image as stored (uint8 RGB (H,W,3), gray (H,W), or uint16 (H,W))."""
    import imageio.v2 as imageio

    path = Path(path)
    if not path.is_file():
        raise BopFormatError(f"{path}: image file not found")
    try:
        return np.asarray(imageio.imread(path))
    except Exception as error:  # imageio raises many types for corrupt files
        raise BopFormatError(f"{path}: cannot read image ({error})") from error


def load_depth_png(path: str | os.PathLike[str], depth_scale: float = 1.0) -> NDArray[np.float32]:
    """Depth in mm as float32 (H, W): raw uint16 × depth_scale computed in float32 as bop_toolkit does."""
    raw = load_image(path)
    if raw.ndim != 2:
        raise BopFormatError(f"{path}: depth image must be single-channel; got shape {raw.shape}")
    return raw.astype(np.float32) * np.float32(depth_scale)


def save_depth_png_atomic(path: str | os.PathLike[str], depth_mm: NDArray[Any], depth_scale: float = 1.0) -> None:
    """Save depth (H, W) in mm as a 16-bit PNG holding round(depth_mm / depth_scale)."""
    raw = np.round(np.asarray(depth_mm, dtype=np.float64) / depth_scale)
    if raw.min(initial=0) < 0 or raw.max(initial=0) > 65535:
        raise ValueError(f"{path}: depth / depth_scale out of the uint16 range")
    save_png_atomic(path, raw.astype(np.uint16))


def save_png_atomic(path: str | os.PathLike[str], image: NDArray[Any]) -> None:
    """Save uint8/uint16 (H,W) or uint8 (H,W,3) as PNG, atomically."""
    import imageio.v2 as imageio

    with atomic_write(path, "wb") as handle:
        imageio.imwrite(handle, np.asarray(image), format="png")


def save_jpg_atomic(path: str | os.PathLike[str], image: NDArray[np.uint8], quality: int = 95) -> None:
    """Save uint8 (H,W,3) RGB as JPEG (BOP PBR images are JPEG), atomically."""
    import imageio.v2 as imageio

    with atomic_write(path, "wb") as handle:
        imageio.imwrite(handle, np.asarray(image), format="jpeg", quality=quality)
