"""Region tables of a hierarchical 16-bit surface encoding (docs/method.md §4.2), as flat arrays.

For every prefix length ``b = 1..n_bits`` the ``2^b`` sub-surfaces (regions) are contiguous code
ranges: prefix ``p`` of length ``b`` holds codes ``p << (n_bits - b) ... ((p + 1) << (n_bits - b)) - 1``.
So the members of all regions of one level are a reshape of the ``(2^n_bits, 3)`` code-point table
to ``(2^b, 2^(n_bits - b), 3)``. The centre of a region is the ``nanmean`` of its member code points
(leaves weighted equally, NaN leaves skipped); NaN members are then replaced by the centre, exactly
as the original ``generate_new_corres_dict_and_region`` does. A region whose members are all NaN is
"empty": its centre is NaN and it is flagged in ``empty``.

Layout: centres of every level live in one heap-ordered array, row ``(1 << b) + p`` for prefix ``p``
of length ``b`` (row 1 = the whole surface, row 0 unused), so a solver looks a centre up with one
integer gather and no dictionaries.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["RegionTables", "build_region_tables", "codes_to_prefix", "heap_index"]


@dataclass(frozen=True)
class RegionTables:
    """Centres and NaN-filled members of every region of an ``n_bits`` encoding.

    Attributes:
        n_bits: code length d (16 for HiPose).
        code_points_mm: (2^d, 3) float64, the raw code-to-model-point table (NaN rows = empty codes).
        centers_mm: (2^(d+1), 3) float64, heap layout: row (1 << b) + p = centre of prefix p of length b.
        empty: (2^(d+1),) bool, True where a region has no finite member (centre is NaN).
        filled_planar_mm: (d + 1, 3, 2^d) float64; ``filled_planar_mm[b, a]`` is coordinate a of the
            code-point table with each NaN row replaced by the centre of its level-b region (level 0 =
            whole surface). Planar (coordinate-major) so a solver gathers each coordinate contiguously.
    """

    n_bits: int
    code_points_mm: NDArray[np.float64]
    centers_mm: NDArray[np.float64]
    empty: NDArray[np.bool_]
    filled_planar_mm: NDArray[np.float64]

    def centers_at(self, b: int) -> NDArray[np.float64]:
        """Centres (2^b, 3) in mm of the level-b regions (a view)."""
        self._check_level(b)
        return self.centers_mm[1 << b : 2 << b]

    def empty_at(self, b: int) -> NDArray[np.bool_]:
        """(2^b,) bool: which level-b regions have no finite member (a view)."""
        self._check_level(b)
        return self.empty[1 << b : 2 << b]

    def members_at(self, b: int) -> NDArray[np.float64]:
        """Members (2^b, 2^(d-b), 3) in mm of the level-b regions, NaN members replaced by the
        region centre (a copy, in code order)."""
        self._check_level(b)
        return self.filled_planar_mm[b].T.reshape(1 << b, 1 << (self.n_bits - b), 3)

    def raw_members_at(self, b: int) -> NDArray[np.float64]:
        """Members (2^b, 2^(d-b), 3) in mm with NaN rows kept (a view of ``code_points_mm``)."""
        self._check_level(b)
        return self.code_points_mm.reshape(1 << b, 1 << (self.n_bits - b), 3)

    def _check_level(self, b: int) -> None:
        if not 0 <= b <= self.n_bits:
            raise ValueError(f"RegionTables: level b must be in [0, {self.n_bits}]; got {b}")


def heap_index(prefix: ArrayLike, length: ArrayLike) -> NDArray[np.int64]:
    """Row of ``RegionTables.centers_mm`` for prefixes (...,) of lengths (...,) (broadcast)."""
    return (np.int64(1) << np.asarray(length, dtype=np.int64)) + np.asarray(prefix, dtype=np.int64)


def codes_to_prefix(codes: ArrayLike, length: ArrayLike, n_bits: int = 16) -> NDArray[np.int64]:
    """Prefix ``code >> (n_bits - length)`` of integer codes (...,) for lengths (...,) in [0, n_bits]."""
    return np.asarray(codes, dtype=np.int64) >> (n_bits - np.asarray(length, dtype=np.int64))


def build_region_tables(code_points_mm: ArrayLike, n_bits: int = 16) -> RegionTables:
    """Build the region tables of every level from a (2^n_bits, 3) code-point table in mm.

    Rows may be NaN (codes that received no face, docs/method.md §2.3). Raises ValueError for a table of
    the wrong shape, a non-NaN infinite value, or a table with no finite row at all.
    """
    if not 1 <= n_bits <= 24:
        raise ValueError(f"build_region_tables: n_bits must be in [1, 24]; got {n_bits}")
    table = np.asarray(code_points_mm, dtype=np.float64)
    if table.shape != (1 << n_bits, 3):
        raise ValueError(
            f"build_region_tables: code_points_mm must have shape ({1 << n_bits}, 3) for n_bits={n_bits};"
            f" got {table.shape}"
        )
    if np.isinf(table).any():
        raise ValueError("build_region_tables: code_points_mm contains +-inf (empty codes must be NaN)")
    # A code point is either fully defined or empty; a partly-NaN row is treated as empty.
    row_nan = np.isnan(table).any(axis=1)
    table = table.copy()
    table[row_nan] = np.nan
    if row_nan.all():
        raise ValueError("build_region_tables: code_points_mm has no finite row")
    table.setflags(write=False)

    size = 1 << n_bits
    centers = np.full((2 << n_bits, 3), np.nan)
    empty = np.ones(2 << n_bits, dtype=bool)
    filled = np.empty((n_bits + 1, 3, size))
    with warnings.catch_warnings():
        # nanmean of an all-NaN region warns and returns NaN: that is the "empty" flag.
        warnings.simplefilter("ignore", RuntimeWarning)
        for b in range(n_bits + 1):
            members = table.reshape(1 << b, size >> b, 3)
            level_centers = np.nanmean(members, axis=1)
            centers[1 << b : 2 << b] = level_centers
            empty[1 << b : 2 << b] = np.isnan(level_centers[:, 0])
            filled[b] = np.where(np.isnan(members), level_centers[:, None, :], members).reshape(size, 3).T
    for array in (centers, empty, filled):
        array.setflags(write=False)
    return RegionTables(
        n_bits=n_bits, code_points_mm=table, centers_mm=centers, empty=empty, filled_planar_mm=filled
    )
