"""The error tables both BOP engines compute and score: their columns, their cache (one folder per key,
the key a content hash of every input, swapped in whole) and the per-scene image widths their meta holds.

A table of errors has one row per (estimate, GT of the same object): the ids, the estimate's score and
the columns of every measurement of :data:`hipose_bop.eval.error_types.MEASUREMENTS` (VSD per tau, MSSD
in mm, MSPD in px); unmeasured columns are NaN.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import shutil
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, cast

import numpy as np
from numpy.typing import NDArray

from hipose_bop import __version__
from hipose_bop.atomic import atomic_folder, remove_stale_temps
from hipose_bop.data import BopDataset
from hipose_bop.data.io import dumps_strict, ensure_writable_dir
from hipose_bop.file_io import hash_file_into

from .error_types import MEASUREMENTS, ErrorConfig

if TYPE_CHECKING:
    import os

    import pandas as pd

__all__ = [
    "BOP19_ENGINE_VERSION",
    "BOP24_ENGINE_VERSION",
    "ID_COLUMNS",
    "ErrorTables",
    "bop19_cache_key",
    "bop24_cache_key",
    "cache_path",
    "cache_root",
    "digest_inputs",
    "error_columns",
    "group_positions",
    "load_cached_tables",
    "save_tables_atomic",
    "scene_image_widths",
]

# Part of every cache key: bump when the error computation changes (v2: VSD snaps to 1/256 px as GL; v3:
# meta holds the input warnings, repeated on a cache hit, and refused inputs (no estimate, none on a target
# image) are never cached).
BOP19_ENGINE_VERSION = "bop19-errors-v3"
# Bump when the BOP'24 pair selection or the stored columns change (v2: meta holds the input warnings,
# repeated on a cache hit; refused inputs are never cached).
BOP24_ENGINE_VERSION = "bop24-errors-v2"

ID_COLUMNS = ("scene_id", "im_id", "obj_id", "est_id", "gt_id", "score")


def error_columns(vsd_taus: Sequence[float]) -> list[str]:
    """Columns of an error table: the ids and score, then each measurement's (VSD one per tau)."""
    return list(ID_COLUMNS) + [c for m in MEASUREMENTS.values() for c, _ in m.columns(vsd_taus)]


@dataclass
class ErrorTables:
    """errors: one row per (estimate, GT of the same object) with columns scene_id, im_id, obj_id,
    est_id, gt_id, score, vsd_0..vsd_9 (per tau), mssd_mm, mspd_px; gts: one row per GT of every
    target image with scene_id, im_id, gt_id, obj_id, visib_fract (NaN = not needed), valid;
    meta: dataset, split, im_width, diameters, obj_ids, scene_ids, times."""

    errors: pd.DataFrame
    gts: pd.DataFrame
    meta: dict[str, Any]


def group_positions(frame: pd.DataFrame, keys: list[str], *,
                    sort: bool) -> list[tuple[tuple[Any, ...], NDArray[np.intp]]]:
    """(key values, row positions (n,)) of every group of ``frame.groupby(keys)``, in pandas' order.
    The casts only tell the type checker what pandas returns (its stub: a Hashable key, loose positions)."""
    return [(cast(tuple[Any, ...], key), cast(NDArray[np.intp], idx))
            for key, idx in frame.groupby(keys, sort=sort).indices.items()]


def scene_image_widths(ds: BopDataset, split: str, scene_ids: Iterable[int]) -> dict[str, int]:
    """{scene id: W of the evaluation images} (MSPD's 640/W factor is per scene: HOT3D's Quest3 and Aria
    scenes differ), as JSON-ready string keys."""
    return {str(int(s)): int(ds.image_size(split, int(s))[0]) for s in scene_ids}


# ----------------------------------------------------------------------------------------- cache keys


def digest_inputs(h: Any, results_csv: Path, ds: BopDataset, split: str, targets_filename: str,
                  obj_ids: Iterable[int], images: Sequence[tuple[int, int]], with_camera_and_depth: bool) -> None:
    """Feed ``h`` (a hashlib object) the content of the input files of an evaluation, in a fixed order:
    the results CSV, the targets file, models_info.json and each object's eval PLY, (the dataset camera
    file,) per scene of ``images`` scene_gt.json, scene_gt_info.json and scene_camera.json, (and each
    image's depth PNG). Each file goes in with its name first, an absent one as ``<absent>``."""
    hash_file_into(h, results_csv)
    hash_file_into(h, ds.targets_path(targets_filename))
    hash_file_into(h, ds.models_dir("eval") / "models_info.json")
    for obj_id in sorted(obj_ids):
        hash_file_into(h, ds.model_path(obj_id, "eval"))
    camera_file = ds.camera_file_path(split)
    if with_camera_and_depth and camera_file is not None:
        hash_file_into(h, camera_file)
    for scene_id in sorted({s for s, _ in images}):
        ds.digest_scene(h, split, scene_id, ("scene_gt", "scene_gt_info", "scene_camera"))
    if with_camera_and_depth:
        for scene_id, im_id in images:
            ds.digest_image(h, split, scene_id, im_id, "depth")


