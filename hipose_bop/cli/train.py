"""`hipose-bop train`: train HiPose networks from a YAML preset or file (thin face over
:func:`hipose_bop.train.train`; the CLI module of ``hipose_bop/train``)."""

from __future__ import annotations

import argparse

# Each command imports what it runs inside its function: start-up stays fast (see hipose_bop.cli).

__all__ = ["register"]


def _train(args: argparse.Namespace) -> int:
    from hipose_bop.train import TrainConfig, train

    overrides = [*args.set, "model.allow_download=true"] if args.allow_download else args.set
    config = TrainConfig.preset(args.config, overrides)
    if args.print_config:
        import yaml

        print(yaml.safe_dump(config.to_dict(), sort_keys=False), end="")
        return 0
    run_dir = train(config, resume=args.resume)
    print(run_dir)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `train` subcommand."""
    p = subparsers.add_parser(
        "train",
        help="train HiPose networks (presets: lmo, ycbv, tless, lmo_all, their *_large, demo, or a YAML path)",
        description="Train HiPose networks. Multi-GPU: torchrun --nproc_per_node=N -m hipose_bop train ...",
    )
    p.add_argument("--config", required=True, help="preset name (lmo, ycbv, tless, lmo_all, demo) or YAML file")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set schedule.iterations=1000 --set dataset.obj_ids=[5] (repeatable)",
    )
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint of the run")
    p.add_argument("--allow-download", action="store_true",
                   help="let model.backbone_weights=timm download the ImageNet weights (nothing is downloaded "
                        "without it; or give a local timm/torchvision weights file)")
    p.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    p.set_defaults(func=_train)
