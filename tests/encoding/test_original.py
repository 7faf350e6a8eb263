"""The original code-coloured PLY (models_GT_color/obj_XXXXXX.ply): writer, reader, import."""

from __future__ import annotations

import numpy as np
import pytest

from hipose_bop.encoding import EncodingFileError, mesh_to_encoding, write_corres_points_txt
from hipose_bop.encoding.original import (
    faces_to_flat_colour_mesh,
    original_files_to_encoding,
    read_gt_color_ply,
    write_gt_color_ply,
)


def _reference_flat_mesh(vertices, faces, face_codes):
    """Loop transcription of ZebraPose create_mesh_with_labeled_color."""
    out_v = [tuple(p) for p in vertices]
    colours = [0] * len(vertices)
    used: set[int] = set()
    out_f = []
    for i, face in enumerate(faces):
        new_face = []
        for vid in face:
            if vid not in used:
                used.add(int(vid))
                colours[vid] = int(face_codes[i])
                new_face.append(int(vid))
            else:
                out_v.append(tuple(vertices[vid]))
                colours.append(int(face_codes[i]))
                used.add(len(out_v) - 1)
                new_face.append(len(out_v) - 1)
        out_f.append(new_face)
    return np.array(out_v), np.array(out_f), np.array(colours)


@pytest.fixture(scope="module")
def small_encoding(lmo_dataset):
    mesh = lmo_dataset.load_model(5)
    return mesh_to_encoding(mesh.vertices_mm, mesh.faces, n_bits=8, seed=0, obj_id=5)


@pytest.fixture(scope="module")
def sphere_encoding():
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=40.0)
    return mesh_to_encoding(sphere.vertices, sphere.faces, n_bits=8, seed=0)


def test_flat_mesh_matches_original_loop() -> None:
    rng = np.random.default_rng(0)
    v = rng.normal(size=(12, 3))
    f = rng.integers(0, 10, size=(15, 3))  # vertices 10, 11 unused
    codes = rng.integers(0, 1 << 16, size=15)
    ref_v, ref_f, ref_c = _reference_flat_mesh(v, f, codes)
    out_v, out_f, rgb = faces_to_flat_colour_mesh(v, f, codes)
    assert np.array_equal(out_v, ref_v) and np.array_equal(out_f, ref_f)
    assert np.array_equal(rgb[:, 0] | rgb[:, 1].astype(np.int64) << 8 | rgb[:, 2].astype(np.int64) << 16, ref_c)


@pytest.mark.parametrize("binary", [False, True])
def test_ply_round_trip_and_import(sphere_encoding, tmp_path, binary: bool) -> None:
    enc = sphere_encoding
    ply = write_gt_color_ply(tmp_path / "obj_000005.ply", enc, binary=binary)
    v, f, face_codes = read_gt_color_ply(ply)
    assert f.shape == enc.faces.shape and np.array_equal(face_codes, enc.face_codes)
    assert np.allclose(v[f], enc.vertices_mm[enc.faces], atol=1e-4)  # float32 in the file
    txt = write_corres_points_txt(tmp_path / "Class_CorresPoint000005.txt", enc.code_points_mm)
    imported = original_files_to_encoding(ply, txt, n_bits=8, obj_id=5)
    assert imported.obj_id == 5
    assert imported.source_kind == "original" and np.array_equal(imported.face_codes, enc.face_codes)
    assert np.allclose(imported.code_points_mm, enc.code_points_mm, atol=1e-4, equal_nan=True)
    # A text file from another encoding is refused.
    other = enc.code_points_mm.copy()
    other[np.isfinite(other[:, 0])] += 5.0
    write_corres_points_txt(tmp_path / "bad.txt", other)
    with pytest.raises(EncodingFileError, match="differ"):
        original_files_to_encoding(ply, tmp_path / "bad.txt", n_bits=8)


def test_imported_encoding_renders_the_same_codes(small_encoding, lmo_dataset, tmp_path) -> None:
    from hipose_bop.encoding import render_code_image
    from hipose_bop.render import Renderer

    imported = original_files_to_encoding(
        write_gt_color_ply(tmp_path / "o.ply", small_encoding, binary=True), n_bits=8, obj_id=5
    )
    cam = lmo_dataset.camera("test", 2, 3)
    gt = next(g for g in lmo_dataset.gt("test", 2, 3) if g.obj_id == 5)
    with Renderer(cam.width, cam.height) as renderer:
        a = render_code_image(renderer, small_encoding, gt.R, gt.t_mm, cam.K)
        b = render_code_image(renderer, imported, gt.R, gt.t_mm, cam.K)
    assert (a >= 0).sum() > 4000 and np.mean(a == b) > 0.999  # float32 positions: a few edge pixels


def test_bad_ply(tmp_path) -> None:
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=40.0)
    small = mesh_to_encoding(sphere.vertices, sphere.faces, n_bits=6, seed=0)
    with pytest.raises(EncodingFileError, match="not found"):
        read_gt_color_ply(tmp_path / "missing.ply")
    (tmp_path / "junk.ply").write_text("not a ply")
    with pytest.raises(EncodingFileError, match="cannot read"):
        read_gt_color_ply(tmp_path / "junk.ply")
    from plyfile import PlyData

    ply = write_gt_color_ply(tmp_path / "o.ply", small, binary=True)
    assert np.array_equal(read_gt_color_ply(ply)[2], small.face_codes)
    data = PlyData.read(str(ply))
    data["vertex"].data["red"][data["face"].data["vertex_indices"][0][1]] ^= 1  # one corner off
    data.write(str(tmp_path / "mixed.ply"))
    with pytest.raises(EncodingFileError, match="flat-coloured"):
        read_gt_color_ply(tmp_path / "mixed.ply")


def test_packed_rgb_property(sphere_encoding, tmp_path) -> None:
    from plyfile import PlyData, PlyElement

    v, f, rgb = faces_to_flat_colour_mesh(sphere_encoding.vertices_mm, sphere_encoding.faces,
                                          sphere_encoding.face_codes)
    packed = (rgb[:, 0].astype(np.uint32) << 16) | (rgb[:, 1].astype(np.uint32) << 8) | rgb[:, 2]
    vert = np.empty(v.shape[0], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("rgb", "f4")])
    vert["x"], vert["y"], vert["z"] = v.T
    vert["rgb"] = packed.view(np.float32)  # PCL stores 0x00RRGGBB in a float
    face = np.empty(f.shape[0], dtype=[("vertex_indices", "i4", (3,))])
    face["vertex_indices"] = f
    PlyData([PlyElement.describe(vert, "vertex"), PlyElement.describe(face, "face")]).write(str(tmp_path / "p.ply"))
    assert np.array_equal(read_gt_color_ply(tmp_path / "p.ply")[2], sphere_encoding.face_codes)
