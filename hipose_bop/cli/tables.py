"""`hipose-bop tables`: rebuild every paper table and figure into reports/ (thin face over build_tables)."""

from __future__ import annotations

import argparse
from pathlib import Path

# Each command imports what it runs inside its function: start-up stays fast (see hipose_bop.cli).


def _run(args: argparse.Namespace) -> int:
    # Imported here so other subcommands do not pay for matplotlib.
    from hipose_bop.tables import build_tables, default_baselines_dir, load_measured_file

    measured = load_measured_file(args.measured) if args.measured else None
    baselines = args.baselines if args.baselines is not None else default_baselines_dir()
    result = build_tables(args.results, baselines, args.reports, measured=measured)
    for table_id, mode in result.modes.items():
        print(f"{table_id:28s} mode: {mode}")
    print(f"{result.measured_records} measured values; {len(result.files)} files written under {args.reports}/ "
          f"(index: {Path(args.reports) / 'index.md'}, {Path(args.reports) / 'index.html'})")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "tables",
        help="regenerate the paper's tables and figures (Markdown, LaTeX, CSV, PNG, index)",
        description="Build every table and figure of the paper from baselines/ (quoted) and "
        "results/measured/*.json (measured), with provenance on every cell.",
    )
    parser.add_argument("--results", default="results", help="results folder (reads results/measured/*.json)")
    parser.add_argument("--reports", default="reports", help="output folder (default: reports)")
    parser.add_argument("--baselines", default=None,
                        help="baselines folder (default: the repository's baselines/, found from the package)")
    parser.add_argument("--measured", default=None, help="extra JSON file of measured records (same schema)")
    parser.set_defaults(func=_run)
