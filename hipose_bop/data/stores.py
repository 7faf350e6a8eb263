"""Per-split file access for the three BOP layouts: scene-wise, imagewise and webdataset.

A :class:`SplitStore` answers what the reader asks of one split folder (scene ids, the per-scene JSON
records, images, depth, masks, content digests) the same way whatever the layout on disk, so that
:class:`hipose_bop.data.bop.BopDataset` reads all three through one interface. The layouts are the BOP
toolkit's (``bop_toolkit_lib/dataset/bop_scenewise.py``, ``bop_imagewise.py``, ``bop_webdataset.py``):

- **scene-wise** (the distributed layout): ``SPLIT/{scene:06d}/scene_camera.json``, ``scene_gt.json``,
  ``scene_gt_info.json``, ``rgb/{im:06d}.png``, ``depth/``, ``gray/``, ``mask/`` and ``mask_visib/``
  (``{im:06d}_{gt:06d}.png``), plus the multi-sensor names (``scene_gt_photoneo.json``,
  ``rgb_photoneo/``, ``mask_visib_photoneo/`` ...).
- **imagewise**: one flat folder of ``KEY.<part><ext>`` files, ``KEY = {scene:06d}_{im:06d}``:
  ``KEY.camera.json`` (one ``scene_camera`` record), ``KEY.gt.json`` / ``KEY.gt_info.json`` (the image's
  lists), ``KEY.mask.json`` / ``KEY.mask_visib.json`` ({gt index: COCO RLE ``{"counts", "size"}``},
  column-major runs starting with zeros) and the images copied with their suffix (``KEY.rgb.png``,
  ``KEY.gray.tif``, ``KEY.depth.png``). The part is the scene-wise file stem without ``scene_``
  (``camera``, ``gt_info``, ``gt_photoneo``) or the folder name (``rgb``, ``mask_visib``,
  ``rgb_photoneo``); the toolkit defines the classic parts, the sensor-suffixed ones follow the same rule.
- **webdataset**: ``shard-{n:06d}.tar`` archives of imagewise files (members ``KEY.<part><ext>``,
  a key's members together, in name order) and ``key_to_shard.json`` ({key: shard number}).
  :class:`WebdatasetStore` indexes every shard's members once (name -> data offset and size, with
  ``tarfile``) and reads one member by seeking to it: random access per image, which is what the
  evaluation does. Shards the toolkit wrote lack the end-of-archive blocks; they read as well.

Images decode exactly as :func:`hipose_bop.data.io.load_image` decodes a file (imageio, the plugin
chosen by the name's suffix), so the same bytes give the same array in every layout; depth must be
single-channel uint16 (float32 also in a TIFF), :func:`hipose_bop.data.io.check_depth_image`. Every failure
is a :class:`~hipose_bop.data.io.BopFormatError` naming the file, or ``shard.tar:member`` for a member
(:meth:`SplitStore.mask_source` names a mask). The reader checks sizes against the camera's
(:class:`hipose_bop.data.bop.BopDataset`); :func:`image_ref_size` reads only an image's header for its
once-per-scene check.
"""

from __future__ import annotations

import abc
import json
import os
import re
import tarfile
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import imageio.v2 as imageio
import numpy as np
from numpy.typing import NDArray

from hipose_bop.data.io import BopFormatError, check_depth_image, load_depth_png, load_image, load_json

__all__ = [
    "LAYOUTS",
    "ImageRef",
    "ImagewiseStore",
    "ScenewiseStore",
    "SplitStore",
    "WebdatasetStore",
    "detect_layout",
    "image_key",
    "image_ref_size",
    "mask_to_rle",
    "open_split_store",
    "parse_image_key",
    "rle_to_mask",
]

LAYOUTS = ("scenewise", "imagewise", "webdataset")
KEY_TO_SHARD = "key_to_shard.json"
SHARD_PATTERN = "shard-%06d.tar"

_KEY = re.compile(r"(\d+)_(\d+)")
_CAMERA_FILE = re.compile(r"\d+_\d+\.camera(_\w+)?\.json")
# A requested image suffix that the toolkit's own readers spell differently (they read ``gray.tiff``).
_SUFFIX_ALIASES = {".tif": (".tif", ".tiff")}
_CACHE_SIZE = 64


