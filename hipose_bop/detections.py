"""2D detections: one interface over the detection files HiPose and BOP use, plus filters.

File formats (`docs/bop_rules.md` §7, `docs/method.md` §9.5), one `DetectionFormat` each in the table
`DETECTION_FORMATS` (name, aliases, top-level JSON kind, parser), from which the accepted names, format
detection and the error texts derive; adding a format is a parser and one entry there
(`tests/detections/test_detection_formats.py` shows one):

- ``"dict"``: the HiPose / GDR-Net / FCOS / YOLOX dict keyed ``"scene_id/im_id"`` (no zero padding),
  each value a list of ``{"bbox_est": [x, y, w, h], "obj_id", "score", "time"}``.
- ``"coco"``: the BOP 2022/2023 COCO-style list (``.json`` or gzip ``.json.gz``) of
  ``{"scene_id", "image_id", "category_id", "bbox", "score", "time", "segmentation"?}``;
  ``segmentation`` is an RLE dict (compressed or uncompressed) decoded with pycocotools.
- ``"gt_oracle"`` (`GT_ORACLE`) is no file format and not in the table: the `DetectionSet.format` of
  boxes built from already-loaded ``scene_gt_info`` records (`gt_info_to_detections`), optionally
  jittered with a seed; `load_detections` refuses the name.

Boxes are ``[x, y, w, h]`` in float pixels, top-left corner. Times are seconds per image; a time
that is missing or negative in a file (BOP writes -1 for "unknown") is stored as NaN.

Files are untrusted: they are read under the size cap of :mod:`hipose_bop.bounded_read` (a gzip
bomb is refused in one line) and parsed record by record (the top-level list or dict is never held
as Python objects next to the detections). A box under 1 px wide or high has no pixel once
int()-truncated as the original does: the reader warns once per file (count, first record) and
keeps it (``empty_boxes="keep"``, the file as it is: the summary, COCO evaluation) or drops it
(``"drop"``: runs, so the network never sees it).
Layer 1: imports only numpy, json and pycocotools (and floor 0).
"""

from __future__ import annotations

import json
import math
import os
import re
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pycocotools import mask as mask_utils

from hipose_bop.atomic import write_bytes_atomic, write_gzip_atomic
from hipose_bop.file_io import read_json_text

EMPTY_BOX_POLICIES = ("keep", "drop")
MIN_BOX_SIDE_PX = 1.0  # a box narrower or lower has no pixel once int()-truncated (the original's loader)
AUTO = "auto"  # load_detections' format: the one format of the table that reads the file's top-level kind
GT_ORACLE = "gt_oracle"  # DetectionSet.format of GT boxes (gt_info_to_detections): not a file format

ImageKey = tuple[int, int]


class DetectionFormatError(ValueError):
    """A detection file or record does not have the expected form (message names file and record)."""


@dataclass(frozen=True, eq=False, slots=True)  # slots: ~40% less memory for a million detections
class Detection:
    """One 2D detection.

    bbox_xywh: (4,) float64, [x, y, w, h] in pixels (top-left corner, width, height).
    time_s: detector time of the whole image in seconds (NaN if unknown).
    mask: (H, W) bool or None (decoded only on request, see `detection_to_mask`).
    segmentation_rle: COCO RLE dict {"counts", "size": [H, W]} or None.
    """

    scene_id: int
    im_id: int
    obj_id: int
    bbox_xywh: NDArray[np.float64]
    score: float
    time_s: float
    mask: NDArray[np.bool_] | None = None
    segmentation_rle: dict[str, Any] | None = None

    @property
    def image_key(self) -> ImageKey:
        return (self.scene_id, self.im_id)


@dataclass
class DetectionSet:
    """Detections of one file plus the per-image detector times.

    image_times_s maps every image the source covers, including images with no detection, to its
    detector time in seconds (NaN if unknown). `format` is one of FORMATS; `source` names the file.
    """

    detections: list[Detection]
    image_times_s: dict[ImageKey, float]
    format: str
    source: str = ""
    inconsistent_time_images: int = 0
    _by_image: dict[ImageKey, list[Detection]] | None = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.detections)

    def __iter__(self) -> Iterator[Detection]:
        return iter(self.detections)

    @property
    def image_keys(self) -> list[ImageKey]:
        """Sorted (scene_id, im_id) of every image the set covers."""
        return sorted(self.image_times_s)

    @property
    def obj_ids(self) -> list[int]:
        return sorted({d.obj_id for d in self.detections})

    def by_image(self) -> dict[ImageKey, list[Detection]]:
        """Detections grouped per image (every covered image is a key; order kept from the file)."""
        if self._by_image is None:
            groups: dict[ImageKey, list[Detection]] = {key: [] for key in self.image_times_s}
            for det in self.detections:
                groups.setdefault(det.image_key, []).append(det)
            self._by_image = groups
        return self._by_image

    def for_image(self, scene_id: int, im_id: int, obj_id: int | None = None) -> list[Detection]:
        """Detections of one image (optionally of one object), best score first.

        Raises KeyError if the image is not covered (as HiPose does), so a missing image is never
        mistaken for an image without detections.
        """
        key = (int(scene_id), int(im_id))
        if key not in self.image_times_s:
            raise KeyError(f"{self.source or 'detections'}: no entry for image {key[0]}/{key[1]}")
        dets = [d for d in self.by_image().get(key, []) if obj_id is None or d.obj_id == obj_id]
        return sorted(dets, key=lambda d: -d.score)

    def with_detections(self, detections: list[Detection]) -> DetectionSet:
        """Same images, times and format, other detections (used by the filters)."""
        return DetectionSet(
            detections=detections,
            image_times_s=dict(self.image_times_s),
            format=self.format,
            source=self.source,
            inconsistent_time_images=self.inconsistent_time_images,
        )

    def scores(self) -> NDArray[np.float64]:
        """(N,) detection scores."""
        return np.asarray([d.score for d in self.detections], dtype=np.float64)

    def boxes_xywh(self) -> NDArray[np.float64]:
        """(N, 4) boxes [x, y, w, h] in pixels."""
        if not self.detections:
            return np.zeros((0, 4), dtype=np.float64)
        return np.stack([d.bbox_xywh for d in self.detections])


