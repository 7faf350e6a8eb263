"""BOP19 6D localization evaluation (bop_toolkit ``eval_bop19_pose.py`` -> ``eval_calc_errors.py`` ->
``eval_calc_scores.py``; docs/bop_rules.md §4), computed once into error tables and scored from them.

Stage 1 (:func:`compute_error_tables`, parallel over images in :mod:`~hipose_bop.eval.workers`, cached as
parquet by :mod:`~hipose_bop.eval.error_tables`): for every BOP19 target (scene, im, obj) the estimates are
sorted by score (stable) and the first ``inst_count`` kept; each kept estimate is compared with every GT
instance of the object in the image: VSD (10 tau), MSSD and MSPD with the bop_toolkit shortcuts
(:mod:`~hipose_bop.eval.error_types`). GT renders are made once per GT and reused for every estimate.
Stage 2 (:func:`score_error_tables`, instant): GT validity by visibility ranking, normalisation (MSSD
/ diameter, MSPD * 640 / W), greedy matching per threshold, recalls and the average recalls.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from hipose_bop.atomic import atomic_path
from hipose_bop.data import BopDataset
from hipose_bop.data.io import BopFormatError, save_json_atomic
from hipose_bop.deprecation import renamed_keywords
from hipose_bop.metrics.batch import metric_backend_device
from hipose_bop.results import PoseEstimate, estimates_to_image_times, load_bop19_csv

from . import error_tables, error_types, inputs, workers
from .error_tables import BOP19_ENGINE_VERSION, ErrorTables, error_columns, group_positions
from .error_types import ERROR_TYPES, normalised_errors, threshold_grid
from .inputs import warn_inputs, warn_untargeted
from .matching import calc_localization_scores, match_group_multi_threshold, valid_gt_mask
from .workers import EstimateGroup, ImageJob, WorkerSetup, auto_workers

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "Bop19Config",
    "ErrorTables",
    "Scores",
    "default_renderer_factory",
    "compute_error_tables",
    "score_error_tables",
    "evaluate_bop19",
    "write_scores",
]

ENGINE_VERSION = BOP19_ENGINE_VERSION  # the version of the BOP'19 error tables (part of their cache key)
default_renderer_factory = workers.default_renderer_factory  # the GL renderer of the VSD depth renders

# BOP'19 scores these error types (hipose_bop.eval.error_types.ERROR_TYPES); its average recall is the
# mean of their average recalls.
ERROR_TYPE_NAMES = ("vsd", "mssd", "mspd")


@dataclass(frozen=True)
class Bop19Config:
    """BOP19 parameters (eval_bop19_pose.py): tau and theta grids, VSD delta (None = per dataset)."""

    vsd_taus: tuple[float, ...] = threshold_grid(0.05, 0.51, 0.05)  # VSD misalignment tolerances (x diameter)
    vsd_ths: tuple[float, ...] = ERROR_TYPES["vsd"].default_thresholds
    mssd_ths: tuple[float, ...] = ERROR_TYPES["mssd"].default_thresholds  # x diameter
    mspd_ths: tuple[float, ...] = ERROR_TYPES["mspd"].default_thresholds  # px at 640 wide
    vsd_delta_mm: float | None = None
    vsd_normalized_by_diameter: bool = True
    vsd_cost: str = "step"
    max_sym_disc_step: float = 0.01
    targets_filename: str = "test_targets_bop19.json"
    # VSD depth renders: "cpu" = hipose_bop.render.CpuDepthRenderer (same BOP pixel conventions,
    # ~2 ms instead of 10-40 ms on llvmpipe; poses reaching the camera plane fall back to GL) or
    # "gl" = the OpenGL Renderer. A renderer_factory passed to evaluate_bop19 overrides both.
    vsd_renderer: str = "cpu"

    def __post_init__(self) -> None:
        if self.vsd_renderer not in ("cpu", "gl"):
            raise ValueError(f"Bop19Config.vsd_renderer must be 'cpu' or 'gl'; got {self.vsd_renderer!r}")


@dataclass
class Scores:
    """BOP19 scores: the four average recalls, the average time per image (-1 if unknown), recall
    per threshold, and per-object / per-scene average recalls."""

    ar: float
    ar_vsd: float
    ar_mssd: float
    ar_mspd: float
    average_time_per_image: float
    recalls: dict[str, dict[str, float]]
    per_object: dict[int, dict[str, float]]
    per_scene: dict[int, dict[str, float]]
    tables: ErrorTables | None = None

    def bop_json(self) -> dict[str, float]:
        """``scores_bop19.json`` content with bop_toolkit's key names."""
        return {
            "bop19_average_recall": self.ar,
            "bop19_average_recall_mspd": self.ar_mspd,
            "bop19_average_recall_mssd": self.ar_mssd,
            "bop19_average_recall_vsd": self.ar_vsd,
            "bop19_average_time_per_image": self.average_time_per_image,
        }


