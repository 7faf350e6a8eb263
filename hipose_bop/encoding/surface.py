"""Surface encodings: face labels, per-code correspondence points, the persisted file format and
the original ``Class_CorresPointXXXXXX.txt`` format (docs/method.md §2.3-2.4).

File layout: ``<dataset>/models_codes/obj_XXXXXX.npz`` (compressed npz, no pickles), written
atomically. ``load_encoding`` re-derives face codes and correspondence points from the stored
vertex codes and refuses the file when they disagree (corrupt), when the format version or
shapes are wrong, or when the source model's SHA-256 differs from the expected one (stale).
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from tqdm.auto import tqdm

from hipose_bop.data.bop import BopDataset
from hipose_bop.data.io import atomic_write, file_sha256
from hipose_bop.encoding.hierarchy import vertices_to_codes
from hipose_bop.encoding.upsample import mesh_to_upsampled

__all__ = [
    "FORMAT_VERSION",
    "EncodingFileError",
    "StaleEncodingError",
    "SurfaceEncoding",
    "vertex_codes_to_face_codes",
    "face_codes_to_code_points",
    "mesh_to_encoding",
    "file_sha256",
    "save_encoding",
    "load_encoding",
    "encoding_path",
    "resolve_model_kind",
    "encode_dataset",
    "load_dataset_encoding",
    "read_corres_points_txt",
    "write_corres_points_txt",
]

FORMAT_VERSION = 1


class EncodingFileError(ValueError):
    """An encoding file is missing, corrupt or in an unknown format; the message names the file."""


class StaleEncodingError(EncodingFileError):
    """An encoding file was computed from a different source model (checksum mismatch)."""


@dataclass(frozen=True)
class SurfaceEncoding:
    """A d-bit hierarchical surface encoding of one object (all coordinates in mm, model frame).

    vertices_mm (V, 3) float64 upsampled vertices; faces (F, 3) int64; vertex_codes (V,) int64 and
    face_codes (F,) int64 in [0, 2**n_bits); code_points_mm (2**n_bits, 3) float64, NaN rows for
    codes that no face received; source_sha256 of the source model file ('' if none).
    """

    format_version: int
    n_bits: int
    vertices_mm: NDArray[np.float64]
    faces: NDArray[np.int64]
    vertex_codes: NDArray[np.int64]
    face_codes: NDArray[np.int64]
    code_points_mm: NDArray[np.float64]
    source_sha256: str
    seed: int
    obj_id: int = -1
    source_kind: str = ""

    @property
    def n_codes(self) -> int:
        return 1 << self.n_bits

    @property
    def empty_codes(self) -> NDArray[np.int64]:
        """Codes (K,) without a correspondence point (no face labelled with them)."""
        return np.flatnonzero(np.isnan(self.code_points_mm[:, 0]))


def vertex_codes_to_face_codes(vertex_codes: ArrayLike, faces: ArrayLike) -> NDArray[np.int64]:
    """Face labels (F,) from vertex codes (V,) and faces (F, 3) by the original rule: the code
    shared by two vertices wins, otherwise the first vertex's code."""
    codes = np.asarray(vertex_codes, dtype=np.int64)
    faces = np.asarray(faces, dtype=np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"vertex_codes_to_face_codes: faces must be (F, 3); got {faces.shape}")
    c = codes[faces]
    c0, c1, c2 = c[:, 0], c[:, 1], c[:, 2]
    return np.where((c0 != c1) & (c0 != c2) & (c1 == c2), c1, c0)


def face_codes_to_code_points(
    face_codes: ArrayLike, faces: ArrayLike, vertices_mm: ArrayLike, n_bits: int
) -> NDArray[np.float64]:
    """Correspondence point per code (2**n_bits, 3) mm: the mean over faces labelled with the code
    of their 3 vertices (with multiplicity); NaN rows where no face has the code."""
    face_codes = np.asarray(face_codes, dtype=np.int64)
    faces = np.asarray(faces, dtype=np.int64)
    xyz = np.asarray(vertices_mm, dtype=np.float64)
    n_codes = 1 << int(n_bits)
    face_sums = xyz[faces].sum(axis=1)  # (F, 3)
    sums = np.stack([np.bincount(face_codes, weights=face_sums[:, i], minlength=n_codes) for i in range(3)], 1)
    counts = 3 * np.bincount(face_codes, minlength=n_codes)
    with np.errstate(invalid="ignore", divide="ignore"):
        return sums / counts[:, None]  # 0/0 = NaN, as the original's empty codes