@dataclass(frozen=True)
class DetectionSummary:
    """What `hipose-bop detections FILE` prints."""

    source: str
    format: str
    images: int
    images_without_detections: int
    detections: int
    obj_ids: list[int]
    detections_per_image_min: int
    detections_per_image_max: int
    score_min: float | None
    score_max: float | None
    time_s_min: float | None
    time_s_max: float | None
    inconsistent_time_images: int
    with_segmentation: int
    boxes_with_negative_origin: int

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


# ----------------------------------------------------------------------------- parsing helpers


def _fail(path: str, where: str, message: str) -> DetectionFormatError:
    return DetectionFormatError(f"{path}: {where}: {message}")


def _as_int(value: Any, path: str, where: str, name: str) -> int:
    if type(value) is int:  # the common case, first
        return value
    # JSON ints only; bool is an int subclass in Python and would silently pass.
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(path, where, f"field '{name}' must be an integer, got {value!r}")
    if isinstance(value, float) and not value.is_integer():
        raise _fail(path, where, f"field '{name}' must be an integer, got {value!r}")
    return int(value)


def _as_float(value: Any, path: str, where: str, name: str) -> float:
    if type(value) is float and math.isfinite(value):  # the common case, first
        return value
    # an int beyond the float range (JSON has no limit) is not finite either: math.isfinite would overflow
    if (isinstance(value, bool) or not isinstance(value, (int, float))
            or (isinstance(value, int) and abs(value) > _FLOAT_MAX) or not math.isfinite(value)):
        raise _fail(path, where, f"field '{name}' must be a finite number, got {_short(value)}")
    return float(value)


_FLOAT_MAX = int(np.finfo(np.float64).max)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:40]}... ({len(text)} characters)"


def _as_time(value: Any, path: str, where: str) -> float:
    if value is None:
        return math.nan
    time_s = _as_float(value, path, where, "time")
    return math.nan if time_s < 0 else time_s  # BOP writes -1 for "unknown"


def _as_bbox(value: Any, path: str, where: str, name: str) -> NDArray[np.float64]:
    if not isinstance(value, (list, tuple)) or len(value) != 4:
        raise _fail(path, where, f"field '{name}' must be a list [x, y, w, h] of 4 numbers, got {value!r}")
    box = np.asarray([_as_float(v, path, where, name) for v in value], dtype=np.float64)
    if box[2] < 0 or box[3] < 0:
        raise _fail(path, where, f"field '{name}' has a negative width or height: {value!r}")
    return box


def box_has_pixel(box_xywh: Any) -> bool:
    """Whether a box [x, y, w, h] keeps a pixel once int()-truncated: w >= 1 and h >= 1 px."""
    return bool(box_xywh[2] >= MIN_BOX_SIDE_PX and box_xywh[3] >= MIN_BOX_SIDE_PX)


@dataclass
class _EmptyBoxes:
    """The boxes without a pixel of one file: their indices among the detections and the first record."""

    indices: list[int] = field(default_factory=list)
    first: str = ""

    def note(self, index: int, where: str, det: Detection) -> None:
        if not box_has_pixel(det.bbox_xywh):
            if not self.indices:
                self.first = f"{where}, box {det.bbox_xywh.tolist()}"
            self.indices.append(index)

    def apply(self, detections: list[Detection], path: str, policy: str) -> list[Detection]:
        """One warning per file; with policy "drop" the detections without them."""
        if not self.indices:
            return detections
        what = (f"{path}: {len(self.indices)} detection(s) with a box under 1 px wide or high (zero width or "
                "height once int()-truncated: nothing to crop)")
        if policy == "drop":
            warnings.warn(f"{what} dropped (first: {self.first})", stacklevel=4)
            bad = set(self.indices)
            return [d for i, d in enumerate(detections) if i not in bad]
        warnings.warn(f"{what}; kept here, run and predict drop them (first: {self.first})", stacklevel=4)
        return detections


def _check_policy(empty_boxes: str) -> None:
    if empty_boxes not in EMPTY_BOX_POLICIES:
        raise ValueError(f"empty_boxes must be one of {EMPTY_BOX_POLICIES}, got {empty_boxes!r}")


def _rle_string_counts(counts: str) -> list[int] | None:
    """Run lengths of a compressed COCO RLE string (pycocotools ``rleFrString``), or None when the
    string is not a valid encoding (a character outside '0'..'o', or a value cut off at the end)."""
    runs: list[int] = []
    value, shift, more = 0, 0, False
    for char in counts:
        c = ord(char) - 48
        if not 0 <= c < 64:
            return None
        value |= (c & 0x1F) << shift
        shift += 5
        more = bool(c & 0x20)
        if not more:
            if c & 0x10:
                value |= -1 << shift
            if len(runs) > 2:
                value += runs[-2]
            runs.append(value)
            value, shift = 0, 0
    return None if more else runs


