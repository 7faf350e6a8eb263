"""Face labels, correspondence points, the npz file (round trip, stale, corrupt), the original text
format, encode_dataset and the `encode` CLI."""

from __future__ import annotations

import numpy as np
import pytest

from hipose_bop.cli import main as cli_main
from hipose_bop.encoding import (
    EncodingFileError,
    StaleEncodingError,
    encode_dataset,
    encoding_path,
    face_codes_to_code_points,
    file_sha256,
    load_dataset_encoding,
    load_encoding,
    mesh_to_encoding,
    read_corres_points_txt,
    save_encoding,
    vertex_codes_to_face_codes,
    write_corres_points_txt,
)


def test_face_rule_known_answer() -> None:
    codes = np.array([5, 5, 7, 7, 9])
    faces = np.array([[0, 1, 2], [2, 0, 3], [0, 2, 4], [2, 3, 3], [4, 0, 2], [0, 2, 1]])
    # v0==v1 -> v0; v1==v2 -> v1; all differ -> v0; v0==v1 -> v0; all differ -> v0; v0==v2 -> v0
    expected = [5, 7, 5, 7, 9, 5]
    assert vertex_codes_to_face_codes(codes, faces).tolist() == expected
    assert vertex_codes_to_face_codes(codes.astype(np.int32), faces.astype(np.int32)).dtype == np.int64


def test_code_points_face_mean_with_multiplicity() -> None:
    v = np.array([[0.0, 0, 0], [3, 0, 0], [0, 3, 0], [0, 0, 3]])
    faces = np.array([[0, 1, 2], [0, 2, 3], [1, 2, 3]])
    points = face_codes_to_code_points(np.array([1, 1, 3]), faces, v, n_bits=2)
    assert points.shape == (4, 3)
    assert np.allclose(points[1], (v[[0, 1, 2, 0, 2, 3]]).mean(0))  # vertices 0 and 2 count twice
    assert np.allclose(points[3], [1, 1, 1])
    assert np.isnan(points[0]).all() and np.isnan(points[2]).all()  # codes without faces


def test_can_encoding_properties(can_encoding) -> None:
    enc = can_encoding
    assert enc.vertices_mm.shape[0] >= 1 << 16 and enc.code_points_mm.shape == (1 << 16, 3)
    assert np.bincount(enc.vertex_codes, minlength=1 << 16).min() >= 1  # every leaf has a vertex
    empty = enc.empty_codes
    assert 0 < empty.size < 0.2 * (1 << 16)  # a few leaves get no face (as in the original)
    finite = np.delete(enc.code_points_mm, empty, axis=0)
    assert np.all(finite >= enc.vertices_mm.min(0) - 1e-9) and np.all(finite <= enc.vertices_mm.max(0) + 1e-9)
    # A leaf's correspondence point lies close to its vertices (mm): sub-surfaces are tiny.
    nonempty = np.isfinite(enc.code_points_mm[enc.vertex_codes, 0])
    gap = np.linalg.norm(enc.vertices_mm[nonempty] - enc.code_points_mm[enc.vertex_codes[nonempty]], axis=1)
    assert np.median(gap) < 2.0


def test_npz_round_trip_and_refusals(can_encoding, tmp_path) -> None:
    path = save_encoding(tmp_path / "models_codes" / "obj_000005.npz", can_encoding)
    back = load_encoding(path, expected_sha256=can_encoding.source_sha256)
    for name in ("vertices_mm", "faces", "vertex_codes", "face_codes"):
        assert np.array_equal(getattr(back, name), getattr(can_encoding, name))
    assert np.array_equal(back.code_points_mm, can_encoding.code_points_mm, equal_nan=True)
    assert (back.n_bits, back.seed, back.obj_id, back.format_version) == (16, 0, 5, 1)
    assert not list(path.parent.glob(".*.tmp"))  # atomic write leaves no temp file

    with pytest.raises(StaleEncodingError, match="obj_000005.npz"):
        load_encoding(path, expected_sha256="0" * 64)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(EncodingFileError, match="truncated.npz"):
        load_encoding(truncated)
    with np.load(path) as data:
        fields = dict(data)
    fields["code_points_mm"] = fields["code_points_mm"] + 0.5
    np.savez(tmp_path / "tampered.npz", **fields)
    with pytest.raises(EncodingFileError, match="code_points_mm disagree"):
        load_encoding(tmp_path / "tampered.npz")
    fields["format_version"] = np.int64(99)
    np.savez(tmp_path / "future.npz", **fields)
    with pytest.raises(EncodingFileError, match="format_version 99"):
        load_encoding(tmp_path / "future.npz")
    with pytest.raises(EncodingFileError, match="not found"):
        load_encoding(tmp_path / "missing.npz")


