"""`hipose-bop code-labels` and `plot-codes` end to end on a copy of the LM-O fixture (8 bits)."""

from __future__ import annotations

import numpy as np

from hipose_bop.cli import build_parser
from hipose_bop.cli import main as cli_main
from hipose_bop.encoding import load_code_label_png


def test_subcommands_registered() -> None:
    text = build_parser().format_help()
    for name in ("encode", "code-labels", "plot-codes"):
        assert name in text


def test_code_labels_and_plot_cli(lmo_copy, tmp_path, capsys) -> None:
    root = str(lmo_copy.root)
    base = ["--datasets-root", root, "--dataset", "lmo"]
    labels = ["code-labels", *base, "--split", "test", "--obj-ids", "5"]
    assert cli_main(labels) == 2  # no encoding yet: a clear error, not a crash
    assert "encoding file not found" in capsys.readouterr().err
    assert cli_main(["encode", *base, "--obj-ids", "5", "--bits", "8"]) == 0
    assert cli_main(labels) == 0
    label = load_code_label_png(lmo_copy.path / "test_GT" / "000002" / "000003_000001.png")
    assert label.shape == (480, 640) and 4000 < (label >= 0).sum() < 4700 and label.max() < 256
    assert np.unique(label[label >= 0]).size > 100
    out = tmp_path / "codes.png"
    assert cli_main(["plot-codes", *base, "--obj-id", "5", "--levels", "1", "8", "--out", str(out)]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"


def test_import_codes_cli(lmo_copy) -> None:
    from hipose_bop.encoding import (
        load_dataset_encoding,
        mesh_to_encoding,
        write_corres_points_txt,
        write_gt_color_ply,
    )

    mesh = lmo_copy.load_model(5)
    enc = mesh_to_encoding(mesh.vertices_mm, mesh.faces, n_bits=8, seed=0, obj_id=5)
    folder = lmo_copy.path / "models_GT_color"
    write_gt_color_ply(folder / "obj_000005.ply", enc, binary=True)
    write_corres_points_txt(folder / "Class_CorresPoint000005.txt", enc.code_points_mm)
    args = ["import-codes", "--datasets-root", str(lmo_copy.root), "--dataset", "lmo", "--obj-ids", "5", "--bits", "8"]
    assert cli_main(args) == 0
    imported = load_dataset_encoding(lmo_copy, 5)  # tied to the current model: not stale
    assert imported.seed == -1 and imported.source_kind == "eval"
    assert np.array_equal(imported.face_codes, enc.face_codes)
