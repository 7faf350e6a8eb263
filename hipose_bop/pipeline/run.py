"""End-to-end runs: detections -> predictions -> every requested solver -> BOP CSVs -> BOP scores.

``run(RunConfig(...))`` is what ``hipose-bop run`` calls. Every stage writes to ``out_dir`` and a
rerun reuses what is there (predictions per image; scores are recomputed from the cached errors).
``run_summary.json`` records what the numbers depend on: the detections (source, file, SHA-256),
the image set, each object's backbone weights (choice and SHA-256), checkpoint SHA-256 (and whether
it was verified against a model card) and checkpoint selection rule; CSV names carry the detections
label (``oracle`` for GT boxes).

A detection file is read as the run needs it (:func:`load_run_detections`): a box under 1 px is
dropped by the reader (one warning), and target images the file does not cover, detections of
objects the dataset does not have and of images its split does not have are ONE warning with the
counts (a missing target image scores 0: the AR would drop without a word).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from hipose_bop.data import BopDataset
from hipose_bop.data.io import BopFormatError, atomic_write, dumps_strict, file_sha256
from hipose_bop.deprecation import renamed_attribute, renamed_keywords
from hipose_bop.detections import (
    Detection,
    DetectionSet,
    filter_detections,
    gt_info_to_detections,
    load_detections,
    select_instances,
)
from hipose_bop.eval import evaluate_bop19, write_scores
from hipose_bop.eval.literature import evaluate_literature, image_set_label, read_keyframes
from hipose_bop.model.loading import TrainedNetwork
from hipose_bop.pipeline.predict import ImagePredictions, load_networks, predict_split
from hipose_bop.pipeline.shard import DistInfo, end_group, rank_device, shard_from_env, start_group
from hipose_bop.pipeline.solve import result_csv_name, solve_images, write_results
from hipose_bop.pipeline.sources import ORACLE_ALIASES, default_detections_dir, resolve_detections
from hipose_bop.solvers import expand_variant_names, objects_from_dataset

__all__ = ["RunConfig", "RunSummary", "image_set_keys", "load_run_detections", "predict", "predict_with_metadata",
           "run", "run_label"]


@renamed_keywords(dataset_root="datasets_root")
@dataclass(frozen=True)
class RunConfig:
    """One end-to-end run.

    detections: a named source of :mod:`hipose_bop.pipeline.sources` (``bop23`` = the BOP'23
    default GDRNPP files of the original's test configs, the default; ``fcos`` = Tab. 3/4;
    ``yolox``), looked up in ``detections_dir`` (default ``<datasets_root>/detection_results``), a
    detection file (HiPose dict or BOP'22/'23 COCO format), or ``"gt"`` for GT-oracle boxes from
    ``scene_gt_info.json`` (jittered when ``gt_jitter_seed`` is set; the run is then marked
    "oracle"). ``min_score`` 0.5 with every instance above it (``instances="many"``) is the
    original's test-time rule; ``instances="one"`` keeps the best box per object and image.
    image_set: ``bop19`` (the BOP'19 targets), ``test_all`` or ``keyframe`` / a keyframe file
    (:func:`hipose_bop.eval.literature.resolve_image_set`). clip_boxes: clip boxes to the image
    before padding (the original does not; off by default).
    """

    datasets_root: Path
    dataset: str
    checkpoints: Path
    out_dir: Path
    detections: str = "bop23"
    detections_dir: Path | None = None
    split: str | None = None
    solvers: tuple[str, ...] = ("hipose",)
    method: str = "hiposebop"
    min_score: float | None = 0.5
    top_k: int | None = None
    instances: str = "many"
    image_set: str = "bop19"
    clip_boxes: bool = False
    gt_jitter_seed: int | None = None
    seed: int = 0
    device: str = "cpu"
    evaluate: bool = True
    n_workers: int | None = None
    progress: bool = True

    dataset_root = renamed_attribute("dataset_root", "datasets_root")  # deprecated spelling, one release


# run_summary.json keeps the config's keys as it always spelled them (a report that tables and users read).
_SUMMARY_CONFIG_KEYS = {"datasets_root": "dataset_root"}


def _summary_config(config: RunConfig) -> dict[str, Any]:
    """The config as ``run_summary.json`` writes it: paths as strings, the file's own key names."""
    return {_SUMMARY_CONFIG_KEYS.get(k, k): str(v) if isinstance(v, Path) else v for k, v in asdict(config).items()}


@dataclass
class RunSummary:
    """What a run produced: one CSV and (with GT) one score record per solver variant.

    On a rank other than 0 of a sharded run only ``n_images`` (its share) is filled."""

    csv_paths: dict[str, Path] = field(default_factory=dict)
    scores: dict[str, dict[str, Any]] = field(default_factory=dict)
    literature: dict[str, dict[str, Any]] = field(default_factory=dict)
    n_images: int = 0
    n_predictions: int = 0
    failures: dict[str, int] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)



