"""`hipose-bop compare-solvers`, `hipose-bop simulate-predictions` and `hipose-bop solver-study`: thin
faces over hipose_bop.solvers (argument parsing only)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hipose_bop.cli.options import add_datasets_root

# Each command imports what it runs inside its function: start-up stays fast (see hipose_bop.cli).


def _add_dataset_args(parser: argparse.ArgumentParser) -> None:
    add_datasets_root(parser)
    parser.add_argument("--dataset", required=True, help="dataset name, e.g. lmo or demo")
    parser.add_argument("--split", default="test", help="split with GT (default: test)")
    parser.add_argument("--preset", default="paper_lmo",
                        help="simulation preset: clean, mild, paper_lmo, heavy, a fitted one "
                        "(hipose_bop/assets/sim_<name>.json) or a .json file")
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
    from hipose_bop.solvers.simulate import SimulationConfig

    predictions = simulate_dataset_predictions(
        dataset, args.split, sim_objects, SimulationConfig.preset(args.preset), args.seed,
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


def _solver_study(args: argparse.Namespace) -> int:
    from hipose_bop.solvers.study_report import SolverStudyRequest, write_solver_study

    baselines = args.baselines
    if baselines is None:
        from hipose_bop.tables.baselines import default_baselines_dir

        baselines = default_baselines_dir()
    written = write_solver_study(SolverStudyRequest(
        predictions=args.predictions, datasets_root=args.datasets_root, dataset=args.dataset, out=args.out,
        baselines=baselines, split=args.split, variants=args.variants, n_boot=args.n_boot, seed=args.seed,
        max_instances=args.max_instances, column=args.column, fit_predictions=args.fit_predictions,
        fit_split=args.fit_split, fit_name=args.fit_name, per_object=args.per_object,
        scale_to_precision=args.scale_to_precision, encode_missing=args.encode_missing))
    print(written.markdown)
    for line in written.summary_lines():
        print(line)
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

    st = subparsers.add_parser(
        "solver-study",
        help="the paper's solver studies (Tab. 1, Tab. 2, Fig. 4) on saved network predictions, with "
        "bootstrap intervals; optionally fit the simulator to another split and compare",
        description="Runs every solver variant on `hipose-bop predict` outputs (GT attached from the dataset), "
        "adds bootstrap 95 %% intervals over instances and paired differences (tie when the interval holds 0); "
        "writes solver_study.json and solver_study.md.",
    )
    st.add_argument("--predictions", type=Path, required=True, help="output folder of `hipose-bop predict` (or .npz)")
    add_datasets_root(st)
    st.add_argument("--dataset", required=True)
    st.add_argument("--split", default="test", help="split of --predictions (default test)")
    st.add_argument("--out", type=Path, required=True, help="output folder")
    # The default set is hipose_bop.solvers.study.STUDY_VARIANTS (not imported here: --help stays fast;
    # tests/solvers/test_study.py checks that this help text names it).
    st.add_argument("--variants", nargs="+", default=None,
                    help="variant names or presets (default: table1 hipose_reference hipose+icp bit_sweep)")
    st.add_argument("--n-boot", type=int, default=2000, help="bootstrap resamples (default 2000)")
    st.add_argument("--seed", type=int, default=0)
    st.add_argument("--max-instances", type=int, default=None)
    st.add_argument("--baselines", type=Path, default=None,
                    help="quoted paper tables (default: the repository's baselines/, found from the package)")
    st.add_argument("--column", default="demo network", help="name of the measured column")
    st.add_argument("--fit-predictions", type=Path, default=None,
                    help="predictions to fit the simulator on (e.g. the validation images); validated on --predictions")
    st.add_argument("--fit-split", default=None, help="split of --fit-predictions (default: --split)")
    st.add_argument("--fit-name", default="demo_network", help="name of the fitted simulator config")
    st.add_argument("--per-object", action="store_true", help="also fit and compare one simulator per object")
    st.add_argument("--scale-to-precision", type=float, default=None,
                    help="also write the fitted model scaled to this first-iteration precision (paper: 0.661)")
    st.add_argument("--encode-missing", action="store_true", help="compute missing encodings on the fly")
    st.set_defaults(func=_solver_study)
