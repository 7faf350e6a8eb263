"""BOP24 6D object detection evaluation (bop_toolkit ``scripts/eval_bop24_pose.py`` ->
``eval_calc_errors.py`` / ``eval_calc_scores.py`` with ``--eval_mode=detection``, ``score.py``
``calc_pose_detection_scores`` / ``calc_ap``, ``pose_matching.py``).

Stage 1 (:func:`compute_detection_error_tables`) runs the per-image workers of both engines
(:mod:`hipose_bop.eval.workers`) with VSD switched off, on the pairs BOP24 needs:
- the images of ``test_targets_bop24.json`` (only their scene_id / im_id count);
- per image, the 100 estimates with the highest score (stable, file order on ties; 200 for xyzibd),
  as ``inout.load_bop_results(max_num_estimates_per_image=...)`` keeps them;
- of those, every estimate of an object that has a GT instance in the image (any visibility),
  against every GT instance of its object: MSSD (mm, inf when the centres are a diameter apart) and
  MSPD (px). Estimates of objects absent from the image's GT are never scored, as in the toolkit.
Pairs already in a cached BOP19 error table of the same inputs are taken from it, not recomputed.

Stage 2 (:func:`score_detection_tables`), per error type (MSSD / diameter, MSSD in mm, MSPD * 640 / W)
and threshold: greedy matching per (image, object) against all GT instances; estimates matched to a
GT with ``visib_fract < 0.1`` are ignored, such GTs are not counted; per object the precision-recall
curve over the estimates sorted by score (stable) and the 101-point COCO-interpolated AP; the mAP of
an error type averages, over the objects with targets, each object's mean AP over the thresholds.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from tqdm import tqdm

from hipose_bop.atomic import atomic_path
from hipose_bop.data import BopDataset
from hipose_bop.data.io import BopFormatError, save_json_atomic
from hipose_bop.dataset_registry import BOP24_MAX_ESTIMATES_DEFAULT, dataset_entry
from hipose_bop.deprecation import renamed_keywords
from hipose_bop.metrics.batch import metric_backend_device
from hipose_bop.results import PoseEstimate, load_bop19_csv

from . import error_tables
from .bop19 import Bop19Config
from .error_tables import BOP24_ENGINE_VERSION, ErrorTables, error_columns, group_positions, scene_image_widths
from .error_types import ERROR_TYPES, measurements_of, normalised_errors
from .inputs import dataset_and_split, require_estimates_on_targets, warn_inputs, warn_untargeted
from .targets import load_targets_bop24
from .workers import EstimateGroup, ImageJob, WorkerSetup, auto_workers, iter_image_errors

__all__ = [
    "Bop24Config",
    "DetectionScores",
    "calc_ap",
    "compute_detection_error_tables",
    "score_detection_tables",
    "evaluate_bop24",
    "write_scores_bop24",
]

ENGINE_VERSION = BOP24_ENGINE_VERSION  # the version of the BOP'24 error tables (part of their cache key)

# BOP'24 scores these error types (hipose_bop.eval.error_types.ERROR_TYPES), each into its own mAP.
ERROR_TYPE_NAMES = ("mssd", "mssd_mm", "mspd")


@dataclass(frozen=True)
class Bop24Config:
    """eval_bop24_pose.py parameters: thresholds per error type, visib_gt_min, estimates per image."""

    mssd_ths: tuple[float, ...] = ERROR_TYPES["mssd"].default_thresholds  # x diameter
    mssd_mm_ths: tuple[float, ...] = ERROR_TYPES["mssd_mm"].default_thresholds  # mm
    mspd_ths: tuple[float, ...] = ERROR_TYPES["mspd"].default_thresholds  # px at 640 wide
    visib_gt_min: float = 0.1
    max_num_estimates_per_image: int | None = None  # None = the toolkit's: 100, 200 for xyzibd
    max_sym_disc_step: float = 0.01
    targets_filename: str = "test_targets_bop24.json"

    def estimates_per_image(self, dataset: str) -> int:
        """The cap of estimates kept per image: the config's, else the registry's (100; 200 for xyzibd)."""
        if self.max_num_estimates_per_image is not None:
            return int(self.max_num_estimates_per_image)
        entry = dataset_entry(dataset)
        return entry.bop24_max_estimates_per_image if entry is not None else BOP24_MAX_ESTIMATES_DEFAULT


@dataclass
class DetectionScores:
    """BOP24 scores: mAP per error type, AP per (error type, object, threshold), targets per object."""

    map_mssd: float
    map_mssd_mm: float
    map_mspd: float
    average_time_per_image: float
    ap: dict[str, dict[int, list[float]]]  # error type -> obj_id -> AP per threshold
    thresholds: dict[str, list[float]]
    num_targets_per_object: dict[int, int]
    tables: ErrorTables | None = None

    def bop_json(self) -> dict[str, float]:
        """``scores_bop24.json`` content with the toolkit's keys (bop24_mAP = mean of MSSD and MSPD)."""
        return {
            "bop24_mAP_mssd": self.map_mssd,
            "bop24_mAP_mssd_mm": self.map_mssd_mm,
            "bop24_mAP_mspd": self.map_mspd,
            "bop24_mAP": float(np.mean([self.map_mssd, self.map_mspd])),
            "bop25_mAP": float(np.mean([self.map_mssd])),
            "bop25_mAP_mm": float(np.mean([self.map_mssd_mm])),
            "bop24_average_time_per_image": self.average_time_per_image,
        }

    def per_object(self) -> dict[int, dict[str, float]]:
        """obj_id -> mean AP over the thresholds per error type (objects with targets only)."""
        return {o: {kind: float(np.mean(self.ap[kind][o])) for kind in self.ap} | {"targets": n}
                for o, n in self.num_targets_per_object.items() if n > 0}


