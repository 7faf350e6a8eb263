"""Named solver variants (paper Tab. 1 ids, the Fig. 4 bit sweep, the RANSAC grid, ICP on/off) and
one entry point, ``solve``, that runs any of them on a ``Prediction`` or raw arrays.

A name is a base name, optionally followed by an ICP suffix. Every base name is one row of
``VARIANT_PATTERNS`` (pattern -> factory): the list of names below, the error text of an unknown
name and ``get_variant`` are all read from that table, and ``solve`` runs a variant through the
``SOLVER_KINDS`` table, so a new variant is one row. Names:
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hipose_bop.encoding.regions import RegionTables
from hipose_bop.solvers.classic import (
    IcpConfig,
    RansacConfig,
    ransac_grid,
    refine_icp,
    solve_kabsch,
    solve_ransac,
)
from hipose_bop.solvers.hierarchical import HierarchicalConfig, solve_hierarchical_arrays
from hipose_bop.solvers.prediction import Prediction
from hipose_bop.solvers.result import SolverResult

__all__ = [
    "SolverObject",
    "SolverVariant",
    "VariantPattern",
    "VARIANT_PATTERNS",
    "ICP_SUFFIXES",
    "SOLVER_KINDS",
    "TABLE1_IDS",
    "VARIANT_PRESETS",
    "variant_names_help",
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
    """A runnable solver configuration; ``kind`` is a key of ``SOLVER_KINDS``."""

    name: str
    kind: str
    hierarchical: HierarchicalConfig | None = None
    weighted: bool = False
    ransac: RansacConfig | None = None
    icp: IcpConfig | None = None


# ------------------------------------------------------------------ the name table

# A factory gets the variant's full name, the match of its base name and the seed.
VariantFactory = Callable[[str, "re.Match[str]", int], SolverVariant]


@dataclass(frozen=True)
class VariantPattern:
    """One family of base names: ``pattern`` (a full-match regex), how the help and the error text
    spell it, what it is, and the factory that builds the variant. ``accepts`` narrows the pattern
    (the bit range); a name it refuses is an unknown name."""

    pattern: str
    spelling: str
    description: str
    factory: VariantFactory
    accepts: Callable[[re.Match[str]], bool] = lambda match: True


def _hierarchical(config: HierarchicalConfig) -> VariantFactory:
    def build(name: str, match: re.Match[str], seed: int) -> SolverVariant:
        return SolverVariant(name, "hierarchical", config)  # frozen: one config serves every call

    return build


def _trust_band(name: str, match: re.Match[str], seed: int) -> SolverVariant:
    band = {"0": 0.08, "1": 0.06, "2": 0.04}[match["band"]]
    return SolverVariant(name, "hierarchical", HierarchicalConfig(trust_band=band))


def _initial_bit(name: str, match: re.Match[str], seed: int) -> SolverVariant:
    return SolverVariant(name, "hierarchical", HierarchicalConfig(initial_bit=int(match["bit"])))


def _kabsch(name: str, match: re.Match[str], seed: int) -> SolverVariant:
    return SolverVariant(name, "kabsch", weighted=match["weighted"] == "w")


def _ransac_default(name: str, match: re.Match[str], seed: int) -> SolverVariant:
    return SolverVariant(name, "ransac", ransac=RansacConfig(seed=seed))


def _ransac_sized(name: str, match: re.Match[str], seed: int) -> SolverVariant:
    n, it = int(match["n"]), int(match["it"])
    if n < 3 or it < 1:
        raise ValueError(f"solver variant {name!r}: RANSAC needs >= 3 points and >= 1 iteration")
    return SolverVariant(name, "ransac", ransac=RansacConfig(sample_size=n, iterations=it, seed=seed))


VARIANT_PATTERNS: tuple[VariantPattern, ...] = (
    VariantPattern("hipose_reference", "hipose_reference", "the original code exactly (== solve_reference)",
                   _hierarchical(HierarchicalConfig())),
    VariantPattern("hipose|A2", "hipose, A2", "the paper's default (identical settings to the reference)",
                   _hierarchical(HierarchicalConfig())),
    VariantPattern("B(?P<band>[0-2])", "B0-B2", "trust band 0.08 / 0.06 / 0.04", _trust_band),
    VariantPattern("C0", "C0", "mean instead of median", _hierarchical(HierarchicalConfig(use_mean=True))),
    VariantPattern(r"bit(?P<bit>\d+)", "bit5-bit16",
                   "initial bit (region_bit) 5..16; bit16 = one Kabsch on the 16-bit points", _initial_bit,
                   accepts=lambda match: 5 <= int(match["bit"]) <= 16),
    VariantPattern("hipose_fast", "hipose_fast", "hipose with model-frame distances (same maths, last-bit "
                   "rounding differs)", _hierarchical(HierarchicalConfig(exact_distances=False))),
    VariantPattern("hipose_cumulative", "hipose_cumulative", "improvement: each level fits only never-pruned points",
                   _hierarchical(HierarchicalConfig(cumulative=True))),
    VariantPattern("A0(?P<weighted>w?)", "A0, A0w",
                   "plain / confidence-weighted Kabsch on all foreground correspondences", _kabsch),
    VariantPattern("A1", "A1", "Open3D RANSAC + Kabsch, 10 points x 1000 iterations, 20 mm", _ransac_default),
    VariantPattern(r"A1_n(?P<n>\d+)_it(?P<it>\d+)", "A1_n<N>_it<IT>",
                   "RANSAC with N points per sample and IT iterations", _ransac_sized),
)

# Suffix -> ICP method; ``<name>+icp`` runs point-to-point ICP after the base variant.
ICP_SUFFIXES: dict[str, str] = {"+icp": "point_to_point", "+icp_plane": "point_to_plane"}

# The paper's Tab. 1 ids (A0 Kabsch, A1 RANSAC, A2 = HiPose, B0-B2 trust bands, C0 mean criterion).
TABLE1_IDS: tuple[str, ...] = ("A0", "A1", "A2", "B0", "B1", "B2", "C0")

VARIANT_PRESETS: dict[str, list[str]] = {
    "table1": list(TABLE1_IDS),
    "bit_sweep": [f"bit{b}" for b in range(5, 17)],
    "ransac_grid": [f"A1_n{c.sample_size}_it{c.iterations}" for c in ransac_grid()],
    "icp": ["hipose", "hipose+icp", "hipose+icp_plane", "A1", "A1+icp"],
    "default": [
        "hipose_reference", "hipose", "hipose_fast", "hipose_cumulative", "A0", "A0w", "A1", "C0", "B0", "hipose+icp",
    ],
}


def variant_names_help() -> str:
    """The list of names (one line per ``VARIANT_PATTERNS`` row, then the suffixes and presets)."""
    width = max(len(p.spelling) for p in VARIANT_PATTERNS)
    lines = [f"    {p.spelling:<{width}}  {p.description}" for p in VARIANT_PATTERNS]
    suffixes = ", ".join(f"<name>{s}" for s in ICP_SUFFIXES)
    methods = " / ".join(m.replace("_", "-") for m in ICP_SUFFIXES.values())
    lines.append(f"    {suffixes}   any of the above, then {methods} ICP")
    lines.append(f"Presets (expand_variant_names): {', '.join(VARIANT_PRESETS)}.")
    return "\n".join(lines) + "\n"


__doc__ = (__doc__ or "") + variant_names_help()


def _unknown_name_error(name: str) -> ValueError:
    spellings = ", ".join(p.spelling for p in VARIANT_PATTERNS)
    suffixes = " or ".join(ICP_SUFFIXES)
    return ValueError(f"unknown solver variant {name!r}; expected {spellings}, optionally with {suffixes}")


def get_variant(name: str, seed: int = 0) -> SolverVariant:
    """Parse a variant name (see the module docstring); ``seed`` seeds RANSAC and ICP sampling."""
    base, icp = name, None
    for suffix, method in ICP_SUFFIXES.items():
        if name.endswith(suffix):
            base, icp = name[: -len(suffix)], IcpConfig(method=method, seed=seed)
            break
    for row in VARIANT_PATTERNS:
        match = re.fullmatch(row.pattern, base)
        if match is not None and row.accepts(match):
            return replace(row.factory(name, match, seed), icp=icp)
    raise _unknown_name_error(name)


def expand_variant_names(names: Sequence[str]) -> list[str]:
    """Replace preset names (the keys of ``VARIANT_PRESETS``) by their variants, keep order."""
    out: list[str] = []
    for name in names:
        for item in VARIANT_PRESETS.get(name, [name]):
            if item not in out:
                out.append(item)
    return out


# ------------------------------------------------------------------ running a variant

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


@dataclass(frozen=True)
class _SolverInput:
    """The arrays of one solve: points (N, 3) in m, mask (N,), codes (N, 16), optional GT for the
    hierarchical solver's precision diagnostics."""

    xyz: ArrayLike
    mask: ArrayLike
    code: ArrayLike
    R_gt: NDArray | None
    t_gt: NDArray | None


