"""`hipose-bop compare-solvers`, `hipose-bop simulate-predictions` and `hipose-bop solver-study`: thin
faces over hipose_bop.solvers (argument parsing only)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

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


def _write_json(path: Path, data: object) -> None:
    from hipose_bop.data.io import atomic_write, dumps_strict

    with atomic_write(path) as handle:  # strict JSON: NaN medians of empty groups become null
        handle.write(dumps_strict(data, where=str(path), indent=1))


def _solver_study(args: argparse.Namespace) -> int:
    from hipose_bop.data import BopDataset
    from hipose_bop.solvers import error_stats, study
    from hipose_bop.solvers.compare import objects_from_dataset
    from hipose_bop.solvers.simulate import config_to_dict

    dataset = BopDataset(args.datasets_root, args.dataset)
    if args.max_instances is not None and args.max_instances < 1:
        raise ValueError(f"solver-study --max-instances: must be at least 1; got {args.max_instances}")
    predictions = study.load_study_predictions(args.predictions, dataset, args.split)
    if args.max_instances is not None:
        predictions = predictions[: args.max_instances]
    solver_objects, sim_objects = objects_from_dataset(dataset, sorted({p.obj_id for p in predictions}),
                                                       args.encode_missing, args.seed)
    network = study.run_solver_study(predictions, solver_objects, args.variants, n_boot=args.n_boot, seed=args.seed)
    out = Path(args.out)
    report: dict[str, Any] = {"predictions": str(args.predictions), "dataset": str(dataset.path),
                              "split": args.split, "network": study.study_to_dict(network),
                              "error_statistics": error_stats.measure_error_statistics(predictions,
                                                                                        sim_objects).to_dict()}
    extra = {}
    if args.fit_predictions is not None:
        fit_split = args.fit_split or args.split
        fit_set = study.load_study_predictions(args.fit_predictions, dataset, fit_split)
        _, fit_objects = objects_from_dataset(dataset, sorted({p.obj_id for p in fit_set}), args.encode_missing,
                                              args.seed)
        stats = error_stats.measure_error_statistics(fit_set, fit_objects)
        config = error_stats.fit_simulation_config(stats, name=args.fit_name)
        simulated = study.run_solver_study(error_stats.simulate_like(predictions, sim_objects, config, args.seed),
                                           solver_objects, args.variants, n_boot=args.n_boot, seed=args.seed)
        extra["fitted simulator"] = simulated
        if args.per_object:
            per_object = error_stats.fit_per_object(fit_set, fit_objects, name=args.fit_name)
            simulated_obj = study.run_solver_study(
                error_stats.simulate_like(predictions, sim_objects, per_object, args.seed), solver_objects,
                args.variants, n_boot=args.n_boot, seed=args.seed)
            extra["fitted per object"] = simulated_obj
            report["fit_per_object"] = {"configs": {str(k): config_to_dict(v) for k, v in per_object.items()},
                                        "simulated": study.study_to_dict(simulated_obj),
                                        "gaps": study.simulator_gaps(network, simulated_obj)}
        report["fit"] = {"predictions": str(args.fit_predictions), "split": fit_split,
                         "statistics": stats.to_dict(), "config": config_to_dict(config),
                         "simulated": study.study_to_dict(simulated), "gaps": study.simulator_gaps(network, simulated)}
        _write_json(out / f"{args.fit_name}_simulator.json", {"config": config_to_dict(config),
                                                               "fitted_on": str(args.fit_predictions)})
        if args.scale_to_precision is not None:
            scaled, achieved = error_stats.scale_to_precision(fit_set, fit_objects, config, args.scale_to_precision,
                                                              args.seed)
            scaled = type(scaled)(**{**config_to_dict(scaled), "name": args.fit_name + "_scaled"})
            report["scaled"] = {"target_precision": args.scale_to_precision, "achieved": achieved,
                                "config": config_to_dict(scaled)}
            _write_json(out / f"{args.fit_name}_scaled_simulator.json", {"config": config_to_dict(scaled)})
    _write_json(out / "solver_study.json", report)
    notes = []
    if "fit" in report:
        notes.append(f"fitted simulator: the measured error model of hipose_bop.solvers.simulate, each field set to "
                     f"the network's statistic on {args.fit_predictions} (fit_simulation_config), simulated on the "
                     "points and GT poses of the records above (simulate_like)")
    if "fitted per object" in extra:
        notes.append("fitted per object: the same, one fit per object (fit_per_object)")
    markdown = study.study_to_markdown(network, study.paper_numbers(args.baselines), args.column, extra, notes)
    from hipose_bop.data.io import atomic_write

    with atomic_write(out / "solver_study.md") as handle:
        handle.write(markdown)
    print(markdown)
    if "fit" in report:
        gaps = report["fit"]["gaps"]
        print(f"fitted simulator vs network: max |gap| {gaps['max_abs_gap_pts']:.2f} points "
              f"({'within' if gaps['within'] else 'NOT within'} {gaps['tolerance_pts']})")
    print(f"wrote {out / 'solver_study.json'}, {out / 'solver_study.md'}")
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
    st.add_argument("--variants", nargs="+", default=["table1", "hipose_reference", "hipose+icp", "bit_sweep"])
    st.add_argument("--n-boot", type=int, default=2000, help="bootstrap resamples (default 2000)")
    st.add_argument("--seed", type=int, default=0)
    st.add_argument("--max-instances", type=int, default=None)
    st.add_argument("--baselines", type=Path, default=Path("baselines"),
                    help="quoted paper tables (default baselines/)")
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