def mesh_to_encoding(
    vertices_mm: ArrayLike,
    faces: ArrayLike,
    n_bits: int = 16,
    seed: int = 0,
    method: str = "auto",
    source_sha256: str = "",
    obj_id: int = -1,
    source_kind: str = "",
    progress: bool = False,
) -> SurfaceEncoding:
    """Upsample a mesh to >= 2**n_bits vertices, encode it and derive face codes and points."""
    v, f = mesh_to_upsampled(vertices_mm, faces, min_vertices=1 << n_bits, method=method)
    codes = vertices_to_codes(v, n_bits=n_bits, seed=seed, progress=progress)
    face_codes = vertex_codes_to_face_codes(codes, f)
    points = face_codes_to_code_points(face_codes, f, v, n_bits)
    return SurfaceEncoding(
        FORMAT_VERSION, int(n_bits), v, f, codes, face_codes, points, source_sha256, int(seed), int(obj_id), source_kind
    )


def save_encoding(path: str | Path, encoding: SurfaceEncoding) -> Path:
    """Write an encoding as compressed npz, atomically (temp file + rename); returns the path."""
    path = Path(path)
    arrays = {
        "format_version": np.int64(encoding.format_version),
        "n_bits": np.int64(encoding.n_bits),
        "vertices_mm": np.asarray(encoding.vertices_mm, dtype=np.float64),
        "faces": np.asarray(encoding.faces, dtype=np.int64),
        "vertex_codes": np.asarray(encoding.vertex_codes, dtype=np.int64),
        "face_codes": np.asarray(encoding.face_codes, dtype=np.int64),
        "code_points_mm": np.asarray(encoding.code_points_mm, dtype=np.float64),
        "source_sha256": np.str_(encoding.source_sha256),
        "seed": np.int64(encoding.seed),
        "obj_id": np.int64(encoding.obj_id),
        "source_kind": np.str_(encoding.source_kind),
    }
    with atomic_write(path, "wb") as handle:
        # numpy's stub reads **arrays as possibly holding allow_pickle: bool; no key here is that name
        np.savez_compressed(handle, **arrays)  # type: ignore[arg-type]
    return path


_REQUIRED = ("format_version", "n_bits", "vertices_mm", "faces", "vertex_codes", "face_codes",
             "code_points_mm", "source_sha256", "seed")


def load_encoding(path: str | Path, expected_sha256: str | None = None) -> SurfaceEncoding:
    """Read and verify an encoding file; raises EncodingFileError (corrupt/unknown format) or
    StaleEncodingError (source checksum differs from ``expected_sha256``)."""
    path = Path(path)
    if not path.is_file():
        raise EncodingFileError(f"{path}: encoding file not found (run `hipose-bop encode`)")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in _REQUIRED if k not in data.files]
            if missing:
                raise EncodingFileError(f"{path}: corrupt encoding file, missing fields {missing}")
            raw = {k: data[k] for k in data.files}
    except EncodingFileError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as error:
        raise EncodingFileError(f"{path}: corrupt encoding file, cannot read npz ({error})") from error
    version = int(raw["format_version"])
    if version != FORMAT_VERSION:
        raise EncodingFileError(f"{path}: format_version {version}, expected {FORMAT_VERSION}; re-encode")
    enc = SurfaceEncoding(
        format_version=version,
        n_bits=int(raw["n_bits"]),
        vertices_mm=raw["vertices_mm"],
        faces=raw["faces"],
        vertex_codes=raw["vertex_codes"],
        face_codes=raw["face_codes"],
        code_points_mm=raw["code_points_mm"],
        source_sha256=str(raw["source_sha256"]),
        seed=int(raw["seed"]),
        obj_id=int(raw["obj_id"]) if "obj_id" in raw else -1,
        source_kind=str(raw["source_kind"]) if "source_kind" in raw else "",
    )
    _check_consistent(path, enc)
    if expected_sha256 is not None and enc.source_sha256 != expected_sha256:
        raise StaleEncodingError(
            f"{path}: stale encoding, source_sha256 {enc.source_sha256[:12]}... != model "
            f"{expected_sha256[:12]}...; re-run `hipose-bop encode --force`"
        )
    return enc


