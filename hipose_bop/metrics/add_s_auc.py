"""The literature metrics' maths (docs/bop_rules.md §10): ADD(-S) recall at 0.1 d (LM-O style) and the
PoseCNN AUC of ADD-S / ADD(-S) up to 10 cm (YCB-V style), as per-object tables of given errors.
Evaluating a results CSV with them (image sets, estimates matched to GT) is ``eval.literature``.

Symmetric-object sets are named presets (docs/bop_rules.md §10.3): ``"paper"`` = HiPose's ``*_symmetry_obj`` (= the
paper's starred objects, the PoseCNN convention for YCB-V), ``"bop"`` = bop_toolkit's
``symmetric_obj_ids``. They differ only on YCB-V.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hipose_bop.dataset_registry import REGISTRY

__all__ = [
    "SYMMETRIC_PRESETS",
    "symmetric_obj_ids",
    "auc_posecnn",
    "ObjectTable",
    "add_recall_table",
    "auc_table",
]

# Both presets come from the dataset registry: "paper" for the datasets HiPose reports on, "bop" for all.
SYMMETRIC_PRESETS: dict[str, dict[str, tuple[int, ...]]] = {
    "paper": {name: e.literature_symmetric for name, e in REGISTRY.items() if e.in_hipose_paper},
    "bop": {name: e.symmetric_obj_ids for name, e in REGISTRY.items()},
}


def symmetric_obj_ids(dataset: str, preset: str = "paper") -> tuple[int, ...]:
    """Symmetric objects (ADI instead of ADD) of ``dataset`` under ``preset`` ("paper" or "bop")."""
    if preset not in SYMMETRIC_PRESETS:
        raise ValueError(f"symmetric preset must be one of {sorted(SYMMETRIC_PRESETS)}; got {preset!r}")
    table = SYMMETRIC_PRESETS[preset]
    if dataset not in table:
        raise ValueError(f"no symmetric-object preset for dataset {dataset!r} (known: {sorted(table)})")
    return table[dataset]


def auc_posecnn(errors_m: ArrayLike, max_threshold_m: float = 0.1) -> float:
    """Area under the accuracy-threshold curve up to ``max_threshold_m`` (PoseCNN /
    YCB_Video_toolbox ``evaluate_poses_keyframe.m``, HiPose ``compute_auc_posecnn``), in [0, 1].

    errors_m: (n,) errors in **metres** (failures as inf or any value > max). Steps exactly as
    docs/bop_rules.md §10.2: sort; > max -> inf; acc = (1..n)/n; keep finite; mrec = [0, d, max],
    mpre = [0, acc, acc_last]; running max; sum of (mrec[i] - mrec[i-1]) mpre[i] over changes, / max.
    NaN when no error is within the range (as the original).
    """
    d = np.sort(np.asarray(errors_m, dtype=np.float64).reshape(-1))
    if d.size == 0:
        raise ValueError("auc_posecnn: empty error list")
    if np.any(np.isnan(d)):
        raise ValueError("auc_posecnn: errors contain NaN (encode failures as inf)")
    d[d > max_threshold_m] = np.inf
    accuracy = np.cumsum(np.ones(d.shape)) / d.size
    finite = np.isfinite(d)
    d, accuracy = d[finite], accuracy[finite]
    if d.size == 0:
        return float("nan")
    mrec = np.concatenate(([0.0], d, [max_threshold_m]))
    mpre = np.concatenate(([0.0], accuracy, [accuracy[-1]]))
    mpre = np.maximum.accumulate(mpre)  # mpre[i] = max(mpre[i], mpre[i-1]) for increasing i
    i = np.flatnonzero(mrec[1:] != mrec[:-1]) + 1
    return float(np.sum((mrec[i] - mrec[i - 1]) * mpre[i]) / max_threshold_m)


@dataclass
class ObjectTable:
    """Per-object values (e.g. recall or AUC in [0, 1]), their mean over objects ("Average") and the
    value pooled over all instances ("All"), with the instance count per object."""

    per_object: dict[int, float]
    counts: dict[int, int]
    mean: float
    pooled: float

    def to_rows(self, names: Mapping[int, str] | None = None) -> list[dict[str, object]]:
        rows: list[dict[str, object]] = [
            {"obj_id": o, "name": (names or {}).get(o, str(o)), "value": v, "count": self.counts[o]}
            for o, v in self.per_object.items()
        ]
        rows.append({"obj_id": -1, "name": "mean", "value": self.mean, "count": sum(self.counts.values())})
        return rows


def _group(obj_ids: ArrayLike, values: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    obj = np.asarray(obj_ids, dtype=np.int64).reshape(-1)
    val = np.asarray(values, dtype=np.float64).reshape(-1)
    if obj.shape != val.shape:
        raise ValueError(f"obj_ids and errors must have the same length; got {obj.shape} and {val.shape}")
    if obj.size == 0:
        raise ValueError("no instances to score")
    return obj, val


def add_recall_table(
    obj_ids: ArrayLike,
    errors_mm: ArrayLike,
    diameters_mm: Mapping[int, float],
    threshold: float = 0.1,
    objects: Sequence[int] | None = None,
) -> ObjectTable:
    """ADD(-S) recall: fraction of instances with error < threshold * diameter (strict), per object.

    obj_ids, errors_mm: (n,) one entry per GT instance (a missing estimate = inf; NaN counts as a
    failure like HiPose's 10000). objects: the rows of the table (default: the objects present).
    """
    obj, err = _group(obj_ids, errors_mm)
    err = np.where(np.isnan(err), np.inf, err)
    try:
        limit = np.array([threshold * float(diameters_mm[int(o)]) for o in obj])
    except KeyError as error:
        raise ValueError(f"add_recall_table: no diameter for object {error}") from error
    ok = err < limit
    keys = list(objects) if objects is not None else sorted(set(obj.tolist()))
    per = {int(o): float(ok[obj == o].mean()) if np.any(obj == o) else 0.0 for o in keys}
    counts = {int(o): int(np.sum(obj == o)) for o in keys}
    return ObjectTable(per, counts, float(np.mean(list(per.values()))), float(ok.mean()))


def auc_table(
    obj_ids: ArrayLike, errors_mm: ArrayLike, max_threshold_m: float = 0.1, objects: Sequence[int] | None = None
) -> ObjectTable:
    """PoseCNN AUC per object from errors in mm (converted to metres, as HiPose divides by 1000)."""
    obj, err = _group(obj_ids, errors_mm)
    err_m = np.where(np.isnan(err), np.inf, err) / 1000.0
    keys = list(objects) if objects is not None else sorted(set(obj.tolist()))
    per = {int(o): auc_posecnn(err_m[obj == o], max_threshold_m) if np.any(obj == o) else float("nan")
           for o in keys}
    counts = {int(o): int(np.sum(obj == o)) for o in keys}
    finite = [v for v in per.values() if not np.isnan(v)]  # objects without any error < max are NaN
    mean = float(np.mean(finite)) if finite else float("nan")
    return ObjectTable(per, counts, mean, auc_posecnn(err_m, max_threshold_m))
