"""Which 2D detections and which test images each paper table used (per dataset), by name.

The paper's tables were not all made with the same detections (HiPose paper §4.2-4.4; `docs/method.md` §14.8 and
the original's ``hipose/detection_results/`` folder, whose file names are kept here verbatim):

- Tab. 1 and Tab. 3 (LM-O ADD(-S)): "2D detection provided by CDPN ... FCOS ... trained only with
  PBR images" -> ``lmo/fcos_V57eSE_MSx1333_ColorAugAAEWeaker_8e_lmo_pbr.json``, on all 1,214 LM-O
  test images;
- Tab. 4 (YCB-V AUC): FCOS "trained with both real and synthetic images" ->
  ``ycbv/fcos_V57eSE_MSx1333_ColorAugAAEWeaker_8e_ycbv_real_pbr_8e_test_keyframe.json``, on the
  2,949 PoseCNN keyframes (``ycbv/keyframe.txt``);
- Tab. 5 (BOP): the BOP'23 default detections (GDRNPP), the ``gdrnpp/gdrnppdet-*`` files of the
  original's test configs (LM-O's detector is pbr+real), on the BOP'19 targets.

Which FCOS file the paper used is inferred from the text; no released config names it. GT-oracle
boxes (``gt``) are used only when asked for, and every output of such a run says "oracle".

A source name resolves to ``<detections_dir>/<file name as in the release>``; a missing file is an
error naming the file and where to put it (no silent fallback).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from hipose_bop.data.io import file_sha256

__all__ = [
    "DetectionSource",
    "DETECTION_SOURCES",
    "TablePreset",
    "TABLE_PRESETS",
    "ORACLE",
    "MissingDetectionsError",
    "ResolvedDetections",
    "default_detections_dir",
    "detection_source",
    "resolve_detections",
    "table_preset",
]

ORACLE = "gt"  # GT-oracle boxes from scene_gt_info.json (never a default)
ORACLE_ALIASES = ("gt", "oracle", "gt_oracle")


class MissingDetectionsError(FileNotFoundError):
    """A named detection source whose file is not where it should be (the message says where)."""


@dataclass(frozen=True)
class DetectionSource:
    """A detection file of the original release: ``file_name`` relative to ``detection_results/``."""

    name: str
    dataset: str
    file_name: str
    detector: str
    format: str  # "dict" (format A) or "coco" (BOP'22/'23, format B)


_FCOS = "fcos_V57eSE_MSx1333_ColorAugAAEWeaker_8e"
DETECTION_SOURCES: dict[tuple[str, str], DetectionSource] = {
    ("lmo", "fcos"): DetectionSource("fcos", "lmo", f"lmo/{_FCOS}_lmo_pbr.json", "CDPN FCOS, PBR only", "dict"),
    ("ycbv", "fcos"): DetectionSource("fcos", "ycbv", f"ycbv/{_FCOS}_ycbv_real_pbr_8e_test_keyframe.json",
                                      "CDPN FCOS, real + PBR, keyframes", "dict"),
    ("tless", "fcos"): DetectionSource("fcos", "tless", f"tless/{_FCOS}_tless_real_pbr.json",
                                       "CDPN FCOS, real + PBR", "dict"),
    ("lmo", "bop23"): DetectionSource("bop23", "lmo",
                                      "gdrnpp/gdrnppdet-pbrreal_lmo-test_202a2f15-cbd0-49df-90de-650428c6d157.json",
                                      "BOP'23 default (GDRNPP YOLOX, pbr+real)", "coco"),
    ("ycbv", "bop23"): DetectionSource("bop23", "ycbv",
                                       "gdrnpp/gdrnppdet-pbr_ycbv-test_cfa8a0cb-5ebe-45d9-b9ba-1fd53633ca01.json",
                                       "BOP'23 default (GDRNPP YOLOX, pbr)", "coco"),
    ("tless", "bop23"): DetectionSource("bop23", "tless",
                                        "gdrnpp/gdrnppdet-pbr_tless-test_bed88a8e-1e0e-405b-8c62-8e7b83cf8934.json",
                                        "BOP'23 default (GDRNPP YOLOX, pbr)", "coco"),
    # The original's train configs (format A): GDRNPP's YOLOX on the BOP'19 test images.
    ("lmo", "yolox"): DetectionSource("yolox", "lmo", "gdrnpp/yolox_x_640_lmo_pbr_lmo_bop_test.json",
                                      "GDRNPP YOLOX-x 640, PBR (train configs)", "dict"),
    ("ycbv", "yolox"): DetectionSource("yolox", "ycbv", "gdrnpp/yolox_x_640_ycbv_pbr_ycbv_bop_test.json",
                                       "GDRNPP YOLOX-x 640, PBR (train configs)", "dict"),
    ("tless", "yolox"): DetectionSource("yolox", "tless", "gdrnpp/yolox_x_640_tless_pbr_tless_bop_test.json",
                                        "GDRNPP YOLOX-x 640, PBR (train configs)", "dict"),
}


@dataclass(frozen=True)
class TablePreset:
    """What a real run for one paper table uses: detection source and image set per dataset."""

    table: str
    detections: dict[str, str]
    image_set: dict[str, str]
    note: str


TABLE_PRESETS: dict[str, TablePreset] = {
    "tab1_ablation": TablePreset("tab1_ablation", {"lmo": "fcos"}, {"lmo": "test_all"},
                                 "ablation on LM-O, as Tab. 3"),
    "tab3_lmo_add": TablePreset("tab3_lmo_add", {"lmo": "fcos"}, {"lmo": "test_all"},
                                "CDPN FCOS (PBR only), all 1,214 LM-O test images"),
    "tab4_ycbv_auc": TablePreset("tab4_ycbv_auc", {"ycbv": "fcos"}, {"ycbv": "keyframe"},
                                 "CDPN FCOS (real + PBR), 2,949 YCB-V keyframes"),
    "tab5_bop": TablePreset("tab5_bop", {"lmo": "bop23", "ycbv": "bop23", "tless": "bop23"},
                            {"lmo": "bop19", "ycbv": "bop19", "tless": "bop19"},
                            "BOP'23 default detections (GDRNPP), BOP'19 targets"),
}


def table_preset(table: str, dataset: str) -> tuple[str, str]:
    """(detection source name, image set) of ``table`` on ``dataset``; ValueError if the table
    has no real run on that dataset."""
    preset = TABLE_PRESETS.get(table)
    if preset is None or dataset not in preset.detections:
        raise ValueError(f"table {table!r} has no real-data preset for dataset {dataset!r} "
                         f"(known: { {t: sorted(p.detections) for t, p in TABLE_PRESETS.items()} })")
    return preset.detections[dataset], preset.image_set[dataset]


def detection_source(dataset: str, name: str) -> DetectionSource:
    """The named source of ``dataset``; ValueError listing the names that exist."""
    source = DETECTION_SOURCES.get((dataset, name))
    if source is None:
        names = sorted(n for d, n in DETECTION_SOURCES if d == dataset)
        raise ValueError(f"no detection source {name!r} for dataset {dataset!r}; expected one of {names}, "
                         f"'gt' (GT-oracle boxes) or a detection file path")
    return source


def default_detections_dir(datasets_root: str | Path) -> Path:
    """Where named sources are looked up by default: ``<datasets_root>/detection_results`` (a copy of
    the original release's ``hipose/detection_results/``, subfolders kept)."""
    return Path(datasets_root) / "detection_results"


@dataclass(frozen=True)
class ResolvedDetections:
    """What a run uses: ``kind`` "oracle" | "source" | "file", the file (None for oracle), a label
    for CSV names / tables (``oracle`` for GT boxes) and the file's SHA-256."""

    kind: str
    label: str
    path: Path | None
    description: str
    sha256: str | None

    def to_dict(self) -> dict[str, str | None]:
        return {"kind": self.kind, "label": self.label, "path": None if self.path is None else str(self.path),
                "description": self.description, "sha256": self.sha256}


def _label_of_file(path: Path) -> str:
    """A short CSV-safe label of a detection file: its stem without a ``_<dataset>-<split>`` tail."""
    stem = re.sub(r"_[a-z0-9]+-[a-z0-9_]+$", "", path.name.split(".")[0])
    return "".join(c if c.isalnum() else "-" for c in stem).strip("-")[:40] or "file"


def resolve_detections(dataset: str, spec: str, detections_dir: str | Path | None = None,
                       *, check: bool = True, digest: bool = True) -> ResolvedDetections:
    """A detections argument -> what the run reads. ``spec``: ``gt`` (oracle), a source name of
    :data:`DETECTION_SOURCES` (looked up in ``detections_dir``) or a file path. ``check``: raise
    :class:`MissingDetectionsError` when the file is missing (``False`` for dry runs)."""
    if spec in ORACLE_ALIASES:
        return ResolvedDetections("oracle", "oracle", None, "GT-oracle boxes from scene_gt_info.json", None)
    if (dataset, spec) in DETECTION_SOURCES:
        source = detection_source(dataset, spec)
        if detections_dir is None:
            raise ValueError(f"detection source {spec!r} needs a detections folder (--detections-dir)")
        path = Path(detections_dir) / source.file_name
        if not path.is_file():
            if check:
                raise MissingDetectionsError(
                    f"detections {spec!r} of {dataset}: expected file {source.file_name} under {detections_dir} "
                    f"(not found: {path}); copy it from the HiPose release's hipose/detection_results/ "
                    f"(keep the subfolder) or pass --detections-dir / a file path")
            return ResolvedDetections("source", spec, path, source.detector, None)
        return ResolvedDetections("source", spec, path, source.detector, file_sha256(path) if digest else None)
    path = Path(spec)
    if not path.is_file():
        if any(n == spec for _, n in DETECTION_SOURCES):
            detection_source(dataset, spec)  # a known name, but not for this dataset: say which exist
        if check:
            raise MissingDetectionsError(f"detections {spec!r}: no such file, and not a source name of {dataset} "
                                         f"({sorted(n for d, n in DETECTION_SOURCES if d == dataset)}) or 'gt'")
        return ResolvedDetections("file", _label_of_file(path), path, "detection file", None)
    return ResolvedDetections("file", _label_of_file(path), path, "detection file",
                              file_sha256(path) if digest else None)