def image_key(scene_id: int, im_id: int) -> str:
    """The imagewise / webdataset key of an image, as the toolkit's converter builds it."""
    return f"{scene_id:06d}_{im_id:06d}"


def parse_image_key(key: str) -> tuple[int, int] | None:
    """(scene_id, im_id) of a key ``<digits>_<digits>``; None for any other name."""
    match = _KEY.fullmatch(key)
    return (int(match.group(1)), int(match.group(2))) if match else None


@dataclass(frozen=True)
class ImageRef:
    """Where one image (or JSON / mask file) lives: a file, or a member of a tar shard.

    ``where`` is what messages name (the file, or ``<shard>.tar:<member>``); ``path`` is the file or the
    shard; ``offset`` and ``size`` locate a member's data in its shard (``offset`` -1: the whole file)."""

    where: str
    path: Path
    offset: int = -1
    size: int = -1

    @property
    def in_shard(self) -> bool:
        return self.offset >= 0

    @property
    def suffix(self) -> str:
        """Lower-case suffix of the file or member name (what picks the image decoder)."""
        return Path(self.where.rsplit(":", 1)[-1] if self.in_shard else self.path.name).suffix.lower()


@runtime_checkable
class SplitStore(Protocol):
    """What the reader asks of one split folder, whatever its layout."""

    layout: str  # "scenewise" | "imagewise" | "webdataset"
    location: Path  # the split folder

    def scene_ids(self) -> list[int]: ...

    def has_json(self, scene_id: int, stem: str) -> bool: ...

    def scene_json(self, scene_id: int, stem: str) -> dict[int, Any]:
        """{im_id: record} of the scene-wise file ``<stem>.json`` (``scene_camera``, ``scene_gt``,
        ``scene_gt_info``, ``scene_gt_coco``, or one with a sensor suffix such as ``scene_gt_xyz``), as
        ``json.load`` of that file with int keys; cached."""
        ...

    def json_source(self, scene_id: int, stem: str) -> str:
        """What error messages name for that JSON."""
        ...

    def image_ids(self, scene_id: int, stem: str = "scene_camera") -> list[int]: ...

    def find_image(self, scene_id: int, im_id: int, folder: str, exts: tuple[str, ...]) -> ImageRef:
        """The first of ``exts`` that exists for the image in the scene-wise ``folder`` (``rgb``,
        ``gray``, ``depth``, ``rgb_photoneo`` ...); BopFormatError "<where>: image file not found"."""
        ...

    def has_folder(self, scene_id: int, folder: str) -> bool: ...

    def read_image(self, ref: ImageRef) -> NDArray[Any]: ...

    def read_depth(self, ref: ImageRef, depth_scale: float) -> NDArray[np.float32]: ...

    def mask(self, scene_id: int, im_id: int, gt_idx: int, folder: str) -> NDArray[np.bool_]: ...

    def mask_source(self, scene_id: int, im_id: int, gt_idx: int, folder: str) -> str:
        """What messages name for one GT instance's mask (a PNG, or ``KEY.mask_visib.json`` and the key)."""
        ...

    def has_masks(self, scene_id: int, folder: str) -> bool: ...

    def digest_scene(self, h: Any, scene_id: int, parts: Iterable[str]) -> None:
        """Feed ``h`` the content of the scene's files named by ``parts`` (JSON stems ``scene_*`` and
        folder names), for cache keys."""
        ...


# ------------------------------------------------------------------------------------ shared readers


def read_ref_bytes(ref: ImageRef) -> bytes:
    """Raw bytes of a file or of a shard member (no gunzip): what a cache key digests."""
    try:
        with open(ref.path, "rb") as handle:
            if not ref.in_shard:
                return handle.read()
            handle.seek(ref.offset)
            data = handle.read(ref.size)
    except FileNotFoundError:
        raise BopFormatError(f"{ref.where}: file not found") from None
    except OSError as error:
        raise BopFormatError(f"{ref.where}: cannot read ({error.strerror or error})") from None
    if len(data) != ref.size:
        raise BopFormatError(f"{ref.where}: truncated shard (member of {ref.size} bytes, {len(data)} left)")
    return data