# ------------------------------------------------------------------------------------ stage 1


def _cap_message(estimates: Sequence[PoseEstimate], kept: Sequence[tuple[int, PoseEstimate]],
                 max_per_image: int) -> str | None:
    """The warning for the estimates beyond the per-image cap (the toolkit's ``inout.load_bop_results``
    logs "Ignored N estimates."), or None when every estimate is kept."""
    n_ignored = len(estimates) - len(kept)
    if n_ignored <= 0:
        return None
    per_image: dict[tuple[int, int], int] = {}
    for est in estimates:
        key = (est.scene_id, est.im_id)
        per_image[key] = per_image.get(key, 0) + 1
    over = sorted((key for key, n in per_image.items() if n > max_per_image), key=lambda k: (-per_image[k], k))
    worst = over[0]
    return (f"{n_ignored} estimate(s) on {len(over)} image(s) are ignored: BOP'24 keeps the {max_per_image} "
            f"best-scored estimates per image (most: {per_image[worst]} in scene {worst[0]} image {worst[1]}; "
            f"the toolkit logs \"Ignored {n_ignored} estimates.\")")


def _select_estimates(estimates: Sequence[PoseEstimate], max_per_image: int) -> list[tuple[int, PoseEstimate]]:
    """(est_id, estimate) of the estimates the toolkit keeps: per image the ``max_per_image`` best by
    score (stable); est_id = index in file order within the (scene, im, obj) group, as in BOP19."""
    group_sizes: dict[tuple[int, int, int], int] = {}
    per_image: dict[tuple[int, int], list[tuple[int, PoseEstimate]]] = {}
    for est in estimates:
        key = (est.scene_id, est.im_id, est.obj_id)
        est_id = group_sizes.get(key, 0)
        group_sizes[key] = est_id + 1
        per_image.setdefault((est.scene_id, est.im_id), []).append((est_id, est))
    kept: list[tuple[int, PoseEstimate]] = []
    for ests in per_image.values():
        kept.extend(sorted(ests, key=lambda item: item[1].score, reverse=True)[:max_per_image])
    return kept


