"""Dataset subcommands: make-demo, validate-dataset, gt-info, inspect."""

from __future__ import annotations

import argparse
from pathlib import Path

from hipose_bop.cli import print_json
from hipose_bop.cli.options import add_datasets_root

# Each command imports what it runs inside its function: start-up stays fast (see hipose_bop.cli).


def _make_demo(args: argparse.Namespace) -> int:
    from hipose_bop.synth import DemoConfig, generate_demo_dataset, validate_demo_dataset

    if args.config is not None:
        config = DemoConfig.from_yaml(args.config)
    else:
        config = DemoConfig.preset(args.preset, seed=args.seed)
    out = generate_demo_dataset(args.datasets_root, config, progress=not args.quiet)
    problems = [] if args.no_validate else validate_demo_dataset(args.datasets_root, config.name)
    for problem in problems:
        print(f"problem: {problem}")
    print(f"demo dataset '{config.name}' written to {out} ({'valid' if not problems else 'INVALID'})")
    return 1 if problems else 0


def _validate(args: argparse.Namespace) -> int:
    from hipose_bop.data.validate import dataset_location, validate_bop_dataset
    from hipose_bop.synth.validate import validate_demo_dataset
    from hipose_bop.synth.writer import is_generated_demo

    root, name = dataset_location(args.datasets_root, args.dataset)
    if is_generated_demo(root / name):
        # A dataset this package generated also gets the generator's own, stricter checks.
        if not args.quiet:
            print(f"{root / name}: generated demo dataset: BOP checks plus the generator's own")
        problems = validate_demo_dataset(root, name, recompute_gt_info=args.recompute, progress=not args.quiet)
    elif args.recompute:
        raise ValueError(f"{root / name}: --recompute re-renders GT info as the demo generator does; it applies "
                         "only to a generated demo dataset (dataset_info.json with its generator stamp)")
    else:
        problems = validate_bop_dataset(root, name, progress=not args.quiet)
    for problem in problems:
        print(f"problem: {problem}")
    print("OK" if not problems else f"{len(problems)} problem(s)")
    return 1 if problems else 0


def _gt_info(args: argparse.Namespace) -> int:
    from hipose_bop.data import BopDataset
    from hipose_bop.data.gt_info import compute_gt_info_for_split

    dataset = BopDataset(args.datasets_root, args.dataset)
    split = args.split or dataset.params.test_split
    result = compute_gt_info_for_split(dataset, split, scene_ids=args.scene_ids, delta_mm=args.delta_mm,
                                       write_masks=not args.no_masks, progress=not args.quiet,
                                       model_kind=args.model_kind)
    n_images = sum(len(images) for images in result.values())
    print(f"scene_gt_info.json written for {len(result)} scene(s), {n_images} image(s) of {dataset.path / split}")
    return 0


def _inspect(args: argparse.Namespace) -> int:
    from hipose_bop.data import BopDataset
    from hipose_bop.data.inspect import inspect_dataset

    print_json(inspect_dataset(BopDataset(args.datasets_root, args.dataset)), indent=2)
    return 0


def _datasets(args: argparse.Namespace) -> int:
    from hipose_bop.data.inspect import registry_table_markdown

    print(registry_table_markdown(), end="")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("make-demo", help="generate the embedded demo dataset (BOP layout) and validate it")
    add_datasets_root(p, required=False, default=Path("datasets"))
    p.add_argument("--preset", default="default",
                   help="size preset: tiny, default, demo_network (the shipped network's data), medium, large")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", type=Path, default=None, help="a DemoConfig YAML instead of a preset")
    p.add_argument("--no-validate", action="store_true", help="skip reading the dataset back")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_make_demo)

    p = subparsers.add_parser("validate-dataset", help="read a BOP dataset back and check every file (a generated "
                              "demo dataset also gets the generator's own checks)")
    add_datasets_root(p, required=False, default=Path("datasets"))
    p.add_argument("--dataset", default="demo")
    p.add_argument("--recompute", action="store_true", help="also re-render GT info and masks (demo datasets)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_validate)

    p = subparsers.add_parser("gt-info", help="compute scene_gt_info.json, mask/ and mask_visib/ of a split (BOP rule)")
    add_datasets_root(p)
    p.add_argument("--dataset", required=True)
    p.add_argument("--split", default=None, help="default: the dataset's test split")
    p.add_argument("--scene-ids", type=int, nargs="*", default=None)
    p.add_argument("--delta-mm", type=float, default=15.0, help="visibility tolerance (BOP: 15 mm, 5 mm for PBR)")
    p.add_argument("--no-masks", action="store_true")
    p.add_argument("--model-kind", choices=["auto", "full", "eval"], default="auto",
                   help="models/ or models_eval/ (auto: models/ when complete)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_gt_info)

    p = subparsers.add_parser("datasets", help="list every BOP dataset the toolkit knows by name (the registry), "
                              "with its test split, image sizes, layout and the tasks it is scored with")
    p.set_defaults(func=_datasets)
    p = subparsers.add_parser("inspect", help="summarise a BOP dataset (objects, splits, scenes, images)")
    add_datasets_root(p)
    p.add_argument("--dataset", required=True)
    p.set_defaults(func=_inspect)
