"""Convert a BOP split between layouts, writing what the BOP toolkit's converters write.

- :func:`convert_scenewise_to_imagewise` (toolkit ``bop_toolkit_lib/dataset/convert_scenewise_to_imagewise.py``):
  per image ``KEY.camera.json``, ``KEY.gt.json``, ``KEY.gt_info.json`` (records re-serialised as the
  toolkit does: ``cam_K``, ``cam_R_w2c``, ``cam_t_w2c``, ``cam_R_m2c``, ``cam_t_m2c`` and
  ``cam_model.projection_params`` become float lists, ``obj_bb`` ints; ``inout.save_json``'s text
  layout), ``KEY.mask.json`` / ``KEY.mask_visib.json`` (COCO RLE per GT index) and the images copied
  byte for byte (``KEY.rgb.png``, ``KEY.gray.tif``, ``KEY.depth.png``), ``KEY = {scene:06d}_{im:06d}``.
- :func:`convert_imagewise_to_webdataset` (toolkit ``convert_imagewise_to_webdataset.py``):
  ``shard-{n:06d}.tar`` holding each key's files as members ``KEY.<part><ext>`` (in name order, mode
  0444, owner ``bigdata``), a new shard after ``max_images_per_shard`` images or 3e9 bytes of member
  data, and ``key_to_shard.json`` ({key: shard number}, one line).

Where the toolkit's converters work, the files are the same bytes (``tests/fixtures/layout_oracle``
holds the toolkit's digests), except:

- a mask whose first pixel (top-left) is set gets the leading 0 run that COCO RLE requires: the
  toolkit tests ``pixel == 1`` on 0/255 PNGs and drops it, so its own reader decodes that mask inverted;
- keys are written in sorted order (``shuffle`` shuffles them with ``np.random.RandomState(seed)``);
  the toolkit iterates a ``set``, so its order changes with ``PYTHONHASHSEED``;
- tar members carry mtime 0 (shards are byte-reproducible) instead of the write time, and the last
  shard is closed properly (the toolkit never closes its writer: its last shard lacks the
  end-of-archive blocks).

Where the toolkit fails or drops data, these converters keep it: every JSON ``scene_*.json`` keyed by
image id is converted (sensor streams ``scene_gt_photoneo.json`` -> ``KEY.gt_photoneo.json``), every
image and mask folder (``rgb_photoneo/`` -> ``KEY.rgb_photoneo.png``, ``mask_visib_photoneo/`` ->
``KEY.mask_visib_photoneo.json``), a missing ``scene_gt*.json`` or image is skipped, an image without
GT gets ``{}`` masks, and every shard holds all of a key's files (the toolkit picks the members of
every key from the first key's files and packs only ``rgb.png|jpg``, ``depth.png``, ``gray.tiff`` and
the JSONs: it drops ``gray.tif`` and fails on a split mixing PNG and JPEG rgb). Masks are keyed by the
GT index of their file name (the toolkit numbers the files it finds).

Every converter builds its output in a stage folder beside the destination and swaps it in whole
(:func:`hipose_bop.atomic.atomic_folder`): an interrupted conversion leaves no partial output, and an
existing destination stays as it was until the new one is complete.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import tarfile
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from hipose_bop.atomic import atomic_folder
from hipose_bop.data.io import BopFormatError, dumps_strict, ensure_writable_dir, load_image, read_text
from hipose_bop.data.stores import (
    KEY_TO_SHARD,
    SHARD_PATTERN,
    detect_layout,
    image_key,
    mask_to_rle,
    parse_image_key,
)

__all__ = [
    "CONVERSIONS",
    "DEFAULT_OUTPUT_SUFFIX",
    "ConvertResult",
    "convert_imagewise_to_webdataset",
    "convert_scenewise_to_imagewise",
    "convert_split",
    "default_output_dir",
    "toolkit_json_text",
]

MAX_IMAGES_PER_SHARD = 1000  # the toolkit's --maxcount default
MAX_SHARD_BYTES = 3e9  # webdataset.ShardWriter's maxsize default (member data bytes)
TAR_MODE, TAR_OWNER = 0o444, "bigdata"  # webdataset.TarWriter's defaults
# The toolkit's converter help: ``--output ./ycbv/train_pbr_imwise`` and ``./ycbv/train_pbr_web``.
DEFAULT_OUTPUT_SUFFIX = {"imagewise": "_imwise", "webdataset": "_web"}

_CAMERA_SHAPES = {"cam_K": (3, 3), "cam_R_w2c": (3, 3), "cam_t_w2c": (3, 1)}
_GT_SHAPES = {"cam_R_m2c": (3, 3), "cam_t_m2c": (3, 1)}
_MASK_FILE = re.compile(r"(\d+)_(\d+)\.png")


@dataclass(frozen=True)
class ConvertResult:
    """What a conversion wrote: the split folder, its layout, images, files (or members) and shards."""

    path: Path
    layout: str
    images: int
    files: int
    shards: int = 0


# ------------------------------------------------------------------------------------ JSON as the toolkit


def toolkit_json_text(content: Any, where: str, key: str = "") -> str:
    """The text ``bop_toolkit_lib.inout.save_json`` writes for ``content``: a dict as ``{\\n  "k": v,\\n ...}``
    with items in key order, a list as ``[\\n  v,\\n ...]``, each value ``json.dumps(v, sort_keys=True)``.
    Always strict JSON: a non-finite number raises BopFormatError naming ``where`` (the source file) and
    the key (``key`` is where ``content`` sits in that file, e.g. the image id)."""

    def dump(value: Any, sub: str) -> str:
        path = f"{key}/{sub}" if key and sub else (key or sub)
        try:
            return dumps_strict(value, nonfinite="error", where=f"{where}: key {path}", sort_keys=True)
        except (TypeError, ValueError) as error:
            message = str(error)
            raise BopFormatError(message if message.startswith(where) else f"{where}: key {path}: {message}") from None

    if isinstance(content, dict):
        try:
            items = sorted(content.items(), key=lambda kv: kv[0])
        except TypeError:
            raise BopFormatError(f"{where}: keys mix numbers and names; expected one kind") from None
        return "{\n" + ",\n".join(f'  "{k}": {dump(v, str(k))}' for k, v in items) + ("\n}" if items else "}")
    if isinstance(content, list):
        return "[\n" + ",\n".join(f"  {dump(v, f'{i}')}" for i, v in enumerate(content)) + ("\n]" if content else "]")
    return dump(content, "")


def _toolkit_keys(obj: dict[str, Any]) -> dict[Any, Any]:
    # ``inout.load_json(keys_to_int=True)`` converts digit keys of every object, nested ones too.
    return {int(k) if k.lstrip("-").isdigit() else k: v for k, v in obj.items()}


def _load_toolkit_json(path: Path) -> Any:
    text = read_text(path, "JSON file")
    try:
        return json.loads(text[1:] if text.startswith("\ufeff") else text, object_hook=_toolkit_keys)
    except json.JSONDecodeError as error:
        raise BopFormatError(f"{path}:{error.lineno}:{error.colno}: not valid JSON ({error.msg}); "
                             "expected a JSON document") from None


def _floats(value: Any, shape: tuple[int, int] | None, path: Path, key: str) -> list[float]:
    """``np.array(value, np.float64)`` reshaped to ``shape`` (any shape when None), as a flat list."""
    try:
        array = np.asarray(value, dtype=np.float64)
        return list((array if shape is None else array.reshape(shape)).ravel().tolist())
    except (TypeError, ValueError):
        count = "numbers" if shape is None else f"{shape[0] * shape[1]} numbers"
        raise BopFormatError(f"{path}: key '{key}' must be {count}; got {value!r}") from None


def _camera_record(rec: Any, path: Path, im_id: int) -> dict[str, Any]:
    """A scene_camera record as the toolkit writes it per image (``_camera_as_numpy`` + ``_camera_as_json``)."""
    if not isinstance(rec, dict):
        raise BopFormatError(f"{path}: key '{im_id}' must be a camera record (a JSON object); got {rec!r}")
    if "cam_K" in rec and "cam_model" in rec:
        raise BopFormatError(f"{path}: image {im_id} has both 'cam_K' and 'cam_model'; expected one of them")
    out = dict(rec)
    for key, shape in _CAMERA_SHAPES.items():
        if key in out:
            out[key] = _floats(out[key], shape, path, f"{im_id}/{key}")
    if "cam_model" in out:
        model = out["cam_model"]
        if not isinstance(model, dict) or "projection_params" not in model:
            raise BopFormatError(f"{path}: key '{im_id}/cam_model' must be an object with 'projection_params'")
        out["cam_model"] = {**model, "projection_params": _floats(model["projection_params"], None, path,
                                                                  f"{im_id}/cam_model/projection_params")}
    return out


def _gt_records(recs: Any, path: Path, im_id: int) -> list[dict[str, Any]]:
    """A scene_gt / scene_gt_info list as the toolkit writes it per image (``_gt_as_json``)."""
    if not isinstance(recs, list):
        raise BopFormatError(f"{path}: key '{im_id}' must be a list of GT records; got {type(recs).__name__}")
    out = []
    for idx, rec in enumerate(recs):
        if not isinstance(rec, dict):
            raise BopFormatError(f"{path}: key '{im_id}/{idx}' must be a GT record (a JSON object); got {rec!r}")
        rec = dict(rec)
        for key, shape in _GT_SHAPES.items():
            if key in rec:
                rec[key] = _floats(rec[key], shape, path, f"{im_id}/{idx}/{key}")
        if "obj_bb" in rec:
            try:
                rec["obj_bb"] = [int(v) for v in rec["obj_bb"]]
            except (TypeError, ValueError):
                raise BopFormatError(f"{path}: key '{im_id}/{idx}/obj_bb' must be numbers; got {rec['obj_bb']!r}") \
                    from None
        out.append(rec)
    return out


# ------------------------------------------------------------------------------------ scene-wise -> imagewise


def _is_mask_folder(name: str) -> bool:
    return name in ("mask", "mask_visib") or name.startswith("mask_")


def _per_image_json_stems(scene: Path) -> list[str]:
    """The scene's JSON files keyed by image id (``scene_camera*``, ``scene_gt*``; not ``scene_gt_coco*``)."""
    return sorted(p.stem for p in scene.glob("scene_*.json")
                  if p.is_file() and not p.stem.startswith("scene_gt_coco"))