def _has_estimates(csv_path: Path) -> bool:
    """Whether a results CSV written by this run has a row below its header."""
    with open(csv_path) as handle:
        return bool(handle.readline()) and bool(handle.readline().strip())

def image_set_keys(dataset: BopDataset, split: str, image_set: str) -> set[tuple[int, int]] | None:
    """(scene, im) of an image set; None for ``test_all`` (every image of the split)."""
    if image_set == "bop19":
        return {(t.scene_id, t.im_id) for t in dataset.targets_bop19()}
    if image_set == "test_all":
        return None
    return set(read_keyframes(dataset.path / "keyframe.txt" if image_set == "keyframe" else image_set))


def _first(dets: list[Detection], with_object: bool) -> str:
    d = dets[0]
    return f"scene {d.scene_id} image {d.im_id}" + (f" object {d.obj_id}" if with_object else "")


def _warn_coverage(dataset: BopDataset, split: str, dets: DetectionSet, image_set: str,
                   target_images: set[tuple[int, int]] | None) -> None:
    """ONE warning when a detection file does not cover the run: target images without an entry (they
    score 0), detections of objects the dataset does not have, of images its split does not have."""
    try:
        split_images = {(s, i) for s in dataset.scene_ids(split) for i in dataset.image_ids(split, s)}
    except BopFormatError:
        split_images = None  # no split to compare with: prediction names the missing folder
    targets = target_images if target_images is not None else split_images or set()
    missing = sorted(targets - set(dets.image_times_s))
    obj_ids = set(dataset.params.obj_ids)
    unknown_objects = [d for d in dets.detections if d.obj_id not in obj_ids]
    unknown_images = [] if split_images is None else [d for d in dets.detections if d.image_key not in split_images]
    parts = []
    if missing:
        parts.append(f"{len(missing)} of {len(targets)} target image(s) have no entry in the file (first: scene "
                     f"{missing[0][0]} image {missing[0][1]}; their targets score 0)")
    if unknown_objects:
        parts.append(f"{len(unknown_objects)} detection(s) of object(s) the dataset does not have "
                     f"(first: {_first(unknown_objects, True)}; ids {sorted(obj_ids)})")
    if unknown_images:
        parts.append(f"{len(unknown_images)} detection(s) of image(s) that split {split!r} does not have "
                     f"(first: {_first(unknown_images, False)})")
    if parts:
        warnings.warn(f"{dets.source}: detections do not cover image set {image_set} of {dataset.name}/{split}: "
                      + "; ".join(parts) + " (is it the detection file of this dataset?)", stacklevel=3)


def load_run_detections(
    dataset: BopDataset,
    split: str,
    source: str,
    *,
    min_score: float | None = None,
    top_k: int | None = None,
    image_set: str = "bop19",
    instances: str = "many",
    clip_boxes: bool = False,
    gt_jitter_seed: int | None = None,
    detections_dir: str | Path | None = None,
) -> DetectionSet:
    """Detections from a named source, a file or ``source="gt"`` (GT-oracle boxes from
    scene_gt_info, jittered with ``gt_jitter_seed``), filtered: image set (for ``bop19`` also the
    target objects), [clip to the image,] score, top-k, instances.

    A file is read with its boxes under 1 px dropped (one warning naming the file and the first
    record); when it does not cover the image set, or holds objects or images the dataset does not
    have, ONE warning gives the counts. ``min_score`` must be finite (NaN would drop everything).
    """
    if min_score is not None and not math.isfinite(min_score):
        raise ValueError(f"min_score must be a finite number (or None for no threshold), got {min_score!r}")
    targets = dataset.targets_bop19() if image_set == "bop19" else None
    wanted = image_set_keys(dataset, split, image_set)
    if source in ORACLE_ALIASES:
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
        resolved = resolve_detections(dataset.name, source, detections_dir or default_detections_dir(dataset.root),
                                      digest=False)
        assert resolved.path is not None
        dets = load_detections(resolved.path, empty_boxes="drop")  # nothing to crop in a box under 1 px
        _warn_coverage(dataset, split, dets, image_set, wanted)
    if wanted is not None and targets is None:
        dets = dets.with_detections([d for d in dets.detections if (d.scene_id, d.im_id) in wanted])
        dets.image_times_s = {k: v for k, v in dets.image_times_s.items() if k in wanted}
    # The original (hipose/test.py, padding_Bbox) pads the unclipped box; clipping is an option.
    image_size = dataset.params.im_size if clip_boxes else None
    dets = filter_detections(dets, min_score=min_score, top_k=top_k, targets=targets, image_size=image_size)
    return select_instances(dets, instances)


