"""CLI: ``evaluate`` (BOP19), ``check-submission`` and ``merge-results`` (thin faces over the library)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _evaluate(args: argparse.Namespace) -> int:
    from hipose_bop.eval import evaluate_bop19, write_scores

    results = Path(args.results)
    out = Path(args.out) if args.out else results.with_suffix("")
    cache = Path(args.cache_dir) if args.cache_dir else out / "cache"
    scores = evaluate_bop19(results, args.dataset_root, dataset=args.dataset, split=args.split,
                            n_workers=args.workers, cache_dir=cache, progress=not args.quiet, device=args.device)
    path = write_scores(scores, out)
    print(json.dumps(scores.bop_json(), indent=1))
    for obj_id, row in scores.per_object.items():
        if row["targets"]:
            print(f"obj {obj_id:3d}: AR {row['ar']:.4f} (VSD {row['ar_vsd']:.4f}, MSSD {row['ar_mssd']:.4f}, "
                  f"MSPD {row['ar_mspd']:.4f}), {row['targets']} targets")
    if args.literature:
        from hipose_bop.eval.literature import evaluate_literature

        lit = evaluate_literature(results, args.dataset_root, dataset=args.dataset, preset=args.literature,
                                  progress=not args.quiet)
        lit.errors.to_csv(out / "literature_errors.csv", index=False)
        for title, table in (("ADD(-S)<0.1d recall", lit.add_s_recall), ("AUC ADD-S", lit.auc_adds),
                             ("AUC ADD(-S)", lit.auc_add_s)):
            cells = ", ".join(f"{o}: {v:.4f}" for o, v in table.per_object.items())
            print(f"{title} [{args.literature}]: mean {table.mean:.4f}, all {table.pooled:.4f} ({cells})")
    print(f"wrote {path}")
    return 0


def _check(args: argparse.Namespace) -> int:
    from hipose_bop.results import validate_bop19_csv

    status = 0
    for name in args.files:
        problems = validate_bop19_csv(name, check_name=not args.no_name_check)
        if problems:
            status = 1
            for problem in problems:
                print(problem)
        else:
            print(f"{name}: OK")
    return status


def _merge(args: argparse.Namespace) -> int:
    from hipose_bop.results import merge_bop19_csvs

    path = merge_bop19_csvs(args.inputs, args.output, time_policy=args.time_policy)
    print(f"wrote {path}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("evaluate", help="BOP19 evaluation of a results CSV (AR_VSD, AR_MSSD, AR_MSPD, AR)")
    p.add_argument("results", help="METHOD_DATASET-SPLIT.csv")
    p.add_argument("--dataset-root", required=True, help="BOP datasets root (holds DATASET/)")
    p.add_argument("--dataset", default=None, help="dataset name (default: from the file name)")
    p.add_argument("--split", default=None, help="split folder (default: from the file name / dataset)")
    p.add_argument("--out", default=None, help="output folder (default: the CSV path without .csv)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--cache-dir", default=None, help="error cache (default: OUT/cache)")
    p.add_argument("--literature", choices=("paper", "bop"), default=None,
                   help="also report ADD(-S) recall and AUC with this symmetric-object preset")
    p.add_argument("--device", default=None, help="torch device for MSSD/MSPD ('cuda', 'auto'); default numpy")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_evaluate)

    p = subparsers.add_parser("check-submission", help="validate BOP19 result CSVs; prints OK or every problem")
    p.add_argument("files", nargs="+")
    p.add_argument("--no-name-check", action="store_true", help="skip the METHOD_DATASET-SPLIT.csv name check")
    p.set_defaults(func=_check)

    p = subparsers.add_parser("merge-results", help="merge per-object BOP19 CSVs into one submission")
    p.add_argument("inputs", nargs="+")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--time-policy", choices=("sum", "max", "keep"), default="sum",
                   help="per-image time of the merged file (default: sum over the input files)")
    p.set_defaults(func=_merge)
