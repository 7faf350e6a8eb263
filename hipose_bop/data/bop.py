"""Reader for BOP datasets in the scene-wise layout (bop_toolkit ``docs/bop_datasets_format.md``).

``BopDataset(root, name)`` reads ``root/name/``: models (``models/``, ``models_eval/``), their
``models_info.json``, any split (``test``, ``train_pbr``, ``test_primesense`` ...) with
``scene_camera.json``, ``scene_gt.json``, ``scene_gt_info.json``, images and masks, and
``test_targets_bop19.json``. JSON files are parsed once per scene and cached; images load lazily.
Malformed input raises :class:`BopFormatError` naming the file, the key and the expected form.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray
from plyfile import PlyData

from hipose_bop.data.io import BopFormatError, load_json
from hipose_bop.data.params import (
    DatasetParams,
    check_cam_K,
    check_depth_scale,
    check_positive_int,
    check_positive_number,
    get_dataset_params,
)
from hipose_bop.data.stores import (
    ImageRef,
    ScenewiseStore,
    SplitStore,
    image_ref_size,
    open_split_store,
    read_ref_bytes,
)
from hipose_bop.dataset_registry import DatasetEntry, dataset_entry, parse_split_folder

__all__ = [
    "BopDataset",
    "Camera",
    "ImageSizeError",
    "ContinuousSymmetry",
    "GtInfo",
    "GtInstance",
    "Mesh",
    "ModelInfo",
    "Target",
    "parse_model_info",
    "load_mesh",
    "load_mesh_geometry",
]


class ImageSizeError(BopFormatError):
    """An image, depth image or mask that is not of the camera's size; ``shape`` is the array's (H, W[, C])."""

    def __init__(self, message: str, shape: tuple[int, ...]) -> None:
        super().__init__(message)
        self.shape = shape


@dataclass(frozen=True)
class Camera:
    """Intrinsics of one image: K (3, 3), depth_scale (raw depth × scale = mm; None when the record has
    none, which BOP allows only where no depth is read: :meth:`BopDataset.depth_mm` then refuses), image
    size; ``model`` is the image's non-pinhole camera model (HOT3D fisheye, :mod:`hipose_bop.cameras`),
    None for a pinhole camera (K is then exact; with a model, K is its pinhole part, for crops and
    pictures only)."""

    K: NDArray[np.float64]
    depth_scale: float | None
    width: int
    height: int
    model: Any = None


@dataclass(frozen=True)
class GtInstance:
    """One ground-truth object instance: model-to-camera rotation (3, 3) and translation (3,) in mm."""

    obj_id: int
    R: NDArray[np.float64]
    t_mm: NDArray[np.float64]


@dataclass(frozen=True)
class GtInfo:
    """Visibility record of one GT instance (``scene_gt_info.json``); boxes are [x, y, w, h]."""

    bbox_obj: tuple[int, int, int, int]
    bbox_visib: tuple[int, int, int, int]
    px_count_all: int
    px_count_valid: int
    px_count_visib: int
    visib_fract: float

    def to_json(self) -> dict[str, Any]:
        return {
            "bbox_obj": [int(v) for v in self.bbox_obj],
            "bbox_visib": [int(v) for v in self.bbox_visib],
            "px_count_all": int(self.px_count_all),
            "px_count_valid": int(self.px_count_valid),
            "px_count_visib": int(self.px_count_visib),
            "visib_fract": float(self.visib_fract),
        }


@dataclass(frozen=True)
class ContinuousSymmetry:
    """Rotational symmetry about ``axis`` (unit 3-vector) through ``offset_mm`` (3,)."""

    axis: NDArray[np.float64]
    offset_mm: NDArray[np.float64]


@dataclass(frozen=True)
class ModelInfo:
    """``models_info.json`` record of one object (all lengths in mm)."""

    obj_id: int
    diameter_mm: float
    min_xyz_mm: NDArray[np.float64]
    size_xyz_mm: NDArray[np.float64]
    symmetries_discrete: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4, 4)))
    symmetries_continuous: tuple[ContinuousSymmetry, ...] = ()

    @property
    def is_symmetric(self) -> bool:
        return len(self.symmetries_discrete) > 0 or len(self.symmetries_continuous) > 0

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"diameter": float(self.diameter_mm)}
        for axis, lo, size in zip("xyz", self.min_xyz_mm, self.size_xyz_mm):
            out[f"min_{axis}"] = float(lo)
            out[f"size_{axis}"] = float(size)
        if len(self.symmetries_discrete):
            out["symmetries_discrete"] = [[float(v) for v in S.reshape(-1)] for S in self.symmetries_discrete]
        if self.symmetries_continuous:
            out["symmetries_continuous"] = [
                {"axis": [float(v) for v in s.axis], "offset": [float(v) for v in s.offset_mm]}
                for s in self.symmetries_continuous
            ]
        return out


@dataclass(frozen=True)
class Target:
    """One BOP'19 target: estimate ``inst_count`` instances of ``obj_id`` in image (scene_id, im_id)."""

    scene_id: int
    im_id: int
    obj_id: int
    inst_count: int


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh in mm: vertices (V, 3), faces (F, 3), optional normals (V, 3), colours (V, 3) uint8."""

    vertices_mm: NDArray[np.float64]
    faces: NDArray[np.int64]
    normals: NDArray[np.float64] | None = None
    colors: NDArray[np.uint8] | None = None
    path: Path | None = None


def _numbers(path: Path | str, key: str, value: Any, count: int) -> NDArray[np.float64]:
    try:
        array = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as error:
        raise BopFormatError(f"{path}: key '{key}' must be {count} numbers; got {value!r}") from error
    if array.size != count:
        raise BopFormatError(f"{path}: key '{key}' must be {count} numbers; got {array.size}")
    if not np.all(np.isfinite(array)):
        raise BopFormatError(f"{path}: key '{key}' must be {count} finite numbers; got {array.tolist()}")
    return array


def _box(path: Path | str, key: str, value: Any) -> tuple[int, int, int, int]:
    """A BOP box [x, y, w, h] (4 finite numbers, truncated to int)."""
    x, y, w, h = (int(v) for v in _numbers(path, key, value, 4))
    return x, y, w, h


def _require(path: Path | str, record: Any, key: str, where: str) -> Any:
    if not isinstance(record, dict) or key not in record:
        raise BopFormatError(f"{path}: {where} is missing key '{key}'")
    return record[key]


def _count(path: Path | str, key: str, value: Any) -> int:
    """A pixel count of scene_gt_info.json: a non-negative integer (an integral float is accepted)."""
    integral = (isinstance(value, int) and not isinstance(value, bool)) or (
        isinstance(value, float) and math.isfinite(value) and value.is_integer())
    if not integral or value < 0:
        raise BopFormatError(f"{path}: key '{key}' must be a non-negative integer; got {value!r}")
    return int(value)


def _fraction(path: Path | str, key: str, value: Any) -> float:
    """visib_fract of scene_gt_info.json: a finite number."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise BopFormatError(f"{path}: key '{key}' must be a finite number; got {value!r}")
    return float(value)


