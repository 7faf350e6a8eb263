"""CLI: ``visualize`` (pictures of pose estimates and an HTML gallery)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hipose_bop.cli.options import add_datasets_root

# Each command imports what it runs inside its function: start-up stays fast (see hipose_bop.cli).


def _obj_ids(text: str) -> tuple[int, ...]:
    """``--obj-id 1,5,8``: object ids (non-negative integers), refused by argparse with the option named."""
    try:
        ids = tuple(int(part) for part in text.split(","))
    except ValueError:
        ids = ()
    if not ids or any(i < 0 for i in ids):
        raise argparse.ArgumentTypeError(f"expected comma-separated object ids such as 1,5,8; got {text!r}")
    return ids


def _visualize(args: argparse.Namespace) -> int:
    from hipose_bop.visualize import VisualizeConfig, visualize_results

    config = VisualizeConfig(obj_ids=args.obj_id, worst=args.worst, max_images=args.max_images,
                             depth_range_mm=args.depth_range_mm)
    path, rows = visualize_results(args.results, args.datasets_root, Path(args.out), dataset=args.dataset,
                                   split=args.split, config=config, n_workers=args.workers,
                                   cache_dir=args.cache_dir, progress=not args.quiet)
    n_est = sum(len(r.estimates) for r in rows)
    print(f"{len(rows)} images, {n_est} estimates (correct = MSSD/d < {config.mssd_th:g} and MSPD < "
          f"{config.mspd_th_px:g} px at 640 px width)")
    print(f"wrote {path}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("visualize", help="pictures of pose estimates (contours, depth difference) and an "
                              "HTML gallery")
    p.add_argument("results", help="METHOD_DATASET-SPLIT.csv (BOP'19 results)")
    add_datasets_root(p)
    p.add_argument("--out", required=True, help="output folder (index.html, images/, errors/)")
    p.add_argument("--dataset", default=None, help="dataset name (default: from the file name)")
    p.add_argument("--split", default=None, help="split folder (default: from the file name / dataset)")
    p.add_argument("--obj-id", type=_obj_ids, default=None, help="comma-separated object ids to draw (default: all)")
    p.add_argument("--worst", type=int, default=None, help="only the N images with the largest error")
    p.add_argument("--max-images", type=int, default=None, help="at most N images")
    p.add_argument("--depth-range-mm", type=float, default=50.0, help="heat-map range (+-mm)")
    p.add_argument("--workers", type=int, default=1, help="processes for the error tables (default 1)")
    p.add_argument("--cache-dir", default=None, help="error cache of the evaluation engine (reused if present)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_visualize)
