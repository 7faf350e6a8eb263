"""CLI: ``results-from-gt``, the BOP toolkit's ``create_pose_results_file_from_gt.py`` and
``create_coco_results_file_from_gt.py`` in one command.

``--format bop19-csv`` writes ``METHOD_DATASET-SPLIT_pose.csv`` (every GT pose of the target images,
score 1, time -1; targets ``test_targets_bop24.json`` by default, as the toolkit's pose script);
``--format coco-json`` writes ``METHOD_DATASET-SPLIT_coco.json`` (one box + visible-mask RLE per GT
instance; targets ``test_targets_bop19.json`` by default, as the toolkit's COCO script). Scored by
``evaluate`` / ``evaluate-coco``, the file must give AR 1, mAP 1 and AP 1; see
:mod:`hipose_bop.eval.results_from_gt` for exactly what the toolkit's scripts include.
"""

from __future__ import annotations

import argparse

from hipose_bop.cli.options import add_datasets_root

# Each command imports what it runs inside its function: start-up stays fast (see hipose_bop.cli).

_DEFAULT_TARGETS = {"bop19-csv": "test_targets_bop24.json", "coco-json": "test_targets_bop19.json"}


def _results_from_gt(args: argparse.Namespace) -> int:
    from hipose_bop.eval.results_from_gt import CocoFromGt, PoseFromGt, write_results_from_gt

    targets = args.targets or _DEFAULT_TARGETS[args.format]
    options: PoseFromGt | CocoFromGt
    if args.format == "bop19-csv":
        options = PoseFromGt(targets_filename=targets, min_visib_gt=args.min_visib_gt, stdt_mm=args.stdt,
                             stdo_rad=args.stdo, seed=args.seed, n_first=args.n_first)
    else:
        options = CocoFromGt(targets_filename=targets, bbox_type=args.bbox_type, ann_type=args.ann_type,
                             gt_source=args.gt, compress=args.compress)
    path = write_results_from_gt(args.datasets_root, args.dataset, args.out, options, split=args.split,
                                 method=args.method, progress=not args.quiet)
    print(f"wrote {path}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "results-from-gt",
        help="write a results file made from the GT (BOP toolkit create_pose/coco_results_file_from_gt.py): "
             "it must score AR 1 / AP 1",
        description="Write a BOP19 pose CSV or a BOP'22 COCO results JSON from the ground truth, as the BOP "
                    "toolkit's create_pose_results_file_from_gt.py / create_coco_results_file_from_gt.py do.")
    add_datasets_root(p)
    p.add_argument("--dataset", required=True, help="dataset name (folder under the root)")
    p.add_argument("--split", default=None, help="split folder (default: the dataset's test split)")
    p.add_argument("--format", choices=("bop19-csv", "coco-json"), default="bop19-csv",
                   help="bop19-csv: METHOD_DATASET-SPLIT_pose.csv (pose script); coco-json: "
                        "METHOD_DATASET-SPLIT_coco.json (COCO script); default: bop19-csv")
    p.add_argument("--out", required=True, help="output folder (the toolkit's results_path)")
    p.add_argument("--method", default="gt-results", help="METHOD of the file name (default: gt-results, "
                   "the toolkit's results_name)")
    p.add_argument("--targets", default=None, help="targets file in the dataset folder (default: "
                   "test_targets_bop24.json for bop19-csv, test_targets_bop19.json for coco-json)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    pose = p.add_argument_group("bop19-csv")
    pose.add_argument("--min-visib-gt", type=float, default=0.0,
                      help="keep GT with visib_fract >= this (default 0.0: every GT instance)")
    pose.add_argument("--stdt", type=float, default=0.0, help="Gaussian noise on t, mm (default 0: none)")
    pose.add_argument("--stdo", type=float, default=0.0,
                      help="Gaussian noise on the rotation vector of a local perturbation, rad (default 0: none)")
    pose.add_argument("--seed", type=int, default=0, help="seed of the noise (default 0)")
    pose.add_argument("--n-first", type=int, default=None, help="keep only the first N rows")
    coco = p.add_argument_group("coco-json")
    coco.add_argument("--bbox-type", choices=("amodal", "modal"), default="amodal",
                      help="box of the full (amodal) or of the visible (modal) mask")
    coco.add_argument("--ann-type", choices=("segm", "bbox"), default="segm",
                      help="segm: records carry the visible-mask RLE; bbox: boxes only")
    coco.add_argument("--gt", choices=("auto", "file", "compute"), default="auto",
                      help="annotations of scene_gt_coco[_modal].json (file, as the toolkit), built from the masks "
                           "(compute), or the file where present (auto)")
    coco.add_argument("--compress", action="store_true", help="write .json.gz")
    p.set_defaults(func=_results_from_gt)