def _network_metadata(networks: dict[int, TrainedNetwork], checkpoints: Path) -> dict[str, Any]:
    """Backbone weights, selection rule and training config name per object, from the checkpoints; the
    SHA-256 of every checkpoint file and whether it was verified against a model card."""
    files = [checkpoints] if checkpoints.is_file() else sorted(checkpoints.rglob("model_final.pt"))
    backbone: dict[str, Any] = {}
    selection: dict[str, str] = {}
    for obj_id, network in sorted(networks.items()):
        meta = network.meta or {}
        backbone[str(obj_id)] = meta.get("backbone_weights") or {
            "choice": str(meta.get("config", {}).get("model", {}).get("backbone_weights") or "none"),
            "sha256": None, "note": "checkpoint written before backbone weights were recorded"}
        selection[str(obj_id)] = str(meta.get("selection", "last"))
    loaded = {str(n.path): n for n in networks.values() if n.path is not None}
    hashes = {str(f): loaded[str(f)].sha256 if str(f) in loaded and loaded[str(f)].sha256 else file_sha256(f)
              for f in files}
    verification = {str(f): loaded[str(f)].verification if str(f) in loaded
                    else "not used: a later checkpoint serves each of its objects" for f in files}
    return {"checkpoints": hashes, "checkpoint_verification": verification, "backbone_weights": backbone,
            "selection": selection}


def run_label(metadata: dict[str, Any]) -> str:
    """One line for table provenance: detections, image set, backbone weights, selection."""
    det = metadata.get("detections", {})
    choices = sorted({f"{b.get('choice')}" + (f" sha256:{b['sha256'][:12]}" if b.get("sha256") else "")
                      for b in metadata.get("backbone_weights", {}).values()})
    selections = sorted(set(metadata.get("selection", {}).values()))
    text = (f"detections {det.get('label')} ({det.get('description')}), image set {metadata.get('image_set')} "
            f"({metadata.get('n_images')} images), backbone weights {', '.join(choices) or 'unknown'}, "
            f"checkpoint {', '.join(selections) or 'unknown'}")
    if det.get("kind") == "oracle":
        text = "ORACLE boxes: " + text
    if "best_on_test_original" in selections:
        text += " (best on test: optimistic)"
    return text


def predict(config: RunConfig) -> tuple[BopDataset, str, list[ImagePredictions]]:
    """The prediction stage of a run (resumable, sharded under torchrun)."""
    dataset, split, images, _ = _predict(config, shard_from_env())
    return dataset, split, images


def predict_with_metadata(config: RunConfig) -> tuple[BopDataset, str, list[ImagePredictions], dict[str, Any]]:
    """:func:`predict`, also returning the run metadata (detections, image set, checkpoint SHA-256 and
    verification, backbone weights) that ``run`` writes into ``run_summary.json``."""
    return _predict(config, shard_from_env())