def _as_rle(value: Any, path: str, where: str) -> dict[str, Any] | None:
    """A COCO RLE dict checked as pycocotools decodes it: size [H, W] of non-negative ints, counts a
    list of non-negative ints or a compressed string, run lengths summing to H * W."""
    if value is None or (isinstance(value, dict) and not value):
        return None  # BOP's save_coco_results writes {} when there is no mask
    if not isinstance(value, dict) or "counts" not in value or "size" not in value:
        raise _fail(
            path, where, "field 'segmentation' must be an RLE dict {'counts', 'size': [H, W]} "
            f"(polygons are not supported), got {type(value).__name__}"
        )
    size = value["size"]
    if (not isinstance(size, (list, tuple)) or len(size) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in size)):
        raise _fail(path, where, f"segmentation 'size' must be [H, W] with non-negative integers, got {size!r}")
    height, width = int(size[0]), int(size[1])
    counts = value["counts"]
    if isinstance(counts, str):
        runs = _rle_string_counts(counts)
        if runs is None:
            raise _fail(path, where, "segmentation 'counts' is not a valid compressed COCO RLE string "
                        f"(characters '0'..'o'), got {counts[:40]!r}")
    elif isinstance(counts, list):
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in counts):
            raise _fail(path, where, "segmentation 'counts' list must hold integers")
        runs = counts
    else:
        raise _fail(path, where, "segmentation 'counts' must be a string (compressed) or a list of ints")
    if any(r < 0 for r in runs) or sum(runs) != height * width:
        raise _fail(path, where, f"segmentation 'counts' runs must be >= 0 and sum to H * W = {height * width}; "
                    f"got {len(runs)} runs summing to {sum(runs)}")
    return {"counts": counts, "size": [height, width]}


def _read_text(path: Path) -> str:
    """The UTF-8 text of a detection file (gunzipped when gzip, BOM dropped), read under the input size
    cap; a missing file is FileNotFoundError, every other failure a DetectionFormatError naming it."""
    return read_json_text(path, "detection file", error=DetectionFormatError, missing_error=FileNotFoundError)


_WHITESPACE = re.compile(r"[ \t\n\r]*")
_DECODER = json.JSONDecoder()


def _json_failure(path: str, error: Exception) -> DetectionFormatError:
    if isinstance(error, RecursionError):
        return DetectionFormatError(f"{path}: JSON nested too deeply")
    if isinstance(error, json.JSONDecodeError):
        return DetectionFormatError(f"{path}: not valid JSON: {error}")
    # json raises a plain ValueError for an integer over Python's digit limit
    return DetectionFormatError(f"{path}: not valid JSON: {' '.join(str(error).split())}")


def _decode_value(text: str, index: int, path: str) -> tuple[Any, int]:
    try:
        return _DECODER.raw_decode(text, index)
    except (ValueError, RecursionError) as error:
        raise _json_failure(path, error) from None


def _skip(text: str, index: int) -> int:
    match = _WHITESPACE.match(text, index)
    assert match is not None  # "*" always matches
    return match.end()


def _expect(text: str, index: int, path: str, what: str) -> DetectionFormatError:
    return _json_failure(path, json.JSONDecodeError(what, text, index))


def _stream_items(text: str, start: int, path: str, is_object: bool) -> Iterator[tuple[Any, Any]]:
    """(key, value) of a top-level JSON object, or (index, value) of a top-level array, one at a time
    (json.loads would hold the whole document as Python objects next to the detections)."""
    close = "}" if is_object else "]"
    index = _skip(text, start + 1)
    count = 0
    if text.startswith(close, index):
        index += 1
    else:
        while True:
            if is_object:
                if not text.startswith('"', index):
                    raise _expect(text, index, path, "Expecting property name enclosed in double quotes")
                key, index = _decode_value(text, index, path)
                index = _skip(text, index)
                if not text.startswith(":", index):
                    raise _expect(text, index, path, "Expecting ':' delimiter")
                index = _skip(text, index + 1)
            else:
                key = count
            value, index = _decode_value(text, index, path)
            yield key, value
            count += 1
            index = _skip(text, index)
            if text.startswith(",", index):
                index = _skip(text, index + 1)
            elif text.startswith(close, index):
                index += 1
                break
            else:
                raise _expect(text, index, path, "Expecting ',' delimiter")
    if _skip(text, index) != len(text):
        raise _expect(text, _skip(text, index), path, "Extra data")


def _top_level(text: str) -> tuple[str, int]:
    """("dict" | "list" | "other", index of the opening bracket) of a JSON document."""
    index = _skip(text, 0)
    if text.startswith("{", index):
        return "dict", index
    if text.startswith("[", index):
        return "list", index
    return "other", index


def _image_times(
    detections: Sequence[Detection], image_keys: Iterable[ImageKey]
) -> tuple[dict[ImageKey, float], int]:
    """Per-image time = max over its detections (they should all be equal); count inconsistent images."""
    times: dict[ImageKey, float] = {key: math.nan for key in image_keys}
    seen: dict[ImageKey, set[float]] = {}
    for det in detections:
        if math.isnan(det.time_s):
            continue
        seen.setdefault(det.image_key, set()).add(det.time_s)
    for key, values in seen.items():
        times[key] = max(values)
    inconsistent = sum(1 for values in seen.values() if max(values) - min(values) > 1e-9)
    return times, inconsistent


# ----------------------------------------------------------------------------- formats


@dataclass(frozen=True)
class ParseOptions:
    """What a caller asks of a format's parser besides the records.

    empty_boxes: "keep" or "drop" the boxes under 1 px wide or high (one warning per file either way).
    decode_masks: decode every segmentation RLE into `Detection.mask` at load time (formats with masks).
    """

    empty_boxes: str = "keep"
    decode_masks: bool = False


TOP_LEVEL_KINDS = ("dict", "list")  # a JSON object, a JSON array: what a detection file holds at its top

# (key, value) pairs of the top-level JSON container, one at a time: (str key, value) of an object,
# (int index, value) of an array. The same iterable whether the document is streamed or already loaded.
TopLevelItems = Iterable[tuple[Any, Any]]