def _average_time(kept: Sequence[tuple[int, PoseEstimate]]) -> float:
    """Toolkit ``check_consistent_timings`` on the kept estimates: the first time seen per image,
    -1 when any is negative; refuses images whose times differ by more than 1 ms."""
    times: dict[tuple[int, int], float] = {}
    available = True
    for _, est in kept:
        if est.time_s < 0:
            available = False
            continue
        key = (est.scene_id, est.im_id)
        if key in times:
            if abs(times[key] - est.time_s) > 0.001:
                raise ValueError(f"The running time for scene {est.scene_id} and image {est.im_id} is not the "
                                 "same for all estimates.")
        else:
            times[key] = est.time_s
    return float(np.mean(list(times.values()))) if available and times else -1.0


def _build_jobs(kept: Sequence[tuple[int, PoseEstimate]], image_objs: dict[tuple[int, int], set[int]],
                skip: set[tuple[int, int, int, int]]) -> list[ImageJob]:
    """Per-image jobs of the workers: kept estimates of objects in the image's GT, minus ``skip``
    (scene, im, obj, est_id) already computed. Groups are in est_id order."""
    groups: dict[tuple[int, int, int], list[tuple[int, PoseEstimate]]] = {}
    for est_id, est in kept:
        objs = image_objs.get((est.scene_id, est.im_id))
        if objs is None or est.obj_id not in objs or (est.scene_id, est.im_id, est.obj_id, est_id) in skip:
            continue
        groups.setdefault((est.scene_id, est.im_id, est.obj_id), []).append((est_id, est))
    jobs: dict[tuple[int, int], ImageJob] = {}
    for (scene_id, im_id, obj_id), items in sorted(groups.items()):
        items.sort(key=lambda item: item[0])
        job = jobs.setdefault((scene_id, im_id), ImageJob(scene_id, im_id, []))
        job.groups.append(EstimateGroup(
            obj_id=obj_id, est_ids=[i for i, _ in items], scores=[float(e.score) for _, e in items],
            R=np.stack([e.R for _, e in items]), t=np.stack([e.t_mm for _, e in items])))
    return list(jobs.values())


def _gt_table(ds: BopDataset, split: str, images: Sequence[tuple[int, int]]) -> pd.DataFrame:
    """Every GT instance of the target images with its visib_fract and the image's rank in the
    targets file (the toolkit's order, which breaks score ties across images)."""
    rows: list[dict[str, Any]] = []
    for rank, (scene_id, im_id) in enumerate(images):
        if not ds.has_gt_info(split, scene_id):
            path = ds.scene_file(split, scene_id, "scene_gt_info")
            raise BopFormatError(f"{path}: not found; BOP24 needs the GT visibility (run `hipose-bop gt-info`)")
        gts = ds.gt(split, scene_id, im_id)
        infos = ds.gt_info(split, scene_id, im_id)
        if len(infos) != len(gts):
            raise BopFormatError(f"{ds.scene_file(split, scene_id, 'scene_gt_info')}: image {im_id} has "
                                 f"{len(infos)} records; expected {len(gts)} (one per scene_gt.json instance)")
        rows.extend({"scene_id": scene_id, "im_id": im_id, "gt_id": g, "obj_id": gt.obj_id,
                     "visib_fract": info.visib_fract, "im_rank": rank}
                    for g, (gt, info) in enumerate(zip(gts, infos)))
    return pd.DataFrame(rows, columns=["scene_id", "im_id", "gt_id", "obj_id", "visib_fract", "im_rank"])


def _bop19_rows(results_csv: Path, ds: BopDataset, split: str, cache_root: Path, max_sym_disc_step: float,
                allow_non_rotation: bool) -> pd.DataFrame | None:
    """Error rows of a cached BOP19 table of the same inputs (default BOP19 parameters), if any."""
    cfg19 = Bop19Config(max_sym_disc_step=max_sym_disc_step)
    if not (ds.targets_path(cfg19.targets_filename)).is_file():
        return None
    try:
        targets19 = ds.targets_bop19(cfg19.targets_filename)
        key = error_tables.bop19_cache_key(results_csv, ds, split, targets19, cfg19,
                                           float(ds.params.vsd_delta_mm or 0.0), allow_non_rotation)
    except (BopFormatError, TypeError, ValueError):
        return None
    tables = error_tables.load_cached_tables(error_tables.cache_path(cache_root, key))
    return None if tables is None else tables.errors


