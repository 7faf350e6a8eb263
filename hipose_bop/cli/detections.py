"""`hipose-bop detections FILE [--json]`: summary of a detection file (thin face over hipose_bop.detections)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from hipose_bop.cli import print_json
from hipose_bop.cli.options import finite_float

if TYPE_CHECKING:
    from hipose_bop.detections import DetectionSummary


def summary_to_text(summary: DetectionSummary) -> str:
    """Human-readable lines of a DetectionSummary."""

    def rng(lo: float | None, hi: float | None, fmt: str) -> str:
        return "n/a" if lo is None or hi is None else f"{lo:{fmt}} .. {hi:{fmt}}"

    return "\n".join(
        [
            f"file:        {summary.source}",
            f"format:      {summary.format}",
            f"images:      {summary.images} ({summary.images_without_detections} without detections)",
            f"detections:  {summary.detections} "
            f"({summary.detections_per_image_min}-{summary.detections_per_image_max} per image)",
            f"objects:     {len(summary.obj_ids)}: {', '.join(str(o) for o in summary.obj_ids)}",
            f"score range: {rng(summary.score_min, summary.score_max, '.4f')}",
            f"time range:  {rng(summary.time_s_min, summary.time_s_max, '.4f')} s per image"
            + (f" ({summary.inconsistent_time_images} images with unequal times)"
               if summary.inconsistent_time_images else ""),
            f"masks:       {summary.with_segmentation}",
            f"boxes with negative origin: {summary.boxes_with_negative_origin}",
        ]
    )


def _run(args: argparse.Namespace) -> int:
    # Lazy, as every command: hipose_bop.detections pulls numpy and pycocotools, which `--help` does not need.
    from hipose_bop.bounded_read import read_input_bytes
    from hipose_bop.detections import filter_detections, load_detections, summarize_detections

    # The file as it is: boxes under 1 px are counted in a warning and kept (run and predict drop them).
    dets = load_detections(args.file, format=args.format, empty_boxes="keep")
    targets = None
    if args.targets:
        path = Path(args.targets)
        if not path.is_file():
            raise FileNotFoundError(f"targets file not found: {path}")
        try:  # untrusted too: read under the input size cap
            targets = json.loads(read_input_bytes(path, what="targets file").decode("utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as error:
            raise ValueError(f"{path}: not valid JSON: {error}") from None
    dets = filter_detections(dets, min_score=args.min_score, top_k=args.top_k, targets=targets)
    summary = summarize_detections(dets)
    if args.json:
        print_json(summary.to_dict(), indent=2)
    else:
        print(summary_to_text(summary))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "detections",
        help="summarise a detection file (HiPose dict or BOP'22/'23 COCO list)",
        description="Print format, images, detections, objects, score and time ranges of a detection file.",
    )
    parser.add_argument("file", help="detection file (.json or .json.gz)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    # The names of hipose_bop.detections.DETECTION_FORMATS, spelt here because importing the table would load numpy
    # (tests/detections/test_detection_formats.py checks that this help names every format of it).
    parser.add_argument("--format", default="auto", help="auto (default), dict or coco")
    parser.add_argument("--min-score", type=finite_float, default=None,
                        help="summarise only detections >= this score (a finite number)")
    parser.add_argument("--top-k", type=int, default=None, help="keep the k best detections per object and image")
    parser.add_argument("--targets", default=None, help="keep only the targets of a test_targets_bop19.json")
    parser.set_defaults(func=_run)
