"""Reader for BOP datasets in the scene-wise layout (bop_toolkit ``docs/bop_datasets_format.md``).

``BopDataset(root, name)`` reads ``root/name/``: models (``models/``, ``models_eval/``), their
``models_info.json``, any split (``test``, ``train_pbr``, ``test_primesense`` ...) with
``scene_camera.json``, ``scene_gt.json``, ``scene_gt_info.json``, images and masks, and
``test_targets_bop19.json``. JSON files are parsed once per scene and cached; images load lazily.
Malformed input raises :class:`BopFormatError` naming the file, the key and the expected form.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipose_bop.data.io import BopFormatError, load_depth_png, load_image, load_json
from hipose_bop.data.params import DatasetParams, get_dataset_params

__all__ = [
    "BopDataset",
    "Camera",
    "ContinuousSymmetry",
    "GtInfo",
    "GtInstance",
    "Mesh",
    "ModelInfo",
    "Target",
    "parse_model_info",
    "load_mesh",
]


@dataclass(frozen=True)
class Camera:
    """Intrinsics of one image: K (3, 3), depth_scale (raw depth × scale = mm), image size."""

    K: NDArray[np.float64]
    depth_scale: float
    width: int
    height: int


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


def _numbers(path: Path, key: str, value: Any, count: int) -> NDArray[np.float64]:
    try:
        array = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as error:
        raise BopFormatError(f"{path}: key '{key}' must be {count} numbers; got {value!r}") from error
    if array.size != count:
        raise BopFormatError(f"{path}: key '{key}' must be {count} numbers; got {array.size}")
    return array


def _require(path: Path, record: Any, key: str, where: str) -> Any:
    if not isinstance(record, dict) or key not in record:
        raise BopFormatError(f"{path}: {where} is missing key '{key}'")
    return record[key]


def parse_model_info(path: Path, obj_id: int, record: dict[str, Any]) -> ModelInfo:
    """Parse one ``models_info.json`` entry (``path`` is only used in error messages)."""
    where = f"object {obj_id}"
    diameter = float(_require(path, record, "diameter", where))
    min_xyz = np.array([float(_require(path, record, f"min_{a}", where)) for a in "xyz"])
    size_xyz = np.array([float(_require(path, record, f"size_{a}", where)) for a in "xyz"])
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
    from plyfile import PlyData

    vertex = PlyData.read(str(path))["vertex"]
    names = vertex.data.dtype.names or ()
    if not {"nx", "ny", "nz"} <= set(names):
        return None
    return np.stack([vertex["nx"], vertex["ny"], vertex["nz"]], axis=1).astype(np.float64)


def load_mesh(path: str | Path) -> Mesh:
    """Load a BOP PLY (or any mesh trimesh reads) without reordering or merging vertices."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise BopFormatError(f"{path}: model file not found")
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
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