def _key(h: Any, parameters: Sequence[Any]) -> str:
    h.update(json.dumps(list(parameters)).encode())
    return str(h.hexdigest()[:20])


class _Target(Protocol):
    @property
    def scene_id(self) -> int: ...

    @property
    def im_id(self) -> int: ...

    @property
    def obj_id(self) -> int: ...


class Bop19TablesConfig(ErrorConfig, Protocol):
    """The parameters the BOP'19 tables depend on: the measurements' and the targets file."""

    @property
    def targets_filename(self) -> str: ...


def bop19_cache_key(results_csv: Path, ds: BopDataset, split: str, targets: Sequence[_Target],
                    config: Bop19TablesConfig, delta_mm: float, allow_non_rotation: bool = False) -> str:
    """Content hash of every input the BOP'19 error tables depend on: the results CSV, the target list,
    the eval models (models_info.json + each target object's PLY), the dataset camera file and per target
    scene scene_gt.json, scene_gt_info.json and scene_camera.json (K, depth_scale), each target image's
    depth PNG, the dataset parameters, the evaluation parameters and the code version. The dataset's
    location is not part of it: a moved dataset keeps its cache, an edited one never hits."""
    h = hashlib.sha256()
    images = sorted({(t.scene_id, t.im_id) for t in targets})
    digest_inputs(h, results_csv, ds, split, config.targets_filename, {t.obj_id for t in targets}, images,
                  with_camera_and_depth=True)
    return _key(h, [BOP19_ENGINE_VERSION, __version__, ds.name, split, delta_mm, repr(ds.params), config.vsd_taus,
                    config.vsd_normalized_by_diameter, config.vsd_cost, config.max_sym_disc_step,
                    config.targets_filename, config.vsd_renderer, allow_non_rotation])


def bop24_cache_key(results_csv: Path, ds: BopDataset, split: str, images: Sequence[tuple[int, int]],
                    obj_ids: Sequence[int], targets_filename: str, max_sym_disc_step: float,
                    estimates_per_image: int, allow_non_rotation: bool) -> str:
    """Content hash of every input of the BOP'24 error tables (no depth: MSSD and MSPD only)."""
    h = hashlib.sha256()
    digest_inputs(h, results_csv, ds, split, targets_filename, obj_ids, images, with_camera_and_depth=False)
    return _key(h, [BOP24_ENGINE_VERSION, BOP19_ENGINE_VERSION, __version__, ds.name, split, repr(ds.params),
                    max_sym_disc_step, estimates_per_image, allow_non_rotation])


# ------------------------------------------------------------------------------------ the cache folder


def cache_root(cache_dir: str | os.PathLike[str]) -> Path:
    """The cache folder, checked writable (before any computation), without the ``errors_*`` stage
    folders (``.errors_<key>.tmp<PID>.<random>``; ``errors_<key>.tmp<PID>`` from earlier versions) left
    by evaluations that were killed (PID no longer alive)."""
    root = ensure_writable_dir(cache_dir, "evaluation cache folder")
    remove_stale_temps(root, "errors_*", include_own=True)
    return root


def cache_path(root: Path, key: str) -> Path:
    """The folder of the tables of ``key``."""
    return root / f"errors_{key}"


def load_cached_tables(cache_path: Path) -> ErrorTables | None:
    """Error tables of a cache folder; None (with a warning, the folder removed) when it is corrupt."""
    if not cache_path.is_dir():
        return None
    try:
        meta = json.loads((cache_path / "meta.json").read_text(encoding="utf-8"))
        meta["diameters"] = {int(k): v for k, v in meta["diameters"].items()}
        import pandas as pd  # lazy: spawned workers import this module and never need pandas (~1 s each)

        return ErrorTables(pd.read_parquet(cache_path / "errors.parquet"),
                           pd.read_parquet(cache_path / "gts.parquet"), meta)
    except Exception as error:  # any corruption (JSON, parquet, missing file): recompute
        warnings.warn(f"{cache_path}: corrupt evaluation cache ({type(error).__name__}: "
                      f"{str(error).splitlines()[0] if str(error) else ''}); recomputing", stacklevel=3)
        shutil.rmtree(cache_path, ignore_errors=True)
        return None


def save_tables_atomic(path: Path, tables: ErrorTables) -> None:
    """Cache the tables as one folder, swapped in whole; if another run cached the same key first,
    theirs stays. A cache that cannot be written (OSError) is skipped: it only saves time."""
    with contextlib.suppress(OSError), atomic_folder(path, if_exists="keep") as stage:
        tables.errors.to_parquet(stage / "errors.parquet", index=False)
        tables.gts.to_parquet(stage / "gts.parquet", index=False)
        (stage / "meta.json").write_text(dumps_strict(tables.meta, where=str(path / "meta.json"), indent=1,
                                                      sort_keys=True))
