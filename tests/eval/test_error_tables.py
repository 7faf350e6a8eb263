"""The error tables both BOP engines share (hipose_bop.eval.error_tables): their columns, the content key
of their cache and the cache folder itself."""

from __future__ import annotations

import hashlib
import json
import shutil
import warnings
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from hipose_bop.data import BopDataset
from hipose_bop.eval import Bop19Config, error_tables
from hipose_bop.eval.error_tables import ErrorTables, bop19_cache_key, digest_inputs, error_columns

DATASETS = Path(__file__).resolve().parents[1] / "fixtures" / "oracle" / "bop19" / "inputs" / "datasets"
RESULTS = Path(__file__).resolve().parents[1] / "fixtures" / "oracle" / "bop19" / "inputs" / "results"


def test_columns_are_the_ids_then_each_measurement() -> None:
    assert error_columns(Bop19Config().vsd_taus) == (
        ["scene_id", "im_id", "obj_id", "est_id", "gt_id", "score"] + [f"vsd_{k}" for k in range(10)]
        + ["mssd_mm", "mspd_px"])
    assert error_columns(()) == ["scene_id", "im_id", "obj_id", "est_id", "gt_id", "score", "mssd_mm", "mspd_px"]


def _old_file_digest(h: Any, path: Path) -> None:
    """The per-file hashing the cache keys used before hipose_bop.file_io (name, NUL, content or <absent>)."""
    h.update(path.name.encode() + b"\0")
    h.update(path.read_bytes() if path.is_file() else b"<absent>")


def test_input_digest_is_the_one_the_keys_always_used() -> None:
    """Cache keys stay byte-identical across the move to hipose_bop.file_io: cached tables still hit."""
    ds = BopDataset(DATASETS, "demo")
    csv = RESULTS / "gt_demo-test.csv"
    images = sorted({(t.scene_id, t.im_id) for t in ds.targets_bop19()})
    new = hashlib.sha256()
    digest_inputs(new, csv, ds, "test", "test_targets_bop19.json", [2, 1], images, with_camera_and_depth=False)
    old = hashlib.sha256()
    for path in (csv, ds.targets_path("test_targets_bop19.json"), ds.models_dir("eval") / "models_info.json",
                 ds.model_path(1, "eval"), ds.model_path(2, "eval")):
        _old_file_digest(old, path)
    for scene_id in sorted({s for s, _ in images}):
        ds.digest_scene(old, "test", scene_id, ("scene_gt", "scene_gt_info", "scene_camera"))
    assert new.hexdigest() == old.hexdigest()


def test_key_follows_the_content_not_the_location(tmp_path: Path) -> None:
    shutil.copytree(DATASETS / "demo", tmp_path / "a" / "demo")
    shutil.copytree(DATASETS / "demo", tmp_path / "b" / "demo")
    csv = RESULTS / "gt_demo-test.csv"
    cfg = Bop19Config()

    def key(root: Path, **kwargs: object) -> str:
        ds = BopDataset(root, "demo")
        return bop19_cache_key(csv, ds, "test", ds.targets_bop19(), cfg, 15.0, **kwargs)  # type: ignore[arg-type]

    moved = key(tmp_path / "b")
    assert key(tmp_path / "a") == moved and len(moved) == 20
    assert key(tmp_path / "a", allow_non_rotation=True) != moved
    info = tmp_path / "a" / "demo" / "models_eval" / "models_info.json"
    info.write_text(json.dumps(json.loads(info.read_text()), indent=2))  # same values, other bytes
    assert key(tmp_path / "a") != moved


def _tables() -> ErrorTables:
    errors = pd.DataFrame([[0, 0, 1, 0, 0, 0.5] + [0.1] * 10 + [1.0, 2.0]],
                          columns=error_columns(Bop19Config().vsd_taus))
    gts = pd.DataFrame([[0, 0, 0, 1, 0.9, True]], columns=["scene_id", "im_id", "gt_id", "obj_id", "visib_fract",
                                                           "valid"])
    return ErrorTables(errors, gts, {"diameters": {1: 100.0}, "warnings": ["a warning"]})


def test_cache_round_trip_and_the_first_writer_stays(tmp_path: Path) -> None:
    root = error_tables.cache_root(tmp_path / "cache")
    path = error_tables.cache_path(root, "k" * 20)
    assert error_tables.load_cached_tables(path) is None
    error_tables.save_tables_atomic(path, _tables())
    other = _tables()
    other.meta["warnings"] = ["another"]
    error_tables.save_tables_atomic(path, other)  # a second run with the same key: the first one's stays
    loaded = error_tables.load_cached_tables(path)
    assert loaded is not None and loaded.meta == {"diameters": {1: 100.0}, "warnings": ["a warning"]}
    pd.testing.assert_frame_equal(loaded.errors, _tables().errors)
    pd.testing.assert_frame_equal(loaded.gts, _tables().gts)


def test_a_corrupt_cache_is_removed_with_a_warning(tmp_path: Path) -> None:
    path = error_tables.cache_path(error_tables.cache_root(tmp_path), "c" * 20)
    error_tables.save_tables_atomic(path, _tables())
    (path / "errors.parquet").write_bytes(b"not parquet")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert error_tables.load_cached_tables(path) is None
    assert any("corrupt evaluation cache" in str(w.message) for w in caught)
    assert not path.exists()


def test_image_widths_are_per_scene() -> None:
    ds = BopDataset(DATASETS, "demo")
    widths = error_tables.scene_image_widths(ds, "test", [1, 0])
    assert widths == {"1": int(ds.image_size("test", 1)[0]), "0": int(ds.image_size("test", 0)[0])}


@pytest.mark.parametrize("sort", [True, False])
def test_group_positions(sort: bool) -> None:
    frame = pd.DataFrame({"a": [2, 1, 2, 1], "b": [0, 0, 0, 1]})
    groups = dict(error_tables.group_positions(frame, ["a", "b"], sort=sort))
    assert {k: v.tolist() for k, v in groups.items()} == {(2, 0): [0, 2], (1, 0): [1], (1, 1): [3]}
