"""Real LM-O frame (scene 2, image 3): the can rendered at its GT pose against the sensor depth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hipose_bop.render import Renderer


@pytest.fixture(scope="module")
def frame(lmo_frame_root: Path) -> dict:
    from hipose_bop.data import BopDataset

    ds = BopDataset(lmo_frame_root, "lmo")
    cam = ds.camera("test", 2, 3)
    gt = [g for g in ds.gt("test", 2, 3) if g.obj_id == 5]
    assert len(gt) == 1
    return {"ds": ds, "K": cam.K, "depth": ds.depth_mm("test", 2, 3), "gt": gt[0],
            "mesh": ds.load_model(5), "size": (cam.width, cam.height)}


def _median_abs_diff(renderer: Renderer, frame: dict, t_mm: np.ndarray) -> tuple[float, int, int, float]:
    rendered = renderer.render_depth(5, frame["gt"].R, t_mm, frame["K"])
    silhouette = rendered > 0
    valid = silhouette & (frame["depth"] > 0)
    diff = np.abs(rendered[valid] - frame["depth"][valid])
    return float(np.median(diff)), int(silhouette.sum()), int(valid.sum()), float((diff < 30).mean())


def test_can_gt_pose_matches_sensor_depth(frame: dict, capsys: pytest.CaptureFixture[str]) -> None:
    depth = frame["depth"]
    r = Renderer(depth.shape[1], depth.shape[0])
    r.add_mesh(5, frame["mesh"])
    med, n_sil, n_valid, within30 = _median_abs_diff(r, frame, frame["gt"].t_mm)
    shifted = frame["gt"].t_mm + np.array([20.0, 0.0, 0.0])
    med_x, _, _, within30_x = _median_abs_diff(r, frame, shifted)
    r.close()
    with capsys.disabled():
        print(f"\n[real LM-O 2/3 can] silhouette {n_sil} px, valid {n_valid} px, median |diff| {med:.2f} mm, "
              f"{100 * within30:.1f}% < 30 mm; t+20mm x: median {med_x:.2f} mm, {100 * within30_x:.1f}% < 30 mm")
    # ORIGIN.md (integer-coordinate sampling): 4,329 px, median 7.0 mm, 84.2 % within 30 mm.
    assert abs(n_sil - 4329) < 150
    assert med < 10.0
    assert within30 > 0.75
    assert med_x > med + 8.0 and within30_x < within30 - 0.15
