"""Region tables: shapes, NaN handling, known centres, flat heap indexing, dtypes."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from hipose_bop.encoding.regions import RegionTables, build_region_tables, codes_to_prefix, heap_index

# The 16-bit synthetic encoding the solver tests share (tests/solvers/solvers_synthetic.py): put on
# sys.path, as tests/solvers/conftest.py does, because the test folders are not packages.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "solvers"))

from solvers_synthetic import synthetic_encoding  # noqa: E402


@pytest.fixture(scope="module")
def code_points() -> np.ndarray:
    return synthetic_encoding(seed=0)[2]


@pytest.fixture(scope="module")
def tables(code_points: np.ndarray) -> RegionTables:
    return build_region_tables(code_points)


def _small_table() -> np.ndarray:
    # 3-bit encoding: 8 codes, code c at (c, 0, 0); codes 1 and 6, 7 empty.
    table = np.stack([np.arange(8.0), np.zeros(8), np.zeros(8)], axis=1)
    table[[1, 6, 7]] = np.nan
    return table


def test_smoke_shapes(tables, code_points):
    assert tables.centers_mm.shape == (2 << 16, 3)
    assert tables.filled_planar_mm.shape == (17, 3, 65536)
    assert tables.members_at(10).shape == (1024, 64, 3)
    assert tables.centers_at(16).shape == (65536, 3)
    # level 16: centre = the code point itself (NaN where empty)
    np.testing.assert_array_equal(tables.centers_at(16), code_points)


def test_known_answer_small_table():
    t = build_region_tables(_small_table(), n_bits=3)
    # level 1: codes 0-3 -> mean(0, 2, 3) = 5/3; codes 4-7 -> mean(4, 5) = 4.5
    np.testing.assert_allclose(t.centers_at(1)[:, 0], [5 / 3, 4.5])
    # level 2: prefixes (0,1) (2,3) (4,5) (6,7) -> 0, 2.5, 4.5, NaN (empty)
    np.testing.assert_allclose(t.centers_at(2)[:3, 0], [0.0, 2.5, 4.5])
    assert np.isnan(t.centers_at(2)[3]).all()
    np.testing.assert_array_equal(t.empty_at(2), [False, False, False, True])
    # NaN members replaced by their region's centre: code 1 at level 2 -> 0; at level 1 -> 5/3
    assert t.members_at(2)[0, 1, 0] == 0.0
    assert t.members_at(1)[0, 1, 0] == pytest.approx(5 / 3)
    # raw members keep NaN
    assert np.isnan(t.raw_members_at(2)[0, 1, 0])
    # heap layout: row (1 << b) + p
    assert t.centers_mm[heap_index(3, 2), 0] == pytest.approx(np.nan, nan_ok=True)
    assert t.centers_mm[heap_index(1, 1), 0] == pytest.approx(4.5)
    assert t.centers_mm[1, 0] == pytest.approx(np.nanmean(_small_table()[:, 0]))


def test_members_are_code_order_views(tables, code_points):
    finite = ~np.isnan(code_points[:, 0])
    for b in (1, 5, 11, 16):
        members = tables.members_at(b).reshape(-1, 3)
        np.testing.assert_array_equal(members[finite], code_points[finite])


def test_batch_prefix_and_heap_index_match_scalar():
    rng = np.random.default_rng(1)
    codes = rng.integers(0, 65536, 50)
    lengths = rng.integers(0, 17, 50)
    vec = heap_index(codes_to_prefix(codes, lengths), lengths)
    loop = [(1 << int(b)) + (int(c) >> (16 - int(b))) for c, b in zip(codes, lengths)]
    np.testing.assert_array_equal(vec, loop)


def test_dtype_float32_input_gives_float64_tables():
    t32 = build_region_tables(_small_table().astype(np.float32), n_bits=3)
    t64 = build_region_tables(_small_table(), n_bits=3)
    assert t32.centers_mm.dtype == np.float64
    np.testing.assert_allclose(t32.centers_mm, t64.centers_mm, equal_nan=True)


def test_tables_are_read_only(tables):
    with pytest.raises(ValueError):
        tables.centers_mm[2, 0] = 1.0


@pytest.mark.parametrize(
    "table, n_bits, match",
    [
        (np.zeros((100, 3)), 16, "shape"),
        (np.zeros((8, 2)), 3, "shape"),
        (np.full((8, 3), np.nan), 3, "no finite row"),
        (np.array([[np.inf, 0, 0]] + [[0, 0, 0]] * 7), 3, "inf"),
        (np.zeros((8, 3)), 0, "n_bits"),
    ],
)
def test_bad_input(table, n_bits, match):
    with pytest.raises(ValueError, match=match):
        build_region_tables(table, n_bits=n_bits)


def test_bad_level(tables):
    with pytest.raises(ValueError, match="level"):
        tables.members_at(17)
