"""Literature evaluation of a results CSV: ADD(-S) < 0.1 d recall and PoseCNN AUC tables (docs/bop_rules.md §10).

Image sets (``image_set``, see :func:`resolve_image_set`):

- ``"bop19"``: the BOP'19 targets (``test_targets_bop19.json``; LM-O 200 images, YCB-V 900) — the
  set of the BOP table (Tab. 5), not of the paper's ADD(-S)/AUC tables;
- ``"test_all"``: every image of the test split, every GT instance (LM-O 1,214 images, Tab. 3);
- ``"keyframe"`` or a path: a keyframe file, one ``<scene>/<im>`` per line (YCB-V ``keyframe.txt``
  of PoseCNN, 2,949 images, Tab. 4); ``"keyframe"`` reads ``<dataset>/keyframe.txt``.

Per target (scene, im, obj): the estimates with score >= ``min_score`` (0.5, the detection
threshold of the original's ``test.py``) are ranked by score; ``instances="inst_count"`` keeps the
top ``inst_count`` of them (BOP rule; LM-O has one instance per object, so this is the
"one detection per object" rule of CDPN/GDR-Net), ``instances="all"`` keeps all of them. They are
assigned greedily (by score) to the GT instances of the object with the smallest ADD(-S); a GT
without an estimate gets an infinite error (HiPose counts failures as 10000 mm, which is the same
for both metrics). Vertices come from ``models/`` like HiPose (``model_kind="full"``), falling back
to ``models_eval/``. The recall and AUC maths is :mod:`hipose_bop.metrics.add_s_auc`;
:func:`write_literature_report` is ``hipose-bop evaluate --literature`` (the errors CSV and the summary).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from hipose_bop.atomic import atomic_write
from hipose_bop.data import BopDataset
from hipose_bop.data.bop import Target
from hipose_bop.data.io import read_text
from hipose_bop.deprecation import renamed_keywords
from hipose_bop.metrics.add_s_auc import (
    SYMMETRIC_PRESETS,
    ObjectTable,
    add_recall_table,
    auc_table,
    symmetric_obj_ids,
)
from hipose_bop.metrics.pose_error import PointModel, add, adi
from hipose_bop.results import load_bop19_csv, parse_result_filename

__all__ = ["IMAGE_SETS", "INSTANCE_RULES", "LiteratureResult", "LiteratureReport", "evaluate_literature",
           "read_keyframes", "resolve_image_set", "image_set_label", "write_literature_report"]

IMAGE_SETS = ("bop19", "test_all", "keyframe")
INSTANCE_RULES = ("inst_count", "all")
# The original's hipose/test.py (get_detection_results_vivo) keeps detections with score >= 0.5.
ORIGINAL_MIN_SCORE = 0.5


def read_keyframes(path: str | os.PathLike[str]) -> list[tuple[int, int]]:
    """(scene_id, im_id) pairs of a keyframe file: one ``<scene>/<im>`` per line (PoseCNN / YCB-V
    ``keyframe.txt``, e.g. ``0048/000001``); blank lines and ``#`` comments are skipped."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: keyframe file not found (YCB-V: keyframe.txt of PoseCNN, "
                                f"one <scene>/<im> per line, put it at <datasets>/ycbv/keyframe.txt)")
    out = []
    for number, line in enumerate(read_text(path, "keyframe file").splitlines(), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        parts = text.replace("/", " ").split()
        if len(parts) != 2 or not all(p.isdigit() for p in parts):
            raise ValueError(f"{path}: line {number}: expected <scene_id>/<im_id> (e.g. 0048/000001), got {line!r}")
        out.append((int(parts[0]), int(parts[1])))
    return out


def image_set_label(image_set: str) -> str:
    """Short text for CSV names, metadata and table provenance (a path -> ``keyframe:<file name>``)."""
    return image_set if image_set in ("bop19", "test_all", "keyframe") else f"keyframe:{Path(image_set).name}"


def resolve_image_set(ds: BopDataset, split: str, image_set: str = "bop19") -> list[Target]:
    """Targets (scene, im, obj, inst_count) of an image set of ``ds``; see the module docstring.

    For ``test_all`` and keyframes every GT instance of the listed images is a target (the literature
    convention: no visibility filter)."""
    if image_set == "bop19":
        return ds.targets_bop19()
    if image_set == "test_all":
        images = [(s, i) for s in ds.scene_ids(split) for i in ds.image_ids(split, s)]
    else:
        images = read_keyframes(ds.path / "keyframe.txt" if image_set == "keyframe" else image_set)
    targets = []
    for scene_id, im_id in images:
        counts: dict[int, int] = {}
        for g in ds.gt(split, scene_id, im_id):
            counts[g.obj_id] = counts.get(g.obj_id, 0) + 1
        targets += [Target(scene_id, im_id, o, n) for o, n in sorted(counts.items())]
    return targets


@dataclass
class LiteratureResult:
    """errors: one row per target GT (scene_id, im_id, obj_id, gt_id, est_id, add_mm, adi_mm,
    add_s_mm = ADD(-S) under the preset); the three per-object tables."""

    errors: pd.DataFrame
    add_s_recall: ObjectTable
    auc_adds: ObjectTable
    auc_add_s: ObjectTable
    preset: str
    image_set: str = "bop19"
    n_images: int = 0
    min_score: float | None = ORIGINAL_MIN_SCORE
    instances: str = "inst_count"


@renamed_keywords(dataset_root="datasets_root")
def evaluate_literature(
    results_csv: str | os.PathLike[str],
    datasets_root: str | os.PathLike[str],
    dataset: str | None = None,
    split: str | None = None,
    preset: str = "paper",
    model_kind: str = "full",
    threshold: float = 0.1,
    progress: bool = True,
    image_set: str = "bop19",
    min_score: float | None = ORIGINAL_MIN_SCORE,
    instances: str = "inst_count",
) -> LiteratureResult:
    """ADD(-S) recall at ``threshold`` * diameter and AUC of ADD-S / ADD(-S) up to 10 cm over the
    targets of ``image_set``; ``min_score`` (None = all) and ``instances`` as in the module docstring."""
    if instances not in INSTANCE_RULES:
        raise ValueError(f"instances must be one of {INSTANCE_RULES}; got {instances!r}")
    results_csv = Path(results_csv)
    if dataset is None:
        dataset = parse_result_filename(results_csv).dataset
    ds = BopDataset(datasets_root, dataset)
    split = split or ds.params.test_split
    # Datasets without a published symmetric set (e.g. the demo) use their models_info symmetries.
    sym = set(symmetric_obj_ids(dataset, preset) if dataset in SYMMETRIC_PRESETS[preset]
              else ds.params.symmetric_obj_ids)
    info = ds.models_info("eval")
    estimates = [e for e in load_bop19_csv(results_csv) if min_score is None or e.score >= min_score]
    targets = resolve_image_set(ds, split, image_set)
    by_key: dict[tuple[int, int, int], list] = {}
    for est in estimates:
        by_key.setdefault((est.scene_id, est.im_id, est.obj_id), []).append(est)
    models: dict[int, PointModel] = {}
    rows = []
    for target in tqdm(targets, desc="ADD(-S)", unit="target", disable=not progress):
        o = target.obj_id
        if o not in models:
            kind = model_kind if ds.has_model(o, model_kind) else "eval"
            models[o] = PointModel.from_points(ds.load_model(o, kind).vertices_mm)
        gts = [(i, g) for i, g in enumerate(ds.gt(split, target.scene_id, target.im_id)) if g.obj_id == o]
        kept = sorted(by_key.get((target.scene_id, target.im_id, o), []), key=lambda e: e.score,
                      reverse=True)[: target.inst_count if instances == "inst_count" else None]
        errs = np.array([[(add(e.R, e.t_mm, g.R, g.t_mm, models[o].pts), adi(e.R, e.t_mm, g.R, g.t_mm, models[o]))
                          for _, g in gts] for e in kept]).reshape(len(kept), len(gts), 2)
        choice = errs[..., 1] if o in sym else errs[..., 0]
        taken: dict[int, int] = {}
        for e in range(len(kept)):  # greedy by score (kept is sorted), smallest ADD(-S) first
            free = [k for k in range(len(gts)) if k not in taken.values()]
            if free:
                taken[e] = free[int(np.argmin(choice[e, free]))]
        gt_to_est = {k: e for e, k in taken.items()}
        for k, (gt_id, _) in enumerate(gts):
            matched = gt_to_est.get(k)
            a, s = (np.inf, np.inf) if matched is None else errs[matched, k]
            rows.append({"scene_id": target.scene_id, "im_id": target.im_id, "obj_id": o, "gt_id": gt_id,
                         "est_id": -1 if matched is None else matched, "add_mm": a, "adi_mm": s,
                         "add_s_mm": s if o in sym else a})
    frame = pd.DataFrame(rows, columns=["scene_id", "im_id", "obj_id", "gt_id", "est_id", "add_mm", "adi_mm",
                                        "add_s_mm"])
    if frame.empty:
        raise ValueError(f"{results_csv}: no target of {dataset} in image set {image_set!r} to evaluate")
    diam = {int(k): float(v.diameter_mm) for k, v in info.items()}
    objs = sorted(set(frame["obj_id"].tolist()))
    return LiteratureResult(
        errors=frame,
        add_s_recall=add_recall_table(frame["obj_id"], frame["add_s_mm"], diam, threshold, objs),
        auc_adds=auc_table(frame["obj_id"], frame["adi_mm"], objects=objs),
        auc_add_s=auc_table(frame["obj_id"], frame["add_s_mm"], objects=objs),
        preset=preset,
        image_set=image_set_label(image_set),
        n_images=len({(t.scene_id, t.im_id) for t in targets}),
        min_score=min_score,
        instances=instances,
    )


@dataclass(frozen=True)
class LiteratureReport:
    """What :func:`write_literature_report` wrote: the evaluation and its errors CSV."""

    result: LiteratureResult
    errors_csv: Path

    def summary_lines(self) -> list[str]:
        """One line per table: mean over objects, pooled over instances, and every object."""
        lines = []
        for title, table in (("ADD(-S)<0.1d recall", self.result.add_s_recall), ("AUC ADD-S", self.result.auc_adds),
                             ("AUC ADD(-S)", self.result.auc_add_s)):
            cells = ", ".join(f"{o}: {v:.4f}" for o, v in table.per_object.items())
            lines.append(f"{title} [{self.result.preset}]: mean {table.mean:.4f}, all {table.pooled:.4f} ({cells})")
        return lines


@renamed_keywords(dataset_root="datasets_root")
def write_literature_report(
    results_csv: str | os.PathLike[str],
    datasets_root: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    dataset: str | None = None,
    preset: str = "paper",
    progress: bool = True,
    image_set: str = "bop19",
    min_score: float | None = ORIGINAL_MIN_SCORE,
    instances: str = "inst_count",
) -> LiteratureReport:
    """:func:`evaluate_literature` of a results CSV, its per-GT errors written to
    ``out_dir/literature_errors.csv``."""
    result = evaluate_literature(results_csv, datasets_root, dataset=dataset, preset=preset, progress=progress,
                                 image_set=image_set, min_score=min_score, instances=instances)
    path = Path(out_dir) / "literature_errors.csv"
    with atomic_write(path, "w", encoding="utf-8", newline="") as handle:
        result.errors.to_csv(handle, index=False)
    return LiteratureReport(result, path)