def _check_consistent(path: Path, enc: SurfaceEncoding) -> None:
    """Shapes, ranges, and derived arrays recomputed from the vertex codes must match."""
    v, f, n = enc.vertices_mm, enc.faces, enc.n_bits
    problems = []
    if not 1 <= n <= 30:
        problems.append(f"n_bits {n} not in [1, 30]")
    elif v.ndim != 2 or v.shape[1] != 3:
        problems.append(f"vertices_mm shape {v.shape}, expected (V, 3)")
    elif f.ndim != 2 or f.shape[1] != 3 or (f.size and (f.min() < 0 or f.max() >= v.shape[0])):
        problems.append(f"faces shape {f.shape} or indices outside [0, {v.shape[0]})")
    elif enc.vertex_codes.shape != (v.shape[0],) or enc.face_codes.shape != (f.shape[0],):
        problems.append("vertex_codes/face_codes lengths do not match vertices/faces")
    elif enc.vertex_codes.min() < 0 or enc.vertex_codes.max() >= (1 << n):
        problems.append(f"vertex_codes outside [0, 2**{n})")
    elif enc.code_points_mm.shape != (1 << n, 3):
        problems.append(f"code_points_mm shape {enc.code_points_mm.shape}, expected ({1 << n}, 3)")
    elif not np.array_equal(vertex_codes_to_face_codes(enc.vertex_codes, f), enc.face_codes):
        problems.append("face_codes disagree with vertex_codes")
    elif not np.allclose(
        face_codes_to_code_points(enc.face_codes, f, v, n), enc.code_points_mm, rtol=0, atol=1e-9, equal_nan=True
    ):
        problems.append("code_points_mm disagree with faces and vertices")
    if problems:
        raise EncodingFileError(f"{path}: corrupt encoding file: {problems[0]}")


def encoding_path(dataset_path: str | Path, obj_id: int) -> Path:
    """``<dataset>/models_codes/obj_XXXXXX.npz``."""
    return Path(dataset_path) / "models_codes" / f"obj_{int(obj_id):06d}.npz"


def resolve_model_kind(dataset: BopDataset, obj_id: int, model_kind: str = "auto") -> str:
    """'full' (models/, what the original encoded) when present, else 'eval', for ``auto``."""
    if model_kind not in ("auto", "full", "eval"):
        raise ValueError(f"model_kind must be 'auto', 'full' or 'eval'; got {model_kind!r}")
    if model_kind != "auto":
        return model_kind
    return "full" if dataset.model_path(obj_id, "full").is_file() else "eval"


def encode_dataset(
    dataset: BopDataset,
    obj_ids: list[int] | None = None,
    n_bits: int = 16,
    seed: int = 0,
    progress: bool = True,
    model_kind: str = "auto",
    force: bool = False,
    method: str = "auto",
) -> dict[int, Path]:
    """Encode every object (or ``obj_ids``) of a BopDataset into ``models_codes/``.

    Up-to-date files (same source checksum, n_bits and seed) are kept; a stale or corrupt file is
    an error unless ``force``. Returns {obj_id: path}.
    """
    ids = list(dataset.params.obj_ids) if obj_ids is None else [int(i) for i in obj_ids]
    written: dict[int, Path] = {}
    for obj_id in tqdm(ids, desc=f"encode {dataset.name}", disable=not progress):
        kind = resolve_model_kind(dataset, obj_id, model_kind)
        model_path = dataset.model_path(obj_id, kind)
        sha = file_sha256(model_path)
        out = encoding_path(dataset.path, obj_id)
        if out.exists() and not force:
            old = load_encoding(out, expected_sha256=sha)  # raises on stale / corrupt
            if old.n_bits != n_bits or old.seed != seed:
                raise EncodingFileError(
                    f"{out}: existing encoding has n_bits={old.n_bits}, seed={old.seed} (asked "
                    f"{n_bits}, {seed}); use --force to overwrite"
                )
            written[obj_id] = out
            continue
        mesh = dataset.load_model(obj_id, kind)
        enc = mesh_to_encoding(
            mesh.vertices_mm, mesh.faces, n_bits, seed, method, sha, obj_id, kind, progress=progress
        )
        written[obj_id] = save_encoding(out, enc)
    return written