# The scene files keyed by image id (with any sensor / stream suffix): their keys must all be image ids.
_IMAGE_KEYED = ("scene_camera", "scene_gt", "scene_gt_info")


def parse_model_info(path: Path, obj_id: int, record: dict[str, Any]) -> ModelInfo:
    """Parse one ``models_info.json`` entry (``path`` is only used in error messages)."""
    where = f"object {obj_id}"
    diameter = check_positive_number(_require(path, record, "diameter", where), path, f"{obj_id}/diameter")
    min_xyz = _numbers(path, f"{obj_id}/min_xyz", [_require(path, record, f"min_{a}", where) for a in "xyz"], 3)
    size_xyz = _numbers(path, f"{obj_id}/size_xyz", [_require(path, record, f"size_{a}", where) for a in "xyz"], 3)
    sym_d = record.get("symmetries_discrete", [])
    discrete = (
        np.stack([_numbers(path, f"{obj_id}/symmetries_discrete", s, 16).reshape(4, 4) for s in sym_d])
        if sym_d
        else np.zeros((0, 4, 4))
    )
    continuous = tuple(
        ContinuousSymmetry(
            axis=_numbers(path, f"{obj_id}/symmetries_continuous/axis", _require(path, s, "axis", where), 3),
            offset_mm=_numbers(
                path, f"{obj_id}/symmetries_continuous/offset", _require(path, s, "offset", where), 3
            ),
        )
        for s in record.get("symmetries_continuous", [])
    )
    return ModelInfo(obj_id, diameter, min_xyz, size_xyz, discrete, continuous)


def _ply_vertex_normals(path: Path) -> NDArray[np.float64] | None:
    # trimesh recomputes normals; the file's own (BOP models ship them) are read with plyfile.
    vertex = PlyData.read(str(path))["vertex"]
    names = vertex.data.dtype.names or ()
    if not {"nx", "ny", "nz"} <= set(names):
        return None
    return np.stack([vertex["nx"], vertex["ny"], vertex["nz"]], axis=1).astype(np.float64)