def _convert_scene(scene: Path, scene_id: int, out: Path) -> tuple[int, int]:
    """Write one scene's imagewise files into ``out``; returns (images, files)."""
    stems = _per_image_json_stems(scene)
    camera_stems = [s for s in stems if s == "scene_camera" or s.startswith("scene_camera_")]
    if not camera_stems:
        raise BopFormatError(f"{scene}/scene_camera.json: JSON file not found (a scene needs scene_camera.json or "
                             "scene_camera_<sensor>.json)")
    image_ids: set[int] = set()
    files = 0
    for stem in stems:
        path = scene / f"{stem}.json"
        data = _load_toolkit_json(path)
        if not isinstance(data, dict):
            raise BopFormatError(f"{path}: expected an object keyed by image id")
        is_camera = stem in camera_stems
        part = stem[len("scene_"):]
        for im_id, rec in data.items():
            if not isinstance(im_id, int) or im_id < 0:
                raise BopFormatError(f"{path}: key '{im_id}' is not an image id (expected a non-negative integer)")
            content: Any = _camera_record(rec, path, im_id) if is_camera else _gt_records(rec, path, im_id)
            name = f"{image_key(scene_id, im_id)}.{part}.json"
            (out / name).write_text(toolkit_json_text(content, str(path), str(im_id)))
            files += 1
            if is_camera:
                image_ids.add(im_id)
    folders = sorted(p for p in scene.iterdir() if p.is_dir())
    for folder in folders:
        names = sorted(p.name for p in folder.iterdir() if p.is_file())
        if _is_mask_folder(folder.name):
            by_image: dict[int, list[tuple[int, str]]] = {}
            for name in names:
                match = _MASK_FILE.fullmatch(name)
                if match:
                    by_image.setdefault(int(match.group(1)), []).append((int(match.group(2)), name))
            for im_id in sorted(image_ids):
                masks = {gt_idx: mask_to_rle(_binary(load_image(folder / name)))
                         for gt_idx, name in sorted(by_image.get(im_id, []))}
                target = out / f"{image_key(scene_id, im_id)}.{folder.name}.json"
                target.write_text(toolkit_json_text(masks, str(folder), f"{im_id:06d}_*.png"))
                files += 1
            continue
        by_stem: dict[str, list[str]] = {}
        for name in names:
            by_stem.setdefault(name.split(".", 1)[0], []).append(name)
        for im_id in sorted(image_ids):
            for name in by_stem.get(f"{im_id:06d}", []):
                suffix = name[len(f"{im_id:06d}"):]
                shutil.copyfile(folder / name, out / f"{image_key(scene_id, im_id)}.{folder.name}{suffix}")
                files += 1
    return len(image_ids), files


