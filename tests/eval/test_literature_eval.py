"""ADD(-S) recall / AUC evaluation of a results CSV on the real LM-O frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hipose_bop.eval.literature import evaluate_literature
from hipose_bop.results import PoseEstimate, load_bop19_csv, save_bop19_csv_atomic


def test_translation_offset_known_add(tmp_path: Path, test_data_dir: Path, lmo_frame_root: Path) -> None:
    rows = [e for e in load_bop19_csv(test_data_dir / "lmo_test_gt_bop19.csv") if (e.scene_id, e.im_id) == (2, 3)]
    can = next(e for e in rows if e.obj_id == 5)
    for shift, passes in ((19.0, True), (21.0, False)):  # 0.1 d = 20.14 mm
        est = PoseEstimate(2, 3, 5, 1.0, can.R, can.t_mm + [0.0, 0.0, shift], 1.0)
        path = save_bop19_csv_atomic(tmp_path / f"s{int(shift)}_lmo-test.csv", [est])
        res = evaluate_literature(path, lmo_frame_root, progress=False)
        assert res.errors["add_mm"].iloc[0] == pytest.approx(shift, rel=1e-9)  # pure translation
        assert res.errors["adi_mm"].iloc[0] <= shift + 1e-9
        assert res.add_s_recall.per_object == {5: 1.0 if passes else 0.0}
        assert res.auc_add_s.per_object[5] == pytest.approx(1.0)  # one error < 10 cm: right-endpoint area
    empty = save_bop19_csv_atomic(tmp_path / "none_lmo-test.csv", [r for r in rows if r.obj_id != 5])
    res = evaluate_literature(empty, lmo_frame_root, progress=False)
    assert np.isinf(res.errors["add_s_mm"].iloc[0]) and res.add_s_recall.mean == 0.0
    assert np.isnan(res.auc_adds.per_object[5])