def load_mesh(path: str | Path) -> Mesh:
    """Load a BOP PLY (or any mesh trimesh reads) without reordering or merging vertices."""
    import trimesh  # lazy: heavy (~2 s); evaluation workers read BOP PLYs with load_mesh_geometry, without it

    path = Path(path)
    if not path.is_file():
        raise BopFormatError(f"{path}: model file not found")
    try:
        mesh = cast("trimesh.Trimesh", trimesh.load(path, process=False, force="mesh"))  # force="mesh": a Trimesh
    except Exception as error:
        raise BopFormatError(f"{path}: cannot read mesh ({error})") from error
    if len(mesh.faces) == 0:
        raise BopFormatError(f"{path}: mesh has no faces (expected a triangle mesh)")
    colors = None
    visual = getattr(mesh, "visual", None)
    if visual is not None and getattr(visual, "kind", None) == "vertex":
        colors = np.asarray(visual.vertex_colors)[:, :3].astype(np.uint8)
    normals = _ply_vertex_normals(path) if path.suffix.lower() == ".ply" else None
    return Mesh(
        vertices_mm=np.asarray(mesh.vertices, dtype=np.float64),
        faces=np.asarray(mesh.faces, dtype=np.int64),
        normals=normals,
        colors=colors,
        path=path,
    )


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def _binary_ply_geometry(path: Path) -> tuple[NDArray[np.float64], NDArray[np.int64]] | None:
    """Vertices (V, 3) and triangles (F, 3) of a binary PLY whose elements are ``vertex`` (scalar
    properties) then ``face`` (one list property, every face a triangle), read with two numpy
    structured reads; None for any other layout (the caller falls back to trimesh)."""
    with open(path, "rb") as handle:
        head = handle.read(1 << 16)
    end = head.find(b"end_header\n")
    if not head.startswith(b"ply") or end < 0:
        return None
    lines = head[:end].decode("ascii", "replace").splitlines()
    fmt = next((ln.split()[1] for ln in lines if ln.startswith("format ")), "")
    order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(fmt)
    elements: list[tuple[str, int, list[list[str]]]] = []
    for ln in lines:
        words = ln.split()
        if words[:1] == ["element"] and len(words) == 3:
            elements.append((words[1], int(words[2]), []))
        elif words[:1] == ["property"] and elements:
            elements[-1][2].append(words[1:])
    if order is None or [e[0] for e in elements] != ["vertex", "face"]:
        return None
    (_, n_vert, vprops), (_, n_face, fprops) = elements
    if any(len(pr) != 2 or pr[0] not in _PLY_TYPES for pr in vprops) or len(fprops) != 1:
        return None
    if len(fprops[0]) != 4 or fprops[0][0] != "list" or fprops[0][1] not in _PLY_TYPES \
            or fprops[0][2] not in _PLY_TYPES:
        return None
    vdtype = np.dtype([(name, order + _PLY_TYPES[t]) for t, name in vprops])
    if not {"x", "y", "z"} <= set(vdtype.names or ()):
        return None
    fdtype = np.dtype([("n", order + _PLY_TYPES[fprops[0][1]]), ("idx", order + _PLY_TYPES[fprops[0][2]], (3,))])
    data = np.fromfile(path, dtype=np.uint8, offset=end + len(b"end_header\n"))
    need = n_vert * vdtype.itemsize + n_face * fdtype.itemsize
    if len(data) < need:
        return None
    vert = np.frombuffer(data[: n_vert * vdtype.itemsize].tobytes(), dtype=vdtype, count=n_vert)
    face = np.frombuffer(data[n_vert * vdtype.itemsize: need].tobytes(), dtype=fdtype, count=n_face)
    if n_face == 0 or not np.all(face["n"] == 3):
        return None  # polygons or a wrong layout: let trimesh read (and triangulate) it
    faces = face["idx"].astype(np.int64)
    if faces.min() < 0 or faces.max() >= n_vert:
        return None
    xyz = np.stack([vert["x"], vert["y"], vert["z"]], axis=1).astype(np.float64)
    return xyz, faces


def load_mesh_geometry(path: str | Path) -> Mesh:
    """Vertices and faces only (no normals, no colours) of a mesh file: the evaluation's loader. A
    binary triangle PLY (every BOP model) is read directly, about 50x faster than :func:`load_mesh`
    (which imports trimesh and reads the file twice); any other file goes through :func:`load_mesh`.
    Vertex and face order are the file's, as with ``load_mesh``."""
    path = Path(path)
    if not path.is_file():
        raise BopFormatError(f"{path}: model file not found")
    fast = _binary_ply_geometry(path) if path.suffix.lower() == ".ply" else None
    if fast is None:
        full = load_mesh(path)
        return Mesh(vertices_mm=full.vertices_mm, faces=full.faces, path=full.path)
    return Mesh(vertices_mm=fast[0], faces=fast[1], path=path)


def _file_of(ref: ImageRef) -> Path:
    if ref.in_shard:
        raise BopFormatError(f"{ref.where}: the image is a member of a webdataset shard, not a file")
    return ref.path