def _binary(image: Any) -> Any:
    return image > 0 if image.ndim == 2 else image[..., 0] > 0


def _check_paths(src: Path, dst: Path, layout: str) -> None:
    found = detect_layout(src)
    if found != layout:
        raise BopFormatError(f"{src}: the split is {found}; expected a {layout} split")
    s, d = src.resolve(), dst.resolve()
    if s == d or s.is_relative_to(d) or d.is_relative_to(s):
        raise ValueError(f"{dst}: the output folder must lie outside the source split {src} (and not hold it)")
    ensure_writable_dir(dst, "output folder")


def convert_scenewise_to_imagewise(src_split_dir: str | os.PathLike[str], dst_split_dir: str | os.PathLike[str],
                                   *, scene_ids: Sequence[int] | None = None, progress: bool = True) -> ConvertResult:
    """Write the imagewise form of a scene-wise split (all scenes, or ``scene_ids``) into
    ``dst_split_dir``, replacing it whole when the conversion is complete."""
    src, dst = Path(src_split_dir), Path(dst_split_dir)
    _check_paths(src, dst, "scenewise")
    available = sorted(int(p.name) for p in src.iterdir() if p.is_dir() and p.name.isdigit())
    wanted = available if scene_ids is None else sorted(set(scene_ids))
    missing = sorted(set(wanted) - set(available))
    if missing:
        raise BopFormatError(f"{src}: no scene folder for scene id(s) {missing}; it has {available}")
    images = files = 0
    with atomic_folder(dst) as stage:
        for scene_id in tqdm(wanted, desc="scenewise -> imagewise", unit="scene", disable=not progress):
            n_images, n_files = _convert_scene(src / f"{scene_id:06d}", scene_id, stage)
            images += n_images
            files += n_files
    return ConvertResult(dst, "imagewise", images, files)