# ------------------------------------------------------------------------------------ stage 1


def _build_jobs(estimates: Sequence[PoseEstimate], targets: Sequence[Any]) -> list[ImageJob]:
    """Top inst_count estimates by score (stable) per target; est_id = index in file order within
    the (scene, im, obj) group."""
    by_key: dict[tuple[int, int, int], list[tuple[int, PoseEstimate]]] = {}
    for est in estimates:
        key = (est.scene_id, est.im_id, est.obj_id)
        group = by_key.setdefault(key, [])
        group.append((len(group), est))
    jobs: dict[tuple[int, int], ImageJob] = {}
    for target in targets:
        key_im = (target.scene_id, target.im_id)
        job = jobs.setdefault(key_im, ImageJob(target.scene_id, target.im_id, []))
        ests = by_key.get((target.scene_id, target.im_id, target.obj_id), [])
        kept = sorted(ests, key=lambda item: item[1].score, reverse=True)[: target.inst_count]
        if not kept:
            continue
        job.groups.append(
            EstimateGroup(
                obj_id=target.obj_id,
                est_ids=[i for i, _ in kept],
                scores=[float(e.score) for _, e in kept],
                R=np.stack([e.R for _, e in kept]),
                t=np.stack([e.t_mm for _, e in kept]),
            )
        )
    return sorted(jobs.values(), key=lambda j: (j.scene_id, j.im_id))


def _check_target_models(ds: BopDataset, targets: Sequence[Any],
                         targets_filename: str = "test_targets_bop19.json") -> dict[int, Any]:
    """Every target object needs an eval model and a models_info entry (else its recall would be a silent 0)."""
    info = ds.models_info("eval")
    info_path = ds.models_dir("eval") / "models_info.json"
    for obj_id in sorted({t.obj_id for t in targets}):
        if obj_id not in info:
            raise BopFormatError(f"{info_path}: no entry for target object {obj_id} "
                                 f"(every object of {ds.targets_path(targets_filename)} needs one)")
        if not ds.has_model(obj_id, "eval"):
            raise BopFormatError(f"{ds.model_path(obj_id, 'eval')}: model of target object {obj_id} not found "
                                 "(every target object needs an eval model)")
    return info


