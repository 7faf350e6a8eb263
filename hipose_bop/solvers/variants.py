"""Named solver variants (paper Tab. 1 ids, the Fig. 4 bit sweep, the RANSAC grid, ICP on/off) and
one entry point, ``solve``, that runs any of them on a ``Prediction`` or raw arrays.

Names:
    hipose_reference  the original code exactly (== solve_reference)
    hipose, A2        the paper's default (identical settings to the reference)
    B0 B1 B2          trust band 0.08 / 0.06 / 0.04;  C0: mean instead of median
    bit5 ... bit16    initial bit (region_bit) 5..16; bit16 = one Kabsch on the 16-bit points
    hipose_fast       hipose with model-frame distances (same maths, last-bit rounding differs)
    hipose_cumulative improvement: each level fits only never-pruned points
    A0, A0w           plain / confidence-weighted Kabsch on all foreground correspondences
    A1                Open3D RANSAC + Kabsch, 10 points x 1000 iterations, 20 mm
    A1_n<N>_it<IT>    RANSAC with N points per sample and IT iterations
    <name>+icp, <name>+icp_plane   any of the above, then point-to-point / point-to-plane ICP
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hipose_bop.encoding.regions import RegionTables
from hipose_bop.solvers.classic import IcpConfig, RansacConfig, refine_icp, solve_kabsch, solve_ransac
from hipose_bop.solvers.hierarchical import HierarchicalConfig, solve_hierarchical_arrays
from hipose_bop.solvers.prediction import Prediction
from hipose_bop.solvers.result import SolverResult

__all__ = [
    "SolverObject",
    "SolverVariant",
    "VARIANT_PRESETS",
    "get_variant",
    "expand_variant_names",
    "solve",
    "solve_hierarchical",
]


@dataclass(frozen=True)
class SolverObject:
    """What the solvers need to know about one object.

    tables: region tables of its encoding; model_points_mm (M, 3) the model points of the ADD(-S)
    metric (and of ICP when ``icp_points_mm`` is None); icp_points_mm (K, 3) e.g. the encoding
    vertices; diameter_mm and symmetric for the metrics. Point sets may be None when unused.
    """

    obj_id: int
    tables: RegionTables
    model_points_mm: NDArray[np.float64] | None = None
    diameter_mm: float = float("nan")
    symmetric: bool = False
    icp_points_mm: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class SolverVariant:
    """A runnable solver configuration; ``kind`` is 'hierarchical', 'kabsch' or 'ransac'."""

    name: str
    kind: str
    hierarchical: HierarchicalConfig | None = None
    weighted: bool = False
    ransac: RansacConfig | None = None
    icp: IcpConfig | None = None


_TRUST_BANDS = {"B0": 0.08, "B1": 0.06, "B2": 0.04}
_ICP_SUFFIXES = {"+icp": "point_to_point", "+icp_plane": "point_to_plane"}

VARIANT_PRESETS: dict[str, list[str]] = {
    "table1": ["A0", "A1", "A2", "B0", "B1", "B2", "C0"],
    "bit_sweep": [f"bit{b}" for b in range(5, 17)],
    "ransac_grid": [f"A1_n{n}_it{it}" for it in (500, 1000, 1500) for n in (4, 6, 8, 10, 20, 30)],
    "icp": ["hipose", "hipose+icp", "hipose+icp_plane", "A1", "A1+icp"],
    "default": [
        "hipose_reference", "hipose", "hipose_fast", "hipose_cumulative", "A0", "A0w", "A1", "C0", "B0", "hipose+icp",
    ],
}


def get_variant(name: str, seed: int = 0) -> SolverVariant:
    """Parse a variant name (see the module docstring); ``seed`` seeds RANSAC and ICP sampling."""
    base, icp = name, None
    for suffix, method in _ICP_SUFFIXES.items():
        if name.endswith(suffix):
            base, icp = name[: -len(suffix)], IcpConfig(method=method, seed=seed)
            break
    ransac_match = re.fullmatch(r"A1_n(\d+)_it(\d+)", base)
    bit_match = re.fullmatch(r"bit(\d+)", base)
    if base in ("hipose_reference", "hipose", "A2"):
        variant = SolverVariant(name, "hierarchical", HierarchicalConfig())
    elif base in _TRUST_BANDS:
        variant = SolverVariant(name, "hierarchical", HierarchicalConfig(trust_band=_TRUST_BANDS[base]))
    elif base == "C0":
        variant = SolverVariant(name, "hierarchical", HierarchicalConfig(use_mean=True))
    elif base == "hipose_fast":
        variant = SolverVariant(name, "hierarchical", HierarchicalConfig(exact_distances=False))
    elif base == "hipose_cumulative":
        variant = SolverVariant(name, "hierarchical", HierarchicalConfig(cumulative=True))
    elif bit_match and 5 <= int(bit_match.group(1)) <= 16:
        variant = SolverVariant(name, "hierarchical", HierarchicalConfig(initial_bit=int(bit_match.group(1))))
    elif base in ("A0", "A0w"):
        variant = SolverVariant(name, "kabsch", weighted=base == "A0w")
    elif base == "A1":
        variant = SolverVariant(name, "ransac", ransac=RansacConfig(seed=seed))
    elif ransac_match:
        n, it = int(ransac_match.group(1)), int(ransac_match.group(2))
        if n < 3 or it < 1:
            raise ValueError(f"solver variant {name!r}: RANSAC needs >= 3 points and >= 1 iteration")
        variant = SolverVariant(name, "ransac", ransac=RansacConfig(sample_size=n, iterations=it, seed=seed))
    else:
        raise ValueError(
            f"unknown solver variant {name!r}; expected hipose_reference, hipose, A0, A0w, A1, A1_n<N>_it<IT>, "
            "A2, B0-B2, C0, bit5-bit16, hipose_fast, hipose_cumulative, optionally with +icp or +icp_plane"
        )
    return replace(variant, icp=icp)


def expand_variant_names(names: Sequence[str]) -> list[str]:
    """Replace preset names (table1, bit_sweep, ransac_grid, icp, default) by their variants, keep order."""
    out: list[str] = []
    for name in names:
        for item in VARIANT_PRESETS.get(name, [name]):
            if item not in out:
                out.append(item)
    return out


def _arrays(
    data: Prediction | tuple[ArrayLike, ArrayLike, ArrayLike],
) -> tuple[ArrayLike, ArrayLike, ArrayLike, NDArray | None, NDArray | None]:
    if isinstance(data, Prediction):
        return data.xyz_m, data.mask_prob, data.code_prob, data.R_gt, data.t_gt_mm
    if isinstance(data, tuple) and len(data) == 3:
        return data[0], data[1], data[2], None, None
    raise ValueError("solver input must be a Prediction or a tuple (xyz_m, mask_prob, code_prob)")


def solve_hierarchical(
    data: Prediction | tuple[ArrayLike, ArrayLike, ArrayLike],
    tables: RegionTables,
    config: HierarchicalConfig | None = None,
) -> SolverResult:
    """Hierarchical pruning on a Prediction (its GT, if any, feeds the precision diagnostics) or on
    a tuple (xyz_m (N, 3), mask_prob (N,), code_prob (N, 16))."""
    xyz, mask, code, R_gt, t_gt = _arrays(data)
    return solve_hierarchical_arrays(xyz, mask, code, tables, config or HierarchicalConfig(), R_gt, t_gt)


def solve(
    variant: SolverVariant | str,
    data: Prediction | tuple[ArrayLike, ArrayLike, ArrayLike],
    obj: SolverObject,
    seed: int = 0,
) -> SolverResult:
    """Run one variant; ICP variants need ``obj.icp_points_mm`` (or ``model_points_mm``)."""
    if isinstance(variant, str):
        variant = get_variant(variant, seed=seed)
    xyz, mask, code, R_gt, t_gt = _arrays(data)
    if variant.kind == "hierarchical":
        assert variant.hierarchical is not None
        result = solve_hierarchical_arrays(xyz, mask, code, obj.tables, variant.hierarchical, R_gt, t_gt)
    elif variant.kind == "kabsch":
        result = solve_kabsch(xyz, mask, code, obj.tables, weighted=variant.weighted)
    elif variant.kind == "ransac":
        assert variant.ransac is not None
        result = solve_ransac(xyz, mask, code, obj.tables, variant.ransac)
    else:
        raise ValueError(f"solver variant {variant.name!r}: unknown kind {variant.kind!r}")
    if variant.icp is not None:
        points = obj.icp_points_mm if obj.icp_points_mm is not None else obj.model_points_mm
        if points is None:
            raise ValueError(f"solver variant {variant.name!r} needs SolverObject.icp_points_mm for ICP")
        result = refine_icp(result, xyz, mask, points, variant.icp)
    return result
