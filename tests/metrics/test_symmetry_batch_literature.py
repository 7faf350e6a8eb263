"""Symmetry transformations, batched errors (numpy and torch), literature metrics."""

from __future__ import annotations

import numpy as np
import pytest

from hipose_bop.data import ContinuousSymmetry, ModelInfo
from hipose_bop.geometry import axis_angle_to_matrix, random_rotations
from hipose_bop.metrics import PointModel, adi, get_symmetry_transformations, mspd, mssd
from hipose_bop.metrics.batch import add_batch, adi_batch, mspd_batch, mssd_batch, re_batch, te_batch
from hipose_bop.metrics.literature import add_recall_table, auc_posecnn, auc_table, symmetric_obj_ids
from hipose_bop.metrics.symmetry import axis_rotation_matrices, symmetries_to_arrays

K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
FLIP_X = [1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1]


def test_identity_discrete_and_counts() -> None:
    syms = get_symmetry_transformations({"diameter": 10})
    assert len(syms) == 1 and np.array_equal(syms[0]["R"], np.eye(3)) and syms[0]["t"].shape == (3, 1)
    disc = get_symmetry_transformations({"symmetries_discrete": [FLIP_X, FLIP_X]})
    assert len(disc) == 3
    cont = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}
    assert len(get_symmetry_transformations(cont)) == 315  # ceil(pi / 0.01)
    both = get_symmetry_transformations({**cont, "symmetries_discrete": [FLIP_X]})
    assert len(both) == 630
    # Order: discrete outermost; entry i of the first block is a rotation by i * 2 pi / 315.
    R_s, _ = symmetries_to_arrays(both)
    assert np.allclose(R_s[0], np.eye(3)) and np.allclose(R_s[315], np.reshape(FLIP_X, (4, 4))[:3, :3])
    step = 2 * np.pi / 315
    assert np.allclose(R_s[1], axis_angle_to_matrix(np.array([0, 0, step])), atol=1e-15)
    assert len(get_symmetry_transformations(cont, max_sym_disc_step=0.1)) == 32


def test_offset_and_model_info_dataclass() -> None:
    offset = np.array([0.0, 0.0, 10.0])
    info = ModelInfo(obj_id=1, diameter_mm=100.0, min_xyz_mm=np.zeros(3), size_xyz_mm=np.ones(3),
                     symmetries_discrete=np.reshape(FLIP_X, (1, 4, 4)).astype(float),
                     symmetries_continuous=(ContinuousSymmetry(np.array([0.0, 1.0, 0.0]), offset),))
    syms = get_symmetry_transformations(info)
    assert len(syms) == 630
    # Every transform maps the offset point (on the axis) of the continuous block to itself.
    for s in syms[:315]:
        assert np.allclose(s["R"] @ offset + s["t"].ravel(), offset)
    with pytest.raises(ValueError, match="axis"):
        axis_rotation_matrices(np.zeros(1), [0, 0, 0])
    with pytest.raises(ValueError, match="16 numbers"):
        get_symmetry_transformations({"symmetries_discrete": [[1, 2, 3]]})


def test_cylinder_rotated_by_a_discretised_step_has_zero_mssd() -> None:
    n = 315
    ang = np.arange(n) * 2 * np.pi / n  # the point set has exactly the discretised symmetry
    pts = np.concatenate([np.stack([30 * np.cos(ang), 30 * np.sin(ang), np.full(n, z)], 1) for z in (-40, 0, 40)])
    syms = get_symmetry_transformations({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]})
    R_g = random_rotations(1, 5)[0]
    t_g = np.array([0.0, 0.0, 700.0])
    R_e = R_g @ axis_angle_to_matrix(np.array([0, 0, 17 * 2 * np.pi / n]))
    assert mssd(R_e, t_g, R_g, t_g, pts, syms) == pytest.approx(0.0, abs=1e-9)
    assert mspd(R_e, t_g, R_g, t_g, K, pts, syms) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("device", [None, "cpu"])