def _json_from_bytes(data: bytes, where: str) -> Any:
    """Parse JSON bytes as :func:`hipose_bop.data.io.load_json` parses a file; errors name ``where``."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise BopFormatError(f"{where}: byte {error.start} is not UTF-8 ({data[error.start:error.start + 1]!r}); "
                             "expected UTF-8 text") from None
    try:
        return json.loads(text[1:] if text.startswith("\ufeff") else text)
    except json.JSONDecodeError as error:
        raise BopFormatError(f"{where}:{error.lineno}:{error.colno}: not valid JSON ({error.msg}); "
                             "expected a JSON document") from None
    except RecursionError:
        raise BopFormatError(f"{where}: JSON nested too deeply") from None


def _read_ref_json(ref: ImageRef) -> Any:
    return _json_from_bytes(read_ref_bytes(ref), ref.where) if ref.in_shard else load_json(ref.path)


def decode_image_bytes(data: bytes, where: str, suffix: str) -> NDArray[Any]:
    """Decode an encoded image as :func:`hipose_bop.data.io.load_image` decodes a file named ``*<suffix>``:
    imageio's ``imread`` with the plugin order of that suffix, so values and dtype are identical."""
    try:
        # ``format=".png"`` becomes imopen's ``extension``: the plugin order a file of that name gets.
        return np.asarray(imageio.imread(data, format=suffix or None))
    except Exception as error:  # imageio raises many types for corrupt data
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise BopFormatError(f"{where}: cannot read image ({reason}); expected a PNG/JPEG/TIFF image") from None


def _read_ref_image(ref: ImageRef) -> NDArray[Any]:
    return decode_image_bytes(read_ref_bytes(ref), ref.where, ref.suffix) if ref.in_shard else load_image(ref.path)


def _read_ref_depth(ref: ImageRef, depth_scale: float) -> NDArray[np.float32]:
    if not ref.in_shard:
        return load_depth_png(ref.path, depth_scale)
    raw = _read_ref_image(ref)
    check_depth_image(raw, ref.where, ref.suffix)
    return raw.astype(np.float32) * np.float32(depth_scale)


def image_ref_size(ref: ImageRef) -> tuple[int, int] | None:
    """(W, H) of an image from its header only (Pillow opens lazily), or None when it cannot be told (the
    file does not decode: whoever reads the image reports that). For the once-per-scene size check."""
    import io

    from PIL import Image

    try:
        source: Any = io.BytesIO(read_ref_bytes(ref)) if ref.in_shard else ref.path
        with Image.open(source) as image:
            width, height = image.size
    except Exception:  # any decoder failure: the size is unknown here
        return None
    return int(width), int(height)


def _feed(h: Any, name: str, data: bytes | None) -> None:
    """A file's name and content (or its absence), as the evaluation's cache keys always fed them."""
    h.update(name.encode() + b"\0")
    h.update(b"<absent>" if data is None else data)


class _Lru(OrderedDict[Any, Any]):
    """A small least-recently-used cache (dict order = use order)."""

    def get_or(self, key: Any, make: Callable[[], Any]) -> Any:
        if key in self:
            self.move_to_end(key)
            return self[key]
        value = make()
        self[key] = value
        if len(self) > _CACHE_SIZE:
            self.popitem(last=False)
        return value


def _without_caches(state: dict[str, Any]) -> dict[str, Any]:
    """A store's state for pickling (spawned workers): the caches are left behind, not the index."""
    return {k: (_Lru() if isinstance(v, _Lru) else v) for k, v in state.items()}


# ------------------------------------------------------------------------------------ RLE masks