class BopDataset:
    """One BOP dataset under a datasets root: ``BopDataset(root, "lmo")`` reads ``root/lmo`` (the
    registry's folder: ``hbs`` reads ``root/hb``).

    Split arguments are split *folders* (``test``, ``test_primesense``, ``train_pbr``); the registry
    entry says, per split folder and scene, which annotation files (``scene_gt.json``,
    ``scene_gt_photoneo.json``, ``scene_gt_gray1.json``), image folders and extensions the evaluation
    reads (:meth:`scene_file`, :meth:`image_folder`)."""

    def __init__(self, root: str | os.PathLike[str], name: str) -> None:
        self.root = Path(root)
        self.name = name
        entry = dataset_entry(name)
        self.path = self.root / (entry.dataset_folder if entry is not None else name)
        if not self.path.is_dir():
            raise BopFormatError(f"{self.path}: dataset folder not found (datasets root {self.root}, name {name})")
        self.params: DatasetParams = get_dataset_params(name, self.path)
        self.entry: DatasetEntry = self.params.entry
        self._stores: dict[str, SplitStore] = {}
        self._sizes_checked: set[tuple[str, int]] = set()  # (split, scene) whose images were seen to fit

    def __repr__(self) -> str:
        return f"BopDataset(root={str(self.root)!r}, name={self.name!r})"

    # ---------------------------------------------------------------- models
    def models_dir(self, kind: str = "eval") -> Path:
        if kind not in ("eval", "full"):
            raise ValueError(f"model kind must be 'eval' or 'full'; got {kind!r}")
        sub = "models_eval" if kind == "eval" else "models"
        if kind == "full" and self.entry.full_model_type and not (self.path / sub).is_dir():
            sub = f"models_{self.entry.full_model_type}"
        return self.path / sub

    @functools.lru_cache(maxsize=4)  # noqa: B019 - datasets live as long as the process
    def models_info(self, kind: str = "eval") -> dict[int, ModelInfo]:
        path = self.models_dir(kind) / "models_info.json"
        data = load_json(path, keys_to_int=True)
        if not isinstance(data, dict):
            raise BopFormatError(f"{path}: expected an object keyed by object id")
        return {obj_id: parse_model_info(path, obj_id, rec) for obj_id, rec in data.items()}

    def model_path(self, obj_id: int, kind: str = "eval") -> Path:
        return self.models_dir(kind) / f"obj_{obj_id:06d}.ply"

    def has_model(self, obj_id: int, kind: str = "eval") -> bool:
        return self.model_path(obj_id, kind).is_file()

    def load_model(self, obj_id: int, kind: str = "eval") -> Mesh:
        return load_mesh(self.model_path(obj_id, kind))

    def camera_file_path(self, split: str | None = None) -> Path | None:
        """The dataset-level camera file of a split folder (``camera_primesense.json``), None if none."""
        split_type = parse_split_folder(split)[1] if split is not None else self.entry.test_split_type
        filename = self.entry.camera_filename(split_type)
        return None if filename is None else self.path / filename

    def dataset_camera(self, split: str | None = None) -> Camera:
        """The dataset-level ``camera*.json`` (fx, fy, cx, cy, width, height[, depth_scale])."""
        path = self.camera_file_path(split)
        if path is None:
            raise BopFormatError(f"{self.path}: dataset {self.name} has no dataset-level camera file "
                                 "(its cameras are per image, in scene_camera*.json)")
        rec = load_json(path)
        missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if not isinstance(rec, dict) or k not in rec]
        if missing:
            raise BopFormatError(f"{path}: missing key {missing[0]!r} (expected fx, fy, cx, cy, width, height)")
        fx, fy, cx, cy = _numbers(path, "fx, fy, cx, cy", [rec[k] for k in ("fx", "fy", "cx", "cy")], 4)
        K = check_cam_K(np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), path, "fx, fy, cx, cy")
        width = check_positive_int(rec["width"], path, "width")
        height = check_positive_int(rec["height"], path, "height")
        # Optional in camera.json (bop_toolkit inout.load_cam_params); the images' own is in scene_camera.json.
        depth_scale = check_depth_scale(rec["depth_scale"], path) if "depth_scale" in rec else None
        return Camera(K=K, depth_scale=depth_scale, width=width, height=height)

    # ---------------------------------------------------------------- splits and scenes
    def split_path(self, split: str) -> Path:
        return self.path / split

    def scene_path(self, split: str, scene_id: int) -> Path:
        return self.split_path(split) / f"{scene_id:06d}"

    def store(self, split: str) -> SplitStore:
        """The reader of a split folder in its layout (scenewise, imagewise or webdataset shards:
        :mod:`hipose_bop.data.stores`); every read of the split goes through it."""
        store = self._stores.get(split)
        if store is None:
            path = self.split_path(split)
            store = open_split_store(path, default_layout="scenewise") if path.is_dir() else ScenewiseStore(path)
            self._stores[split] = store
        return store

    def layout(self, split: str) -> str:
        """``scenewise``, ``imagewise`` or ``webdataset``."""
        return self.store(split).layout

    def require_scenewise(self, split: str, what: str) -> None:
        """Refuse to write ``what`` into a split that is not scenewise (the BOP toolkit writes derived
        files only there; convert or unpack the split first)."""
        layout = self.layout(split)
        if layout != "scenewise":
            raise BopFormatError(f"{self.split_path(split)}: {what} is written only into scenewise splits; this split "
                                 f"is {layout} (its files are read, not rewritten)")

    def scene_ids(self, split: str) -> list[int]:
        path = self.split_path(split)
        if not path.is_dir():
            raise BopFormatError(f"{path}: split folder not found")
        return self.store(split).scene_ids()

    def resolve_split(self, split: str | None, split_type: str | None = None) -> str:
        """The split folder of a (split, split type) as a results file name gives them
        (``METHOD_DATASET-SPLIT[-TYPE]``): the split type defaults to the registry's, so ``hb-test`` is
        ``test_primesense`` and ``tudl-train`` is ``train_render``, as bop_toolkit's ``get_split_params``;
        no split is the dataset's test split."""
        if split is None:
            return self.params.test_split
        return self.entry.split_folder(split, split_type or self.entry.default_split_type(split))

    def split_and_type(self, split: str) -> tuple[str, str | None]:
        """``test_primesense`` -> ("test", "primesense"): the registry's terms for a split folder."""
        return parse_split_folder(split)

    def eval_stream(self, split: str, scene_id: int) -> tuple[str, str] | None:
        """(sensor, modality) the evaluation reads in a scene (BOP-Industrial, HOT3D); None if classic."""
        name, split_type = parse_split_folder(split)
        try:
            return self.entry.eval_stream(name, split_type, scene_id)
        except KeyError as error:
            raise BopFormatError(f"{self.scene_path(split, scene_id)}: {error.args[0]}") from None

    def annotation_suffix(self, split: str, scene_id: int) -> str:
        """``""``, or the evaluation stream's suffix of the annotation files (``_photoneo``, ``_gray1``)."""
        stream = self.eval_stream(split, scene_id)
        return "" if stream is None else self.entry.sensor(stream[0]).annotation_suffix(stream[1])

    def scene_file(self, split: str, scene_id: int, stem: str) -> Path:
        """A scene's annotation file of the evaluation stream: ``stem`` is ``scene_gt``,
        ``scene_gt_info``, ``scene_camera`` or ``scene_gt_coco`` (-> ``scene_gt_xyz.json`` ...)."""
        return self.scene_path(split, scene_id) / f"{stem}{self.annotation_suffix(split, scene_id)}.json"

    def image_folder(self, split: str, scene_id: int, modality: str) -> str:
        """The scene sub-folder of a modality of the evaluation stream (``depth``, ``depth_photoneo``, ``rgb``)."""
        name, split_type = parse_split_folder(split)
        stream = self.eval_stream(split, scene_id)
        if stream is None:
            return modality
        return self.entry.sensor(stream[0]).image_folder(modality, self.entry.flat_image_folders)

    def eval_modality(self, split: str, scene_id: int) -> str:
        """The image modality the evaluation reads (``rgb``, ``gray``, HOT3D Quest3 ``gray1``)."""
        stream = self.eval_stream(split, scene_id)
        if stream is not None:
            return stream[1]
        return "gray" if "rgb" not in self.entry.modalities else "rgb"

    def has_depth(self, split: str, scene_id: int) -> bool:
        name, split_type = parse_split_folder(split)
        return self.entry.has_depth(name, split_type, scene_id)

    def image_size(self, split: str, scene_id: int) -> tuple[int, int]:
        """(W, H) of the evaluation images of a scene (the registry's; a generic dataset's camera.json).

        The first call for a scene also checks that the scene's images are of that size (the headers of
        the first image's colour/gray and depth files), once per scene and BopDataset: the evaluation
        normalises MSPD by this width and renders at this size even where it reads no image (BOP24), so a
        ``camera.json`` or registry size that the images contradict is refused, naming the image."""
        size = self._eval_size(split, scene_id)
        if (split, scene_id) not in self._sizes_checked:
            self._check_scene_image_size(split, scene_id, size)
            self._sizes_checked.add((split, scene_id))
        return size

    def _eval_size(self, split: str, scene_id: int) -> tuple[int, int]:
        """(W, H) of a scene's evaluation images, from the registry or camera.json (no image is read)."""
        name, split_type = parse_split_folder(split)
        try:
            width, height = self.entry.eval_im_size(name, split_type, scene_id)
        except KeyError as error:
            raise BopFormatError(f"{self.split_path(split)}: {error.args[0]}") from None
        return int(width), int(height)

    @property
    def image_size_known(self) -> bool:
        """False only for a dataset outside the registry without a ``camera.json`` (640x480 is guessed):
        then image sizes are not checked."""
        return not any(g.startswith("image size") for g in self.entry.guessed)

    def _size_source(self, split: str) -> str:
        if dataset_entry(self.name) is None:
            return f"width and height of {self.path / 'camera.json'}"
        return f"the dataset registry's size of {self.name} {split}, as bop_toolkit's dataset_params"

    def _size_error(self, where: str, what: str, shape: tuple[int, ...], expected: tuple[int, int],
                    split: str) -> ImageSizeError:
        """``what`` of ``shape`` (H, W[, C]) is not of the ``expected`` (W, H)."""
        return ImageSizeError(f"{where}: {what} is {shape[1]}x{shape[0]}; expected the camera's {expected[0]}x"
                              f"{expected[1]} ({self._size_source(split)})", tuple(int(n) for n in shape))

    def _check_size(self, where: str, what: str, shape: tuple[int, ...], split: str, scene_id: int) -> None:
        """Refuse an image (H, W[, C]) that is not of the scene's image size, when that size is known."""
        if not self.image_size_known:
            return
        width, height = self._eval_size(split, scene_id)
        if tuple(shape[:2]) != (height, width):
            raise self._size_error(where, what, shape, (width, height), split)

    def _check_scene_image_size(self, split: str, scene_id: int, size: tuple[int, int]) -> None:
        """The cross-file check of :meth:`image_size`: the first image of the scene (its colour or gray
        image and its depth) has the size the registry or camera.json gives. Files that are missing or do
        not decode are left to whoever reads them."""
        if not self.image_size_known:
            return
        try:
            im_ids = self.image_ids(split, scene_id)
        except BopFormatError:
            return  # the scene_camera problem is reported by whoever reads the cameras
        if not im_ids:
            return
        for find in (self.rgb_ref, self.depth_ref):
            try:
                ref = find(split, scene_id, im_ids[0])
            except BopFormatError:
                continue
            got = image_ref_size(ref)
            if got is not None and got != size:
                raise self._size_error(ref.where, "image", (got[1], got[0]), size, split)

    def scene_source(self, split: str, scene_id: int, stem: str) -> str:
        """What messages name for a scene's annotation file (a path, or ``shard.tar:KEY.gt.json``)."""
        return self.store(split).json_source(scene_id, stem + self.annotation_suffix(split, scene_id))

    def has_scene_json(self, split: str, scene_id: int, stem: str) -> bool:
        return self.store(split).has_json(scene_id, stem + self.annotation_suffix(split, scene_id))

    def _scene_json(self, split: str, scene_id: int, stem: str) -> dict[int, Any]:
        data = self.store(split).scene_json(scene_id, stem + self.annotation_suffix(split, scene_id))
        if not isinstance(data, dict):
            raise BopFormatError(f"{self.scene_source(split, scene_id, stem)}: expected an object keyed by image id")
        if stem in _IMAGE_KEYED:
            bad = next((k for k in data if not isinstance(k, int)), None)
            if bad is not None:
                raise BopFormatError(f"{self.scene_source(split, scene_id, stem)}: key {bad!r} is not an image id "
                                     '(expected an object keyed by image id: {"0": ..., "1": ...})')
        return data

    def digest_scene(self, h: Any, split: str, scene_id: int, stems: tuple[str, ...]) -> None:
        """Feed ``h`` the content of a scene's annotation files (name + content, or their absence), for
        cache keys; the same bytes in every layout."""
        suffix = self.annotation_suffix(split, scene_id)
        self.store(split).digest_scene(h, scene_id, [stem + suffix for stem in stems])

    def digest_image(self, h: Any, split: str, scene_id: int, im_id: int, modality: str) -> None:
        """Feed ``h`` one image's file name and bytes (``<absent>`` when it is missing), for cache keys."""
        try:
            find = self.depth_ref if modality == "depth" else self.rgb_ref
            ref = find(split, scene_id, im_id)
        except BopFormatError:
            h.update(f"<no {modality} {scene_id}/{im_id}>".encode())
            return
        h.update(ref.where.rsplit("/", 1)[-1].rsplit(":", 1)[-1].encode() + b"\0")
        h.update(read_ref_bytes(ref))

    def scene_json(self, split: str, scene_id: int, stem: str) -> dict[int, Any]:
        """A scene's annotation file as {im_id: record} (parsed once, cached)."""
        return self._scene_json(split, scene_id, stem)

    def image_ids(self, split: str, scene_id: int) -> list[int]:
        return sorted(self._scene_json(split, scene_id, "scene_camera"))

    def _image_record(self, split: str, scene_id: int, im_id: int, stem: str) -> Any:
        data = self._scene_json(split, scene_id, stem)
        if im_id not in data:
            path = self.scene_source(split, scene_id, stem)
            raise BopFormatError(f"{path}: no entry for image id {im_id} (key '{im_id}')")
        return data[im_id]

    def camera(self, split: str, scene_id: int, im_id: int) -> Camera:
        path = self.scene_source(split, scene_id, "scene_camera")
        rec = self._image_record(split, scene_id, im_id, "scene_camera")
        width, height = self._eval_size(split, scene_id)
        model = None
        if isinstance(rec, dict) and "cam_model" in rec:
            from hipose_bop.cameras import CameraModelError, camera_model_from_bop

            try:
                model = camera_model_from_bop(rec, f"{path}: image {im_id}")
            except CameraModelError as error:
                raise BopFormatError(str(error)) from None
            # A fisheye's K is its pinhole part (crops, pictures); its projection is model.project.
            K = model.K if model.K is not None else np.array(
                [[model.fx, 0.0, model.cx], [0.0, model.fy, model.cy], [0.0, 0.0, 1.0]])
            if self.image_size_known and (model.width, model.height) != (width, height):
                raise self._size_error(f"{path}: key '{im_id}/cam_model/image_width, image_height'", "the camera",
                                       (int(model.height or 0), int(model.width or 0)), (width, height), split)
        else:
            K = _numbers(path, f"{im_id}/cam_K", _require(path, rec, "cam_K", f"image {im_id}"), 9).reshape(3, 3)
            K = check_cam_K(K, path, f"{im_id}/cam_K")
        # BOP requires depth_scale for images with depth; the toolkit reads it only where it loads depth
        # (VSD, GT info), so a record without one (HOT3D's) is fine until then (depth_mm refuses).
        depth_scale = (check_depth_scale(rec["depth_scale"], path, f"{im_id}/depth_scale")
                       if "depth_scale" in rec else None)
        return Camera(K=K, depth_scale=depth_scale, width=width, height=height,
                      model=None if model is None or model.is_pinhole else model)

    def gt(self, split: str, scene_id: int, im_id: int) -> list[GtInstance]:
        path = self.scene_source(split, scene_id, "scene_gt")
        records = self._image_record(split, scene_id, im_id, "scene_gt")
        if not isinstance(records, list):
            raise BopFormatError(f"{path}: image {im_id} must map to a list of GT instances")
        out = []
        for idx, rec in enumerate(records):
            where = f"image {im_id} instance {idx}"
            R = _numbers(path, f"{im_id}/{idx}/cam_R_m2c", _require(path, rec, "cam_R_m2c", where), 9)
            t = _numbers(path, f"{im_id}/{idx}/cam_t_m2c", _require(path, rec, "cam_t_m2c", where), 3)
            obj_id = _require(path, rec, "obj_id", where)
            if not isinstance(obj_id, int) or isinstance(obj_id, bool) or obj_id < 0:
                raise BopFormatError(
                    f"{path}: key '{im_id}/{idx}/obj_id' must be a non-negative integer; got {obj_id!r}")
            out.append(GtInstance(obj_id, R.reshape(3, 3), t))
        return out

    def gt_info(self, split: str, scene_id: int, im_id: int) -> list[GtInfo]:
        path = self.scene_source(split, scene_id, "scene_gt_info")
        records = self._image_record(split, scene_id, im_id, "scene_gt_info")
        if not isinstance(records, list):
            raise BopFormatError(f"{path}: image {im_id} must map to a list of GT-info records")
        out = []
        for idx, rec in enumerate(records):
            where = f"image {im_id} instance {idx}"
            fields = {k: _require(path, rec, k, where) for k in (
                "bbox_obj", "bbox_visib", "px_count_all", "px_count_valid", "px_count_visib", "visib_fract")}
            key = f"{im_id}/{idx}"
            out.append(
                GtInfo(
                    bbox_obj=_box(path, f"{key}/bbox_obj", fields["bbox_obj"]),
                    bbox_visib=_box(path, f"{key}/bbox_visib", fields["bbox_visib"]),
                    px_count_all=_count(path, f"{key}/px_count_all", fields["px_count_all"]),
                    px_count_valid=_count(path, f"{key}/px_count_valid", fields["px_count_valid"]),
                    px_count_visib=_count(path, f"{key}/px_count_visib", fields["px_count_visib"]),
                    visib_fract=_fraction(path, f"{key}/visib_fract", fields["visib_fract"]),
                )
            )
        return out

    def has_gt_info(self, split: str, scene_id: int) -> bool:
        return self.has_scene_json(split, scene_id, "scene_gt_info")

    # ---------------------------------------------------------------- images
    def _find_image(self, split: str, scene_id: int, folder: str, im_id: int, exts: tuple[str, ...]) -> ImageRef:
        return self.store(split).find_image(scene_id, im_id, folder, exts)

    def _exts(self, split: str, scene_id: int, modality: str, fallbacks: tuple[str, ...]) -> tuple[str, ...]:
        """The registry's extension of a modality first, then the other BOP extensions."""
        _, split_type = parse_split_folder(split)
        stream = self.eval_stream(split, scene_id)
        try:
            first = self.entry.image_ext(modality, split_type, stream[0] if stream else None)
        except KeyError:
            return fallbacks
        return (first, *(e for e in fallbacks if e != first))

    def rgb_ref(self, split: str, scene_id: int, im_id: int) -> ImageRef:
        """The colour (or, for gray datasets and streams, gray) image the evaluation reads."""
        modality = self.eval_modality(split, scene_id)
        folder = self.image_folder(split, scene_id, modality)
        return self._find_image(split, scene_id, folder, im_id,
                                self._exts(split, scene_id, modality, (".png", ".jpg", ".jpeg", ".tif")))

    def rgb(self, split: str, scene_id: int, im_id: int) -> NDArray[np.uint8]:
        """RGB image (H, W, 3) uint8 (gray datasets give 3 equal channels). An image that is not 8-bit, or
        (when the image size is known) not of the camera's size, is refused naming the file."""
        try:
            ref = self.rgb_ref(split, scene_id, im_id)
        except BopFormatError:
            if self.entry.is_multi_sensor or not self.store(split).has_folder(scene_id, "gray"):
                raise  # names rgb/: a gray/ fallback that does not exist would mislead
            ref = self._find_image(split, scene_id, "gray", im_id,
                                   self._exts(split, scene_id, "gray", (".png", ".tif", ".jpg")))
        image = self.store(split).read_image(ref)
        if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (3, 4)):
            raise BopFormatError(f"{ref.where}: colour/gray image is {image.dtype} of shape {image.shape}; expected "
                                 "an 8-bit (uint8) RGB, RGBA or gray image")
        self._check_size(ref.where, "image", image.shape, split, scene_id)
        if image.ndim == 2:
            image = np.repeat(image[..., None], 3, axis=2)
        return np.ascontiguousarray(image[..., :3])

    def depth_ref(self, split: str, scene_id: int, im_id: int) -> ImageRef:
        if not self.has_depth(split, scene_id):
            raise BopFormatError(f"{self.scene_path(split, scene_id)}: dataset {self.name} has no depth images "
                                 "in this scene's evaluation stream")
        folder = self.image_folder(split, scene_id, "depth")
        return self._find_image(split, scene_id, folder, im_id, self._exts(split, scene_id, "depth", (".png", ".tif")))

    def depth_mm(self, split: str, scene_id: int, im_id: int) -> NDArray[np.float32]:
        """Depth (H, W) float32 in mm = raw × depth_scale (0 = no measurement). Refused, naming the file:
        a ``scene_camera`` record without ``depth_scale`` (BOP requires it for images with depth), a depth
        image that is not single-channel uint16 (float32 also for a TIFF), and, when the image size is
        known (a registry dataset or a ``camera.json``), a depth image of another size: VSD and the GT
        masks would compare pixels of different cameras."""
        camera = self.camera(split, scene_id, im_id)
        if camera.depth_scale is None:
            raise BopFormatError(f"{self.scene_source(split, scene_id, 'scene_camera')}: image {im_id} is missing key "
                                 "'depth_scale' (BOP requires it for images with depth: raw depth x depth_scale = mm)")
        ref = self.depth_ref(split, scene_id, im_id)
        depth = self.store(split).read_depth(ref, camera.depth_scale)
        self._check_size(ref.where, "depth image", depth.shape, split, scene_id)
        return depth

    def rgb_path(self, split: str, scene_id: int, im_id: int) -> Path:
        """The file of :meth:`rgb_ref` (scenewise and imagewise splits; a shard member has no file)."""
        return _file_of(self.rgb_ref(split, scene_id, im_id))

    def depth_path(self, split: str, scene_id: int, im_id: int) -> Path:
        """The file of :meth:`depth_ref` (scenewise and imagewise splits; a shard member has no file)."""
        return _file_of(self.depth_ref(split, scene_id, im_id))

    def mask_folder(self, split: str, scene_id: int, visible: bool = False) -> str:
        """``mask``/``mask_visib`` with the evaluation stream's suffix (``mask_visib_photoneo``)."""
        return ("mask_visib" if visible else "mask") + self.annotation_suffix(split, scene_id)

    def mask_path(self, split: str, scene_id: int, im_id: int, gt_idx: int, visible: bool = False) -> Path:
        folder = self.mask_folder(split, scene_id, visible)
        return self.scene_path(split, scene_id) / folder / f"{im_id:06d}_{gt_idx:06d}.png"

    def mask(self, split: str, scene_id: int, im_id: int, gt_idx: int, visible: bool = False) -> NDArray[np.bool_]:
        """One GT instance's mask (H, W) bool; when the image size is known, a mask of another size is
        refused naming the file (COCO GT and the validation would compare pixels of different cameras)."""
        store = self.store(split)
        folder = self.mask_folder(split, scene_id, visible)
        mask = store.mask(scene_id, im_id, gt_idx, folder)
        self._check_size(store.mask_source(scene_id, im_id, gt_idx, folder), "mask", mask.shape, split, scene_id)
        return mask

    def has_masks(self, split: str, scene_id: int, visible: bool = False) -> bool:
        return self.store(split).has_masks(scene_id, self.mask_folder(split, scene_id, visible))

    # ---------------------------------------------------------------- targets
    def targets_path(self, filename: str) -> Path:
        """Where a targets file is read from: ``<root>/<name>/`` as the BOP toolkit reads it (its
        ``base_path`` is set before ``hbs`` is mapped to ``hb/``), when the file is there; else the
        dataset folder."""
        own = self.root / self.name / filename
        return own if own.is_file() else self.path / filename

    def targets_bop19(self, filename: str = "test_targets_bop19.json") -> list[Target]:
        path = self.targets_path(filename)
        data = load_json(path)
        if not isinstance(data, list):
            raise BopFormatError(f"{path}: expected a list of {{scene_id, im_id, obj_id, inst_count}}")
        out = []
        for idx, rec in enumerate(data):
            where = f"target {idx}"
            ids = []
            for key in ("scene_id", "im_id", "obj_id"):
                value = _require(path, rec, key, where)
                if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                    raise BopFormatError(f"{path}: {where} key '{key}' must be a non-negative integer; got {value!r}")
                ids.append(value)
            count = check_positive_int(_require(path, rec, "inst_count", where), path, f"[{idx}]/inst_count")
            out.append(Target(scene_id=ids[0], im_id=ids[1], obj_id=ids[2], inst_count=count))
        return out
