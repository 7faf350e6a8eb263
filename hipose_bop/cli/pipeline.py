"""Pipeline subcommands: predict, run, demo, reproduce-tables."""

from __future__ import annotations

import argparse
from pathlib import Path

from hipose_bop.cli.options import add_datasets_root, finite_float

# Each command imports what it runs inside its function: start-up stays fast (see hipose_bop.cli).


def _run_config(args: argparse.Namespace, evaluate: bool):
    from hipose_bop.pipeline import RunConfig

    image_set = "test_all" if args.all_images else args.image_set
    return RunConfig(
        datasets_root=args.datasets_root, dataset=args.dataset, checkpoints=args.checkpoints, out_dir=args.out_dir,
        detections=args.detections, detections_dir=args.detections_dir, split=args.split,
        solvers=tuple(args.solvers), method=args.method,
        min_score=None if args.min_score < 0 else args.min_score, top_k=args.top_k, instances=args.instances,
        image_set=image_set, clip_boxes=args.clip_boxes, gt_jitter_seed=args.gt_jitter_seed, seed=args.seed,
        device=args.device, evaluate=evaluate, n_workers=args.workers, progress=not args.no_progress,
    )


def _print_checkpoints(metadata: dict) -> None:
    """One line per checkpoint file: which bytes ran (SHA-256) and whether a model card vouched for them."""
    verification = metadata.get("checkpoint_verification", {})
    for path, sha256 in metadata.get("checkpoints", {}).items():
        print(f"checkpoint {path}: sha256 {sha256} ({verification.get(path, 'not verified')})")


def _predict(args: argparse.Namespace) -> int:
    from hipose_bop.pipeline.run import predict_with_metadata
    from hipose_bop.pipeline.shard import shard_from_env

    config = _run_config(args, evaluate=False)
    _, _, images, metadata = predict_with_metadata(config)
    if shard_from_env().is_main:
        _print_checkpoints(metadata)
        n = sum(len(i.predictions) for i in images)
        print(f"{n} predictions for {len(images)} images written under {Path(config.out_dir) / 'predictions'}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from hipose_bop.pipeline import run
    from hipose_bop.pipeline.shard import shard_from_env

    summary = run(_run_config(args, evaluate=not args.no_eval))
    if shard_from_env().is_main:
        _print_checkpoints(summary.metadata)
    if summary.metadata.get("detections", {}).get("kind") == "oracle":
        print("note: GT-oracle boxes (--detections gt): numbers are not comparable with the paper")
    for variant, path in summary.csv_paths.items():
        scores = summary.scores.get(variant, {})
        ar = scores.get("bop19_average_recall")
        print(f"{variant}: {path}" + (f"  AR={ar:.4f}" if isinstance(ar, float) else ""))
    return 0


def _demo(args: argparse.Namespace) -> int:
    from hipose_bop.pipeline.demo import DemoRunConfig, run_demo

    run_demo(DemoRunConfig(datasets_root=args.datasets_root, results_dir=args.results, reports_dir=args.reports,
                           dataset_preset=args.dataset_preset, train_overrides=tuple(args.train_set), seed=args.seed,
                           n_workers=args.workers, network=args.network, retrain=args.retrain))
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from hipose_bop.pipeline.reproduce import reproduce_tables

    if args.check_real:
        from hipose_bop.pipeline.reproduce import check_real, format_check_real

        print(format_check_real(check_real(args.runs)))
        return 0
    reproduce_tables(args.runs, datasets_root=args.datasets_root, results_dir=args.results, reports_dir=args.reports)
    return 0


def _add_run_arguments(p: argparse.ArgumentParser) -> None:
    add_datasets_root(p)
    p.add_argument("--dataset", required=True)
    p.add_argument("--split", default=None, help="default: the dataset's test split")
    p.add_argument("--detections", default="bop23",
                   help="named source (bop23 = BOP'23 default GDRNPP, the original's test configs; fcos = paper "
                        "Tab. 3/4; yolox), a detection file (dict or COCO format), or 'gt' for GT-oracle boxes")
    p.add_argument("--detections-dir", type=Path, default=None,
                   help="folder of named sources, laid out as the HiPose release's hipose/detection_results/ "
                        "(default: <datasets-root>/detection_results)")
    p.add_argument("--checkpoints", type=Path, required=True, help="a model_final.pt or a folder of them")
    p.add_argument("--out-dir", type=Path, required=True)
    p.add_argument("--solvers", nargs="+", default=["hipose"], help="solver variants or presets (table1, icp, ...)")
    p.add_argument("--method", default="hiposebop", help="method name in the CSV file names")
    p.add_argument("--min-score", type=finite_float, default=0.5,
                   help="detection score threshold, a finite number (<0: none)")
    p.add_argument("--top-k", type=int, default=None, help="keep the k best detections per object and image")
    p.add_argument("--image-set", default="bop19",
                   help="bop19 (test_targets_bop19.json), test_all (every test image), keyframe "
                        "(<dataset>/keyframe.txt) or a keyframe file")
    p.add_argument("--all-images", action="store_true", help="same as --image-set test_all")
    p.add_argument("--instances", choices=["many", "one"], default="many",
                   help="many: every detection >= min-score (original test.py); one: the best per object and image")
    p.add_argument("--clip-boxes", action="store_true",
                   help="clip boxes to the image before padding (the original does not)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--gt-jitter-seed", type=int, default=None, help="jitter GT-oracle boxes with this seed")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--workers", type=int, default=None, help="evaluation worker processes")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("predict", help="run the network on every detection of a split (resumable; "
                              "shards images across torchrun ranks)")
    _add_run_arguments(p)
    p.set_defaults(func=_predict)

    p = subparsers.add_parser("run", help="predict + solve + write BOP CSVs + evaluate (resumable per image; "
                              "torchrun: images sharded across ranks, rank 0 merges)")
    _add_run_arguments(p)
    p.add_argument("--no-eval", action="store_true", help="do not evaluate even if the split has GT")
    p.set_defaults(func=_run)

    p = subparsers.add_parser("demo", help="the whole toolkit end to end on the embedded demo dataset")
    add_datasets_root(p, required=False, default=Path("datasets"))
    p.add_argument("--results", type=Path, default=Path("results/demo"))
    p.add_argument("--reports", type=Path, default=Path("reports"))
    p.add_argument("--dataset-preset", default="default")
    p.add_argument("--train-set", nargs="*", default=[], metavar="KEY=VALUE", help="overrides of the demo train preset")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--network", choices=("shipped", "trained"), default="shipped",
                   help="network of the results table: the shipped demo model (hipose_bop/assets/demo_network.pt, "
                   "default) or the short run this command trains")
    p.add_argument("--retrain", action="store_true",
                   help="reproduce the shipped model (its dataset and training presets; hours on a CPU), use it, "
                   "and compare its weights with the shipped ones")
    p.set_defaults(func=_demo)

    p = subparsers.add_parser("reproduce-tables", help="re-run the declared runs and regenerate every paper table")
    p.add_argument("--runs", type=Path, default=None,
                   help="runs file (default: the package's hipose_bop/configs/runs.yaml)")
    add_datasets_root(p, required=False, default=Path("datasets"))
    p.add_argument("--results", type=Path, default=Path("results"))
    p.add_argument("--reports", type=Path, default=Path("reports"))
    p.add_argument("--check-real", action="store_true",
                   help="dry run: list what each real run would use (data, checkpoints, detections, image set, "
                        "backbone weights) and what is missing; runs nothing")
    p.set_defaults(func=_reproduce)