def mask_to_rle(mask: NDArray[Any]) -> dict[str, Any]:
    """COCO uncompressed RLE of a binary (H, W) mask as imagewise ``KEY.mask*.json`` files hold it:
    ``{"counts": [...], "size": [H, W]}``, run lengths over the column-major pixels starting with a run
    of zeros (so a leading 0 when the first pixel is set)."""
    binary = np.asarray(mask).astype(bool)
    flat = binary.ravel(order="F")
    size = [int(n) for n in binary.shape]
    if flat.size == 0:
        return {"counts": [], "size": size}
    bounds = np.concatenate(([0], np.flatnonzero(flat[1:] != flat[:-1]) + 1, [flat.size]))
    counts = np.diff(bounds).tolist()
    return {"counts": ([0] + counts) if flat[0] else counts, "size": size}


def rle_to_mask(rle: Any, where: str, key: str) -> NDArray[np.bool_]:
    """Decode one RLE record (uncompressed ``counts`` list, or a compressed COCO string) to a bool
    (H, W) mask; a malformed record raises BopFormatError naming ``where`` and ``key``."""
    expected = 'expected {"counts": [run lengths], "size": [H, W]}'
    if not isinstance(rle, dict) or "counts" not in rle or "size" not in rle:
        raise BopFormatError(f"{where}: key '{key}' is not an RLE mask; {expected}")
    size, counts = rle["size"], rle["counts"]
    if (not isinstance(size, list) or len(size) != 2
            or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in size)):
        raise BopFormatError(f"{where}: key '{key}/size' must be [H, W] (two non-negative integers); got {size!r}")
    height, width = size
    if isinstance(counts, str):
        from pycocotools import mask as mask_utils  # lazy: only compressed RLE needs it

        try:
            decoded = mask_utils.decode({"counts": counts.encode(), "size": [height, width]})
        except Exception as error:
            raise BopFormatError(f"{where}: key '{key}/counts' is not a valid compressed RLE ({error})") from None
        return np.ascontiguousarray(decoded.astype(bool))
    # A list of ints becomes an integer array; floats, bools, nested lists and huge numbers do not.
    runs = (np.asarray(counts) if counts else np.zeros(0, np.int64)) if isinstance(counts, list) else np.zeros(0, bool)
    if runs.ndim != 1 or runs.dtype.kind not in "iu" or (runs.size and runs.min() < 0):
        raise BopFormatError(f"{where}: key '{key}/counts' must be a list of non-negative integers; {expected}")
    total = int(runs.sum())
    if total != height * width:
        raise BopFormatError(f"{where}: key '{key}/counts' sums to {total} pixels; expected H*W = "
                             f"{height}*{width} = {height * width}")
    values = np.arange(runs.size) % 2 == 1
    flat = np.repeat(values, runs)
    return np.ascontiguousarray(flat.reshape((height, width), order="F"))


def _binary_mask(image: NDArray[Any]) -> NDArray[np.bool_]:
    """A scene-wise mask PNG as a bool mask (first channel of a colour PNG)."""
    return image > 0 if image.ndim == 2 else image[..., 0] > 0


def _json_part(stem: str) -> str:
    """Imagewise part of a scene-wise JSON stem: ``scene_gt_info`` -> ``gt_info``."""
    return stem[len("scene_"):] if stem.startswith("scene_") else stem


# ------------------------------------------------------------------------------------ scene-wise