@renamed_keywords(dataset_root="datasets_root")
def compute_error_tables(
    results_csv: str | os.PathLike[str],
    datasets_root: str | os.PathLike[str],
    *,
    dataset: str | None = None,
    split: str | None = None,
    config: Bop19Config | None = None,
    n_workers: int | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    renderer_factory: Callable[[int, int], Any] | None = None,
    progress: bool = True,
    device: str | None = None,
    allow_non_rotation: bool = False,
) -> ErrorTables:
    """Stage 1: per-estimate VSD / MSSD / MSPD errors against every GT of the same object, for the
    BOP19 targets only. n_workers: processes, one image per task (None = automatic: in this process
    for small submissions, else up to all cores; 1 = in this process; more than one spawns
    interpreters, so scripts must call this under an ``if __name__ == "__main__":`` guard);
    cache_dir: where the error tables are cached (keyed by the content of every input, see
    :func:`~hipose_bop.eval.error_tables.bop19_cache_key`; checked writable before any computation);
    allow_non_rotation: score rotation matrices that are not rotations, with a warning."""
    cfg = config or Bop19Config()
    results_csv = Path(results_csv)
    ds, split = inputs.dataset_and_split(results_csv, datasets_root, dataset, split)
    dataset = ds.name
    refusal = ds.entry.bop19_refusal()
    if refusal is not None:
        raise BopFormatError(f"{results_csv}: {refusal}")
    delta = float(cfg.vsd_delta_mm if cfg.vsd_delta_mm is not None else ds.params.vsd_delta_mm)  # type: ignore[arg-type]

    targets = ds.targets_bop19(cfg.targets_filename)
    _check_target_models(ds, targets, cfg.targets_filename)
    cache_path = None
    if cache_dir is not None:
        key = error_tables.bop19_cache_key(results_csv, ds, split, targets, cfg, delta, allow_non_rotation)
        cache_path = error_tables.cache_path(error_tables.cache_root(cache_dir), key)
        cached = error_tables.load_cached_tables(cache_path)
        if cached is not None:
            warn_inputs(results_csv, cached.meta.get("warnings", []))
            return cached

    estimates = load_bop19_csv(results_csv, allow_non_rotation=allow_non_rotation)
    inputs.require_estimates_on_targets(estimates, ((t.scene_id, t.im_id) for t in targets), results_csv, split,
                                        ds.targets_path(cfg.targets_filename))
    times = estimates_to_image_times(estimates, results_csv)
    input_warnings = warn_untargeted(estimates, ((t.scene_id, t.im_id) for t in targets),
                                     ds.params.obj_ids or list(ds.models_info("eval")), results_csv)
    jobs = _build_jobs(estimates, targets)
    inst_counts: dict[tuple[int, int], dict[int, int]] = {}
    for t in targets:
        inst_counts.setdefault((t.scene_id, t.im_id), {})[t.obj_id] = t.inst_count
    setup = WorkerSetup(str(Path(datasets_root)), dataset, split, cfg, delta, renderer_factory,
                        metric_backend_device(device))

    n_pairs = sum(len(g.est_ids) * inst_counts.get((j.scene_id, j.im_id), {}).get(g.obj_id, 1)
                  for j in jobs for g in j.groups)  # a lower bound: GTs beyond inst_count are not known yet
    n_workers = auto_workers(n_workers, len(jobs), n_pairs, with_vsd=True)
    rows: list[dict[str, Any]] = []
    gt_rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(jobs), desc=f"BOP19 errors {dataset}/{split}", unit="im", disable=not progress)
    for r, g in workers.iter_image_errors(jobs, setup, inst_counts, n_workers):
        rows.extend(r)
        gt_rows.extend(g)
        bar.update(1)
    bar.close()

    import pandas as pd  # here, not at module level: spawned workers never need it (~1 s of start-up each)

    errors = pd.DataFrame(rows, columns=error_columns(cfg.vsd_taus))
    errors = errors.sort_values(["scene_id", "im_id", "obj_id", "est_id", "gt_id"], kind="stable")
    errors = errors.reset_index(drop=True)
    gts = pd.DataFrame(gt_rows, columns=["scene_id", "im_id", "gt_id", "obj_id", "visib_fract"])
    gts = gts.sort_values(["scene_id", "im_id", "gt_id"], kind="stable").reset_index(drop=True)
    gts["valid"] = _valid_flags(gts, inst_counts)
    info = ds.models_info("eval")
    scene_ids = list(ds.params.test_scene_ids) or sorted({t.scene_id for t in targets})
    scene_ids = sorted(set(scene_ids) | {t.scene_id for t in targets})
    meta = {
        "dataset": dataset,
        "split": split,
        "im_width": int(ds.params.im_size[0]),
        "im_widths": error_tables.scene_image_widths(ds, split, scene_ids),
        "vsd_delta_mm": delta,
        "vsd_taus": list(cfg.vsd_taus),
        "diameters": {int(o): float(i.diameter_mm) for o, i in info.items()},
        "obj_ids": [int(o) for o in ds.params.obj_ids] or sorted(info),
        "scene_ids": [int(s) for s in scene_ids],
        "average_time_per_image": -1.0 if times is None else float(np.mean(list(times.values()))),
        "n_estimates": len(estimates),
        "warnings": input_warnings,  # repeated on a cache hit, prefixed with the results file
    }
    tables = ErrorTables(errors, gts, meta)
    if cache_path is not None:
        error_tables.save_tables_atomic(cache_path, tables)
    return tables


def _valid_flags(gts: pd.DataFrame, inst_counts: dict[tuple[int, int], dict[int, int]]) -> NDArray[np.bool_]:
    valid = np.zeros(len(gts), dtype=bool)
    for (scene_id, im_id), idx in group_positions(gts, ["scene_id", "im_id"], sort=False):
        sub = gts.iloc[idx]
        visib = sub["visib_fract"].to_numpy()
        counts = inst_counts.get((int(scene_id), int(im_id)), {})
        valid[idx] = valid_gt_mask(sub["obj_id"].to_numpy(), None if np.isnan(visib).all() else visib, counts)
    return valid


