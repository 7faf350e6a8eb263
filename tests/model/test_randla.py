"""RandLA helpers and the neighbour-index builder (`docs/method.md` §6.2, §9.3)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from hipose_bop.model.presets import RGB_DS_STRIDES, RGB_UP_STRIDES, NetworkConfig
from hipose_bop.model.randla import (
    DilatedResBlock,
    build_point_indices,
    gather_neighbours,
    knn_indices,
    nearest_to_features,
    neighbours_to_maxpool,
    point_index_shapes,
    xyz_map_to_grid,
)

CFG = NetworkConfig.preset("demo")


def _xyz_map(side: int, seed: int, invalid_fraction: float = 0.0) -> np.ndarray:
    """Continuous random surface (no distance ties unless pixels are invalid)."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[:side, :side].astype(np.float64)
    z = 0.6 + 0.1 * u / side + 0.02 * rng.random((side, side))
    if invalid_fraction:
        z = z * (rng.random((side, side)) > invalid_fraction)
    f = 1.2 * side
    return np.stack([(u - side / 2) * z / f, (v - side / 2) * z / f, z], axis=-1)


def _choose(xyz_map: np.ndarray, n: int, seed: int) -> np.ndarray:
    valid = np.flatnonzero(xyz_map[..., 2].ravel() > 1e-6)
    return np.random.default_rng(seed).permutation(valid)[:n]