# ------------------------------------------------------------------------------------ imagewise -> webdataset


class _ShardWriter:
    """``shard-%06d.tar`` files like ``webdataset.ShardWriter(maxcount, maxsize)`` writes them: a new shard
    before a sample once the current one holds ``max_images`` samples or ``max_bytes`` of member data."""

    def __init__(self, folder: Path, max_images: int, max_bytes: float) -> None:
        self.folder, self.max_images, self.max_bytes = folder, max_images, max_bytes
        self.number = -1
        self.count = 0
        self.size = 0
        self.tar: tarfile.TarFile | None = None
        self._next()

    def _next(self) -> None:
        self.close()
        self.number += 1
        self.tar = tarfile.open(self.folder / (SHARD_PATTERN % self.number), "w", format=tarfile.PAX_FORMAT)
        self.count = self.size = 0

    def write(self, members: list[tuple[str, bytes]]) -> int:
        """Write one sample (its members in the given order); returns the shard number it went to."""
        if self.count >= self.max_images or self.size >= self.max_bytes:
            self._next()
        assert self.tar is not None
        for name, data in members:
            info = tarfile.TarInfo(name)
            info.size, info.mtime, info.mode = len(data), 0, TAR_MODE
            info.uname = info.gname = TAR_OWNER
            self.tar.addfile(info, _BytesReader(data))
            self.size += len(data)
        self.count += 1
        return self.number

    def close(self) -> None:
        if self.tar is not None:
            self.tar.close()
            self.tar = None


class _BytesReader:
    """The minimal file object ``TarFile.addfile`` reads a member's data from."""

    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    def read(self, size: int = -1) -> bytes:
        end = len(self.data) if size < 0 else self.pos + size
        chunk = self.data[self.pos:end]
        self.pos += len(chunk)
        return chunk


def _imagewise_keys(src: Path) -> dict[str, list[str]]:
    """key -> the key's file names (sorted) of an imagewise folder; files that are not ``KEY.*`` are left out."""
    keys: dict[str, list[str]] = {}
    with os.scandir(src) as entries:
        for entry in entries:
            key = entry.name.split(".", 1)[0]
            if "." in entry.name and parse_image_key(key) is not None and entry.is_file():
                keys.setdefault(key, []).append(entry.name)
    return {key: sorted(names) for key, names in keys.items()}


def _key_order(key: str) -> tuple[int, int, str]:
    ids = parse_image_key(key)
    assert ids is not None
    return ids[0], ids[1], key