# ------------------------------------------------------------------------------------ stage 2


def _match_groups(tables: ErrorTables) -> list[tuple[NDArray, NDArray, NDArray, int, int, NDArray, NDArray]]:
    """Per (scene, im, obj) group of the error table: row indices, estimate / GT position of each row,
    the group's shape, the estimates' scores and the GT rows in ``tables.gts``. Computed once per
    table and reused by every error column (plain arrays: pandas indexing per group was most of stage 2)."""
    cached = getattr(tables, "_match_groups_cache", None)
    if cached is not None and cached[0] is tables.errors:
        return cached[1]
    gts, err = tables.gts, tables.errors
    gt_index = {key: i for i, key in enumerate(zip(gts["scene_id"].tolist(), gts["im_id"].tolist(),
                                                   gts["gt_id"].tolist()))}
    scene, im = err["scene_id"].to_numpy(), err["im_id"].to_numpy()
    est, gt, score = err["est_id"].to_numpy(), err["gt_id"].to_numpy(), err["score"].to_numpy(dtype=np.float64)
    groups = []
    for _, idx in group_positions(err, ["scene_id", "im_id", "obj_id"], sort=False):
        est_ids, est_pos = np.unique(est[idx], return_inverse=True)
        gt_ids, gt_pos = np.unique(gt[idx], return_inverse=True)
        scores = np.zeros(len(est_ids))
        scores[est_pos] = score[idx]
        s0, i0 = int(scene[idx[0]]), int(im[idx[0]])
        rows = np.array([gt_index[(s0, i0, int(g))] for g in gt_ids])
        groups.append((idx, est_pos.reshape(-1), gt_pos.reshape(-1), len(est_ids), len(gt_ids), scores, rows))
    tables._match_groups_cache = (tables.errors, groups)  # type: ignore[attr-defined]  # a private cache slot
    return groups


def _match_all(tables: ErrorTables, values: NDArray[np.float64], ths: NDArray[np.float64]) -> NDArray:
    """Matched flags (T, n_gts) for one error column (``values``: one normalised error per row)."""
    gts = tables.gts
    matched = np.zeros((len(ths), len(gts)), dtype=bool)
    if len(tables.errors) == 0:
        return matched
    valid = gts["valid"].to_numpy()
    for idx, est_pos, gt_pos, n_est, n_gt, scores, rows in _match_groups(tables):
        E = np.full((n_est, n_gt), np.inf)
        E[est_pos, gt_pos] = values[idx]
        # est_id = file order, so a stable sort by score over est_id order breaks ties like bop_toolkit.
        matched[:, rows] |= match_group_multi_threshold(scores, E, ths, valid[rows])
    return matched


def score_error_tables(tables: ErrorTables, config: Bop19Config | None = None) -> Scores:
    """Stage 2: BOP19 recalls and average recalls from error tables (any thresholds, instant)."""
    cfg = config or Bop19Config()
    err, gts, meta = tables.errors, tables.gts, tables.meta
    obj_ids, scene_ids = meta["obj_ids"], meta["scene_ids"]
    g_scene, g_obj, g_valid = gts["scene_id"].to_numpy(), gts["obj_id"].to_numpy(), gts["valid"].to_numpy()

    recalls: dict[str, dict[str, float]] = {}
    per_obj: dict[int, dict[str, list[float]]] = {o: {} for o in obj_ids}
    per_scene: dict[int, dict[str, list[float]]] = {s: {} for s in scene_ids}

    def collect(kind: str, label: str, matched: NDArray[np.bool_], ths: Sequence[float]) -> None:
        for k, th in enumerate(ths):
            sc = calc_localization_scores(scene_ids, obj_ids, g_scene, g_obj, g_valid, matched[k])
            recalls.setdefault(kind, {})[f"{label}th={th}"] = sc.recall
            for o, r in sc.obj_recalls.items():
                per_obj[o].setdefault(kind, []).append(r)
            for s, r in sc.scene_recalls.items():
                per_scene[s].setdefault(kind, []).append(r)

    for error_type in (ERROR_TYPES[name] for name in ERROR_TYPE_NAMES):
        ths = error_type.thresholds(cfg)
        ths_array = np.asarray(ths, dtype=np.float64)
        for column, label in error_type.columns(meta["vsd_taus"]):  # VSD: one column per tau
            values = normalised_errors(error_type, column, err, meta)
            collect(error_type.name, label, _match_all(tables, values, ths_array), ths)

    def mean(values: dict[str, float] | list[float]) -> float:
        vals = list(values.values()) if isinstance(values, dict) else values
        return float(np.mean(vals)) if vals else 0.0

    # The scoring rule: each average recall (overall, per object, per scene) is the mean over the error types.
    ars = {name: mean(recalls.get(name, {})) for name in ERROR_TYPE_NAMES}

    def summarize(table: dict[int, dict[str, list[float]]]) -> dict[int, dict[str, float]]:
        out = {}
        for key, kinds in table.items():
            row = {f"ar_{name}": mean(kinds.get(name, [])) for name in ERROR_TYPE_NAMES}
            row["ar"] = sum(row[f"ar_{name}"] for name in ERROR_TYPE_NAMES) / len(ERROR_TYPE_NAMES)
            row["targets"] = int((g_valid & ((g_obj if table is per_obj else g_scene) == key)).sum())
            out[int(key)] = row
        return out

    return Scores(
        ar=sum(ars.values()) / len(ars),
        ar_vsd=ars["vsd"],
        ar_mssd=ars["mssd"],
        ar_mspd=ars["mspd"],
        average_time_per_image=float(meta["average_time_per_image"]),
        recalls=recalls,
        per_object=summarize(per_obj),
        per_scene=summarize(per_scene),
        tables=tables,
    )