def _reference_indices(xyz_map: np.ndarray, choose: np.ndarray, k: int) -> dict[str, np.ndarray]:
    """The original dataset loop, with scipy's exact KD-tree standing in for nanoflann."""

    def knn(support: np.ndarray, query: np.ndarray, kk: int) -> np.ndarray:
        _, idx = cKDTree(support).query(query, k=kk)
        return idx.reshape(len(query), kk).astype(np.int64)

    h, w, _ = xyz_map.shape
    chw = xyz_map.transpose(2, 0, 1)
    scale2xyz = {1: chw.reshape(3, -1).T}
    for i in range(4):
        s = 2 ** (i + 1)
        ys, xs = np.mgrid[: h // s, : w // s]
        scale2xyz[s] = chw[:, ys * s, xs * s].reshape(3, -1).T
    cld = xyz_map.reshape(-1, 3)[choose]
    out: dict[str, np.ndarray] = {}
    for i in range(4):
        nei = knn(cld, cld, k)
        sub = cld[: cld.shape[0] // 4]
        out[f"cld_xyz{i}"] = cld
        out[f"cld_nei_idx{i}"] = nei
        out[f"cld_sub_idx{i}"] = nei[: cld.shape[0] // 4]
        out[f"cld_interp_idx{i}"] = knn(sub, cld, 1)
        out[f"r2p_ds_nei_idx{i}"] = knn(scale2xyz[RGB_DS_STRIDES[i]], sub, k)
        out[f"p2r_ds_nei_idx{i}"] = knn(sub, scale2xyz[RGB_DS_STRIDES[i]], 1)
        cld = sub
    for i in range(3):
        level = out[f"cld_xyz{3 - i}"]
        out[f"r2p_up_nei_idx{i}"] = knn(scale2xyz[RGB_UP_STRIDES[i]], level, k)
        out[f"p2r_up_nei_idx{i}"] = knn(level, scale2xyz[RGB_UP_STRIDES[i]], 1)
    return out


# ---------------------------------------------------------------------------------------- knn
@pytest.mark.parametrize("backend", ["torch", "kdtree", "auto"])
def test_knn_known_answer(backend: str) -> None:
    support = torch.tensor([[0.0, 0, 0], [1, 0, 0], [3, 0, 0], [10, 0, 0]])
    query = torch.tensor([[0.9, 0, 0], [9.0, 0, 0]])
    idx = knn_indices(support, query, 2, backend=backend)
    assert idx.dtype == torch.int64
    assert idx.tolist() == [[1, 0], [3, 2]]
    assert knn_indices(support, query, 1, backend=backend).tolist() == [[1], [3]]


@pytest.mark.parametrize("backend", ["torch", "kdtree"])
def test_knn_matches_kdtree_and_batches(backend: str) -> None:
    gen = torch.Generator().manual_seed(0)
    support = torch.rand(2, 300, 3, generator=gen, dtype=torch.float64)
    query = torch.rand(2, 50, 3, generator=gen, dtype=torch.float64)
    idx = knn_indices(support, query, 16, backend=backend)
    assert idx.shape == (2, 50, 16)
    for b in range(2):
        _, ref = cKDTree(support[b].numpy()).query(query[b].numpy(), k=16)
        np.testing.assert_array_equal(idx[b].numpy(), ref)


def test_knn_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="exceeds"):
        knn_indices(torch.zeros(3, 3), torch.zeros(1, 3), 4)
    with pytest.raises(ValueError, match="backend"):
        knn_indices(torch.zeros(3, 3), torch.zeros(1, 3), 1, backend="nanoflann")


# ------------------------------------------------------------------------------------ gathers
def test_gather_helpers_known_answer() -> None:
    feats = torch.tensor([[[1.0, 5.0, 3.0, -2.0]]])  # (B=1, C=1, N=4)
    pooled = neighbours_to_maxpool(feats, torch.tensor([[[0, 3], [2, 3], [1, 0]]]))
    assert pooled.shape == (1, 1, 3, 1)
    assert pooled.flatten().tolist() == [1.0, 3.0, 5.0]
    interp = nearest_to_features(feats.unsqueeze(-1), torch.tensor([[[3], [1]]]))
    assert interp.flatten().tolist() == [-2.0, 5.0]
    pts = torch.arange(12.0).reshape(1, 4, 3)
    nb = gather_neighbours(pts, torch.tensor([[[1, 2], [0, 0]]]))
    assert nb.shape == (1, 2, 2, 3)
    assert nb[0, 0, 1].tolist() == [6.0, 7.0, 8.0]


def test_xyz_map_to_grid_takes_top_left_samples() -> None:
    xyz = torch.arange(8 * 8 * 3, dtype=torch.float32).reshape(8, 8, 3)
    grid = xyz_map_to_grid(xyz, 4)
    assert grid.shape == (4, 3)
    torch.testing.assert_close(grid, xyz[::4, ::4].reshape(-1, 3))


# -------------------------------------------------------------------------------- index build
@pytest.mark.parametrize("backend", ["torch", "kdtree"])
def test_build_point_indices_matches_original_loop(backend: str) -> None:
    side, n = 64, 1024
    xyz_map = _xyz_map(side, seed=1)
    choose = _choose(xyz_map, n, seed=2)
    ours = build_point_indices(torch.from_numpy(xyz_map), torch.from_numpy(choose), CFG, backend=backend)
    ref = _reference_indices(xyz_map, choose, CFG.rndla_k)
    assert set(ours) == set(ref)
    shapes = point_index_shapes(CFG, n_points=n, crop_size=side)
    for key, value in ref.items():
        assert tuple(ours[key].shape) == shapes[key] == value.shape, key
        if key.startswith("cld_xyz"):
            np.testing.assert_array_equal(ours[key].numpy(), value)
        else:
            assert ours[key].dtype == torch.int64
            np.testing.assert_array_equal(ours[key].numpy(), value, err_msg=key)


def test_build_point_indices_with_invalid_pixels_gives_same_distances() -> None:
    # Invalid pixels are all (0,0,0): ties among them may be ordered differently, distances may not.
    side, n = 64, 1024
    xyz_map = _xyz_map(side, seed=3, invalid_fraction=0.3)
    choose = _choose(xyz_map, n, seed=4)
    ours = build_point_indices(torch.from_numpy(xyz_map), torch.from_numpy(choose), CFG, backend="torch")
    ref = _reference_indices(xyz_map, choose, CFG.rndla_k)
    grid4 = xyz_map[::4, ::4].reshape(-1, 3)
    sub = xyz_map.reshape(-1, 3)[choose][: n // 4]
    d_ours = np.linalg.norm(grid4[ours["r2p_ds_nei_idx0"].numpy()] - sub[:, None], axis=-1)
    d_ref = np.linalg.norm(grid4[ref["r2p_ds_nei_idx0"]] - sub[:, None], axis=-1)
    np.testing.assert_allclose(d_ours, d_ref, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ours["cld_nei_idx0"].numpy(), ref["cld_nei_idx0"])


def test_build_point_indices_batch_equals_single_and_dtype() -> None:
    side, n = 64, 1024
    maps = [_xyz_map(side, seed=s) for s in (5, 6)]
    chooses = [_choose(m, n, seed=s) for m, s in zip(maps, (7, 8))]
    batched = build_point_indices(
        torch.from_numpy(np.stack(maps)).float(), torch.from_numpy(np.stack(chooses)).unsqueeze(1), CFG, "torch"
    )
    for b in range(2):
        single = build_point_indices(torch.from_numpy(maps[b]).float(), torch.from_numpy(chooses[b]), CFG, "kdtree")
        for key, value in single.items():
            assert torch.equal(batched[key][b], value), key
    assert batched["cld_xyz0"].dtype == torch.float32
    assert batched["cld_nei_idx0"].shape == (2, n, CFG.rndla_k)


def test_build_point_indices_full_size_shapes() -> None:
    xyz_map = _xyz_map(256, seed=9)
    choose = _choose(xyz_map, 2730, seed=10)
    base = NetworkConfig.preset("convnext_base")
    out = build_point_indices(torch.from_numpy(xyz_map).float(), torch.from_numpy(choose), base)
    expected = point_index_shapes(base)
    assert {k: tuple(v.shape) for k, v in out.items()} == expected
    assert expected["cld_xyz3"] == (42, 3) and expected["cld_sub_idx3"] == (10, 16)
    assert expected["p2r_ds_nei_idx0"] == (4096, 1) and expected["p2r_up_nei_idx0"] == (1024, 1)
    # self is the nearest neighbour of every point (no duplicates here)
    assert torch.equal(out["cld_nei_idx0"][:, 0], torch.arange(2730))


@pytest.mark.parametrize(
    ("xyz", "choose", "match"),
    [
        (torch.zeros(64, 64), torch.zeros(1024, dtype=torch.int64), "xyz_map_m must be"),
        (torch.zeros(64, 64, 3, dtype=torch.int64), torch.zeros(1024, dtype=torch.int64), "floating point"),
        (torch.zeros(64, 48, 3), torch.zeros(1024, dtype=torch.int64), "square crop"),
        (torch.zeros(64, 64, 3), torch.zeros(1024), "int64"),
        (torch.zeros(64, 64, 3), torch.full((1024,), 64 * 64, dtype=torch.int64), "must lie in"),
    ],
)
def test_build_point_indices_bad_input(xyz: torch.Tensor, choose: torch.Tensor, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        build_point_indices(xyz, choose, CFG)


# ------------------------------------------------------------------------------------ blocks
def test_dilated_res_block_shapes_dtype_and_grad() -> None:
    torch.manual_seed(0)
    block = DilatedResBlock(8, 16).double()
    xyz = torch.rand(2, 64, 3, dtype=torch.float64)
    nei = knn_indices(xyz, xyz, 16)
    feats = torch.randn(2, 8, 64, 1, dtype=torch.float64, requires_grad=True)
    out = block(feats, xyz, nei)
    assert out.shape == (2, 32, 64, 1) and out.dtype == torch.float64
    out.sum().backward()
    assert feats.grad is not None and torch.isfinite(feats.grad).all()
    # BN keeps the original's eps 1e-6 and (PyTorch) momentum 0.99
    assert block.mlp1.bn.bn.eps == 1e-6 and block.mlp1.bn.bn.momentum == 0.99