def _run_jobs(jobs: Sequence[ImageJob], setup: WorkerSetup, n_workers: int, progress: bool,
              desc: str) -> list[dict[str, Any]]:
    """Error rows of the jobs: in this process, or in spawned workers (torn down on any error)."""
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(jobs), desc=desc, unit="im", disable=not progress)
    for r, _ in iter_image_errors(jobs, setup, {}, n_workers):
        rows.extend(r)
        bar.update(1)
    bar.close()
    return rows


@renamed_keywords(dataset_root="datasets_root")
def compute_detection_error_tables(
    results_csv: str | os.PathLike[str],
    datasets_root: str | os.PathLike[str],
    *,
    dataset: str | None = None,
    split: str | None = None,
    config: Bop24Config | None = None,
    n_workers: int | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    progress: bool = True,
    device: str | None = None,
    allow_non_rotation: bool = False,
) -> ErrorTables:
    """Stage 1 of BOP24 (see the module docstring). errors: one row per (estimate, GT of its object)
    with the BOP19 columns (vsd_* NaN); gts: every GT of the target images with visib_fract, im_rank
    and valid (visib_fract >= visib_gt_min); meta as BOP19's plus the BOP24 parameters.
    n_workers: None = automatic (in this process for small submissions: spawning costs seconds)."""
    cfg = config or Bop24Config()
    results_csv = Path(results_csv)
    ds, split = dataset_and_split(results_csv, datasets_root, dataset, split)
    dataset = ds.name
    images = load_targets_bop24(ds.targets_path(cfg.targets_filename))
    gts = _gt_table(ds, split, images)
    gts["valid"] = gts["visib_fract"].to_numpy() >= cfg.visib_gt_min
    image_objs: dict[tuple[int, int], set[int]] = {}
    for s, i, o in zip(gts["scene_id"], gts["im_id"], gts["obj_id"]):
        image_objs.setdefault((int(s), int(i)), set()).add(int(o))
    obj_ids = sorted({o for objs in image_objs.values() for o in objs})
    info = ds.models_info("eval")
    for obj_id in obj_ids:
        if obj_id not in info or not ds.has_model(obj_id, "eval"):
            raise BopFormatError(f"{ds.models_dir('eval')}: object {obj_id} of the GT needs a models_info.json "
                                 f"entry and an eval model (obj_{obj_id:06d}.ply)")

    cache_path = cache_root = None
    if cache_dir is not None:
        cache_root = error_tables.cache_root(cache_dir)
        key = error_tables.bop24_cache_key(results_csv, ds, split, images, obj_ids, cfg.targets_filename,
                                           cfg.max_sym_disc_step, cfg.estimates_per_image(ds.name), allow_non_rotation)
        cache_path = error_tables.cache_path(cache_root, key)
        cached = error_tables.load_cached_tables(cache_path)
        if cached is not None:
            warn_inputs(results_csv, cached.meta.get("warnings", []))
            return cached

    estimates = load_bop19_csv(results_csv, allow_non_rotation=allow_non_rotation)
    require_estimates_on_targets(estimates, images, results_csv, split, ds.targets_path(cfg.targets_filename))
    # Unknown objects and images outside the targets are ignored, as by the toolkit, with a warning.
    input_warnings = warn_untargeted(estimates, images, ds.params.obj_ids or list(info), results_csv)
    max_per_image = cfg.estimates_per_image(dataset)
    kept = _select_estimates(estimates, max_per_image)
    cap = _cap_message(estimates, kept, max_per_image)
    if cap is not None:
        input_warnings.append(cap)
        warn_inputs(results_csv, [cap])
    average_time = _average_time(kept)
    wanted = {(e.scene_id, e.im_id, e.obj_id, i) for i, e in kept
              if e.obj_id in image_objs.get((e.scene_id, e.im_id), ())}

    # Reuse: estimates a cached BOP19 table already compared with every GT of their object.
    reused = pd.DataFrame(columns=error_columns(Bop19Config().vsd_taus))
    if cache_root is not None:
        rows19 = _bop19_rows(results_csv, ds, split, cache_root, cfg.max_sym_disc_step, allow_non_rotation)
        if rows19 is not None and len(rows19):
            keys = list(zip(rows19["scene_id"], rows19["im_id"], rows19["obj_id"], rows19["est_id"]))
            mask = np.array([k in wanted for k in keys], dtype=bool)
            reused = rows19[mask]
    skip = set(zip(reused["scene_id"], reused["im_id"], reused["obj_id"], reused["est_id"]))
    jobs = _build_jobs(kept, image_objs, skip)

    gt_counts: dict[tuple[int, int, int], int] = {}
    for gt_key in zip(gts["scene_id"], gts["im_id"], gts["obj_id"]):
        gt_counts[gt_key] = gt_counts.get(gt_key, 0) + 1
    n_pairs = sum(len(g.est_ids) * gt_counts.get((j.scene_id, j.im_id, g.obj_id), 0) for j in jobs for g in j.groups)
    workers = auto_workers(n_workers, len(jobs), n_pairs, with_vsd=False)
    cfg19 = Bop19Config(max_sym_disc_step=cfg.max_sym_disc_step)
    setup = WorkerSetup(str(datasets_root), dataset, split, cfg19, float(ds.params.vsd_delta_mm or 0.0), None,
                        metric_backend_device(device), measurements=measurements_of(ERROR_TYPE_NAMES))
    rows = _run_jobs(jobs, setup, workers, progress, f"BOP24 errors {dataset}/{split}")

    columns = error_columns(setup.config.vsd_taus)
    frames = [pd.DataFrame(rows, columns=columns)] + ([reused[columns]] if len(reused) else [])
    errors = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
    errors = errors.sort_values(["scene_id", "im_id", "obj_id", "est_id", "gt_id"], kind="stable")
    errors = errors.reset_index(drop=True)
    meta = {
        "task": "bop24",
        "dataset": dataset,
        "split": split,
        "im_width": int(ds.params.im_size[0]),
        "im_widths": scene_image_widths(ds, split, sorted({s for s, _ in images})),
        "diameters": {int(o): float(i.diameter_mm) for o, i in info.items()},
        "obj_ids": [int(o) for o in ds.params.obj_ids] or sorted(info),
        "average_time_per_image": average_time,
        "n_estimates": len(estimates),
        "n_estimates_kept": len(kept),
        "n_pairs_reused_from_bop19": int(len(reused)),
        "visib_gt_min": cfg.visib_gt_min,
        "warnings": input_warnings,  # repeated on a cache hit, prefixed with the results file
    }
    tables = ErrorTables(errors, gts, meta)
    if cache_path is not None:
        error_tables.save_tables_atomic(cache_path, tables)
    return tables


