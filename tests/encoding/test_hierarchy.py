"""Balanced hierarchical 2-means: balance, prefix nesting, leaves, determinism, the split rule."""

from __future__ import annotations

import numpy as np
import pytest

from hipose_bop.encoding import segment_kmeans2, vertices_to_codes
from hipose_bop.encoding.hierarchy import _balanced_split


def _split_reference(points: np.ndarray, c0: np.ndarray, c1: np.ndarray) -> list[list[int]]:
    """Line-by-line transcription of ZebraPose Divide_PointCloud_Opencv_Samesize after kmeans."""
    n = len(points)
    dist = [[float(((p - c0) ** 2).sum()), float(((p - c1) ** 2).sum())] for p in points]
    local: list[list[int]] = [[], []]
    for i in range(n):
        local[0 if dist[i][0] <= dist[i][1] else 1].append(i)  # std::min_element: first minimum
    target = n // 2
    n0, n1 = len(local[0]), len(local[1])
    if n0 > target:
        vp = sorted(((int(dist[local[0][j]][1]), j) for j in range(n0)), reverse=True)
        cleaned = [local[0][vp[j][1]] for j in range(target)]
        local[1] += [local[0][vp[j][1]] for j in range(target, n0)]
        local[0] = cleaned
    if n1 > target:
        vp = sorted(((int(dist[local[1][j]][0]), j) for j in range(n1)), reverse=True)
        cleaned = [local[1][vp[j][1]] for j in range(target)]
        local[0] += [local[1][vp[j][1]] for j in range(target, n1)]
        local[1] = cleaned
    return local


def test_split_matches_original_rule_with_ties() -> None:
    rng = np.random.default_rng(3)
    sizes = [1, 2, 7, 8, 31, 64]  # odd/even, tiny groups
    # Integer grid points: many equal int-truncated distances, so the tie order is exercised.
    points = np.concatenate([rng.integers(0, 4, size=(s, 3)).astype(np.float64) for s in sizes])
    seg = np.repeat(np.arange(len(sizes)), sizes)
    order = np.arange(points.shape[0]) + 100
    centres = rng.integers(0, 4, size=(len(sizes), 2, 3)).astype(np.float64)
    centres[2, 1] = centres[2, 0]  # equal centres: every point ties -> class 0, then trimmed
    final, new_seg, new_order = _balanced_split(points, seg, order, centres, len(sizes))
    starts = np.cumsum(sizes) - sizes
    for g, (s0, size) in enumerate(zip(starts, sizes)):
        ref = _split_reference(points[s0 : s0 + size], centres[g, 0], centres[g, 1])
        for k in (0, 1):
            got = new_order[new_seg == 2 * g + k] - 100 - s0
            assert got.tolist() == ref[k], (g, k)
            assert np.all(final[new_seg == 2 * g + k] == k)


@pytest.mark.parametrize("n", [256, 257, 1000])
def test_exact_balance_every_level(n: int) -> None:
    xyz = np.random.default_rng(0).normal(scale=50.0, size=(n, 3))
    codes = vertices_to_codes(xyz, n_bits=8, seed=1)
    assert codes.dtype == np.int64 and codes.shape == (n,)
    for level in range(1, 9):
        parent = np.bincount(codes >> (8 - level + 1), minlength=1 << (level - 1)) if level > 1 else np.array([n])
        child = np.bincount(codes >> (8 - level), minlength=1 << level).reshape(-1, 2)
        assert np.array_equal(child.sum(1), parent)
        assert np.array_equal(np.sort(child, axis=1), np.stack([parent // 2, parent - parent // 2], 1))


def test_leaves_unique_when_enough_vertices() -> None:
    xyz = np.random.default_rng(5).uniform(-100, 100, size=(1 << 10, 3))
    codes = vertices_to_codes(xyz, n_bits=10, seed=0)
    assert np.array_equal(np.sort(codes), np.arange(1 << 10))  # V = 2^d: a permutation
    more = vertices_to_codes(np.concatenate([xyz, xyz[:300] + 0.5]), n_bits=10, seed=0)
    assert np.bincount(more, minlength=1 << 10).min() >= 1


def test_prefix_nesting_and_determinism() -> None:
    xyz = np.random.default_rng(2).normal(scale=30.0, size=(3000, 3))
    full = vertices_to_codes(xyz, n_bits=10, seed=7)
    assert np.array_equal(full, vertices_to_codes(xyz, n_bits=10, seed=7))
    for level in (1, 3, 6):
        # A coarser encoding is exactly the prefix of the finer one: sub-surfaces nest.
        assert np.array_equal(vertices_to_codes(xyz, n_bits=level, seed=7), full >> (10 - level))


def test_known_answer_blobs_on_a_line() -> None:
    rng = np.random.default_rng(0)
    blob = np.repeat(np.arange(8), 32)
    xyz = np.stack([blob * 100.0, np.zeros(256), np.zeros(256)], 1) + rng.normal(scale=1.0, size=(256, 3))
    codes = vertices_to_codes(xyz, n_bits=8, seed=0)
    prefix3 = codes >> 5
    for b in range(8):
        assert np.unique(prefix3[blob == b]).size == 1  # each blob is one level-3 sub-surface
    assert np.unique(prefix3).size == 8
    # Level 1 splits the line into its two halves (blobs 0-3 vs 4-7).
    assert np.unique((codes >> 7)[blob < 4]).size == 1 and np.unique((codes >> 7)[blob >= 4]).size == 1


def test_dtype_float32_same_codes() -> None:
    xyz = np.random.default_rng(4).normal(scale=40.0, size=(500, 3))
    a = vertices_to_codes(xyz.astype(np.float32), n_bits=6, seed=3)
    b = vertices_to_codes(xyz.astype(np.float32).astype(np.float64), n_bits=6, seed=3)
    assert np.array_equal(a, b)


def test_segment_kmeans_batch_of_groups() -> None:
    rng = np.random.default_rng(1)
    means = rng.uniform(-500, 500, size=(5, 2, 3))
    pts = np.concatenate([np.concatenate([m[0] + rng.normal(size=(20, 3)), m[1] + rng.normal(size=(30, 3))])
                          for m in means])
    seg = np.repeat(np.arange(5), 50)
    seg = np.where(seg >= 3, seg + 1, seg)  # group 3 empty
    centres = segment_kmeans2(pts, seg, 6, np.random.default_rng(0))
    assert centres.shape == (6, 2, 3) and np.isnan(centres[3]).all()
    for g_in, g_out in zip(range(5), [0, 1, 2, 4, 5]):
        found = centres[g_out]
        err = min(np.abs(found - means[g_in]).max(), np.abs(found[::-1] - means[g_in]).max())
        assert err < 1.0


@pytest.mark.parametrize(
    "xyz, bits",
    [(np.zeros((10, 2)), 4), (np.full((10, 3), np.nan), 4), (np.zeros((0, 3)), 4), (np.zeros((10, 3)), 0)],
)
def test_bad_input(xyz: np.ndarray, bits: int) -> None:
    with pytest.raises(ValueError, match="vertices_to_codes"):
        vertices_to_codes(xyz, n_bits=bits)
