"""The original release files: ``models_GT_color/obj_XXXXXX.ply`` (faces coloured by code).

ZebraPose's ``create_mesh_with_labeled_color`` writes every face with a flat colour
R = code & 0xFF, G = (code >> 8) & 0xFF, B = (code >> 16) & 0xFF: walking faces and corners in
order, the first use of a vertex keeps its index and every later use appends a duplicate. So each
vertex belongs to at most one face and carries that face's code. Reading such a file (with the
matching ``Class_CorresPointXXXXXX.txt``) gives a :class:`SurfaceEncoding` with the authors' exact
codes, for bit-level parity with their labels and solver inputs; the k-means itself cannot be
re-run identically (OpenCV RNG, docs/method.md §2.2).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import cast

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray
from plyfile import PlyData
from tqdm.auto import tqdm

from hipose_bop.data.bop import BopDataset
from hipose_bop.data.io import atomic_write
from hipose_bop.encoding.surface import (
    FORMAT_VERSION,
    EncodingFileError,
    SurfaceEncoding,
    encoding_path,
    face_codes_to_code_points,
    file_sha256,
    read_corres_points_txt,
    resolve_model_kind,
    save_encoding,
    vertex_codes_to_face_codes,
)

__all__ = [
    "faces_to_flat_colour_mesh",
    "write_gt_color_ply",
    "read_gt_color_ply",
    "original_files_to_encoding",
    "import_original_encodings",
]


def faces_to_flat_colour_mesh(
    vertices_mm: ArrayLike, faces: ArrayLike, face_codes: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.uint8]]:
    """Duplicate vertices as the original does -> (vertices (V', 3), faces (F, 3), rgb (V', 3) uint8).

    Unused vertices keep colour 0, like the C++ default-constructed points.
    """
    v = np.asarray(vertices_mm, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    codes = np.asarray(face_codes, dtype=np.int64)
    flat = f.ravel()  # corners in (face, corner) order, the C++ loop order
    _, first_idx = np.unique(flat, return_index=True)
    is_first = np.zeros(flat.size, dtype=bool)
    is_first[first_idx] = True
    new_ids = v.shape[0] + np.cumsum(~is_first) - 1  # duplicates appended in loop order
    out_flat = np.where(is_first, flat, new_ids)
    out_v = np.concatenate([v, v[flat[~is_first]]])
    corner_codes = np.repeat(codes, 3)
    vertex_codes = np.zeros(out_v.shape[0], dtype=np.int64)
    vertex_codes[out_flat] = corner_codes
    rgb = np.stack([vertex_codes & 0xFF, (vertex_codes >> 8) & 0xFF, (vertex_codes >> 16) & 0xFF], 1)
    return out_v, out_flat.reshape(-1, 3), rgb.astype(np.uint8)


def write_gt_color_ply(path: str | Path, encoding: SurfaceEncoding, binary: bool = False) -> Path:
    """Write the encoding as the original's code-coloured PLY (ASCII like PCL's savePLYFile)."""
    v, f, rgb = faces_to_flat_colour_mesh(encoding.vertices_mm, encoding.faces, encoding.face_codes)
    header = (
        f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\nelement vertex {v.shape[0]}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        f"element face {f.shape[0]}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    path = Path(path)
    with atomic_write(path, "wb") as handle:
        handle.write(header.encode("ascii"))
        if binary:
            vert = np.empty(v.shape[0], dtype=[("xyz", "<f4", (3,)), ("rgb", "u1", (3,))])
            vert["xyz"], vert["rgb"] = v, rgb
            face = np.empty(f.shape[0], dtype=[("n", "u1"), ("idx", "<i4", (3,))])
            face["n"], face["idx"] = 3, f
            handle.write(vert.tobytes())
            handle.write(face.tobytes())
        else:  # numpy text writer: plyfile's ASCII path is ~100x slower on 1e5 vertices
            xyz = v.astype(np.float32).astype(np.float64)
            np.savetxt(handle, np.column_stack([xyz, rgb]), fmt="%.9g %.9g %.9g %d %d %d")
            np.savetxt(handle, np.column_stack([np.full(f.shape[0], 3), f]), fmt="%d")
    return path


def _ply_arrays(path: Path) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64] | None]:
    """Vertices, faces and packed 0xBBGGRR-ordered codes (or None without colours) of a PLY."""
    mesh = cast(trimesh.Trimesh, trimesh.load(path, process=False, force="mesh"))  # force="mesh": a Trimesh
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    visual = getattr(mesh, "visual", None)
    if visual is None or getattr(visual, "kind", None) != "vertex":
        return v, f, None
    c = np.asarray(visual.vertex_colors)[:, :3].astype(np.int64)
    return v, f, (c[:, 2] << 16) | (c[:, 1] << 8) | c[:, 0]


def _ply_packed_rgb(path: Path) -> NDArray[np.int64]:
    """Codes from a PCL-style packed ``rgb`` vertex property (0x00RRGGBB in a float/uint32)."""
    vert = PlyData.read(str(path))["vertex"].data
    if "rgb" not in (vert.dtype.names or ()):
        raise EncodingFileError(f"{path}: vertex element needs red green blue (or a packed rgb) colours")
    packed = np.ascontiguousarray(vert["rgb"]).view(np.uint32).astype(np.int64)
    red, green, blue = (packed >> 16) & 0xFF, (packed >> 8) & 0xFF, packed & 0xFF
    return (blue << 16) | (green << 8) | red


def read_gt_color_ply(path: str | Path) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    """Read an original code-coloured PLY -> (vertices_mm (V, 3), faces (F, 3), face_codes (F,)).

    Checks that the three corners of every face carry the same colour (flat colouring).
    """
    path = Path(path)
    if not path.is_file():
        raise EncodingFileError(f"{path}: GT colour mesh not found")
    try:
        v, f, codes = _ply_arrays(path)
        if codes is None:
            codes = _ply_packed_rgb(path)
    except EncodingFileError:
        raise
    except Exception as error:  # trimesh / plyfile raise many types on malformed files
        raise EncodingFileError(f"{path}: cannot read PLY ({error})") from error
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0 or f.min() < 0 or f.max() >= v.shape[0]:
        raise EncodingFileError(f"{path}: faces must be triangles indexing the {v.shape[0]} vertices")
    corner = codes[f]
    if not (np.all(corner[:, 0] == corner[:, 1]) and np.all(corner[:, 0] == corner[:, 2])):
        raise EncodingFileError(f"{path}: faces are not flat-coloured (corner colours differ)")
    return v, f, corner[:, 0]


def original_files_to_encoding(
    ply_path: str | Path,
    txt_path: str | Path | None = None,
    n_bits: int = 16,
    obj_id: int = -1,
    source_sha256: str = "",
    rel_tol: float = 1e-4,
) -> SurfaceEncoding:
    """Build a SurfaceEncoding from the original ``models_GT_color`` files.

    Vertex codes are the colours of the (duplicated) vertices, so the face rule reproduces the
    face colours exactly. Correspondence points are recomputed from the mesh (float64) and, when
    ``txt_path`` is given, checked against the text file (6 significant digits there, so to
    ``rel_tol`` of max(1 mm, |coordinate|), and the same NaN codes).
    """
    v, f, face_codes = read_gt_color_ply(ply_path)
    if face_codes.max(initial=0) >= 1 << n_bits:
        raise EncodingFileError(f"{ply_path}: face code {face_codes.max()} does not fit in {n_bits} bits")
    vertex_codes = np.zeros(v.shape[0], dtype=np.int64)
    vertex_codes[f.ravel()] = np.repeat(face_codes, 3)
    if not np.array_equal(vertex_codes_to_face_codes(vertex_codes, f), face_codes):
        raise EncodingFileError(f"{ply_path}: a vertex is shared by faces of different codes")
    points = face_codes_to_code_points(face_codes, f, v, n_bits)
    if txt_path is not None:
        ref = read_corres_points_txt(txt_path)
        if ref.shape != points.shape:
            raise EncodingFileError(f"{txt_path}: {ref.shape[0]} codes, the mesh has 2**{n_bits}")
        if not np.array_equal(np.isnan(ref[:, 0]), np.isnan(points[:, 0])):
            raise EncodingFileError(f"{txt_path}: NaN codes differ from the codes without faces in {ply_path}")
        ok = np.isfinite(ref[:, 0])
        err = np.abs(ref[ok] - points[ok]) / np.maximum(1.0, np.abs(points[ok]))
        if err.size and err.max() > rel_tol:
            raise EncodingFileError(
                f"{txt_path}: correspondence points differ from {ply_path} (max relative {err.max():.2g})"
            )
    return SurfaceEncoding(FORMAT_VERSION, int(n_bits), v, f, vertex_codes, face_codes, points, source_sha256,
                           -1, int(obj_id), "original")


def import_original_encodings(
    dataset: BopDataset,
    gt_color_dir: str | Path | None = None,
    obj_ids: list[int] | None = None,
    n_bits: int = 16,
    model_kind: str = "auto",
    progress: bool = True,
) -> dict[int, Path]:
    """Convert the authors' ``models_GT_color/{obj_XXXXXX.ply, Class_CorresPointXXXXXX.txt}`` into
    ``models_codes/obj_XXXXXX.npz`` (overwriting), tied to the dataset's current model checksum
    so that :func:`load_dataset_encoding` accepts them. ``seed`` is stored as -1 (not re-computable)."""
    folder = Path(gt_color_dir) if gt_color_dir is not None else dataset.path / "models_GT_color"
    ids = list(dataset.params.obj_ids) if obj_ids is None else [int(i) for i in obj_ids]
    written: dict[int, Path] = {}
    for obj_id in tqdm(ids, desc=f"import {folder.name}", disable=not progress):
        kind = resolve_model_kind(dataset, obj_id, model_kind)
        enc = original_files_to_encoding(
            folder / f"obj_{obj_id:06d}.ply", folder / f"Class_CorresPoint{obj_id:06d}.txt", n_bits, obj_id
        )
        enc = replace(enc, source_sha256=file_sha256(dataset.model_path(obj_id, kind)), source_kind=kind)
        written[obj_id] = save_encoding(encoding_path(dataset.path, obj_id), enc)
    return written