def test_batch_equals_single(device: str | None) -> None:
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(400, 3)) * [20, 30, 40]
    model = PointModel.from_points(pts)
    syms = get_symmetry_transformations({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]},
                                        max_sym_disc_step=0.2)
    B = 4
    R_g = random_rotations(B, rng)
    t_g = rng.normal(size=(B, 3)) * 20 + [0, 0, 700]
    R_e = np.stack([axis_angle_to_matrix(rng.normal(size=3) * 0.1) @ R for R in R_g])
    t_e = t_g + rng.normal(size=(B, 3)) * 5
    single = np.array([mssd(R_e[i], t_e[i], R_g[i], t_g[i], model, syms) for i in range(B)])
    np.testing.assert_allclose(mssd_batch(R_e, t_e, R_g, t_g, model, syms, device=device), single, rtol=1e-12)
    single = np.array([mspd(R_e[i], t_e[i], R_g[i], t_g[i], K, model, syms) for i in range(B)])
    np.testing.assert_allclose(mspd_batch(R_e, t_e, R_g, t_g, K, model, syms, device=device), single, rtol=1e-12)
    single = np.array([adi(R_e[i], t_e[i], R_g[i], t_g[i], model) for i in range(B)])
    np.testing.assert_allclose(adi_batch(R_e, t_e, R_g, t_g, model, device=device), single, rtol=1e-9)
    add_ref = np.linalg.norm((pts @ np.swapaxes(R_e, 1, 2) + t_e[:, None]) - (pts @ np.swapaxes(R_g, 1, 2)
                                                                              + t_g[:, None]), axis=2).mean(1)
    np.testing.assert_allclose(add_batch(R_e, t_e, R_g, t_g, pts, device=device), add_ref, rtol=1e-12)
    assert re_batch(R_e, R_e).max() < 1e-5 and te_batch(t_e, t_g).shape == (B,)
    with pytest.raises(ValueError, match="B, 3"):
        mssd_batch(R_e, t_e[:2], R_g, t_g, model, syms, device=device)


def test_auc_posecnn_hand_made() -> None:
    # Errors 0.02, 0.05 (and two failures): the PoseCNN sum uses the accuracy at the right end of each
    # step, [0, 0.02] * 1/4 + [0.02, 0.05] * 2/4 + [0.05, 0.1] * 2/4, divided by 0.1.
    auc = auc_posecnn([0.05, np.inf, 0.02, 0.3])
    assert auc == pytest.approx((0.02 * 0.25 + 0.03 * 0.5 + 0.05 * 0.5) / 0.1)
    assert auc_posecnn([0.0, 0.0]) == pytest.approx(1.0)
    assert np.isnan(auc_posecnn([0.2, 0.5]))
    assert auc_posecnn([0.1]) == pytest.approx(1.0)  # right-endpoint quirk of the original
    with pytest.raises(ValueError):
        auc_posecnn([])
    with pytest.raises(ValueError, match="NaN"):
        auc_posecnn([np.nan])


def test_add_recall_and_auc_tables() -> None:
    obj = [1, 1, 2, 2, 2]
    err = [9.99, 10.0, 1.0, np.nan, np.inf]  # strict: 10.0 is not < 0.1 * 100
    table = add_recall_table(obj, err, {1: 100.0, 2: 50.0})
    assert table.per_object == {1: 0.5, 2: pytest.approx(1 / 3)}
    assert table.mean == pytest.approx((0.5 + 1 / 3) / 2) and table.pooled == pytest.approx(2 / 5)
    assert table.counts == {1: 2, 2: 3} and table.to_rows()[-1]["name"] == "mean"
    auc = auc_table(obj, [20.0, 50.0, 0.0, 0.0, 200.0])
    assert auc.per_object[1] == pytest.approx((0.02 * 0.5 + 0.03 * 1.0 + 0.05 * 1.0) / 0.1)
    assert auc.per_object[2] == pytest.approx(2 / 3)
    with pytest.raises(ValueError, match="diameter"):
        add_recall_table([3], [1.0], {1: 1.0})
    with pytest.raises(ValueError, match="same length"):
        auc_table([1, 2], [1.0])


def test_symmetric_presets() -> None:
    assert symmetric_obj_ids("lmo", "paper") == symmetric_obj_ids("lmo", "bop") == (10, 11)
    assert symmetric_obj_ids("ycbv", "paper") == (13, 16, 19, 20, 21)
    assert 1 in symmetric_obj_ids("ycbv", "bop")
    with pytest.raises(ValueError):
        symmetric_obj_ids("ycbv", "nope")
