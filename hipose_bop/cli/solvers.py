"""`hipose-bop compare-solvers` and `hipose-bop simulate-predictions`: thin faces over
hipose_bop.solvers (argument parsing only)."""

from __future__ import annotations

import argparse
from pathlib import Path


def _add_dataset_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--datasets-root", required=True, help="BOP datasets root that holds <dataset>/")
    parser.add_argument("--dataset", required=True, help="dataset name, e.g. lmo or demo")
    parser.add_argument("--split", default="test", help="split with GT (default: test)")
    parser.add_argument("--preset", default="paper_lmo", help="simulation preset: clean, mild, paper_lmo, heavy")
    parser.add_argument("--seed", type=int, default=0, help="seed of every random choice (default 0)")
    parser.add_argument("--max-instances", type=int, default=None, help="stop after this many instances")
    parser.add_argument("--all-gt", action="store_true", help="use every GT instance, not only the BOP'19 targets")
    parser.add_argument(
        "--encode-missing", action="store_true", help="compute missing encodings on the fly (not saved)"
    )


def _dataset_objects(args: argparse.Namespace):
    from hipose_bop.data import BopDataset
    from hipose_bop.solvers.compare import objects_from_dataset

    dataset = BopDataset(args.datasets_root, args.dataset)
    obj_ids = list(dataset.models_info("eval"))
    solver_objects, sim_objects = objects_from_dataset(dataset, obj_ids, args.encode_missing, args.seed)
    return dataset, solver_objects, sim_objects


def _simulated(args: argparse.Namespace, dataset, sim_objects):
    from hipose_bop.solvers.compare import simulate_dataset_predictions
    from hipose_bop.solvers.simulate import get_preset

    predictions = simulate_dataset_predictions(
        dataset, args.split, sim_objects, get_preset(args.preset), args.seed,
        use_targets=not args.all_gt, max_instances=args.max_instances,
    )
    if not predictions:
        raise ValueError(f"no GT instance with a model and an encoding in {dataset.path} split {args.split}")
    return predictions


def _compare_solvers(args: argparse.Namespace) -> int:
    from hipose_bop.solvers.compare import compare_solvers, write_comparison
    from hipose_bop.solvers.prediction import load_predictions

    predictions = load_predictions(args.predictions) if args.predictions else None  # fail fast on a bad file
    dataset, solver_objects, sim_objects = _dataset_objects(args)
    if predictions is not None:
        if args.max_instances is not None:
            predictions = predictions[: args.max_instances]
    else:
        predictions = _simulated(args, dataset, sim_objects)
    comparison = compare_solvers(predictions, args.variants, solver_objects, seed=args.seed)
    paths = write_comparison(comparison, args.out_dir, args.stem)
    print(comparison.to_markdown())
    print("wrote " + ", ".join(paths))
    return 0


def _simulate_predictions(args: argparse.Namespace) -> int:
    from hipose_bop.solvers.prediction import save_predictions

    dataset, _, sim_objects = _dataset_objects(args)
    predictions = _simulated(args, dataset, sim_objects)
    path = save_predictions(args.out, predictions)
    print(f"wrote {len(predictions)} simulated predictions to {path}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    compare = subparsers.add_parser(
        "compare-solvers",
        help="run solver variants side by side on saved or simulated predictions",
        description="ADD(-S) recall, rotation/translation error and time per solver variant, plus the "
        "hierarchical solver's per-iteration precision; writes CSV + Markdown.",
    )
    _add_dataset_args(compare)
    compare.add_argument("--predictions", default=None, help="saved prediction file (.npz); default: simulate")
    compare.add_argument(
        "--variants", nargs="+", default=["default"],
        help="variant names or presets (table1, bit_sweep, ransac_grid, icp, default)",
    )
    compare.add_argument("--out-dir", default="reports/solvers", help="output folder (default reports/solvers)")
    compare.add_argument("--stem", default="compare_solvers", help="output file stem")
    compare.set_defaults(func=_compare_solvers)

    simulate = subparsers.add_parser(
        "simulate-predictions",
        help="write simulated network outputs for every GT instance of a split",
        description="Simulated predictions (seeded error model of hipose_bop.solvers.simulate) as one .npz.",
    )
    _add_dataset_args(simulate)
    simulate.add_argument("--out", type=Path, required=True, help="output .npz")
    simulate.set_defaults(func=_simulate_predictions)