@dataclass(frozen=True)
class DetectionFormat:
    """One detection file format: how to recognise it and how to parse it.

    name: the format's name, `DetectionSet.format` of what it reads.
    top_level: "dict" (a JSON object) or "list" (a JSON array): the file's top-level container.
        `load_detections(format="auto")` reads a file with the first format of the table of that kind.
    expected: what the top level should be, as errors say it ("expected <expected>, got list").
    parse: (items, path, options) -> DetectionSet, the items of the top level one at a time (the
        document is never held whole as Python objects); errors are DetectionFormatError naming
        `path` and the record.
    aliases: other names `load_detections(format=...)` accepts (lower case).
    """

    name: str
    top_level: str
    expected: str
    parse: Callable[[TopLevelItems, str, ParseOptions], DetectionSet]
    aliases: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.top_level not in TOP_LEVEL_KINDS:
            raise ValueError(f"detection format {self.name!r}: top_level must be one of {TOP_LEVEL_KINDS}, "
                             f"got {self.top_level!r}")


def _image_key(key: Any, path: str) -> ImageKey:
    parts = str(key).split("/")
    if len(parts) != 2 or not all(p.strip().isascii() and p.strip().isdigit() for p in parts):
        raise _fail(path, f"key {key!r}", "expected 'scene_id/im_id' with non-negative integers, e.g. '2/3'")
    return int(parts[0]), int(parts[1])


def _dict_detections(items: TopLevelItems, path: str, options: ParseOptions) -> DetectionSet:
    detections: list[Detection] = []
    empty = _EmptyBoxes()
    keys: dict[ImageKey, Any] = {}
    for key, records in items:
        image_key = _image_key(key, path)
        if image_key in keys:  # json.loads would keep the last silently; "2/3" and "02/3" are one image
            raise _fail(path, f"key {key!r}", f"repeats image {image_key[0]}/{image_key[1]} of key "
                        f"{keys[image_key]!r}; expected one key per image")
        keys[image_key] = key
        if not isinstance(records, list):
            raise _fail(path, f"key {key!r}", f"expected a list of detections, got {type(records).__name__}")
        for index, record in enumerate(records):
            where = f"key {key!r} record {index}"
            if not isinstance(record, dict):
                raise _fail(path, where, f"expected a dict, got {type(record).__name__}")
            for name in ("bbox_est", "obj_id", "score"):
                if name not in record:
                    raise _fail(path, where, f"missing field '{name}'")
            det = Detection(
                scene_id=image_key[0],
                im_id=image_key[1],
                obj_id=_as_int(record["obj_id"], path, where, "obj_id"),
                bbox_xywh=_as_bbox(record["bbox_est"], path, where, "bbox_est"),
                score=_as_float(record["score"], path, where, "score"),
                time_s=_as_time(record.get("time"), path, where),
            )
            empty.note(len(detections), where, det)
            detections.append(det)
    times, inconsistent = _image_times(detections, keys)
    detections = empty.apply(detections, path, options.empty_boxes)
    return DetectionSet(detections, times, "dict", path, inconsistent)


def _coco_detections(items: TopLevelItems, path: str, options: ParseOptions) -> DetectionSet:
    detections: list[Detection] = []
    empty = _EmptyBoxes()
    for index, record in items:
        where = f"record {index}"
        if not isinstance(record, dict):
            raise _fail(path, where, f"expected a dict, got {type(record).__name__}")
        for name in ("scene_id", "image_id", "category_id", "bbox", "score"):
            if name not in record:
                raise _fail(path, where, f"missing field '{name}'")
        rle = _as_rle(record.get("segmentation"), path, where)
        det = Detection(
            scene_id=_as_int(record["scene_id"], path, where, "scene_id"),
            im_id=_as_int(record["image_id"], path, where, "image_id"),
            obj_id=_as_int(record["category_id"], path, where, "category_id"),
            bbox_xywh=_as_bbox(record["bbox"], path, where, "bbox"),
            score=_as_float(record["score"], path, where, "score"),
            time_s=_as_time(record.get("time"), path, where),
            segmentation_rle=rle,
        )
        empty.note(len(detections), where, det)
        detections.append(det)
    times, inconsistent = _image_times(detections, (d.image_key for d in detections))
    detections = empty.apply(detections, path, options.empty_boxes)
    if options.decode_masks:
        detections = decode_detection_masks(detections)
    return DetectionSet(detections, times, "coco", path, inconsistent)


# The detection file formats, by name: the one place a format is added (its parser above, one entry
# here). The alias map, format detection, the error texts and load_detections derive from it; the CLI's
# `--format` help is a literal (building the parser loads no numpy), a test checks it names every entry.
# Order matters only for format="auto": the first entry of a top-level kind reads such files.
DETECTION_FORMATS: dict[str, DetectionFormat] = {
    "dict": DetectionFormat("dict", "dict", "a dict keyed 'scene_id/im_id'", _dict_detections,
                            aliases=("hipose", "fcos", "gdrnet", "yolox")),
    "coco": DetectionFormat("coco", "list", "a list of COCO-style records", _coco_detections,
                            aliases=("bop22", "bop23", "bop_coco")),
}
# Every value DetectionSet.format takes with the shipped formats: the file formats, then the GT
# oracle, which is no file (gt_info_to_detections builds it from loaded GT, load_detections refuses it).
FORMATS = (*DETECTION_FORMATS, GT_ORACLE)


def format_aliases() -> dict[str, str]:
    """Every name `load_detections(format=...)` accepts -> the format it names ("auto" -> "auto"),
    read from DETECTION_FORMATS at each call (a format added to the table is offered at once)."""
    aliases = {AUTO: AUTO}
    for fmt in DETECTION_FORMATS.values():
        aliases.update(dict.fromkeys((fmt.name, *fmt.aliases), fmt.name))
    return aliases


def _chosen_format(format: str) -> DetectionFormat | None:
    """The format `format` names (any case), None for "auto"; ValueError listing every name if unknown."""
    aliases = format_aliases()
    name = aliases.get(str(format).lower())
    if name is None:
        raise ValueError(f"unknown detection format {format!r}; expected one of {sorted(aliases)}")
    return None if name == AUTO else DETECTION_FORMATS[name]


