"""Options that several commands share, spelled once.

``--datasets-root`` is the BOP datasets root: the folder that holds ``<dataset>/`` folders (the BOP
toolkit's ``config.datasets_path``). Every command takes it under this one name; where it is required,
it defaults to the environment variable ``BOP_PATH`` when that is set, as in the BOP toolkit.

:func:`finite_float` is the ``type=`` of every float option that must be a finite number (``--min-score``):
``float`` alone accepts ``nan`` and ``inf``, and a NaN threshold would drop every detection without a word.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

DATASETS_ROOT_HELP = "BOP datasets root (the folder that holds <dataset>/)"

# Deprecated spelling, still accepted (hidden from --help) for one release; see CHANGELOG.md.
DEPRECATED_DATASETS_ROOT_FLAG = "--dataset-root"


class _DeprecatedSpelling(argparse.Action):
    """Store like the shown option, and say on stderr (one line) which spelling to use instead."""

    def __init__(self, option_strings: Sequence[str], dest: str, *, replacement: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, **kwargs)
        self.replacement = replacement

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        print(f"{parser.prog}: warning: {option_string} is deprecated and will be removed in the next release; "
              f"use {self.replacement}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_datasets_root(parser: argparse.ArgumentParser, *, required: bool = True,
                      default: Path | None = None, help: str = DATASETS_ROOT_HELP) -> None:
    """Add ``--datasets-root PATH`` (``args.datasets_root``, a :class:`~pathlib.Path`) to ``parser``.

    The deprecated ``--dataset-root`` writes the same destination, is not listed in ``--help`` and prints
    a one-line warning on stderr.
    Both sit in one mutually exclusive group, so a required root may be given under either name
    (argparse would otherwise demand the shown one) and never under both.
    """
    bop_path = os.environ.get("BOP_PATH")
    if required and default is None and bop_path:  # bop_toolkit config.datasets_path
        required, default, help = False, Path(bop_path), f"{help} (from $BOP_PATH)"
    group = parser.add_mutually_exclusive_group(required=required)
    shown_help = help if default is None else f"{help}; default: {default}"
    group.add_argument("--datasets-root", dest="datasets_root", type=Path, default=default, metavar="PATH",
                       help=shown_help)
    group.add_argument(DEPRECATED_DATASETS_ROOT_FLAG, dest="datasets_root", type=Path, default=argparse.SUPPRESS,
                       help=argparse.SUPPRESS, action=_DeprecatedSpelling, replacement="--datasets-root")


def finite_float(text: str) -> float:
    """argparse ``type=`` for a float option that must be a finite number: ``nan``, ``inf`` and ``-inf``
    (which ``float`` accepts) are refused when the command line is parsed, naming the option."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value
