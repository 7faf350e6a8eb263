"""Prediction records: validation, save/load round trip, clear errors on bad files."""

from __future__ import annotations

import numpy as np
import pytest
from solvers_synthetic import random_case

from hipose_bop.solvers import Prediction, PredictionFileError, load_predictions, save_predictions


def _prediction(seed: int, with_gt: bool, code_points) -> Prediction:
    xyz, mask, prob, R, t = random_case(np.random.default_rng(seed), code_points, n=100 + seed, dtype=np.float32)
    return Prediction(
        xyz, mask, prob, obj_id=5, scene_id=2, im_id=3 + seed, box_xywh=np.array([1.0, 2.0, 30.0, 40.0]),
        score=0.9, encoding_path="lmo/models_codes/obj_000005.npz", encoding_sha256="ab" * 32,
        R_gt=R if with_gt else None, t_gt_mm=t if with_gt else None,
    )


def test_round_trip_many_records(tmp_path, code_points):
    records = [_prediction(0, True, code_points), _prediction(1, False, code_points)]
    path = save_predictions(tmp_path / "preds.npz", records)
    loaded = load_predictions(path)
    assert len(loaded) == 2
    for a, b in zip(records, loaded):
        assert np.array_equal(a.xyz_m, b.xyz_m) and np.array_equal(a.code_prob, b.code_prob)
        assert np.array_equal(a.mask_prob, b.mask_prob)
        assert (a.obj_id, a.scene_id, a.im_id, a.score) == (b.obj_id, b.scene_id, b.im_id, b.score)
        assert a.encoding_path == b.encoding_path and a.encoding_sha256 == b.encoding_sha256
        np.testing.assert_array_equal(a.box_xywh, b.box_xywh)
        assert a.has_gt == b.has_gt
    np.testing.assert_array_equal(loaded[0].R_gt, records[0].R_gt)
    assert loaded[1].R_gt is None
    assert not list(tmp_path.glob(".*tmp*"))  # atomic write leaves no temp file


def test_empty_file_round_trip(tmp_path):
    assert load_predictions(save_predictions(tmp_path / "none.npz", [])) == []


def test_float64_records_are_stored_as_float32(tmp_path, code_points):
    xyz, mask, prob, _, _ = random_case(np.random.default_rng(5), code_points, n=50)
    loaded = load_predictions(save_predictions(tmp_path / "p.npz", [Prediction(xyz, mask, prob, obj_id=1)]))[0]
    assert loaded.xyz_m.dtype == np.float32
    np.testing.assert_allclose(loaded.xyz_m, xyz, rtol=1e-6)


def test_validation_errors():
    with pytest.raises(ValueError, match="code_prob"):
        Prediction(np.zeros((4, 3)), np.zeros(4), np.zeros((4, 8)), obj_id=1)
    with pytest.raises(ValueError, match="both R_gt and t_gt_mm"):
        Prediction(np.zeros((4, 3)), np.zeros(4), np.zeros((4, 16)), obj_id=1, R_gt=np.eye(3))


def test_bad_files(tmp_path, code_points):
    with pytest.raises(PredictionFileError, match="not found"):
        load_predictions(tmp_path / "missing.npz")
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip")
    with pytest.raises(PredictionFileError, match="readable"):
        load_predictions(garbage)
    old = tmp_path / "old.npz"
    np.savez(old, format_version=np.array(99), count=np.array(0))
    with pytest.raises(PredictionFileError, match="format_version 99"):
        load_predictions(old)
    path = save_predictions(tmp_path / "p.npz", [_prediction(0, True, code_points)])
    arrays = dict(np.load(path))
    arrays["r0_code_prob"] = arrays["r0_code_prob"][:, :8]
    broken = tmp_path / "broken.npz"
    np.savez(broken, **arrays)
    with pytest.raises(PredictionFileError, match="r0_code_prob"):
        load_predictions(broken)
    del arrays["r0_mask_prob"]
    np.savez(broken, **arrays)
    with pytest.raises(PredictionFileError, match="missing array 'r0_mask_prob'"):
        load_predictions(broken)
    with pytest.raises(ValueError, match=".npz"):
        save_predictions(tmp_path / "p.txt", [])