def _format_of_top_level(kind: str) -> DetectionFormat | None:
    """The format "auto" picks for a top-level "dict" or "list" (the first of the table), else None."""
    return next((fmt for fmt in DETECTION_FORMATS.values() if fmt.top_level == kind), None)


def _cannot_tell(type_name: str) -> str:
    return f"cannot tell the detection format of a top-level {type_name}"


def _kind(data: Any) -> str:
    """"dict" | "list" | "other": the top-level kind of already-loaded JSON (as `_top_level` of text)."""
    return "dict" if isinstance(data, dict) else "list" if isinstance(data, list) else "other"


def _parse_document(fmt: DetectionFormat, data: Any, path: str, options: ParseOptions) -> DetectionSet:
    """Parse already-loaded JSON with `fmt`, refusing a top level of the wrong kind."""
    _check_policy(options.empty_boxes)
    kind = _kind(data)
    if kind != fmt.top_level:
        raise _fail(path, "top level", f"expected {fmt.expected}, got {type(data).__name__}")
    return fmt.parse(data.items() if kind == "dict" else enumerate(data), path, options)


def dict_records_to_detections(data: Any, path: str = "<dict>", empty_boxes: str = "keep") -> DetectionSet:
    """Parse the "scene/im"-keyed dict format (already loaded JSON) into a DetectionSet.

    empty_boxes: "keep" or "drop" the boxes under 1 px wide or high (one warning per file either way).
    """
    return _parse_document(DETECTION_FORMATS["dict"], data, path, ParseOptions(empty_boxes))


def coco_records_to_detections(data: Any, path: str = "<list>", decode_masks: bool = False,
                               empty_boxes: str = "keep") -> DetectionSet:
    """Parse the BOP 2022/2023 COCO-style list (already loaded JSON) into a DetectionSet.

    decode_masks: decode every `segmentation` RLE into `Detection.mask` ((H, W) bool) at load time;
    off by default because a full BOP file would need gigabytes (use `detection_to_mask` instead).
    empty_boxes: "keep" or "drop" the boxes under 1 px wide or high (one warning per file either way).
    """
    return _parse_document(DETECTION_FORMATS["coco"], data, path, ParseOptions(empty_boxes, decode_masks))


def detect_format(data: Any) -> str:
    """Format of already-loaded detection JSON, by its top-level kind: "dict" for a dict, "coco" for a
    list (the first format of DETECTION_FORMATS with that top level)."""
    fmt = _format_of_top_level(_kind(data))
    if fmt is None:
        raise DetectionFormatError(_cannot_tell(type(data).__name__))
    return fmt.name


def load_detections(path: str | os.PathLike[str], format: str = AUTO, decode_masks: bool = False,
                    empty_boxes: str = "keep") -> DetectionSet:
    """Load a detection file (a format of DETECTION_FORMATS, plain or gzip JSON).

    format: "auto" (the top level tells: dict -> "dict", list -> "coco"), or a name or alias of
    DETECTION_FORMATS (`format_aliases()`: "dict" or hipose/fcos/gdrnet/yolox, "coco" or
    bop22/bop23/bop_coco), in any case. empty_boxes: "keep" (the file as it is) or "drop" (runs) the
    boxes under 1 px wide or high, with one warning per file either way. The file is read under the
    input size cap (:mod:`hipose_bop.bounded_read`) and parsed record by record. Raises
    DetectionFormatError naming the file and the bad record.
    """
    chosen = _chosen_format(format)
    options = ParseOptions(empty_boxes, decode_masks)
    _check_policy(empty_boxes)
    path = Path(path)
    spath = str(path)
    text = _read_text(path)
    found, start = _top_level(text)
    if found == "other":  # not a container: json.loads gives the syntax error or the type to refuse
        try:
            data = json.loads(text)
        except (ValueError, RecursionError) as error:
            raise _json_failure(spath, error) from None
        if chosen is None:
            raise DetectionFormatError(f"{spath}: {_cannot_tell(type(data).__name__)}")
        return _parse_document(chosen, data, spath, options)
    fmt = chosen or _format_of_top_level(found)
    if fmt is None:  # "auto", and no format of the table reads this top-level kind
        raise DetectionFormatError(f"{spath}: {_cannot_tell(found)}")
    if fmt.top_level != found:
        raise _fail(spath, "top level", f"expected {fmt.expected}, got {found}")
    return fmt.parse(_stream_items(text, start, spath, is_object=found == "dict"), spath, options)


# ----------------------------------------------------------------------------- masks


def rle_to_mask(rle: Mapping[str, Any]) -> NDArray[np.bool_]:
    """Decode a COCO RLE (compressed string or uncompressed list counts) to an (H, W) bool mask."""
    height, width = (int(v) for v in rle["size"])
    counts = rle["counts"]
    if isinstance(counts, list):
        # the stub's RLE type knows only compressed (str/bytes) counts; pycocotools also takes a list
        encoded = mask_utils.frPyObjects({"counts": counts, "size": [height, width]},  # type: ignore[call-overload]
                                         height, width)
    else:
        encoded = {"counts": counts.encode("ascii") if isinstance(counts, str) else counts, "size": [height, width]}
    return mask_utils.decode(encoded).astype(bool)


def mask_to_rle(mask: NDArray[np.bool_]) -> dict[str, Any]:
    """Encode an (H, W) bool mask as a compressed COCO RLE {"counts": str, "size": [H, W]}."""
    if mask.ndim != 2:
        raise ValueError(f"mask must be (H, W), got shape {mask.shape}")
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    counts = rle["counts"]  # bytes from encode()
    return {"counts": counts.decode("ascii") if isinstance(counts, bytes) else counts,
            "size": [int(s) for s in rle["size"]]}


