"""CLI: ``evaluate`` (BOP19 / BOP24), ``targets``, ``check-submission``, ``merge-results`` (thin faces)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hipose_bop.cli import print_json
from hipose_bop.cli.options import add_datasets_root

# Each command imports what it runs inside its function: start-up stays fast (see hipose_bop.cli).


def _evaluate(args: argparse.Namespace) -> int:
    from hipose_bop.data.io import ensure_writable_dir
    from hipose_bop.eval import evaluate_bop19, write_scores

    results = Path(args.results)
    out = Path(args.out) if args.out else results.with_suffix("")
    cache = Path(args.cache_dir) if args.cache_dir else out / "cache"
    if not results.is_file():  # before creating OUT next to it
        raise FileNotFoundError(f"{results}: results CSV not found" if not results.is_dir()
                                else f"{results}: is a folder; expected a BOP19 results CSV file")
    ensure_writable_dir(out)  # fail now, not after computing every error
    if args.task == "bop24":
        return _evaluate_bop24(args, results, out, cache)
    scores = evaluate_bop19(results, args.datasets_root, dataset=args.dataset, split=args.split,
                            n_workers=args.workers, cache_dir=cache, progress=not args.quiet, device=args.device,
                            allow_non_rotation=args.allow_non_rotation)
    path = write_scores(scores, out)
    print_json(scores.bop_json(), indent=1)
    for obj_id, row in scores.per_object.items():
        if row["targets"]:
            print(f"obj {obj_id:3d}: AR {row['ar']:.4f} (VSD {row['ar_vsd']:.4f}, MSSD {row['ar_mssd']:.4f}, "
                  f"MSPD {row['ar_mspd']:.4f}), {row['targets']} targets")
    if args.literature:
        from hipose_bop.eval.literature import write_literature_report

        min_score = None if args.literature_min_score < 0 else args.literature_min_score  # <0: keep all
        report = write_literature_report(results, args.datasets_root, out, dataset=args.dataset,
                                         preset=args.literature, progress=not args.quiet, image_set=args.image_set,
                                         min_score=min_score, instances=args.literature_instances)
        for line in report.summary_lines():
            print(line)
    print(f"wrote {path}")
    return 0


def _evaluate_bop24(args: argparse.Namespace, results: Path, out: Path, cache: Path) -> int:
    from hipose_bop.eval.bop24 import evaluate_bop24, write_scores_bop24

    if args.literature:
        raise ValueError("evaluate --literature: only with --task bop19")
    scores = evaluate_bop24(results, args.datasets_root, dataset=args.dataset, split=args.split,
                            n_workers=args.workers, cache_dir=cache, progress=not args.quiet, device=args.device,
                            allow_non_rotation=args.allow_non_rotation)
    path = write_scores_bop24(scores, out)
    print_json(scores.bop_json(), indent=1)
    for obj_id, row in scores.per_object().items():
        print(f"obj {obj_id:3d}: AP MSSD {row['mssd']:.4f}, MSSD-mm {row['mssd_mm']:.4f}, MSPD {row['mspd']:.4f}, "
              f"{row['targets']} targets")
    print(f"wrote {path}")
    return 0


def _targets(args: argparse.Namespace) -> int:
    from hipose_bop.eval.targets import write_targets

    path = write_targets(args.datasets_root, args.dataset, task=args.task, split=args.split,
                         min_visib_fract=args.min_visib_fract, out=args.out)
    print(f"wrote {path}")
    return 0


def _check(args: argparse.Namespace) -> int:
    from hipose_bop.results import validate_bop19_csv

    status = 0
    for name in args.files:
        problems = validate_bop19_csv(name, check_name=not args.no_name_check,
                                      allow_non_rotation=args.allow_non_rotation)
        errors = [p for p in problems if p.severity == "error"]
        for problem in problems:
            print(problem if problem.severity == "error" else f"warning: {problem}")
        if errors:
            status = 1
        else:
            print(f"{name}: OK")
    return status


def _merge(args: argparse.Namespace) -> int:
    from hipose_bop.results import merge_bop19_csvs

    path = merge_bop19_csvs(args.inputs, args.output, time_policy=args.time_policy)
    print(f"wrote {path}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("evaluate", help="BOP19 (AR_VSD, AR_MSSD, AR_MSPD, AR) or BOP24 (mAP) evaluation")
    p.add_argument("results", help="METHOD_DATASET-SPLIT.csv")
    p.add_argument("--task", choices=("bop19", "bop24"), default="bop19",
                   help="bop19: 6D localization (scores_bop19.json); bop24: 6D detection (scores_bop24.json)")
    add_datasets_root(p)
    p.add_argument("--dataset", default=None, help="dataset name (default: from the file name)")
    p.add_argument("--split", default=None,
                   help="split folder (default: from the file name / dataset; a BOP file name's split, or one of "
                        "its split types, only)")
    p.add_argument("--out", default=None, help="output folder (default: the CSV path without .csv)")
    p.add_argument("--workers", type=int, default=None,
                   help="processes (default: automatic, none spawned for small submissions, else up to all cores)")
    p.add_argument("--cache-dir", default=None, help="error cache (default: OUT/cache)")
    p.add_argument("--literature", choices=("paper", "bop"), default=None,
                   help="also report ADD(-S) recall and AUC with this symmetric-object preset")
    p.add_argument("--image-set", default="bop19",
                   help="images of the --literature metrics: bop19 (the targets file), test_all (every test image), "
                        "keyframe (<dataset>/keyframe.txt) or a keyframe file path")
    p.add_argument("--literature-min-score", type=float, default=0.5,
                   help="--literature: drop estimates below this score, as the original test.py (<0: keep all)")
    p.add_argument("--literature-instances", choices=("inst_count", "all"), default="inst_count",
                   help="--literature: per target the inst_count best estimates, or every estimate")
    p.add_argument("--device", default=None, help="torch device for MSSD/MSPD ('cuda', 'auto'); default numpy")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--allow-non-rotation", action="store_true",
                   help="score R that are not rotations (max |R^T R - I| > 0.02 or det <= 0) with a warning")
    p.set_defaults(func=_evaluate)

    p = subparsers.add_parser("targets", help="write test_targets_bop19.json / test_targets_bop24.json of a split")
    p.add_argument("--task", choices=("bop19", "bop24"), default="bop19")
    add_datasets_root(p)
    p.add_argument("--dataset", required=True, help="dataset name (folder under the root)")
    p.add_argument("--split", default=None, help="split folder (default: the dataset's test split)")
    p.add_argument("--min-visib-fract", type=float, default=0.1,
                   help="GT visible fraction of a target, in [0, 1] (default 0.1)")
    p.add_argument("--out", default=None, help="output file (default: DATASET/test_targets_TASK.json)")
    p.set_defaults(func=_targets)

    p = subparsers.add_parser("check-submission", help="validate BOP19 result CSVs; prints OK or every problem")
    p.add_argument("files", nargs="+")
    p.add_argument("--no-name-check", action="store_true", help="skip the METHOD_DATASET-SPLIT.csv name check")
    p.add_argument("--allow-non-rotation", action="store_true",
                   help="report R that are not rotations as warnings instead of errors")
    p.set_defaults(func=_check)

    p = subparsers.add_parser("merge-results", help="merge per-object BOP19 CSVs into one submission (the inputs must "
                              "be disjoint: a file given twice, a copy of one, or an estimate in two is refused)")
    p.add_argument("inputs", nargs="+")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--time-policy", choices=("sum", "max", "keep"), default="sum",
                   help="per-image time of the merged file (default: sum over the input files)")
    p.set_defaults(func=_merge)
