"""CLI: ``gt-coco``, ``evaluate-coco`` (BOP'22 2D detection / segmentation) and ``compare-detections``."""

from __future__ import annotations

import argparse
from pathlib import Path

from hipose_bop.cli import print_json
from hipose_bop.cli.options import add_datasets_root

# Each command imports what it runs inside its function: start-up stays fast (see hipose_bop.cli).


def _gt_coco(args: argparse.Namespace) -> int:
    from hipose_bop.data.gt_coco import GtCocoOptions, write_gt_coco

    options = GtCocoOptions(targets_filename=args.targets, use_all_gt=args.all_gt, bbox_type=args.bbox_type)
    paths = write_gt_coco(args.datasets_root, args.dataset, args.split, options)
    for path in paths:
        print(f"wrote {path} (and its record of inputs, {path.name}.inputs)")
    return 0


def _print_scores(scores: dict[str, float]) -> None:
    print_json(scores, indent=1)


def _evaluate_coco(args: argparse.Namespace) -> int:
    from hipose_bop.eval.coco import CocoConfig, evaluate_coco, write_coco_scores

    results = Path(args.results)
    config = CocoConfig(ann_type=args.ann_type, bbox_type=args.bbox_type, targets_filename=args.targets)
    scores = evaluate_coco(results, args.datasets_root, dataset=args.dataset, split=args.split, config=config,
                           gt_source=args.gt)
    out = Path(args.out) if args.out else results.parent / results.name.split(".")[0]
    path = write_coco_scores(scores, out)
    _print_scores(scores.scores)
    for obj_id, row in scores.per_object.items():
        print(f"obj {obj_id:3d}: AP {row['AP']:.4f} (AP50 {row['AP50']:.4f}, AP75 {row['AP75']:.4f}), "
              f"{scores.per_object_n_gt.get(obj_id, 0)} GT")
    print(f"wrote {path}")
    return 0


def _compare(args: argparse.Namespace) -> int:
    from hipose_bop.data import save_json_atomic
    from hipose_bop.eval.coco import CocoConfig, compare_detections, comparison_markdown

    config = CocoConfig(ann_type=args.ann_type, bbox_type=args.bbox_type, targets_filename=args.targets)
    names = args.names.split(",") if args.names else None
    table = compare_detections(args.files, args.datasets_root, dataset=args.dataset, split=args.split,
                               config=config, names=names, gt_source=args.gt)
    print(comparison_markdown(table))
    if args.json:
        save_json_atomic(args.json, table)
        print(f"wrote {args.json}")
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    add_datasets_root(p)
    p.add_argument("--dataset", default=None, help="dataset name (default: from the file name)")
    p.add_argument("--split", default=None, help="split folder (default: from the file name / dataset)")
    p.add_argument("--targets", default="test_targets_bop19.json", help="targets file in the dataset folder")
    p.add_argument("--bbox-type", choices=("amodal", "modal"), default="amodal",
                   help="GT boxes of the full (amodal) or the visible (modal) mask")
    p.add_argument("--gt", choices=("auto", "file", "compute"), default="auto",
                   help="scene_gt_coco.json: read it as the toolkit does, refused when its record of inputs says "
                        "it is out of date (file); build it from the masks (compute); or read it where gt-coco "
                        "wrote it and it is current, else build it (auto)")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("gt-coco", help="write scene_gt_coco.json per scene (BOP toolkit calc_gt_coco.py), "
                              "with a record of the inputs it was derived from")
    add_datasets_root(p)
    p.add_argument("--dataset", required=True, help="dataset name (folder under the root)")
    p.add_argument("--split", default="test")
    p.add_argument("--targets", default="test_targets_bop19.json", help="targets file: only its images are kept")
    p.add_argument("--all-gt", action="store_true", help="every image with GT, not only the targets' images")
    p.add_argument("--bbox-type", choices=("amodal", "modal"), default="amodal",
                   help="amodal: box of the full mask (scene_gt_coco.json); modal: of the visible mask "
                        "(scene_gt_coco_modal.json)")
    p.set_defaults(func=_gt_coco)

    p = subparsers.add_parser("evaluate-coco", help="BOP'22 COCO evaluation of detections or segmentations "
                              "(BOP toolkit eval_bop22_coco.py)")
    p.add_argument("results", help="METHOD_DATASET-SPLIT.json (BOP'22 COCO results list)")
    p.add_argument("--ann-type", choices=("bbox", "segm"), default="bbox")
    p.add_argument("--out", default=None, help="output folder (default: the results path up to its first '.')")
    _common(p)
    p.set_defaults(func=_evaluate_coco)

    p = subparsers.add_parser("compare-detections", help="one table of COCO AP per detector and per object")
    p.add_argument("files", nargs="+", help="detection files (BOP'22 COCO list or the HiPose dict format)")
    p.add_argument("--ann-type", choices=("bbox", "segm"), default="bbox")
    p.add_argument("--names", default=None, help="comma-separated detector names (default: file names)")
    p.add_argument("--json", default=None, help="also write the table as JSON here")
    _common(p)
    p.set_defaults(func=_compare)
