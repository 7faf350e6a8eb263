"""End-to-end runs: detections -> predictions -> every requested solver -> BOP CSVs -> BOP scores.

``run(RunConfig(...))`` is what ``hipose-bop run`` calls. Every stage writes to ``out_dir`` and a
rerun reuses what is there (predictions per image; scores are recomputed from the cached errors).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from hipose_bop.data import BopDataset
from hipose_bop.data.io import atomic_write
from hipose_bop.detections import DetectionSet, filter_detections, gt_info_to_detections, load_detections
from hipose_bop.pipeline.predict import ImagePredictions, load_networks, predict_split
from hipose_bop.pipeline.solve import result_csv_name, solve_images, write_results
from hipose_bop.solvers import expand_variant_names, objects_from_dataset

__all__ = ["RunConfig", "RunSummary", "load_run_detections", "predict", "run"]


@dataclass(frozen=True)
class RunConfig:
    """One end-to-end run.

    detections: a detection file (HiPose dict or BOP'22/'23 COCO format) or ``"gt"`` for GT-oracle
    boxes from ``scene_gt_info.json`` (jittered when ``gt_jitter_seed`` is set). ``min_score`` 0.5
    and every instance above it is the HiPose test-time rule.
    """

    dataset_root: Path
    dataset: str
    checkpoints: Path
    out_dir: Path
    detections: str = "gt"
    split: str | None = None
    solvers: tuple[str, ...] = ("hipose",)
    method: str = "hiposebop"
    min_score: float | None = 0.5
    top_k: int | None = None
    only_targets: bool = True
    gt_jitter_seed: int | None = None
    seed: int = 0
    device: str = "cpu"
    evaluate: bool = True
    n_workers: int | None = None
    progress: bool = True


@dataclass
class RunSummary:
    """What a run produced: one CSV and (with GT) one score record per solver variant."""

    csv_paths: dict[str, Path] = field(default_factory=dict)
    scores: dict[str, dict[str, Any]] = field(default_factory=dict)
    n_images: int = 0
    n_predictions: int = 0
    failures: dict[str, int] = field(default_factory=dict)


def load_run_detections(
    dataset: BopDataset,
    split: str,
    source: str,
    *,
    min_score: float | None = None,
    top_k: int | None = None,
    only_targets: bool = True,
    gt_jitter_seed: int | None = None,
) -> DetectionSet:
    """Detections from a file or ``source="gt"`` (GT-oracle boxes from scene_gt_info, jittered
    with ``gt_jitter_seed``), filtered: image bounds, score, BOP'19 targets, top-k."""
    targets = dataset.targets_bop19() if only_targets else None
    if source == "gt":
        wanted = None if targets is None else {(t.scene_id, t.im_id) for t in targets}
        records = {}
        for scene_id in dataset.scene_ids(split):
            for im_id in dataset.image_ids(split, scene_id):
                if wanted is not None and (scene_id, im_id) not in wanted:
                    continue
                gt = dataset.gt(split, scene_id, im_id)
                infos = dataset.gt_info(split, scene_id, im_id)
                records[(scene_id, im_id)] = [(g.obj_id, info) for g, info in zip(gt, infos)]
        dets = gt_info_to_detections(records, jitter_seed=gt_jitter_seed)
    else:
        dets = load_detections(source)
    return filter_detections(dets, min_score=min_score, top_k=top_k, targets=targets, image_size=dataset.params.im_size)


def predict(config: RunConfig) -> tuple[BopDataset, str, list[ImagePredictions]]:
    """The prediction stage of a run (resumable): (dataset, split, per-image predictions)."""
    dataset = BopDataset(config.dataset_root, config.dataset)
    split = config.split or dataset.params.test_split
    detections = load_run_detections(dataset, split, config.detections, min_score=config.min_score,
                                     top_k=config.top_k, only_targets=config.only_targets,
                                     gt_jitter_seed=config.gt_jitter_seed)
    networks = load_networks(config.checkpoints, device=config.device)
    images = predict_split(dataset, split, detections, networks, config.out_dir, seed=config.seed,
                           device=config.device, progress=config.progress)
    return dataset, split, images


def run(config: RunConfig) -> RunSummary:
    """Predict, solve with every variant, write ``<out>/<method>-<variant>_<ds>-<split>.csv`` and,
    when the split has GT, evaluate each CSV with the BOP19 protocol."""
    out_dir = Path(config.out_dir)
    dataset, split, images = predict(config)
    obj_ids = sorted({p.obj_id for image in images for p in image.predictions})
    objects, _ = objects_from_dataset(dataset, obj_ids)
    summary = RunSummary(n_images=len(images), n_predictions=sum(len(i.predictions) for i in images))
    for variant in expand_variant_names(config.solvers):
        solved = solve_images(images, variant, objects, seed=config.seed)
        name = result_csv_name(f"{config.method}-{variant}", dataset.name, split)
        summary.csv_paths[variant] = write_results(solved, out_dir / name)
        summary.failures[variant] = sum(s.n_failed for s in solved)
    if config.evaluate and dataset.has_gt_info(split, dataset.scene_ids(split)[0]):
        from hipose_bop.eval import evaluate_bop19, write_scores

        for variant, csv_path in summary.csv_paths.items():
            scores = evaluate_bop19(csv_path, config.dataset_root, dataset.name, split, n_workers=config.n_workers,
                                    cache_dir=out_dir / "eval_cache", progress=config.progress)
            score_dir = out_dir / "scores" / csv_path.stem
            write_scores(scores, score_dir)
            summary.scores[variant] = scores.bop_json()
    with atomic_write(out_dir / "run_summary.json") as handle:
        json.dump({"config": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(config).items()},
                   "csv_paths": {k: str(v) for k, v in summary.csv_paths.items()}, "scores": summary.scores,
                   "n_images": summary.n_images, "n_predictions": summary.n_predictions,
                   "failures": summary.failures}, handle, indent=2, default=str)
    return summary