class ScenewiseStore:
    """A split in the distributed scene-wise layout (``SPLIT/{scene:06d}/...``)."""

    layout = "scenewise"

    def __init__(self, location: str | os.PathLike[str]) -> None:
        self.location = Path(location)
        self._json_cache = _Lru()

    def __repr__(self) -> str:
        return f"ScenewiseStore({str(self.location)!r})"

    def __getstate__(self) -> dict[str, Any]:
        return _without_caches(self.__dict__)

    def scene_path(self, scene_id: int) -> Path:
        return self.location / f"{scene_id:06d}"

    def scene_ids(self) -> list[int]:
        if not self.location.is_dir():
            raise BopFormatError(f"{self.location}: split folder not found")
        return sorted(int(p.name) for p in self.location.iterdir() if p.is_dir() and p.name.isdigit())

    def _json_path(self, scene_id: int, stem: str) -> Path:
        return self.scene_path(scene_id) / f"{stem}.json"

    def has_json(self, scene_id: int, stem: str) -> bool:
        return self._json_path(scene_id, stem).is_file()

    def json_source(self, scene_id: int, stem: str) -> str:
        return str(self._json_path(scene_id, stem))

    def scene_json(self, scene_id: int, stem: str) -> dict[int, Any]:
        def load() -> dict[int, Any]:
            path = self._json_path(scene_id, stem)
            data = load_json(path, keys_to_int=True)
            if not isinstance(data, dict):
                raise BopFormatError(f"{path}: expected an object keyed by image id")
            return data

        result: dict[int, Any] = self._json_cache.get_or((scene_id, stem), load)
        return result

    def image_ids(self, scene_id: int, stem: str = "scene_camera") -> list[int]:
        return sorted(self.scene_json(scene_id, stem))

    def find_image(self, scene_id: int, im_id: int, folder: str, exts: tuple[str, ...]) -> ImageRef:
        base = self.scene_path(scene_id) / folder
        for ext in exts:
            candidate = base / f"{im_id:06d}{ext}"
            if candidate.is_file():
                return ImageRef(str(candidate), candidate)
        raise BopFormatError(f"{base}/{im_id:06d}{{{','.join(exts)}}}: image file not found")

    def has_folder(self, scene_id: int, folder: str) -> bool:
        return (self.scene_path(scene_id) / folder).is_dir()

    def read_image(self, ref: ImageRef) -> NDArray[Any]:
        return _read_ref_image(ref)

    def read_depth(self, ref: ImageRef, depth_scale: float) -> NDArray[np.float32]:
        return _read_ref_depth(ref, depth_scale)

    def mask_path(self, scene_id: int, im_id: int, gt_idx: int, folder: str) -> Path:
        return self.scene_path(scene_id) / folder / f"{im_id:06d}_{gt_idx:06d}.png"

    def mask(self, scene_id: int, im_id: int, gt_idx: int, folder: str) -> NDArray[np.bool_]:
        return _binary_mask(load_image(self.mask_path(scene_id, im_id, gt_idx, folder)))

    def mask_source(self, scene_id: int, im_id: int, gt_idx: int, folder: str) -> str:
        return str(self.mask_path(scene_id, im_id, gt_idx, folder))

    def has_masks(self, scene_id: int, folder: str) -> bool:
        return (self.scene_path(scene_id) / folder).is_dir()

    def digest_scene(self, h: Any, scene_id: int, parts: Iterable[str]) -> None:
        """Per part: a JSON stem feeds ``<stem>.json`` (name + NUL + content, or ``<absent>``: the bytes
        the BOP19 cache key always fed), a folder feeds each of its files in name order as
        ``<folder>/<name>``."""
        scene = self.scene_path(scene_id)
        for part in parts:
            if part.startswith("scene_"):
                path = scene / f"{part}.json"
                _feed(h, path.name, read_ref_bytes(ImageRef(str(path), path)) if path.is_file() else None)
                continue
            folder = scene / part
            if not folder.is_dir():
                _feed(h, f"{part}/", None)
                continue
            for path in sorted(p for p in folder.iterdir() if p.is_file()):
                _feed(h, f"{part}/{path.name}", read_ref_bytes(ImageRef(str(path), path)))


# ------------------------------------------------------------------------------------ keyed layouts


@dataclass
class _Image:
    """One image key's files: part -> suffix -> locator (a layout-specific value)."""

    key: str
    parts: dict[str, dict[str, Any]]