# ------------------------------------------------------------------------------------ stage 2


def calc_ap(recalls: NDArray[np.float64], precisions: NDArray[np.float64]) -> float:
    """bop_toolkit ``score.calc_ap``: sentinels (0, 0) and (1, 0), then the mean over the 101 recall
    thresholds 0, 0.01, ..., 1 of the highest precision at a recall >= the threshold.
    recalls, precisions: (N,)."""
    mrec = np.concatenate(([0.0], np.asarray(recalls, dtype=np.float64), [1.0]))
    mpre = np.concatenate(([0.0], np.asarray(precisions, dtype=np.float64), [0.0]))
    order = np.argsort(mrec, kind="stable")
    mrec, mpre = mrec[order], mpre[order]
    best_from = np.maximum.accumulate(mpre[::-1])[::-1]  # max precision over recall >= mrec[i]
    rec_thresholds = np.linspace(0.0, 1.00, 101, endpoint=True)
    first = np.searchsorted(mrec, rec_thresholds, side="left")  # mrec ends with 1: always < len
    return float(np.mean(best_from[first]))


def _greedy_assign(scores: NDArray[np.float64], errors: NDArray[np.float64],
                   thresholds: NDArray[np.float64]) -> NDArray[np.int64]:
    """(T, E) index of the GT each estimate is matched to, or -1, for T thresholds at once
    (``pose_matching.match_poses`` with every GT valid: estimates by decreasing score, stable; each
    takes the unmatched GT with the smallest error below the threshold, the first on ties).
    scores: (E,), errors: (E, G)."""
    T = len(thresholds)
    n_est, n_gt = errors.shape
    out = np.full((T, n_est), -1, dtype=np.int64)
    matched = np.zeros((T, n_gt), dtype=bool)
    rows = np.arange(T)
    for e in np.argsort(-scores, kind="stable"):  # a handful of estimates per (image, object)
        ok = ~matched & (errors[e][None, :] < thresholds[:, None])
        best = np.argmin(np.where(ok, errors[e][None, :], np.inf), axis=1)
        hit = ok[rows, best]
        matched[rows[hit], best[hit]] = True
        out[rows[hit], e] = best[hit]
    return out


