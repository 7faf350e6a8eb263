"""`hipose-bop encode`, `import-codes`, `code-labels`, `plot-codes`: thin faces over ``hipose_bop.encoding``."""

from __future__ import annotations

import argparse

from hipose_bop.cli.options import add_datasets_root

# Each command imports what it runs inside its function: start-up stays fast (see hipose_bop.cli).


def _add_dataset_args(p: argparse.ArgumentParser) -> None:
    add_datasets_root(p)
    p.add_argument("--dataset", required=True, help="dataset name, e.g. lmo")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("encode", help="hierarchical surface encoding of the models -> models_codes/")
    _add_dataset_args(p)
    p.add_argument("--obj-ids", type=int, nargs="+", default=None, help="objects (default: all)")
    p.add_argument("--bits", type=int, default=16, help="code length d (default 16)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--model-kind", choices=("auto", "full", "eval"), default="auto",
                   help="models/ (full, the original's choice) or models_eval/; auto = full if present")
    p.add_argument("--upsample", choices=("auto", "midpoint", "uniform"), default="auto")
    p.add_argument("--force", action="store_true", help="overwrite existing (also stale) files")
    p.add_argument("--corres-txt", action="store_true",
                   help="also write models_GT_color/Class_CorresPointXXXXXX.txt (original format)")
    p.set_defaults(func=_encode)

    p = subparsers.add_parser("import-codes", help="convert the authors' models_GT_color/ files to models_codes/")
    _add_dataset_args(p)
    p.add_argument("--gt-color-dir", default=None, help="default: <dataset>/models_GT_color")
    p.add_argument("--obj-ids", type=int, nargs="+", default=None)
    p.add_argument("--bits", type=int, default=16)
    p.add_argument("--model-kind", choices=("auto", "full", "eval"), default="auto")
    p.set_defaults(func=_import)

    p = subparsers.add_parser("code-labels", help="cache per-instance code label PNGs (<split>_GT/)")
    _add_dataset_args(p)
    p.add_argument("--split", default="train_pbr")
    p.add_argument("--scene-ids", type=int, nargs="+", default=None)
    p.add_argument("--obj-ids", type=int, nargs="+", default=None, help="label only these objects")
    p.add_argument("--force", action="store_true")
    p.set_defaults(func=_code_labels)

    p = subparsers.add_parser("plot-codes", help="figure of an encoded object's codes at several levels")
    _add_dataset_args(p)
    p.add_argument("--obj-id", type=int, required=True)
    p.add_argument("--levels", type=int, nargs="+", default=[1, 4, 8, 16])
    p.add_argument("--out", required=True, help="PNG path")
    p.set_defaults(func=_plot)


def _encode(args: argparse.Namespace) -> int:
    from hipose_bop.data import BopDataset
    from hipose_bop.encoding import encode_dataset, load_encoding, write_corres_points_txt

    ds = BopDataset(args.datasets_root, args.dataset)
    paths = encode_dataset(ds, args.obj_ids, args.bits, args.seed, progress=True,
                           model_kind=args.model_kind, force=args.force, method=args.upsample)
    for obj_id, path in paths.items():
        enc = load_encoding(path)
        print(f"obj {obj_id}: {path} ({enc.vertices_mm.shape[0]} vertices, {len(enc.empty_codes)} empty codes)")
        if args.corres_txt:
            txt = ds.path / "models_GT_color" / f"Class_CorresPoint{obj_id:06d}.txt"
            write_corres_points_txt(txt, enc.code_points_mm)
            print(f"obj {obj_id}: {txt}")
    return 0


def _import(args: argparse.Namespace) -> int:
    from hipose_bop.data import BopDataset
    from hipose_bop.encoding import import_original_encodings

    ds = BopDataset(args.datasets_root, args.dataset)
    paths = import_original_encodings(ds, args.gt_color_dir, args.obj_ids, args.bits, args.model_kind)
    for obj_id, path in paths.items():
        print(f"obj {obj_id}: {path}")
    return 0


def _code_labels(args: argparse.Namespace) -> int:
    from hipose_bop.data import BopDataset
    from hipose_bop.encoding.labels import cache_code_labels

    ds = BopDataset(args.datasets_root, args.dataset)
    n = cache_code_labels(ds, args.split, scene_ids=args.scene_ids, force=args.force, progress=True,
                          obj_ids=args.obj_ids)
    print(f"wrote {n} code label images under {ds.path / (args.split + '_GT')}")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from hipose_bop.data import BopDataset
    from hipose_bop.encoding import load_dataset_encoding
    from hipose_bop.encoding.figure import plot_code_levels

    ds = BopDataset(args.datasets_root, args.dataset)
    path = plot_code_levels(load_dataset_encoding(ds, args.obj_id), args.levels, args.out)
    print(f"wrote {path}")
    return 0