class _KeyedStore(abc.ABC):
    """What the imagewise and webdataset layouts share: an index key -> parts, built once."""

    layout = ""
    _sep = "/"  # between the container and a file name in messages

    def __init__(self, location: str | os.PathLike[str]) -> None:
        self.location = Path(location)
        self._index: dict[int, dict[int, _Image]] | None = None
        self._json_cache = _Lru()
        self._mask_cache = _Lru()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.location)!r})"

    def __getstate__(self) -> dict[str, Any]:
        return _without_caches(self.__dict__)

    # -- what a layout provides
    @abc.abstractmethod
    def _entries(self) -> Iterable[tuple[str, Any]]:
        """(file or member name, locator) of every file of the split."""

    @abc.abstractmethod
    def _ref(self, name: str, loc: Any) -> ImageRef:
        """The reference of one file or member."""

    @abc.abstractmethod
    def _container(self, scene_id: int, im_id: int | None = None) -> str:
        """What a message names as the container of the scene's (or image's) files."""

    # -- the index
    def _images(self) -> dict[int, dict[int, _Image]]:
        if self._index is None:
            if not self.location.is_dir():
                raise BopFormatError(f"{self.location}: split folder not found")
            index: dict[int, dict[int, _Image]] = {}
            for name, loc in self._entries():
                key, dot, rest = name.partition(".")
                ids = parse_image_key(key)
                if ids is None or not dot or "/" in name:
                    continue  # not an image file (key_to_shard.json, a README ...)
                part, _, ext = rest.rpartition(".")
                if not part:
                    part, ext = ext, ""
                image = index.setdefault(ids[0], {}).setdefault(ids[1], _Image(key, {}))
                if image.key != key:
                    raise BopFormatError(f"{self.location}: keys {image.key!r} and {key!r} name the same image "
                                         f"(scene {ids[0]}, image {ids[1]})")
                image.parts.setdefault(part, {})[f".{ext}" if ext else ""] = loc
            self._index = {s: dict(sorted(images.items())) for s, images in sorted(index.items())}
        return self._index

    def _scene(self, scene_id: int) -> dict[int, _Image]:
        return self._images().get(scene_id, {})

    def _pattern(self, scene_id: int) -> str:
        images = self._scene(scene_id)
        first = next(iter(images.values()), None)
        return (first.key.split("_")[0] if first is not None else f"{scene_id:06d}") + "_*"

    def _name(self, image: _Image, part: str, ext: str) -> str:
        return f"{image.key}.{part}{ext}"

    def _part_ref(self, image: _Image, part: str, ext: str) -> ImageRef | None:
        loc = image.parts.get(part, {}).get(ext)
        return None if loc is None else self._ref(self._name(image, part, ext), loc)

    # -- the protocol
    def scene_ids(self) -> list[int]:
        return list(self._images())

    def has_json(self, scene_id: int, stem: str) -> bool:
        part = _json_part(stem)
        return any(".json" in image.parts.get(part, {}) for image in self._scene(scene_id).values())

    def json_source(self, scene_id: int, stem: str) -> str:
        return f"{self._container(scene_id)}{self._sep}{self._pattern(scene_id)}.{_json_part(stem)}.json"

    def scene_json(self, scene_id: int, stem: str) -> dict[int, Any]:
        def load() -> dict[int, Any]:
            part = _json_part(stem)
            records = {}
            for im_id, image in self._scene(scene_id).items():
                ref = self._part_ref(image, part, ".json")
                if ref is not None:
                    records[im_id] = _read_ref_json(ref)
            if not records:
                raise BopFormatError(f"{self.json_source(scene_id, stem)}: JSON file not found")
            return records

        result: dict[int, Any] = self._json_cache.get_or((scene_id, stem), load)
        return result

    def image_ids(self, scene_id: int, stem: str = "scene_camera") -> list[int]:
        part = _json_part(stem)
        ids = [im_id for im_id, image in self._scene(scene_id).items() if ".json" in image.parts.get(part, {})]
        if not ids:
            raise BopFormatError(f"{self.json_source(scene_id, stem)}: JSON file not found")
        return ids

    def _missing(self, scene_id: int, im_id: int, part: str, exts: str) -> str:
        image = self._scene(scene_id).get(im_id)
        key = image.key if image is not None else image_key(scene_id, im_id)
        return f"{self._container(scene_id, im_id)}{self._sep}{key}.{part}{exts}"

    def find_image(self, scene_id: int, im_id: int, folder: str, exts: tuple[str, ...]) -> ImageRef:
        image = self._scene(scene_id).get(im_id)
        if image is not None:
            for ext in exts:
                for suffix in _SUFFIX_ALIASES.get(ext, (ext,)):
                    ref = self._part_ref(image, folder, suffix)
                    if ref is not None:
                        return ref
        raise BopFormatError(f"{self._missing(scene_id, im_id, folder, '{' + ','.join(exts) + '}')}: "
                             "image file not found")

    def has_folder(self, scene_id: int, folder: str) -> bool:
        return any(folder in image.parts for image in self._scene(scene_id).values())

    def read_image(self, ref: ImageRef) -> NDArray[Any]:
        return _read_ref_image(ref)

    def read_depth(self, ref: ImageRef, depth_scale: float) -> NDArray[np.float32]:
        return _read_ref_depth(ref, depth_scale)

    def mask(self, scene_id: int, im_id: int, gt_idx: int, folder: str) -> NDArray[np.bool_]:
        image = self._scene(scene_id).get(im_id)
        ref = None if image is None else self._part_ref(image, folder, ".json")
        if ref is None:
            raise BopFormatError(f"{self._missing(scene_id, im_id, folder, '.json')}: mask file not found")
        found = ref

        def load() -> Any:
            data = _read_ref_json(found)
            if not isinstance(data, dict):
                raise BopFormatError(f"{found.where}: expected an object keyed by GT instance index "
                                     '({"0": {"counts": [...], "size": [H, W]}, ...})')
            return data

        masks = self._mask_cache.get_or(ref.where, load)
        if str(gt_idx) not in masks:
            raise BopFormatError(f"{ref.where}: no mask for GT instance {gt_idx} (key '{gt_idx}'); the file has "
                                 f"keys {sorted(masks, key=lambda k: (len(k), k))}")
        return rle_to_mask(masks[str(gt_idx)], ref.where, str(gt_idx))

    def mask_source(self, scene_id: int, im_id: int, gt_idx: int, folder: str) -> str:
        image = self._scene(scene_id).get(im_id)
        ref = None if image is None else self._part_ref(image, folder, ".json")
        where = self._missing(scene_id, im_id, folder, ".json") if ref is None else ref.where
        return f"{where}: key '{gt_idx}'"

    def has_masks(self, scene_id: int, folder: str) -> bool:
        return any(".json" in image.parts.get(folder, {}) for image in self._scene(scene_id).values())

    def digest_scene(self, h: Any, scene_id: int, parts: Iterable[str]) -> None:
        """Per part, in image order: every file (member) of that part as name + NUL + bytes; a part no
        image has feeds its scene-wise name with ``<absent>``. The same data gives the same digest in the
        imagewise and the webdataset layout (their files are the same bytes)."""
        images = self._scene(scene_id)
        for stem_or_folder in parts:
            is_json = stem_or_folder.startswith("scene_")
            part = _json_part(stem_or_folder)
            fed = False
            for image in images.values():
                suffixes = [".json"] if is_json else sorted(image.parts.get(part, {}))
                for ext in suffixes:
                    ref = self._part_ref(image, part, ext)
                    if ref is not None:
                        _feed(h, self._name(image, part, ext), read_ref_bytes(ref))
                        fed = True
            if not fed:
                _feed(h, f"{stem_or_folder}.json" if is_json else f"{stem_or_folder}/", None)


