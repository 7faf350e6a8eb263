"""Layout conversion: convert-dataset (a BOP split to the imagewise or webdataset layout)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hipose_bop.cli.options import add_datasets_root

# Each command imports what it runs inside its function: start-up stays fast (see hipose_bop.cli).
# The targets of hipose_bop.data.convert_layout.CONVERSIONS, spelled here so --help needs no numpy (a test checks).
TARGETS = ("imagewise", "webdataset")


def _convert(args: argparse.Namespace) -> int:
    from hipose_bop.data.convert_layout import convert_split, default_output_dir

    src = args.datasets_root / args.dataset / args.split
    out = args.out if args.out is not None else default_output_dir(src, args.to)
    result = convert_split(src, out, args.to, scene_ids=args.scene_ids, max_images_per_shard=args.maxcount,
                           shuffle=args.shuffle, seed=args.seed, progress=not args.quiet)
    shards = f", {result.shards} shard(s)" if result.layout == "webdataset" else ""
    print(f"{result.layout} split written to {result.path} ({result.images} image(s), {result.files} file(s){shards})")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "convert-dataset",
        help="convert a BOP split to the imagewise or webdataset layout (as the BOP toolkit's converters)",
        description="Convert <datasets-root>/<dataset>/<split> (scene-wise, or imagewise for --to webdataset) as "
                    "bop_toolkit_lib/dataset/convert_scenewise_to_imagewise.py and convert_imagewise_to_webdataset.py "
                    "do; a scene-wise split goes to webdataset through a temporary imagewise copy. The output is "
                    "built beside the destination and swapped in whole.")
    add_datasets_root(p)
    p.add_argument("--dataset", required=True)
    p.add_argument("--split", required=True, help="split folder under the dataset, e.g. test or train_pbr")
    p.add_argument("--to", required=True, choices=TARGETS, help="target layout")
    p.add_argument("--out", type=Path, default=None,
                   help="output split folder; default, as in the toolkit's examples: <split>_imwise for imagewise and "
                        "<split>_web for webdataset beside the split (train_pbr_imwise -> train_pbr_web)")
    p.add_argument("--scene-ids", type=int, nargs="+", default=None, help="only these scenes (scene-wise source)")
    p.add_argument("--maxcount", "--max-images-per-shard", dest="maxcount", type=int, default=1000,
                   help="webdataset: images per shard (the toolkit's --maxcount, default 1000)")
    p.add_argument("--shuffle", action="store_true", help="webdataset: shuffle the images before sharding")
    p.add_argument("--seed", type=int, default=0, help="webdataset: seed of --shuffle (toolkit default 0)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_convert)
