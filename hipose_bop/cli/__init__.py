"""Command-line face of the toolkit: `hipose-bop <subcommand>`.

Each domain registers its subcommands from its own module in this package
(`hipose_bop/cli/<domain>.py` defines `register(subparsers)`); the modules only parse
arguments and call library functions.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

# Order = order in `--help`. A module missing here simply contributes nothing.
_COMMAND_MODULES = (
    "data",
    "encoding",
    "detections",
    "solvers",
    "metrics",
    "model",
    "pipeline",
    "tables",
)


def _setup_environment() -> None:
    # Headless rendering and offline timm must be configured before the libraries load.
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hipose-bop",
        description="HiPose on the BOP benchmark: data, encoding, solvers, network, BOP metrics, tables.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="<command>")
    subparsers.required = True
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(f"hipose_bop.cli.{name}")
        except ModuleNotFoundError as error:
            if error.name == f"hipose_bop.cli.{name}":
                continue
            raise
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    _setup_environment()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
    except (ValueError, FileNotFoundError) as error:
        print(f"hipose-bop {args.command}: error: {error}", file=sys.stderr)
        return 2
    return int(result or 0)


if __name__ == "__main__":
    raise SystemExit(main())
