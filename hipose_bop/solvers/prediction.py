"""The per-detection network output that the solvers consume, and its file format.

File format (``.npz``, compressed, no pickles), written atomically:
``format_version`` (int), ``count`` (int) and, for record ``i``, arrays prefixed ``r{i}_``:
``xyz_m`` (N, 3) float32, ``mask_prob`` (N,) float32, ``code_prob`` (N, 16) float32 (bit 0 = MSB),
``ids`` int64 [obj_id, scene_id, im_id], ``box_xywh`` (4,) float64, ``score`` float64,
``encoding_path`` (str), ``encoding_sha256`` (str), ``R_gt`` (3, 3) / ``t_gt_mm`` (3,) float64 (NaN when
absent). Points are in metres as the network sees them (camera frame); solvers convert to mm.
"""

from __future__ import annotations

import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hipose_bop.data.io import atomic_write
from hipose_bop.solvers.result import N_BITS, validate_network_arrays

__all__ = ["FORMAT_VERSION", "Prediction", "PredictionFileError", "save_predictions", "load_predictions"]

FORMAT_VERSION = 1


class PredictionFileError(ValueError):
    """A prediction file is missing, corrupt or in an unknown format; the message names the file."""


@dataclass(frozen=True)
class Prediction:
    """Network output for one detection.

    Attributes:
        xyz_m: (N, 3) observed points, camera frame, metres.
        mask_prob: (N,) foreground probability.
        code_prob: (N, 16) bit probabilities, bit 0 = MSB.
        obj_id, scene_id, im_id: BOP ids.
        box_xywh: (4,) detection box in pixels; score: detection score.
        encoding_path, encoding_sha256: which encoding file the codes refer to ('' if none).
        R_gt, t_gt_mm: optional GT pose (3, 3) and (3,) mm, for diagnostics and studies.
    """

    xyz_m: NDArray[np.floating]
    mask_prob: NDArray[np.floating]
    code_prob: NDArray[np.floating]
    obj_id: int
    scene_id: int = -1
    im_id: int = -1
    box_xywh: NDArray[np.float64] | None = None
    score: float = 1.0
    encoding_path: str = ""
    encoding_sha256: str = ""
    R_gt: NDArray[np.float64] | None = None
    t_gt_mm: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        validate_network_arrays(self.xyz_m, self.mask_prob, self.code_prob, f"Prediction(obj {self.obj_id})")
        if (self.R_gt is None) != (self.t_gt_mm is None):
            raise ValueError("Prediction: give both R_gt and t_gt_mm or neither")

    @property
    def has_gt(self) -> bool:
        return self.R_gt is not None


def _record_to_arrays(i: int, p: Prediction) -> dict[str, NDArray]:
    box = np.full(4, np.nan) if p.box_xywh is None else np.asarray(p.box_xywh, dtype=np.float64).reshape(4)
    R_gt = np.full((3, 3), np.nan) if p.R_gt is None else np.asarray(p.R_gt, dtype=np.float64)
    t_gt = np.full(3, np.nan) if p.t_gt_mm is None else np.asarray(p.t_gt_mm, dtype=np.float64).reshape(3)
    return {
        f"r{i}_xyz_m": np.asarray(p.xyz_m, dtype=np.float32),
        f"r{i}_mask_prob": np.asarray(p.mask_prob, dtype=np.float32),
        f"r{i}_code_prob": np.asarray(p.code_prob, dtype=np.float32),
        f"r{i}_ids": np.array([p.obj_id, p.scene_id, p.im_id], dtype=np.int64),
        f"r{i}_box_xywh": box,
        f"r{i}_score": np.array(p.score, dtype=np.float64),
        f"r{i}_encoding_path": np.array(p.encoding_path),
        f"r{i}_encoding_sha256": np.array(p.encoding_sha256),
        f"r{i}_R_gt": R_gt,
        f"r{i}_t_gt_mm": t_gt,
    }


def save_predictions(path: str | Path, predictions: Sequence[Prediction]) -> Path:
    """Write many predictions to one compressed ``.npz`` atomically (temp file + rename).

    The arrays are stored as float32 (what a network emits); a float64 record therefore loads back
    rounded to float32.
    """
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"save_predictions: {path} must end in .npz")
    arrays: dict[str, NDArray] = {
        "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
        "count": np.array(len(predictions), dtype=np.int64),
    }
    for i, prediction in enumerate(predictions):
        arrays.update(_record_to_arrays(i, prediction))
    with atomic_write(path, "wb") as handle:
        # numpy's stub reads **arrays as possibly holding allow_pickle: bool; no key here is that name
        np.savez_compressed(handle, **arrays)  # type: ignore[arg-type]
    return path


def _get(path: Path, data: np.lib.npyio.NpzFile, key: str, shape: tuple[int, ...] | None = None) -> NDArray:
    if key not in data.files:
        raise PredictionFileError(f"{path}: missing array '{key}'")
    value = data[key]
    if shape is not None and value.shape != shape:
        raise PredictionFileError(f"{path}: array '{key}' must have shape {shape}; got {value.shape}")
    return value


def load_predictions(path: str | Path) -> list[Prediction]:
    """Read a file written by ``save_predictions``; raises PredictionFileError naming the file and
    the array for a missing file, a wrong format version, or arrays of the wrong shape."""
    path = Path(path)
    if not path.is_file():
        raise PredictionFileError(f"{path}: prediction file not found")
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as error:
        raise PredictionFileError(f"{path}: not a readable .npz file ({error})") from error
    with data:
        version = int(_get(path, data, "format_version", ()))
        if version != FORMAT_VERSION:
            raise PredictionFileError(f"{path}: format_version {version} is not supported (expected {FORMAT_VERSION})")
        count = int(_get(path, data, "count", ()))
        records = []
        for i in range(count):
            xyz = _get(path, data, f"r{i}_xyz_m")
            n = xyz.shape[0] if xyz.ndim == 2 else -1
            if xyz.shape != (n, 3):
                raise PredictionFileError(f"{path}: array 'r{i}_xyz_m' must have shape (N, 3); got {xyz.shape}")
            mask = _get(path, data, f"r{i}_mask_prob", (n,))
            code = _get(path, data, f"r{i}_code_prob", (n, N_BITS))
            obj_id, scene_id, im_id = (int(v) for v in _get(path, data, f"r{i}_ids", (3,)))
            box = _get(path, data, f"r{i}_box_xywh", (4,))
            R_gt = _get(path, data, f"r{i}_R_gt", (3, 3))
            t_gt = _get(path, data, f"r{i}_t_gt_mm", (3,))
            has_gt = bool(np.isfinite(R_gt).all() and np.isfinite(t_gt).all())
            try:
                records.append(
                    Prediction(
                        xyz_m=xyz,
                        mask_prob=mask,
                        code_prob=code,
                        obj_id=obj_id,
                        scene_id=scene_id,
                        im_id=im_id,
                        box_xywh=None if np.isnan(box).all() else box,
                        score=float(_get(path, data, f"r{i}_score", ())),
                        encoding_path=str(_get(path, data, f"r{i}_encoding_path", ())),
                        encoding_sha256=str(_get(path, data, f"r{i}_encoding_sha256", ())),
                        R_gt=R_gt if has_gt else None,
                        t_gt_mm=t_gt if has_gt else None,
                    )
                )
            except ValueError as error:
                raise PredictionFileError(f"{path}: record {i}: {error}") from error
    return records