def _predict(config: RunConfig, shard: DistInfo) -> tuple[BopDataset, str, list[ImagePredictions], dict[str, Any]]:
    dataset = BopDataset(config.datasets_root, config.dataset)
    split = config.split or dataset.params.test_split
    detections_dir = config.detections_dir or default_detections_dir(config.datasets_root)
    resolved = resolve_detections(dataset.name, config.detections, detections_dir)
    detections = load_run_detections(dataset, split, config.detections, min_score=config.min_score,
                                     top_k=config.top_k, image_set=config.image_set, instances=config.instances,
                                     clip_boxes=config.clip_boxes, gt_jitter_seed=config.gt_jitter_seed,
                                     detections_dir=detections_dir)
    device = rank_device(config.device, shard)
    networks = load_networks(config.checkpoints, device=device)
    created = start_group(shard)
    try:
        images = predict_split(dataset, split, detections, networks, config.out_dir, seed=config.seed,
                               device=device, progress=config.progress, shard=shard)
    finally:
        end_group(created)
    metadata = {"detections": resolved.to_dict(), "image_set": image_set_label(config.image_set),
                "n_images": len(images), "min_score": config.min_score, "instances": config.instances,
                "clip_boxes": config.clip_boxes, "world_size": shard.world_size,
                **_network_metadata(networks, Path(config.checkpoints))}
    return dataset, split, images, metadata


def run(config: RunConfig) -> RunSummary:
    """Predict (sharded across torchrun ranks), then on rank 0: solve with every variant, write
    ``<out>/<method>-<variant>-<detections>_<ds>-<split>.csv`` and, when the split has GT,
    evaluate each CSV (BOP19 protocol for the ``bop19`` image set; ADD(-S) and AUC always)."""
    out_dir = Path(config.out_dir)
    shard = shard_from_env()
    dataset, split, images, metadata = _predict(config, shard)
    if not shard.is_main:
        return RunSummary(n_images=len(images), metadata=metadata)
    obj_ids = sorted({p.obj_id for image in images for p in image.predictions})
    objects, _ = objects_from_dataset(dataset, obj_ids)
    summary = RunSummary(n_images=len(images), n_predictions=sum(len(i.predictions) for i in images),
                         metadata=metadata)
    label = metadata["detections"]["label"]
    for variant in expand_variant_names(config.solvers):
        solved = solve_images(images, variant, objects, seed=config.seed)
        name = result_csv_name(f"{config.method}-{variant}-{label}", dataset.name, split)
        summary.csv_paths[variant] = write_results(solved, out_dir / name)
        summary.failures[variant] = sum(s.n_failed for s in solved)
    scene_ids = dataset.scene_ids(split)
    if config.evaluate and config.image_set == "bop19" and dataset.has_gt_info(split, scene_ids[0]):
        for variant, csv_path in summary.csv_paths.items():
            if not _has_estimates(csv_path):  # the evaluation refuses an empty submission: say it, go on
                warnings.warn(f"{csv_path}: solver {variant} gave no estimate; it is not scored", stacklevel=2)
                continue
            scores = evaluate_bop19(csv_path, config.datasets_root, dataset=dataset.name, split=split,
                                    n_workers=config.n_workers,
                                    cache_dir=out_dir / "eval_cache", progress=config.progress)
            score_dir = out_dir / "scores" / csv_path.stem
            write_scores(scores, score_dir)
            summary.scores[variant] = scores.bop_json()
    if config.evaluate and dataset.has_scene_json(split, scene_ids[0], "scene_gt"):
        for variant, csv_path in summary.csv_paths.items():
            if not _has_estimates(csv_path):
                continue
            lit = evaluate_literature(csv_path, config.datasets_root, dataset.name, split, progress=False,
                                      image_set=config.image_set, min_score=config.min_score)
            summary.literature[variant] = {
                "image_set": lit.image_set, "n_images": lit.n_images, "add_s_recall_pct": 100 * lit.add_s_recall.pooled,
                "add_s_recall_per_object": {str(k): v for k, v in lit.add_s_recall.per_object.items()},
                "auc_adds_pct": 100 * lit.auc_adds.pooled, "auc_add_s_pct": 100 * lit.auc_add_s.pooled}
    with atomic_write(out_dir / "run_summary.json") as handle:
        payload = {"config": _summary_config(config),
                   "metadata": metadata, "label": run_label(metadata),
                   "csv_paths": {k: str(v) for k, v in summary.csv_paths.items()}, "scores": summary.scores,
                   "literature": summary.literature, "n_images": summary.n_images,
                   "n_predictions": summary.n_predictions, "failures": summary.failures}
        handle.write(dumps_strict(payload, where=str(out_dir / "run_summary.json"), indent=2, default=str))
    return summary
