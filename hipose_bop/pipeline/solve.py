"""Solving saved predictions with any solver variant and writing BOP19 result CSVs.

The ``time`` column is, per image, the detector's time for the image plus the prediction and
solver time of every estimate of the image, so it is identical for all estimates of an image as
BOP requires (the original writes seconds per detection, which breaks that rule, docs/method.md §10.2).
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from hipose_bop.pipeline.predict import ImagePredictions
from hipose_bop.results import PoseEstimate, save_bop19_csv_atomic
from hipose_bop.solvers import SolverObject, get_variant, solve

__all__ = ["SolvedImage", "solve_images", "result_csv_name", "write_results"]


@dataclass(frozen=True)
class SolvedImage:
    """The estimates of one image by one solver variant and the image's total time (s)."""

    scene_id: int
    im_id: int
    estimates: list[PoseEstimate]
    n_failed: int
    image_time_s: float


def result_csv_name(method: str, dataset: str, split: str) -> str:
    """BOP file name METHOD_DATASET-SPLIT.csv; the method may hold letters, digits and '-' only."""
    method = re.sub(r"[^A-Za-z0-9-]+", "-", method).strip("-")
    if not method:
        raise ValueError("result_csv_name: method name is empty after removing unsupported characters")
    return f"{method}_{dataset}-{split}.csv"


def solve_images(
    images: Sequence[ImagePredictions],
    variant_name: str,
    objects: Mapping[int, SolverObject],
    seed: int = 0,
) -> list[SolvedImage]:
    """Run one solver variant on every prediction; failures give no estimate (as the original)."""
    variant = get_variant(variant_name, seed=seed)
    solved = []
    for image in images:
        estimates, timed = [], []
        failed = 0
        for prediction in image.predictions:
            obj = objects.get(prediction.obj_id)
            if obj is None:
                raise ValueError(f"no encoding/solver object for obj {prediction.obj_id} (encode the dataset first)")
            start = time.perf_counter()
            result = solve(variant, prediction, obj, seed=seed)
            timed.append(time.perf_counter() - start)
            if not result.success:
                failed += 1
                continue
            estimates.append((prediction, result))
        total = image.detection_time_s + sum(image.predict_times_s) + sum(timed)
        solved.append(
            SolvedImage(
                image.scene_id,
                image.im_id,
                [PoseEstimate(image.scene_id, image.im_id, p.obj_id, p.score, r.R, r.t_mm, total)
                 for p, r in estimates],
                failed,
                total,
            )
        )
    return solved


def write_results(solved: Sequence[SolvedImage], path: str | Path) -> Path:
    """Write all estimates to one BOP19 CSV (atomic)."""
    return save_bop19_csv_atomic(path, [est for image in solved for est in image.estimates])