def score_detection_tables(tables: ErrorTables, config: Bop24Config | None = None) -> DetectionScores:
    """Stage 2 of BOP24 (see the module docstring): AP per error type, object and threshold, and mAPs."""
    cfg = config or Bop24Config()
    err, gts, meta = tables.errors, tables.gts, tables.meta
    obj_ids = [int(o) for o in meta["obj_ids"]]
    g_obj = gts["obj_id"].to_numpy(dtype=np.int64)
    g_valid = gts["visib_fract"].to_numpy(dtype=np.float64) >= cfg.visib_gt_min
    gt_index = {k: i for i, k in enumerate(zip(gts["scene_id"], gts["im_id"], gts["gt_id"]))}
    rank_of = {(int(s), int(i)): int(r) for s, i, r in zip(gts["scene_id"], gts["im_id"], gts["im_rank"])}
    num_targets = {o: int((g_valid & (g_obj == o)).sum()) for o in obj_ids}

    # One entry per estimate: its group, score and order key (score desc; ties by targets order, est_id).
    groups = group_positions(err, ["scene_id", "im_id", "obj_id"], sort=True)
    est_obj: list[int] = []
    est_score: list[float] = []
    est_rank: list[tuple[int, int]] = []
    group_slices: list[tuple[slice, NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]] = []
    for (scene_id, im_id, obj_id), idx in groups:
        sub = err.iloc[idx]
        est_ids, est_pos = np.unique(sub["est_id"].to_numpy(), return_inverse=True)
        gt_ids, gt_pos = np.unique(sub["gt_id"].to_numpy(), return_inverse=True)
        scores = np.zeros(len(est_ids))
        scores[est_pos] = sub["score"].to_numpy(dtype=np.float64)
        start = len(est_obj)
        est_obj.extend([int(obj_id)] * len(est_ids))
        est_score.extend(scores.tolist())
        rank = rank_of[(int(scene_id), int(im_id))]
        est_rank.extend((rank, int(e)) for e in est_ids)
        rows = np.array([gt_index[(scene_id, im_id, int(g))] for g in gt_ids], dtype=np.int64)
        group_slices.append((slice(start, len(est_obj)), idx, np.stack([est_pos, gt_pos]), rows))
    est_obj_arr = np.asarray(est_obj, dtype=np.int64)
    est_score_arr = np.asarray(est_score, dtype=np.float64)
    # Toolkit order of ests_info: targets order of the image, then est_id (file order within the
    # image and object); sorted(..., reverse=True) by score keeps it on ties.
    base = sorted(range(len(est_obj)), key=lambda k: est_rank[k])
    order = np.array(sorted(base, key=lambda k: est_score[k], reverse=True), dtype=np.int64)

    ap: dict[str, dict[int, list[float]]] = {}
    thresholds: dict[str, list[float]] = {}
    maps: dict[str, float] = {}
    for error_type in (ERROR_TYPES[name] for name in ERROR_TYPE_NAMES):
        kind = error_type.name
        ths = np.asarray(error_type.thresholds(cfg), dtype=np.float64)
        thresholds[kind] = [float(t) for t in ths]
        [(column, _)] = error_type.columns()  # one AP set per error type: a single-column measurement
        values = normalised_errors(error_type, column, err, meta)
        tp = np.zeros((len(ths), len(est_obj)), dtype=bool)
        ignore = np.zeros((len(ths), len(est_obj)), dtype=bool)
        for sl, idx, (est_pos, gt_pos), rows in group_slices:
            E = np.full((sl.stop - sl.start, len(rows)), np.inf)
            E[est_pos, gt_pos] = values[idx]
            assign = _greedy_assign(est_score_arr[sl], E, ths)
            hit = assign >= 0
            visible = g_valid[rows][np.where(hit, assign, 0)]
            tp[:, sl] = hit & visible
            ignore[:, sl] = hit & ~visible
        ap[kind] = {}
        per_obj_means = []
        for obj_id in obj_ids:
            sel = order[est_obj_arr[order] == obj_id]
            aps = []
            for k in range(len(ths)):
                keep = sel[~ignore[k, sel]]
                tp_cum = np.cumsum(tp[k, keep])
                fp_cum = np.cumsum(~tp[k, keep])
                with np.errstate(divide="ignore", invalid="ignore"):
                    recalls = tp_cum / float(num_targets[obj_id])
                    precisions = tp_cum / (tp_cum + fp_cum)
                precisions[np.isinf(precisions)] = 0.0
                precisions[np.isnan(precisions)] = 0.0
                aps.append(calc_ap(recalls, precisions) if num_targets[obj_id] > 0 else 0.0)
            ap[kind][obj_id] = aps
            if num_targets[obj_id] > 0:
                per_obj_means.append(np.mean(aps))
        maps[kind] = float(np.mean(per_obj_means)) if per_obj_means else 0.0
    return DetectionScores(
        map_mssd=maps["mssd"], map_mssd_mm=maps["mssd_mm"], map_mspd=maps["mspd"],
        average_time_per_image=float(meta["average_time_per_image"]), ap=ap, thresholds=thresholds,
        num_targets_per_object=num_targets, tables=tables)