def load_dataset_encoding(dataset: BopDataset, obj_id: int, model_kind: str = "auto") -> SurfaceEncoding:
    """Load ``models_codes/obj_XXXXXX.npz`` and check it against the dataset's current model (the
    model kind recorded in the file, unless ``model_kind`` names one)."""
    path = encoding_path(dataset.path, obj_id)
    enc = load_encoding(path)
    kind = enc.source_kind if model_kind == "auto" and enc.source_kind in ("full", "eval") else model_kind
    kind = resolve_model_kind(dataset, obj_id, kind)
    sha = file_sha256(dataset.model_path(obj_id, kind))
    if enc.source_sha256 != sha:
        raise StaleEncodingError(
            f"{path}: stale encoding, source_sha256 {enc.source_sha256[:12]}... != {kind} model "
            f"{sha[:12]}...; re-run `hipose-bop encode --force`"
        )
    return enc


def read_corres_points_txt(path: str | Path) -> NDArray[np.float64]:
    """Read an original ``Class_CorresPointXXXXXX.txt`` into code_points_mm (n_codes, 3) float64.

    Header ``<total_class> <divide_number> <iterations>`` (e.g. ``65536 2 16``), then one line
    ``code x y z`` per code (mm, model frame; ``nan``/``-nan`` allowed).
    """
    path = Path(path)
    if not path.is_file():
        raise EncodingFileError(f"{path}: correspondence-point file not found")
    with open(path) as handle:
        header = handle.readline().split()
        try:
            total, divide, iterations = (int(x) for x in header)
        except ValueError as error:
            raise EncodingFileError(
                f"{path}: header must be '<total_class> <divide_number> <iterations>' (e.g. '65536 2 16'); "
                f"got {' '.join(header)!r}"
            ) from error
        if divide != 2 or total != divide**iterations:
            raise EncodingFileError(f"{path}: header {total} {divide} {iterations} is not 2**d codes with divide 2")
        try:
            table = np.loadtxt(handle, dtype=np.float64, ndmin=2)
        except ValueError as error:
            raise EncodingFileError(f"{path}: rows must be 'code x y z' numbers ({error})") from error
    if table.shape != (total, 4):
        raise EncodingFileError(f"{path}: expected {total} rows of 'code x y z'; got shape {table.shape}")
    codes = table[:, 0]
    if not np.array_equal(np.sort(codes), np.arange(total, dtype=np.float64)):
        raise EncodingFileError(f"{path}: codes must be each of 0..{total - 1} exactly once")
    out = np.empty((total, 3))
    out[codes.astype(np.int64)] = table[:, 1:]
    return out


def write_corres_points_txt(path: str | Path, code_points_mm: ArrayLike) -> Path:
    """Write code_points_mm (2**d, 3) in the original text format (6 significant digits, 'nan')."""
    points = np.asarray(code_points_mm, dtype=np.float64)
    n = points.shape[0]
    if points.ndim != 2 or points.shape[1] != 3 or n < 2 or n & (n - 1):
        raise ValueError(f"write_corres_points_txt: code_points_mm must be (2**d, 3); got {points.shape}")
    d = n.bit_length() - 1
    rows = np.column_stack([np.arange(n), points])
    path = Path(path)
    with atomic_write(path, "w") as handle:
        handle.write(f"{n} 2 {d}\n")
        np.savetxt(handle, rows, fmt=["%d", "%g", "%g", "%g"], delimiter=" ")
    return path