class ImagewiseStore(_KeyedStore):
    """A split in the BOP-imagewise layout (one flat folder of ``KEY.<part><ext>`` files)."""

    layout = "imagewise"

    def _entries(self) -> Iterable[tuple[str, Any]]:
        with os.scandir(self.location) as entries:
            return [(entry.name, entry.name) for entry in entries if entry.is_file()]

    def _ref(self, name: str, loc: Any) -> ImageRef:
        path = self.location / loc
        return ImageRef(str(path), path)

    def _container(self, scene_id: int, im_id: int | None = None) -> str:
        return str(self.location)


def _shard_order(path: Path) -> tuple[int, str]:
    digits = re.findall(r"\d+", path.name)
    return (int(digits[0]) if digits else -1, path.name)


class WebdatasetStore(_KeyedStore):
    """A split in the BOP-webdataset layout (``shard-*.tar`` of imagewise files, ``key_to_shard.json``).

    Every shard's members are indexed once, on first use (name -> data offset and size); a read seeks to
    the member's data. ``key_to_shard.json`` is not needed for reading (the index covers it)."""

    layout = "webdataset"
    _sep = ":"

    def __init__(self, location: str | os.PathLike[str]) -> None:
        super().__init__(location)
        self.shards: list[Path] = []
        self._shard_of_scene: dict[int, set[int]] = {}

    def _entries(self) -> Iterable[tuple[str, Any]]:
        self.shards = sorted((p for p in self.location.glob("*.tar") if p.is_file()), key=_shard_order)
        seen: dict[str, int] = {}
        out = []
        for number, shard in enumerate(self.shards):
            try:
                with tarfile.open(shard, "r:") as tar:
                    for member in tar:
                        if not member.isfile():
                            continue
                        if member.name in seen:
                            raise BopFormatError(f"{shard}:{member.name}: member also in "
                                                 f"{self.shards[seen[member.name]]}; expected each file once")
                        seen[member.name] = number
                        out.append((member.name, (number, member.offset_data, member.size)))
                        ids = parse_image_key(member.name.partition(".")[0])
                        if ids is not None:
                            self._shard_of_scene.setdefault(ids[0], set()).add(number)
            except (tarfile.TarError, OSError, EOFError) as error:
                raise BopFormatError(f"{shard}: cannot read the tar shard ({error})") from None
        return out

    def _ref(self, name: str, loc: Any) -> ImageRef:
        number, offset, size = loc
        shard = self.shards[number]
        return ImageRef(f"{shard}:{name}", shard, offset, size)

    def _container(self, scene_id: int, im_id: int | None = None) -> str:
        self._images()
        if im_id is not None:
            image = self._scene(scene_id).get(im_id)
            if image is not None:
                number = next(iter(next(iter(image.parts.values())).values()))[0]
                return str(self.shards[number])
        numbers = self._shard_of_scene.get(scene_id, set())
        if len(numbers) == 1:
            return str(self.shards[next(iter(numbers))])
        return str(self.location / "shard-*.tar")


