"""Pose matching and localization recall with bop_toolkit semantics (``pose_matching.py``, ``score.py``).

- GT validity (``visib_gt_min = -1``): per image, GTs sorted by visib_fract (stable, highest first); for
  each target object the first ``inst_count`` GTs of that object are valid, all others invalid.
- Matching per (image, object): estimates greedily by decreasing score (stable); each takes the valid,
  unmatched GT with the smallest error among those with error < threshold (strict); ties keep the GT
  seen first; one match per GT and per estimate.
- Recall = TP / number of valid GTs (micro average); per-object and per-scene recalls as bop_toolkit.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "valid_gt_mask",
    "match_poses",
    "match_group_multi_threshold",
    "LocalizationScores",
    "calc_localization_scores",
]


def valid_gt_mask(
    gt_obj_ids: ArrayLike,
    gt_visib_fracts: ArrayLike | None,
    inst_counts: Mapping[int, int],
    visib_gt_min: float = -1.0,
) -> NDArray[np.bool_]:
    """Valid GT instances of one image (bop_toolkit ``eval_calc_scores``).

    gt_obj_ids: (G,) object id per GT in scene_gt order; gt_visib_fracts: (G,) visibility fractions
    (may be None when no target object has more GT instances than its inst_count, since the order
    then does not matter); inst_counts: {obj_id: inst_count} of the image's targets.
    """
    obj = np.asarray(gt_obj_ids, dtype=np.int64).reshape(-1)
    valid = np.zeros(len(obj), dtype=bool)
    if visib_gt_min >= 0:
        if gt_visib_fracts is None:
            raise ValueError("valid_gt_mask: visib_gt_min >= 0 needs the GT visibility fractions")
        visib = np.asarray(gt_visib_fracts, dtype=np.float64)
        return np.isin(obj, list(inst_counts)) & (visib >= visib_gt_min)
    if gt_visib_fracts is None:
        for obj_id, count in inst_counts.items():
            idx = np.flatnonzero(obj == obj_id)
            if len(idx) > count:
                raise ValueError(
                    f"valid_gt_mask: object {obj_id} has {len(idx)} GT instances for inst_count {count}; "
                    "visibility fractions are needed to rank them"
                )
            valid[idx] = True
        return valid
    visib = np.asarray(gt_visib_fracts, dtype=np.float64).reshape(-1)
    if visib.shape != obj.shape:
        raise ValueError(f"valid_gt_mask: {len(obj)} GT ids but {len(visib)} visibility fractions")
    order = np.argsort(-visib, kind="stable")  # Python's sorted(reverse=True) keeps ties in order too
    remaining = dict(inst_counts)
    for gt_id in order:  # loop over the GT of one image (a handful)
        obj_id = int(obj[gt_id])
        if remaining.get(obj_id, 0) > 0:
            valid[gt_id] = True
            remaining[obj_id] -= 1
    return valid


def match_poses(
    est_scores: ArrayLike,
    errors: ArrayLike,
    threshold: float | Sequence[float],
    gt_valid: ArrayLike | None = None,
) -> NDArray[np.int64]:
    """Greedy matching of one (image, object) group for one threshold (bop_toolkit ``match_poses``).

    est_scores: (E,); errors: (E, G) or (E, G, M) for M-element errors (all elements must pass);
    threshold: scalar or (M,); gt_valid: (G,) bool. Returns (E,) the matched gt index or -1.
    """
    scores = np.asarray(est_scores, dtype=np.float64).reshape(-1)
    err = np.asarray(errors, dtype=np.float64)
    if err.ndim == 2:
        err = err[..., None]
    if err.ndim != 3 or err.shape[0] != len(scores):
        raise ValueError(f"match_poses: errors must be (E, G[, M]) with E = {len(scores)}; got {np.shape(errors)}")
    ths = np.asarray(threshold, dtype=np.float64).reshape(-1)
    if len(ths) != err.shape[2]:
        raise ValueError(f"match_poses: {err.shape[2]} error elements but {len(ths)} thresholds")
    n_gt = err.shape[1]
    valid = np.ones(n_gt, dtype=bool) if gt_valid is None else np.asarray(gt_valid, dtype=bool).reshape(n_gt)
    matched = np.zeros(n_gt, dtype=bool)
    out = np.full(len(scores), -1, dtype=np.int64)
    for e in np.argsort(-scores, kind="stable"):  # greedy: decreasing score, ties in input order
        best_gt = -1
        best = ths.copy()
        for g in range(n_gt):
            if valid[g] and not matched[g] and np.all(err[e, g] < best):
                best_gt, best = g, err[e, g]
        if best_gt >= 0:
            matched[best_gt] = True
            out[e] = best_gt
    return out


def match_group_multi_threshold(
    est_scores: NDArray[np.float64], errors: NDArray[np.float64], thresholds: NDArray[np.float64],
    gt_valid: NDArray[np.bool_],
) -> NDArray[np.bool_]:
    """Matched flags (T, G) of the GTs of one group for T scalar thresholds at once.

    Same semantics as :func:`match_poses` per threshold: errors (E, G), thresholds (T,). For a scalar
    error the ``all(err < best)`` update of bop_toolkit equals taking the first minimum below the
    threshold, which is what ``argmin`` returns.
    """
    T = len(thresholds)
    n_est, n_gt = errors.shape
    matched = np.zeros((T, n_gt), dtype=bool)
    if n_gt == 0 or n_est == 0:
        return matched
    rows = np.arange(T)
    for e in np.argsort(-est_scores, kind="stable"):
        ok = gt_valid[None, :] & ~matched & (errors[e][None, :] < thresholds[:, None])
        masked = np.where(ok, errors[e][None, :], np.inf)
        best = np.argmin(masked, axis=1)
        hit = ok[rows, best]
        matched[rows[hit], best[hit]] = True
    return matched


@dataclass
class LocalizationScores:
    """bop_toolkit ``calc_localization_scores`` output for one (error, threshold)."""

    recall: float
    obj_recalls: dict[int, float]
    mean_obj_recall: float
    scene_recalls: dict[int, float]
    mean_scene_recall: float
    gt_count: int
    targets_count: int
    tp_count: int

    def to_json(self) -> dict:
        return {
            "recall": self.recall,
            "obj_recalls": {str(k): v for k, v in self.obj_recalls.items()},
            "mean_obj_recall": self.mean_obj_recall,
            "scene_recalls": {str(k): v for k, v in self.scene_recalls.items()},
            "mean_scene_recall": self.mean_scene_recall,
            "gt_count": self.gt_count,
            "targets_count": self.targets_count,
            "tp_count": self.tp_count,
        }


def _recall(tp: float, targets: float) -> float:
    return 0.0 if targets == 0 else tp / float(targets)


def calc_localization_scores(
    scene_ids: Sequence[int],
    obj_ids: Sequence[int],
    gt_scene_ids: ArrayLike,
    gt_obj_ids: ArrayLike,
    gt_valid: ArrayLike,
    gt_matched: ArrayLike,
) -> LocalizationScores:
    """Recalls from per-GT records (G,) of every GT in the target images (n_top = -1).

    targets = valid GTs, TP = valid GTs with a match; mean_obj_recall / mean_scene_recall average
    over ``obj_ids`` / ``scene_ids`` (objects without targets count as 0, as in bop_toolkit).
    """
    scenes = np.asarray(gt_scene_ids, dtype=np.int64)
    objs = np.asarray(gt_obj_ids, dtype=np.int64)
    valid = np.asarray(gt_valid, dtype=bool)
    tp = valid & np.asarray(gt_matched, dtype=bool)
    obj_recalls = {int(o): _recall(int(tp[objs == o].sum()), int(valid[objs == o].sum())) for o in obj_ids}
    scene_recalls = {int(s): _recall(int(tp[scenes == s].sum()), int(valid[scenes == s].sum())) for s in scene_ids}
    return LocalizationScores(
        recall=float(_recall(int(tp.sum()), int(valid.sum()))),
        obj_recalls=obj_recalls,
        mean_obj_recall=float(np.mean(list(obj_recalls.values()))) if obj_recalls else 0.0,
        scene_recalls=scene_recalls,
        mean_scene_recall=float(np.mean(list(scene_recalls.values()))) if scene_recalls else 0.0,
        gt_count=int(len(valid)),
        targets_count=int(valid.sum()),
        tp_count=int(tp.sum()),
    )