class BopDataset:
    """One BOP dataset under a datasets root: ``BopDataset(root, "lmo")`` reads ``root/lmo``."""

    def __init__(self, root: str | Path, name: str) -> None:
        self.root = Path(root)
        self.name = name
        self.path = self.root / name
        if not self.path.is_dir():
            raise BopFormatError(f"{self.path}: dataset folder not found (datasets root {self.root}, name {name})")
        self.params: DatasetParams = get_dataset_params(name, self.path)

    def __repr__(self) -> str:
        return f"BopDataset(root={str(self.root)!r}, name={self.name!r})"

    # ---------------------------------------------------------------- models
    def models_dir(self, kind: str = "eval") -> Path:
        if kind not in ("eval", "full"):
            raise ValueError(f"model kind must be 'eval' or 'full'; got {kind!r}")
        sub = "models_eval" if kind == "eval" else "models"
        if self.name == "tless" and kind == "full" and not (self.path / sub).is_dir():
            sub = "models_cad"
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

    def dataset_camera(self) -> Camera:
        """The dataset-level ``camera*.json`` (fx, fy, cx, cy, width, height[, depth_scale])."""
        path = self.path / self.params.camera_file
        rec = load_json(path)
        try:
            fx, fy, cx, cy = (float(rec[k]) for k in ("fx", "fy", "cx", "cy"))
            width, height = int(rec["width"]), int(rec["height"])
        except KeyError as error:
            raise BopFormatError(f"{path}: missing key {error} (expected fx, fy, cx, cy, width, height)") from error
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return Camera(K=K, depth_scale=float(rec.get("depth_scale", 1.0)), width=width, height=height)

    # ---------------------------------------------------------------- splits and scenes
    def split_path(self, split: str) -> Path:
        return self.path / split

    def scene_path(self, split: str, scene_id: int) -> Path:
        return self.split_path(split) / f"{scene_id:06d}"

    def scene_ids(self, split: str) -> list[int]:
        path = self.split_path(split)
        if not path.is_dir():
            raise BopFormatError(f"{path}: split folder not found")
        return sorted(int(p.name) for p in path.iterdir() if p.is_dir() and p.name.isdigit())

    @functools.lru_cache(maxsize=64)  # noqa: B019
    def _scene_json(self, split: str, scene_id: int, filename: str) -> dict[int, Any]:
        path = self.scene_path(split, scene_id) / filename
        data = load_json(path, keys_to_int=True)
        if not isinstance(data, dict):
            raise BopFormatError(f"{path}: expected an object keyed by image id")
        return data

    def image_ids(self, split: str, scene_id: int) -> list[int]:
        return sorted(self._scene_json(split, scene_id, "scene_camera.json"))

    def _image_record(self, split: str, scene_id: int, im_id: int, filename: str) -> Any:
        data = self._scene_json(split, scene_id, filename)
        if im_id not in data:
            path = self.scene_path(split, scene_id) / filename
            raise BopFormatError(f"{path}: no entry for image id {im_id} (key '{im_id}')")
        return data[im_id]

    def camera(self, split: str, scene_id: int, im_id: int) -> Camera:
        path = self.scene_path(split, scene_id) / "scene_camera.json"
        rec = self._image_record(split, scene_id, im_id, "scene_camera.json")
        K = _numbers(path, f"{im_id}/cam_K", _require(path, rec, "cam_K", f"image {im_id}"), 9).reshape(3, 3)
        depth_scale = float(rec.get("depth_scale", 1.0))
        width, height = self.params.im_size
        if split.startswith("train") and self.params.train_pbr_im_size is not None:
            width, height = self.params.train_pbr_im_size
        return Camera(K=K, depth_scale=depth_scale, width=width, height=height)

    def gt(self, split: str, scene_id: int, im_id: int) -> list[GtInstance]:
        path = self.scene_path(split, scene_id) / "scene_gt.json"
        records = self._image_record(split, scene_id, im_id, "scene_gt.json")
        if not isinstance(records, list):
            raise BopFormatError(f"{path}: image {im_id} must map to a list of GT instances")
        out = []
        for idx, rec in enumerate(records):
            where = f"image {im_id} instance {idx}"
            R = _numbers(path, f"{im_id}/{idx}/cam_R_m2c", _require(path, rec, "cam_R_m2c", where), 9)
            t = _numbers(path, f"{im_id}/{idx}/cam_t_m2c", _require(path, rec, "cam_t_m2c", where), 3)
            out.append(GtInstance(int(_require(path, rec, "obj_id", where)), R.reshape(3, 3), t))
        return out

    def gt_info(self, split: str, scene_id: int, im_id: int) -> list[GtInfo]:
        path = self.scene_path(split, scene_id) / "scene_gt_info.json"
        records = self._image_record(split, scene_id, im_id, "scene_gt_info.json")
        out = []
        for idx, rec in enumerate(records):
            where = f"image {im_id} instance {idx}"
            fields = {k: _require(path, rec, k, where) for k in (
                "bbox_obj", "bbox_visib", "px_count_all", "px_count_valid", "px_count_visib", "visib_fract")}
            out.append(
                GtInfo(
                    bbox_obj=tuple(int(v) for v in _numbers(path, f"{im_id}/{idx}/bbox_obj", fields["bbox_obj"], 4)),
                    bbox_visib=tuple(
                        int(v) for v in _numbers(path, f"{im_id}/{idx}/bbox_visib", fields["bbox_visib"], 4)
                    ),
                    px_count_all=int(fields["px_count_all"]),
                    px_count_valid=int(fields["px_count_valid"]),
                    px_count_visib=int(fields["px_count_visib"]),
                    visib_fract=float(fields["visib_fract"]),
                )
            )
        return out

    def has_gt_info(self, split: str, scene_id: int) -> bool:
        return (self.scene_path(split, scene_id) / "scene_gt_info.json").is_file()

    # ---------------------------------------------------------------- images
    def _find_image(self, split: str, scene_id: int, folder: str, im_id: int, exts: tuple[str, ...]) -> Path:
        base = self.scene_path(split, scene_id) / folder
        for ext in exts:
            candidate = base / f"{im_id:06d}{ext}"
            if candidate.is_file():
                return candidate
        raise BopFormatError(f"{base}/{im_id:06d}{{{','.join(exts)}}}: image file not found")

    def rgb_path(self, split: str, scene_id: int, im_id: int) -> Path:
        return self._find_image(split, scene_id, "rgb", im_id, (".png", ".jpg", ".jpeg"))

    def rgb(self, split: str, scene_id: int, im_id: int) -> NDArray[np.uint8]:
        """RGB image (H, W, 3) uint8 (gray datasets give 3 equal channels)."""
        try:
            path = self.rgb_path(split, scene_id, im_id)
        except BopFormatError:
            path = self._find_image(split, scene_id, "gray", im_id, (".png", ".tif", ".jpg"))
        image = load_image(path)
        if image.ndim == 2:
            image = np.repeat(image[..., None], 3, axis=2)
        return np.ascontiguousarray(image[..., :3]).astype(np.uint8)

    def depth_path(self, split: str, scene_id: int, im_id: int) -> Path:
        return self._find_image(split, scene_id, "depth", im_id, (".png", ".tif"))

    def depth_mm(self, split: str, scene_id: int, im_id: int) -> NDArray[np.float32]:
        """Depth (H, W) float32 in mm = raw × depth_scale (0 = no measurement)."""
        camera = self.camera(split, scene_id, im_id)
        return load_depth_png(self.depth_path(split, scene_id, im_id), camera.depth_scale)

    def mask_path(self, split: str, scene_id: int, im_id: int, gt_idx: int, visible: bool = False) -> Path:
        folder = "mask_visib" if visible else "mask"
        return self.scene_path(split, scene_id) / folder / f"{im_id:06d}_{gt_idx:06d}.png"

    def mask(self, split: str, scene_id: int, im_id: int, gt_idx: int, visible: bool = False) -> NDArray[np.bool_]:
        image = load_image(self.mask_path(split, scene_id, im_id, gt_idx, visible))
        return image > 0 if image.ndim == 2 else image[..., 0] > 0

    # ---------------------------------------------------------------- targets
    def targets_bop19(self, filename: str = "test_targets_bop19.json") -> list[Target]:
        path = self.path / filename
        data = load_json(path)
        if not isinstance(data, list):
            raise BopFormatError(f"{path}: expected a list of {{scene_id, im_id, obj_id, inst_count}}")
        out = []
        for idx, rec in enumerate(data):
            where = f"target {idx}"
            out.append(
                Target(
                    scene_id=int(_require(path, rec, "scene_id", where)),
                    im_id=int(_require(path, rec, "im_id", where)),
                    obj_id=int(_require(path, rec, "obj_id", where)),
                    inst_count=int(_require(path, rec, "inst_count", where)),
                )
            )
        return out