def _run_hierarchical(variant: SolverVariant, x: _SolverInput, tables: RegionTables) -> SolverResult:
    assert variant.hierarchical is not None
    return solve_hierarchical_arrays(x.xyz, x.mask, x.code, tables, variant.hierarchical, x.R_gt, x.t_gt)


def _run_kabsch(variant: SolverVariant, x: _SolverInput, tables: RegionTables) -> SolverResult:
    return solve_kabsch(x.xyz, x.mask, x.code, tables, weighted=variant.weighted)


def _run_ransac(variant: SolverVariant, x: _SolverInput, tables: RegionTables) -> SolverResult:
    assert variant.ransac is not None
    return solve_ransac(x.xyz, x.mask, x.code, tables, variant.ransac)


# SolverVariant.kind -> the solver that runs it.
SOLVER_KINDS: dict[str, Callable[[SolverVariant, _SolverInput, RegionTables], SolverResult]] = {
    "hierarchical": _run_hierarchical,
    "kabsch": _run_kabsch,
    "ransac": _run_ransac,
}


def solve(
    variant: SolverVariant | str,
    data: Prediction | tuple[ArrayLike, ArrayLike, ArrayLike],
    obj: SolverObject,
    seed: int = 0,
) -> SolverResult:
    """Run one variant; ICP variants need ``obj.icp_points_mm`` (or ``model_points_mm``)."""
    if isinstance(variant, str):
        variant = get_variant(variant, seed=seed)
    run = SOLVER_KINDS.get(variant.kind)
    if run is None:
        raise ValueError(f"solver variant {variant.name!r}: unknown kind {variant.kind!r}")
    inputs = _SolverInput(*_arrays(data))
    result = run(variant, inputs, obj.tables)
    if variant.icp is not None:
        points = obj.icp_points_mm if obj.icp_points_mm is not None else obj.model_points_mm
        if points is None:
            raise ValueError(f"solver variant {variant.name!r} needs SolverObject.icp_points_mm for ICP")
        result = refine_icp(result, inputs.xyz, inputs.mask, points, variant.icp)
    return result