def convert_imagewise_to_webdataset(src_split_dir: str | os.PathLike[str], dst_split_dir: str | os.PathLike[str],
                                    max_images_per_shard: int = MAX_IMAGES_PER_SHARD, *,
                                    max_shard_bytes: float = MAX_SHARD_BYTES, shuffle: bool = False, seed: int = 0,
                                    progress: bool = True) -> ConvertResult:
    """Write the webdataset form of an imagewise split into ``dst_split_dir`` (shards of at most
    ``max_images_per_shard`` images, keys sorted or shuffled with ``seed``), replacing it whole."""
    src, dst = Path(src_split_dir), Path(dst_split_dir)
    if not isinstance(max_images_per_shard, int) or max_images_per_shard < 1:
        raise ValueError(f"max_images_per_shard must be a positive integer; got {max_images_per_shard!r}")
    _check_paths(src, dst, "imagewise")
    files_of = _imagewise_keys(src)
    if not files_of:
        raise BopFormatError(f"{src}: no KEY.* image files to convert")
    keys = sorted(files_of, key=_key_order)
    if shuffle:
        np.random.RandomState(seed).shuffle(keys)
    key_to_shard: dict[str, int] = {}
    members = 0
    with atomic_folder(dst) as stage:
        writer = _ShardWriter(stage, max_images_per_shard, max_shard_bytes)
        try:
            for key in tqdm(keys, desc="imagewise -> webdataset", unit="image", disable=not progress):
                sample = [(name, (src / name).read_bytes()) for name in files_of[key]]
                key_to_shard[key] = writer.write(sample)
                members += len(sample)
        finally:
            writer.close()
        (stage / KEY_TO_SHARD).write_text(json.dumps(dict(sorted(key_to_shard.items())), allow_nan=False))
        shards = writer.number + 1
    return ConvertResult(dst, "webdataset", len(keys), members, shards)


# ------------------------------------------------------------------------------------ dispatch


@dataclass(frozen=True)
class _Options:
    scene_ids: Sequence[int] | None
    max_images_per_shard: int
    shuffle: bool
    seed: int
    progress: bool


def _to_imagewise(src: Path, dst: Path, opts: _Options) -> ConvertResult:
    return convert_scenewise_to_imagewise(src, dst, scene_ids=opts.scene_ids, progress=opts.progress)


def _to_webdataset(src: Path, dst: Path, opts: _Options) -> ConvertResult:
    if opts.scene_ids is not None:
        raise ValueError(f"{src}: scene ids select scenes of a scene-wise split; this split is imagewise")
    return convert_imagewise_to_webdataset(src, dst, opts.max_images_per_shard, shuffle=opts.shuffle, seed=opts.seed,
                                           progress=opts.progress)


def _via_imagewise(src: Path, dst: Path, opts: _Options) -> ConvertResult:
    """Scene-wise -> webdataset through a temporary imagewise split beside ``dst`` (as the toolkit's two
    scripts are chained); the temporary split is removed whatever happens."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dst.name}.imagewise.tmp{os.getpid()}.", dir=dst.parent))
    try:
        _to_imagewise(src, tmp / "split", opts)
        return _to_webdataset(tmp / "split", dst, dataclasses.replace(opts, scene_ids=None))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# (source layout, target layout) -> converter.
CONVERSIONS: dict[tuple[str, str], Callable[[Path, Path, _Options], ConvertResult]] = {
    ("scenewise", "imagewise"): _to_imagewise,
    ("imagewise", "webdataset"): _to_webdataset,
    ("scenewise", "webdataset"): _via_imagewise,
}


def default_output_dir(src_split_dir: str | os.PathLike[str], to: str) -> Path:
    """Where the toolkit's converter help puts a converted split: ``<split>_imwise`` and ``<split>_web``
    beside the source (``train_pbr_imwise`` -> ``train_pbr_web``)."""
    if to not in DEFAULT_OUTPUT_SUFFIX:
        raise ValueError(f"target layout must be one of {', '.join(DEFAULT_OUTPUT_SUFFIX)}; got {to!r}")
    src = Path(src_split_dir)
    base = src.name.removesuffix(DEFAULT_OUTPUT_SUFFIX["imagewise"]) if to == "webdataset" else src.name
    return src.parent / f"{base}{DEFAULT_OUTPUT_SUFFIX[to]}"


def convert_split(src: str | os.PathLike[str], dst: str | os.PathLike[str], to: str, *,
                  scene_ids: Sequence[int] | None = None, max_images_per_shard: int = MAX_IMAGES_PER_SHARD,
                  shuffle: bool = False, seed: int = 0, progress: bool = True) -> ConvertResult:
    """Convert the split folder ``src`` (its layout detected) to the layout ``to`` in ``dst``."""
    targets = sorted({target for _, target in CONVERSIONS})
    if to not in targets:
        raise ValueError(f"target layout must be one of {', '.join(targets)}; got {to!r}")
    src_path, dst_path = Path(src), Path(dst)
    source = detect_layout(src_path)
    converter = CONVERSIONS.get((source, to))
    if converter is None:
        supported = ", ".join(f"{a} -> {b}" for a, b in CONVERSIONS)
        raise BopFormatError(f"{src_path}: cannot convert a {source} split to {to} (supported: {supported})")
    opts = _Options(scene_ids, max_images_per_shard, shuffle, seed, progress)
    return converter(src_path, dst_path, opts)