def test_read_original_text_format(tmp_path) -> None:
    # As the C++ writes it: header, then 'code x y z' (default 6 digits, nan/-nan), here shuffled.
    text = "8 2 3\n0 1 2 3\n2 -1.5 0.25 1e-05\n1 nan -nan nan\n3 4 5 6\n4 7 8 9\n6 1 1 1\n5 2 2 2\n7 0 0 0\n"
    (tmp_path / "Class_CorresPoint000001.txt").write_text(text)
    pts = read_corres_points_txt(tmp_path / "Class_CorresPoint000001.txt")
    assert pts.shape == (8, 3) and pts.dtype == np.float64
    assert np.allclose(pts[2], [-1.5, 0.25, 1e-5]) and np.isnan(pts[1]).all() and np.allclose(pts[5], 2)


def test_text_round_trip(can_encoding, tmp_path) -> None:
    path = write_corres_points_txt(tmp_path / "Class_CorresPoint000005.txt", can_encoding.code_points_mm)
    assert path.read_text().splitlines()[0] == "65536 2 16"
    back = read_corres_points_txt(path)
    assert np.array_equal(np.isnan(back), np.isnan(can_encoding.code_points_mm))
    assert np.nanmax(np.abs(back - can_encoding.code_points_mm)) < 1e-3  # 6 significant digits


@pytest.mark.parametrize(
    "text, match",
    [("65536 2\n", "header"), ("8 2 4\n", "2\\*\\*d"), ("2 2 1\n0 1 2 3\n", "expected 2 rows"),
     ("2 2 1\n0 1 2 3\n0 1 2 3\n", "exactly once"), ("2 2 1\n0 a b c\n1 1 1 1\n", "numbers")],
)
def test_text_bad_input(tmp_path, text: str, match: str) -> None:
    (tmp_path / "bad.txt").write_text(text)
    with pytest.raises(EncodingFileError, match=match):
        read_corres_points_txt(tmp_path / "bad.txt")


def test_writer_bad_input(tmp_path) -> None:
    with pytest.raises(ValueError, match="2\\*\\*d"):
        write_corres_points_txt(tmp_path / "x.txt", np.zeros((6, 3)))


def test_encode_dataset_skip_stale_force(lmo_copy) -> None:
    paths = encode_dataset(lmo_copy, obj_ids=[5], n_bits=8, seed=0, progress=False)
    path = paths[5]
    assert path == encoding_path(lmo_copy.path, 5) and path.is_file()
    enc = load_dataset_encoding(lmo_copy, 5)
    assert enc.source_kind == "eval" and enc.source_sha256 == file_sha256(lmo_copy.model_path(5, "eval"))
    mtime = path.stat().st_mtime_ns
    encode_dataset(lmo_copy, obj_ids=[5], n_bits=8, seed=0, progress=False)  # up to date: kept
    assert path.stat().st_mtime_ns == mtime
    with pytest.raises(EncodingFileError, match="n_bits=8"):
        encode_dataset(lmo_copy, obj_ids=[5], n_bits=9, seed=0, progress=False)
    # Change the source model (rewrite with one vertex moved): the file is now stale.
    model = lmo_copy.model_path(5, "eval")
    import trimesh

    mesh = trimesh.load(model, process=False)
    mesh.vertices[0] += 0.1
    mesh.export(model)
    with pytest.raises(StaleEncodingError, match="obj_000005.npz"):
        load_dataset_encoding(lmo_copy, 5)
    with pytest.raises(StaleEncodingError):
        encode_dataset(lmo_copy, obj_ids=[5], n_bits=8, progress=False)
    encode_dataset(lmo_copy, obj_ids=[5], n_bits=8, progress=False, force=True)
    assert load_dataset_encoding(lmo_copy, 5).vertices_mm[0, 0] == pytest.approx(mesh.vertices[0, 0])


def test_deterministic_encoding(lmo_dataset) -> None:
    mesh = lmo_dataset.load_model(5, "eval")
    a = mesh_to_encoding(mesh.vertices_mm, mesh.faces, n_bits=8, seed=3)
    b = mesh_to_encoding(mesh.vertices_mm, mesh.faces, n_bits=8, seed=3)
    assert np.array_equal(a.vertex_codes, b.vertex_codes)
    assert np.array_equal(a.code_points_mm, b.code_points_mm, equal_nan=True)


def test_cli_encode(lmo_copy, capsys) -> None:
    args = ["encode", "--datasets-root", str(lmo_copy.root), "--dataset", "lmo", "--obj-ids", "5", "--bits", "8",
            "--corres-txt"]
    assert cli_main(args) == 0
    assert encoding_path(lmo_copy.path, 5).is_file()
    txt = lmo_copy.path / "models_GT_color" / "Class_CorresPoint000005.txt"
    assert read_corres_points_txt(txt).shape == (256, 3)
    assert cli_main(args[:-3] + ["--bits", "9"]) == 2  # refuses to overwrite a different encoding
    assert "n_bits=8" in capsys.readouterr().err