def write_scores(scores: Scores, out_dir: str | os.PathLike[str]) -> Path:
    """Write ``scores_bop19.json`` (bop_toolkit keys), ``scores_bop19_details.json`` (recall per
    threshold, per-object and per-scene average recalls) and ``errors_bop19.parquet`` /
    ``gt_bop19.parquet`` (the per-estimate error table), each atomically."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_json_atomic(out / "scores_bop19.json", scores.bop_json())
    details = {
        "recalls": scores.recalls,
        "per_object": {str(k): v for k, v in scores.per_object.items()},
        "per_scene": {str(k): v for k, v in scores.per_scene.items()},
    }
    if scores.tables is not None:
        details["meta"] = {k: v for k, v in scores.tables.meta.items() if k != "diameters"}
    save_json_atomic(out / "scores_bop19_details.json", details)
    if scores.tables is not None:
        for name, frame in (("errors_bop19.parquet", scores.tables.errors), ("gt_bop19.parquet", scores.tables.gts)):
            with atomic_path(out / name) as tmp:
                frame.to_parquet(tmp, index=False)
    return out / "scores_bop19.json"


@renamed_keywords(dataset_root="datasets_root")
def evaluate_bop19(
    results_csv: str | os.PathLike[str],
    datasets_root: str | os.PathLike[str],
    *,
    dataset: str | None = None,
    split: str | None = None,
    config: Bop19Config | None = None,
    n_workers: int | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    renderer_factory: Callable[[int, int], Any] | None = None,
    progress: bool = True,
    device: str | None = None,
    allow_non_rotation: bool = False,
) -> Scores:
    """Full BOP19 evaluation of a results CSV: dataset from the file name (METHOD_DATASET-SPLIT.csv)
    unless given; errors cached in ``cache_dir`` so re-scoring with other thresholds is instant.
    device: None = numpy (pruned, fastest per CPU core), "cuda" / "cpu" = the torch brute-force MSSD
    and MSPD (same values), "auto" = "cuda" when available."""
    tables = compute_error_tables(results_csv, datasets_root, dataset=dataset, split=split, config=config,
                                  n_workers=n_workers, cache_dir=cache_dir, renderer_factory=renderer_factory,
                                  progress=progress, device=device, allow_non_rotation=allow_non_rotation)
    return score_error_tables(tables, config)


def config_to_json(config: Bop19Config) -> dict[str, Any]:
    """Plain-JSON form of a config (for logs)."""
    return asdict(config)


# Moved to the shared modules (deprecated here, removed in the next release).
_MOVED = {
    "dataset_and_split": inputs, "require_estimates_on_targets": inputs,
    "digest_inputs": error_tables, "scene_image_widths": error_tables,
    "iter_image_errors": workers, "mspd_scale": error_types,
}


def __getattr__(name: str) -> Any:
    if name not in _MOVED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module = _MOVED[name]
    warnings.warn(f"hipose_bop.eval.bop19.{name} is deprecated: use {module.__name__}.{name}", DeprecationWarning,
                  stacklevel=2)
    return getattr(module, name)
