"""Literature evaluation of a results CSV: ADD(-S) < 0.1 d recall and PoseCNN AUC tables (§10).

Per BOP19 target (scene, im, obj): the top ``inst_count`` estimates by score are assigned greedily
(by score) to the GT instances of the object with the smallest ADD(-S); a GT without an estimate gets
an infinite error (HiPose counts failures as 10000 mm, which is the same for both metrics).
Vertices come from ``models/`` like HiPose (``model_kind="full"``), falling back to ``models_eval/``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from hipose_bop.data import BopDataset
from hipose_bop.metrics.literature import (
    SYMMETRIC_PRESETS,
    ObjectTable,
    add_recall_table,
    auc_table,
    symmetric_obj_ids,
)
from hipose_bop.metrics.pose_error import PointModel, add, adi
from hipose_bop.results import load_bop19_csv, parse_result_filename

__all__ = ["LiteratureResult", "evaluate_literature"]


@dataclass
class LiteratureResult:
    """errors: one row per target GT (scene_id, im_id, obj_id, gt_id, est_id, add_mm, adi_mm,
    add_s_mm = ADD(-S) under the preset); the three per-object tables."""

    errors: pd.DataFrame
    add_s_recall: ObjectTable
    auc_adds: ObjectTable
    auc_add_s: ObjectTable
    preset: str


def evaluate_literature(
    results_csv: str | os.PathLike[str],
    dataset_root: str | os.PathLike[str],
    dataset: str | None = None,
    split: str | None = None,
    preset: str = "paper",
    model_kind: str = "full",
    threshold: float = 0.1,
    progress: bool = True,
) -> LiteratureResult:
    """ADD(-S) recall at ``threshold`` * diameter and AUC of ADD-S / ADD(-S) up to 10 cm."""
    results_csv = Path(results_csv)
    if dataset is None:
        dataset = parse_result_filename(results_csv).dataset
    ds = BopDataset(dataset_root, dataset)
    split = split or ds.params.test_split
    # Datasets without a published symmetric set (e.g. the demo) use their models_info symmetries.
    sym = set(symmetric_obj_ids(dataset, preset) if dataset in SYMMETRIC_PRESETS[preset]
              else ds.params.symmetric_obj_ids)
    info = ds.models_info("eval")
    estimates = load_bop19_csv(results_csv)
    by_key: dict[tuple[int, int, int], list] = {}
    for est in estimates:
        by_key.setdefault((est.scene_id, est.im_id, est.obj_id), []).append(est)
    models: dict[int, PointModel] = {}
    rows = []
    for target in tqdm(ds.targets_bop19(), desc="ADD(-S)", unit="target", disable=not progress):
        o = target.obj_id
        if o not in models:
            kind = model_kind if ds.has_model(o, model_kind) else "eval"
            models[o] = PointModel.from_points(ds.load_model(o, kind).vertices_mm)
        gts = [(i, g) for i, g in enumerate(ds.gt(split, target.scene_id, target.im_id)) if g.obj_id == o]
        kept = sorted(by_key.get((target.scene_id, target.im_id, o), []), key=lambda e: e.score,
                      reverse=True)[: target.inst_count]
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
            e = gt_to_est.get(k)
            a, s = (np.inf, np.inf) if e is None else errs[e, k]
            rows.append({"scene_id": target.scene_id, "im_id": target.im_id, "obj_id": o, "gt_id": gt_id,
                         "est_id": -1 if e is None else e, "add_mm": a, "adi_mm": s,
                         "add_s_mm": s if o in sym else a})
    frame = pd.DataFrame(rows, columns=["scene_id", "im_id", "obj_id", "gt_id", "est_id", "add_mm", "adi_mm",
                                        "add_s_mm"])
    if frame.empty:
        raise ValueError(f"{results_csv}: no BOP19 target of {dataset} to evaluate")
    diam = {int(k): float(v.diameter_mm) for k, v in info.items()}
    objs = sorted(set(frame["obj_id"].tolist()))
    return LiteratureResult(
        errors=frame,
        add_s_recall=add_recall_table(frame["obj_id"], frame["add_s_mm"], diam, threshold, objs),
        auc_adds=auc_table(frame["obj_id"], frame["adi_mm"], objects=objs),
        auc_add_s=auc_table(frame["obj_id"], frame["add_s_mm"], objects=objs),
        preset=preset,
    )