def detection_to_mask(det: Detection) -> NDArray[np.bool_] | None:
    """The detection's (H, W) bool mask: the decoded one, else decoded from its RLE, else None."""
    if det.mask is not None:
        return det.mask
    if det.segmentation_rle is None:
        return None
    return rle_to_mask(det.segmentation_rle)


def decode_detection_masks(detections: Sequence[Detection]) -> list[Detection]:
    """Copies of the detections with `mask` decoded from `segmentation_rle` where present."""
    return [
        det if det.segmentation_rle is None or det.mask is not None
        else _replace(det, mask=rle_to_mask(det.segmentation_rle))
        for det in detections
    ]


def _replace(det: Detection, **changes: Any) -> Detection:
    values = {name: getattr(det, name) for name in Detection.__dataclass_fields__}
    values.update(changes)
    return Detection(**values)


# ----------------------------------------------------------------------------- GT oracle


def jitter_boxes_xywh(
    boxes_xywh: Any,
    seed: int | np.random.Generator,
    shift_frac: float = 0.1,
    scale_frac: float = 0.1,
    *,
    same_scale: bool = False,
    padding: float = 1.0,
    integer: bool = False,
) -> NDArray[Any]:
    """Randomly shift and scale boxes by uniform noise relative to the box size: the one box jitter
    of the package (GT-oracle detections and training crops).

    boxes_xywh: (N, 4) or (4,) [x, y, w, h] px with w, h > 0. The centre moves by
    U(-shift_frac, shift_frac) * (w, h); the sides are scaled by 1 + U(-scale_frac, scale_frac) and
    then by ``padding``. Two draw schemes, each kept exactly so seeded runs repeat:

    - ``same_scale=False`` (GDR-Net "DZI", the GT-oracle detections): one scale per side; the
      shifts (N, 2) of all boxes are drawn first, then the scales (N, 2).
    - ``same_scale=True`` (the original HiPose `aug_Bbox`, training): one scale for both sides;
      box by box, the scale is drawn first, then the shift (2,).

    ``integer=True`` rounds as `aug_Bbox` does: size = max(int(w * s * padding), 1), corner =
    int(centre - size / 2). Returns (N, 4) float64 (int64 with ``integer``).
    """
    boxes = np.asarray(boxes_xywh, dtype=np.float64).reshape(-1, 4)
    if shift_frac < 0 or scale_frac < 0 or scale_frac >= 1:
        raise ValueError(f"need shift_frac >= 0 and 0 <= scale_frac < 1, got {shift_frac}, {scale_frac}")
    if np.any(boxes[:, 2:] <= 0):
        raise ValueError(f"boxes_xywh must have positive width and height; got {boxes_xywh!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    size = boxes[:, 2:]
    if same_scale:
        draws = rng.random((len(boxes), 3))  # per box: scale, then shift x, y (aug_Bbox's order)
        scale = (1.0 + scale_frac * (2.0 * draws[:, :1] - 1.0)) * np.ones((1, 2))
        shift = shift_frac * (2.0 * draws[:, 1:] - 1.0)
    else:
        shift = rng.uniform(-shift_frac, shift_frac, size.shape)
        scale = 1 + rng.uniform(-scale_frac, scale_frac, size.shape)
    centre = boxes[:, :2] + size / 2 + shift * size
    new_size = size * scale * padding  # (w * s) * padding, as aug_Bbox; * 1.0 is exact
    if integer:
        new_size = np.maximum(np.trunc(new_size), 1.0)
        return np.concatenate([np.trunc(centre - new_size / 2.0), new_size], axis=1).astype(np.int64)
    return np.concatenate([centre - new_size / 2, new_size], axis=1)


def gt_info_to_detections(
    gt_info: Mapping[ImageKey, Sequence[Any]],
    min_visib_fract: float = 0.0,
    jitter_seed: int | None = None,
    shift_frac: float = 0.1,
    scale_frac: float = 0.1,
    score: float = 1.0,
    time_s: float = 0.0,
    source: str = "scene_gt_info",
) -> DetectionSet:
    """GT-oracle detections from already-loaded scene_gt_info records.

    gt_info: {(scene_id, im_id): [entry, ...]} with each entry either a tuple
    (obj_id, bbox_visib [x, y, w, h] px, visib_fract) or a pair (obj_id, info) where `info` has the
    attributes `bbox_visib` and `visib_fract` (e.g. hipose_bop.data GtInfo). Instances with no visible
    pixels (BOP writes w = h = -1) or visib_fract < min_visib_fract give no box. jitter_seed=None
    keeps the exact boxes; an int jitters them reproducibly (`jitter_boxes_xywh`).
    """
    rows: list[tuple[ImageKey, int, NDArray[np.float64]]] = []
    for key in sorted(gt_info):
        for index, entry in enumerate(gt_info[key]):
            where = f"image {key[0]}/{key[1]} instance {index}"
            if len(entry) == 3:
                obj_id, bbox, visib = entry
            elif len(entry) == 2:
                obj_id, info = entry
                bbox, visib = info.bbox_visib, info.visib_fract
            else:
                raise _fail(source, where, "expected (obj_id, bbox_visib, visib_fract) or (obj_id, GtInfo)")
            box = np.asarray(bbox, dtype=np.float64).reshape(-1)
            if box.shape != (4,):
                raise _fail(source, where, f"bbox_visib must be [x, y, w, h], got {bbox!r}")
            if box[2] <= 0 or box[3] <= 0 or float(visib) < min_visib_fract:
                continue
            rows.append(((int(key[0]), int(key[1])), int(obj_id), box))
    boxes = np.stack([r[2] for r in rows]) if rows else np.zeros((0, 4))
    if jitter_seed is not None and len(rows):
        boxes = jitter_boxes_xywh(boxes, jitter_seed, shift_frac, scale_frac)
    detections = [
        Detection(key[0], key[1], obj_id, boxes[i], float(score), float(time_s))
        for i, (key, obj_id, _) in enumerate(rows)
    ]
    times = {(int(k[0]), int(k[1])): float(time_s) for k in gt_info}
    return DetectionSet(detections, times, GT_ORACLE, source)


# ----------------------------------------------------------------------------- filters


def filter_by_score(dets: DetectionSet, min_score: float) -> DetectionSet:
    """Keep detections with score >= min_score (HiPose test time uses 0.5). A NaN or infinite threshold
    is refused: NaN would drop every detection without a word."""
    if not math.isfinite(min_score):
        raise ValueError(f"min_score must be a finite number, got {min_score!r}")
    return dets.with_detections([d for d in dets.detections if d.score >= min_score])


def _ranked_within_groups(dets: DetectionSet) -> NDArray[np.int64]:
    """(N,) rank of each detection by descending score within its (scene, im, obj) group (0 = best)."""
    n = len(dets.detections)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    keys = np.asarray([(d.scene_id, d.im_id, d.obj_id) for d in dets.detections], dtype=np.int64)
    order = np.lexsort((np.arange(n), -dets.scores(), keys[:, 2], keys[:, 1], keys[:, 0]))
    sorted_keys = keys[order]
    new_group = np.ones(n, dtype=bool)
    new_group[1:] = np.any(sorted_keys[1:] != sorted_keys[:-1], axis=1)
    group_start = np.maximum.accumulate(np.where(new_group, np.arange(n), 0))
    ranks = np.empty(n, dtype=np.int64)
    ranks[order] = np.arange(n) - group_start
    return ranks


def top_k_per_object(dets: DetectionSet, k: int) -> DetectionSet:
    """Keep the k best-scoring detections of each object in each image (file order otherwise kept)."""
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    ranks = _ranked_within_groups(dets)
    return dets.with_detections([d for d, r in zip(dets.detections, ranks) if r < k])


def select_instances(dets: DetectionSet, mode: str = "many") -> DetectionSet:
    """"one": the best detection per object and image (HiPose train-time validation); "many": all."""
    if mode == "one":
        return top_k_per_object(dets, 1)
    if mode == "many":
        return dets
    raise ValueError(f"instance mode must be 'one' or 'many', got {mode!r}")


def targets_to_counts(targets: Iterable[Any]) -> dict[tuple[int, int, int], int]:
    """Normalise BOP'19 targets to {(scene_id, im_id, obj_id): inst_count}.

    Each target is a dict like the test_targets_bop19.json entries, an object with the attributes
    scene_id, im_id, obj_id, inst_count (hipose_bop.data Target), or a tuple in that order.
    """
    counts: dict[tuple[int, int, int], int] = {}
    for index, target in enumerate(targets):
        values: tuple[Any, ...]
        if isinstance(target, Mapping):
            values = (target.get("scene_id"), target.get("im_id"), target.get("obj_id"), target.get("inst_count", 1))
        elif isinstance(target, (tuple, list)):
            values = tuple(target) + (1,) * (4 - len(target)) if len(target) in (3, 4) else (None,) * 4
        else:
            values = tuple(getattr(target, name, None) for name in ("scene_id", "im_id", "obj_id", "inst_count"))
        if any(v is None for v in values):
            raise ValueError(f"target {index}: expected scene_id, im_id, obj_id, inst_count, got {target!r}")
        key = (int(values[0]), int(values[1]), int(values[2]))
        counts[key] = counts.get(key, 0) + int(values[3])
    return counts


def filter_to_targets(dets: DetectionSet, targets: Iterable[Any], limit_to_inst_count: bool = False) -> DetectionSet:
    """Keep only detections of (scene, im, obj) listed in the targets; images not targeted are dropped.

    limit_to_inst_count: also keep at most inst_count best detections per target.
    """
    counts = targets_to_counts(targets)
    ranks = _ranked_within_groups(dets)
    kept = [
        d for d, r in zip(dets.detections, ranks)
        if (d.scene_id, d.im_id, d.obj_id) in counts
        and (not limit_to_inst_count or r < counts[(d.scene_id, d.im_id, d.obj_id)])
    ]
    out = dets.with_detections(kept)
    target_images = {(s, i) for s, i, _ in counts}
    out.image_times_s = {k: v for k, v in dets.image_times_s.items() if k in target_images}
    return out


def clip_boxes_xywh(boxes_xywh: NDArray[np.float64], width: int, height: int) -> NDArray[np.float64]:
    """Clip (..., 4) [x, y, w, h] boxes to the image [0, width] x [0, height]; outside boxes get w/h 0."""
    boxes = np.asarray(boxes_xywh, dtype=np.float64)
    if boxes.shape[-1:] != (4,):
        raise ValueError(f"boxes must have shape (..., 4), got {boxes.shape}")
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got width={width}, height={height}")
    lo = np.array([0.0, 0.0])
    hi = np.array([float(width), float(height)])
    x0 = np.clip(boxes[..., :2], lo, hi)
    x1 = np.clip(boxes[..., :2] + boxes[..., 2:], lo, hi)
    return np.concatenate([x0, np.maximum(x1 - x0, 0.0)], axis=-1)


def truncate_boxes_xywh(boxes_xywh: NDArray[np.float64]) -> NDArray[np.int64]:
    """(..., 4) boxes truncated toward zero like Python int(), as HiPose does on load (parity)."""
    return np.trunc(np.asarray(boxes_xywh, dtype=np.float64)).astype(np.int64)


def clip_detections(dets: DetectionSet, width: int, height: int, drop_empty: bool = True) -> DetectionSet:
    """Clip every box to the image; drop_empty removes boxes with no pixel left inside the image (under
    1 px wide or high, `box_has_pixel`: the crop of such a box would be empty once int()-truncated).
    Not done by the original before padding (an option of runs: ``--clip-boxes``)."""
    clipped = clip_boxes_xywh(dets.boxes_xywh(), width, height)
    kept = [
        _replace(d, bbox_xywh=box) for d, box in zip(dets.detections, clipped)
        if not drop_empty or box_has_pixel(box)
    ]
    return dets.with_detections(kept)


def filter_detections(
    dets: DetectionSet,
    min_score: float | None = None,
    top_k: int | None = None,
    targets: Iterable[Any] | None = None,
    limit_to_inst_count: bool = False,
    image_size: tuple[int, int] | None = None,
) -> DetectionSet:
    """All filters in one call, applied in this order: clip to image_size (W, H) and drop empty boxes
    (only when image_size is given), score threshold, targets (optionally at most inst_count per
    target), top-k per object and image.

    HiPose test-time parity is `filter_detections(dets, min_score=0.5)`: every instance >= 0.5 and
    boxes NOT clipped (image_size None, the default). The original's test.py int()-truncates the
    box and pads it x1.5 as it is, so a box reaching outside the image gives a crop partly outside
    it (zero-filled); clipping first (image_size given) is an option that changes the crop.
    """
    if image_size is not None:
        dets = clip_detections(dets, int(image_size[0]), int(image_size[1]))
    if min_score is not None:
        dets = filter_by_score(dets, min_score)
    if targets is not None:
        dets = filter_to_targets(dets, targets, limit_to_inst_count=limit_to_inst_count)
    if top_k is not None:
        dets = top_k_per_object(dets, top_k)
    return dets


# ----------------------------------------------------------------------------- summary and writers


def summarize_detections(dets: DetectionSet) -> DetectionSummary:
    """Counts and ranges of a DetectionSet (what the CLI prints)."""
    per_image = np.asarray([len(v) for v in dets.by_image().values()], dtype=np.int64)
    scores = dets.scores()
    times = np.asarray([t for t in dets.image_times_s.values() if not math.isnan(t)], dtype=np.float64)
    boxes = dets.boxes_xywh()
    return DetectionSummary(
        source=dets.source,
        format=dets.format,
        images=len(dets.image_times_s),
        images_without_detections=int(np.sum(per_image == 0)) if per_image.size else 0,
        detections=len(dets.detections),
        obj_ids=dets.obj_ids,
        detections_per_image_min=int(per_image.min()) if per_image.size else 0,
        detections_per_image_max=int(per_image.max()) if per_image.size else 0,
        score_min=float(scores.min()) if scores.size else None,
        score_max=float(scores.max()) if scores.size else None,
        time_s_min=float(times.min()) if times.size else None,
        time_s_max=float(times.max()) if times.size else None,
        inconsistent_time_images=dets.inconsistent_time_images,
        with_segmentation=sum(1 for d in dets.detections if d.segmentation_rle is not None or d.mask is not None),
        boxes_with_negative_origin=int(np.sum(np.any(boxes[:, :2] < 0, axis=1))) if boxes.size else 0,
    )


def _json_time(time_s: float) -> float:
    return -1.0 if math.isnan(time_s) else float(time_s)


def detections_to_dict_records(dets: DetectionSet) -> dict[str, list[dict[str, Any]]]:
    """The "scene/im"-keyed dict format (every covered image is a key, numerically sorted)."""
    groups = dets.by_image()
    out: dict[str, list[dict[str, Any]]] = {}
    for key in sorted(groups):
        time_s = dets.image_times_s.get(key, math.nan)
        out[f"{key[0]}/{key[1]}"] = [
            {
                "bbox_est": [float(v) for v in d.bbox_xywh],
                "obj_id": int(d.obj_id),
                "score": float(d.score),
                "time": _json_time(time_s),
            }
            for d in groups[key]
        ]
    return out


def detections_to_coco_records(dets: DetectionSet) -> list[dict[str, Any]]:
    """The BOP 2022/2023 COCO-style list (segmentation written as compressed RLE where known)."""
    records = []
    for d in dets.detections:
        record: dict[str, Any] = {
            "bbox": [float(v) for v in d.bbox_xywh],
            "category_id": int(d.obj_id),
            "image_id": int(d.im_id),
            "scene_id": int(d.scene_id),
            "score": float(d.score),
            "time": _json_time(dets.image_times_s.get(d.image_key, math.nan)),
        }
        if d.segmentation_rle is not None:
            rle = d.segmentation_rle
            record["segmentation"] = mask_to_rle(rle_to_mask(rle)) if isinstance(rle["counts"], list) else rle
        elif d.mask is not None:
            record["segmentation"] = mask_to_rle(d.mask)
        records.append(record)
    return records


def _write_text_atomic(path: Path, text: str) -> None:
    data = text.encode("utf-8")
    (write_gzip_atomic if path.suffix == ".gz" else write_bytes_atomic)(path, data)


def save_detections_dict_atomic(path: str | os.PathLike[str], dets: DetectionSet) -> None:
    """Write the dict format atomically (temp file + rename), one image key per line."""
    records = detections_to_dict_records(dets)
    # Strict JSON: a non-finite box or score raises here instead of writing NaN/Infinity.
    lines = [f"  {json.dumps(key, allow_nan=False)}: {json.dumps(value, allow_nan=False)}"
             for key, value in records.items()]
    text = "{\n" + ",\n".join(lines) + "\n}\n" if lines else "{}\n"
    _write_text_atomic(Path(path), text)


def save_detections_coco_atomic(path: str | os.PathLike[str], dets: DetectionSet) -> None:
    """Write the BOP COCO-style list atomically, one record per line; gzip if the name ends in .gz."""
    records = detections_to_coco_records(dets)
    lines = [f"  {json.dumps(r, sort_keys=True, allow_nan=False)}" for r in records]
    text = "[\n" + ",\n".join(lines) + "\n]\n" if lines else "[]\n"
    _write_text_atomic(Path(path), text)