def write_scores_bop24(scores: DetectionScores, out_dir: str | os.PathLike[str]) -> Path:
    """Write ``scores_bop24.json`` (toolkit keys), ``scores_bop24_details.json`` (AP per error type,
    object and threshold; targets per object) and ``errors_bop24.parquet``, each atomically."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_json_atomic(out / "scores_bop24.json", scores.bop_json())
    details: dict[str, Any] = {
        "thresholds": scores.thresholds,
        "ap": {kind: {str(o): v for o, v in per.items()} for kind, per in scores.ap.items()},
        "per_object": {str(o): v for o, v in scores.per_object().items()},
        "num_targets_per_object": {str(o): n for o, n in scores.num_targets_per_object.items()},
    }
    if scores.tables is not None:
        details["meta"] = {k: v for k, v in scores.tables.meta.items() if k != "diameters"}
    save_json_atomic(out / "scores_bop24_details.json", details)
    if scores.tables is not None:
        with atomic_path(out / "errors_bop24.parquet") as tmp:
            scores.tables.errors.to_parquet(tmp, index=False)
    return out / "scores_bop24.json"


@renamed_keywords(dataset_root="datasets_root")
def evaluate_bop24(
    results_csv: str | os.PathLike[str],
    datasets_root: str | os.PathLike[str],
    *,
    dataset: str | None = None,
    split: str | None = None,
    config: Bop24Config | None = None,
    n_workers: int | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    progress: bool = True,
    device: str | None = None,
    allow_non_rotation: bool = False,
) -> DetectionScores:
    """Full BOP24 6D detection evaluation of a BOP19-format results CSV (``eval_bop24_pose.py``)."""
    tables = compute_detection_error_tables(results_csv, datasets_root, dataset=dataset, split=split,
                                            config=config, n_workers=n_workers, cache_dir=cache_dir,
                                            progress=progress, device=device,
                                            allow_non_rotation=allow_non_rotation)
    return score_detection_tables(tables, config)
