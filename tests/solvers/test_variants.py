"""The variant-name table: the docstring, the error text, the presets and the solvers all read it."""

from __future__ import annotations

import argparse

import pytest

from hipose_bop.solvers import variants
from hipose_bop.solvers.study import STUDY_VARIANTS
from hipose_bop.solvers.variants import (
    ICP_SUFFIXES,
    SOLVER_KINDS,
    TABLE1_IDS,
    VARIANT_PATTERNS,
    VARIANT_PRESETS,
    expand_variant_names,
    get_variant,
)


def test_docstring_and_error_text_list_every_row() -> None:
    with pytest.raises(ValueError, match="unknown solver variant 'nope'") as info:
        get_variant("nope")
    for row in VARIANT_PATTERNS:
        assert row.spelling in str(info.value) and row.spelling in (variants.__doc__ or "")
        assert row.description in (variants.__doc__ or "")
    for suffix in ICP_SUFFIXES:
        assert suffix in str(info.value) and f"<name>{suffix}" in (variants.__doc__ or "")


def test_every_preset_name_parses_to_a_known_kind() -> None:
    names = expand_variant_names(list(VARIANT_PRESETS))
    assert expand_variant_names(["table1"]) == list(TABLE1_IDS)
    assert len(expand_variant_names(["ransac_grid"])) == 18
    for name in names:
        assert get_variant(name).kind in SOLVER_KINDS, name


@pytest.mark.parametrize(("name", "check"), [
    ("hipose_reference", lambda v: v.hierarchical.initial_bit == 10 and v.icp is None),
    ("A2", lambda v: v.hierarchical == get_variant("hipose").hierarchical),
    ("B1", lambda v: v.hierarchical.trust_band == 0.06),
    ("C0", lambda v: v.hierarchical.use_mean),
    ("bit5", lambda v: v.hierarchical.initial_bit == 5),
    ("bit016", lambda v: v.hierarchical.initial_bit == 16),  # as int() reads it
    ("hipose_fast", lambda v: not v.hierarchical.exact_distances),
    ("A0", lambda v: v.kind == "kabsch" and not v.weighted),
    ("A0w", lambda v: v.kind == "kabsch" and v.weighted),
    ("A1", lambda v: v.kind == "ransac" and v.ransac.seed == 7),
    ("A1_n6_it500", lambda v: (v.ransac.sample_size, v.ransac.iterations, v.ransac.seed) == (6, 500, 7)),
    ("A1+icp_plane", lambda v: v.icp.method == "point_to_plane" and v.icp.seed == 7),
])
def test_names_build_their_settings(name: str, check) -> None:
    variant = get_variant(name, seed=7)
    assert variant.name == name and check(variant)


@pytest.mark.parametrize("name", ["bit4", "bit17", "B3", "A0x", "hipose+icp+icp", "A1_n6"])
def test_names_outside_the_table_are_unknown(name: str) -> None:
    with pytest.raises(ValueError, match="unknown solver variant"):
        get_variant(name)


def test_ransac_sizes_are_checked() -> None:
    with pytest.raises(ValueError, match="RANSAC needs >= 3 points"):
        get_variant("A1_n2_it10")


def _option_help(command: str, dest: str) -> str:
    from hipose_bop.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return next(a.help for a in sub.choices[command]._actions if a.dest == dest) or ""


def test_cli_help_names_the_library_defaults() -> None:
    # The CLI cannot import the solvers while it builds its parser (start-up time), so its help
    # repeats the defaults; this keeps the repetition equal to the one owner.
    assert f"default: {' '.join(STUDY_VARIANTS)}" in _option_help("solver-study", "variants")
    assert f"({', '.join(VARIANT_PRESETS)})" in _option_help("compare-solvers", "variants")