# ------------------------------------------------------------------------------------ layout detection


def _layout_signatures(split_dir: Path) -> list[str]:
    found = set()
    with os.scandir(split_dir) as entries:
        for entry in entries:
            if entry.name.isdigit() and entry.is_dir():
                found.add("scenewise")
            elif entry.name.endswith(".tar") and entry.is_file():
                found.add("webdataset")
            elif _CAMERA_FILE.fullmatch(entry.name) and entry.is_file():
                found.add("imagewise")
    return [layout for layout in LAYOUTS if layout in found]


def detect_layout(split_dir: str | os.PathLike[str], default: str | None = None) -> str:
    """The layout of a split folder: digit-named scene folders -> ``scenewise``; ``KEY.camera*.json``
    files -> ``imagewise``; ``*.tar`` shards -> ``webdataset``. A folder with none of them gives
    ``default`` (BopFormatError when None); one with several raises BopFormatError."""
    split_dir = Path(split_dir)
    if not split_dir.is_dir():
        raise BopFormatError(f"{split_dir}: split folder not found")
    found = _layout_signatures(split_dir)
    if len(found) > 1:
        raise BopFormatError(f"{split_dir}: cannot tell the split layout: it holds files of several layouts "
                             f"({', '.join(found)}); expected one")
    if found:
        return found[0]
    if default is not None:
        if default not in LAYOUTS:
            raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}; got {default!r}")
        return default
    raise BopFormatError(f"{split_dir}: cannot tell the split layout: no scene folder (000001/), no "
                         "KEY.camera.json file (imagewise) and no *.tar shard (webdataset)")


_STORES: dict[str, Callable[[Path], SplitStore]] = {
    "scenewise": ScenewiseStore,
    "imagewise": ImagewiseStore,
    "webdataset": WebdatasetStore,
}


def open_split_store(split_dir: str | os.PathLike[str], default_layout: str | None = None) -> SplitStore:
    """The store of a split folder, its layout detected from the content (:func:`detect_layout`;
    ``default_layout`` is used for a folder that holds none of the three, e.g. an empty split)."""
    split_dir = Path(split_dir)
    return _STORES[detect_layout(split_dir, default_layout)](split_dir)
