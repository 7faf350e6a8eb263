"""Prediction: detections + trained networks -> per-point network outputs, saved per image.

For every test image and every kept detection: crop (padding 1.5, 256²) -> points, normals,
neighbour indices -> network -> sigmoid -> :class:`hipose_bop.solvers.Prediction`. Each image's
records go to ``<out>/predictions/<scene>_<im>.npz`` with a sidecar ``.json`` holding the image's
detection time and the per-detection prediction times; a rerun skips images already done, so an
interrupted run resumes where it stopped.

Under ``torchrun`` the images are sharded across ranks (:mod:`hipose_bop.pipeline.shard`): each rank
writes the files of its own images into the same folder; rank 0 resets a stale folder before the
others start and, after the last barrier, returns every image's outputs (the other ranks return
their own).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from hipose_bop.data import BopDataset
from hipose_bop.data.io import atomic_write, dumps_strict, load_json
from hipose_bop.detections import Detection, DetectionSet, box_has_pixel
from hipose_bop.model.inputs import EmptyCropError, crop_inputs_to_network_dict, frame_to_crop_inputs
from hipose_bop.model.loading import (
    PointIndexBuilder,
    TrainedNetwork,
    load_trained_network,
    make_point_index_builder,
)
from hipose_bop.pipeline.shard import DistInfo, barrier, shard_keys
from hipose_bop.solvers import Prediction, load_predictions, save_predictions

__all__ = [
    "ImagePredictions",
    "load_networks",
    "predict_detection",
    "predict_split",
    "load_image_predictions",
    "image_prediction_paths",
]


@dataclass(frozen=True)
class ImagePredictions:
    """Network outputs of one image, with the times the CSV needs (seconds)."""

    scene_id: int
    im_id: int
    predictions: list[Prediction]
    detection_time_s: float
    predict_times_s: list[float]
    skipped: int  # detections whose crop held no valid depth


def load_networks(checkpoints: str | Path, device: str = "cpu") -> dict[int, TrainedNetwork]:
    """Map object id -> trained network from a checkpoint file or a folder of them.

    A folder is searched for ``**/model_final.pt``; a network trained on several objects serves
    each of them; when two files claim one object, the later path (sorted) wins and is reported.
    """
    path = Path(checkpoints)
    files = [path] if path.is_file() else sorted(path.rglob("model_final.pt"))
    if not files:
        raise FileNotFoundError(f"{path}: no checkpoint (expected a .pt file or a folder with */model_final.pt)")
    networks: dict[int, TrainedNetwork] = {}
    for file in files:
        network = load_trained_network(file, device=device)
        for obj_id in network.obj_ids:
            networks[obj_id] = network
    return networks


def _builders(networks: Mapping[int, TrainedNetwork]) -> dict[int, PointIndexBuilder]:
    # One index builder per distinct network (they differ only by their config).
    cache: dict[int, PointIndexBuilder] = {}
    return {obj_id: cache.setdefault(id(net), make_point_index_builder(net.net_config))
            for obj_id, net in networks.items()}


def predict_detection(
    network: TrainedNetwork,
    point_index_builder: PointIndexBuilder,
    rgb: np.ndarray,
    depth_mm: np.ndarray,
    K: np.ndarray,
    detection: Detection,
    rng: np.random.Generator,
    device: str = "cpu",
) -> Prediction:
    """Network outputs for one detection: points (N, 3) in m, mask_prob (N,), code_prob (N, 16)."""
    inputs = frame_to_crop_inputs(rgb, depth_mm, K, detection.bbox_xywh, rng, padding=network.padding,
                                  n_points=network.n_points, size=network.crop_size,
                                  color_order=network.color_order)  # type: ignore[arg-type]  # str, checked there
    tensors = crop_inputs_to_network_dict(inputs, point_index_builder)
    batch = {key: value.unsqueeze(0).to(device) for key, value in tensors.items()}
    with torch.inference_mode():
        logits = network.logits(batch, detection.obj_id)[0].float()
    probs = torch.sigmoid(logits).cpu().numpy()
    return Prediction(
        xyz_m=inputs.xyz_m,
        mask_prob=probs[0],
        code_prob=np.ascontiguousarray(probs[1:].T),
        obj_id=detection.obj_id,
        scene_id=detection.scene_id,
        im_id=detection.im_id,
        box_xywh=np.asarray(detection.bbox_xywh, dtype=np.float64),
        score=float(detection.score),
    )


def image_prediction_paths(out_dir: str | Path, scene_id: int, im_id: int) -> tuple[Path, Path]:
    """(records .npz, sidecar .json) of one image under ``out_dir/predictions``."""
    stem = Path(out_dir) / "predictions" / f"{scene_id:06d}_{im_id:06d}"
    return stem.with_suffix(".npz"), stem.with_suffix(".json")


def _save_image(out_dir: Path, item: ImagePredictions) -> None:
    npz_path, json_path = image_prediction_paths(out_dir, item.scene_id, item.im_id)
    if item.predictions:
        save_predictions(npz_path, item.predictions)
    # The sidecar is written last: its presence marks the image as done.
    with atomic_write(json_path) as handle:
        handle.write(dumps_strict({"scene_id": item.scene_id, "im_id": item.im_id,
                                   "n_predictions": len(item.predictions), "detection_time_s": item.detection_time_s,
                                   "predict_times_s": item.predict_times_s, "skipped": item.skipped},
                                  where=str(json_path)))


def load_image_predictions(out_dir: str | Path, scene_id: int, im_id: int) -> ImagePredictions | None:
    """The saved outputs of one image, or None if it was not predicted yet."""
    npz_path, json_path = image_prediction_paths(out_dir, scene_id, im_id)
    if not json_path.is_file():
        return None
    meta = load_json(json_path)
    predictions = load_predictions(npz_path) if meta["n_predictions"] else []
    if len(predictions) != meta["n_predictions"]:
        raise ValueError(f"{npz_path}: holds {len(predictions)} records, its sidecar says {meta['n_predictions']}")
    return ImagePredictions(scene_id, im_id, predictions, float(meta["detection_time_s"]),
                            [float(t) for t in meta["predict_times_s"]], int(meta["skipped"]))


def _network_fingerprint(network: TrainedNetwork) -> str:
    h = hashlib.sha256()
    h.update(json.dumps([network.obj_ids, network.crop_size, network.n_points, network.padding,
                         network.color_order]).encode())
    for name, tensor in network.model.state_dict().items():
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def _inputs_fingerprint(dataset: BopDataset, split: str, detections: DetectionSet,
                        networks: Mapping[int, TrainedNetwork], seed: int, device: str) -> dict[str, object]:
    """What the saved predictions depend on: the weights (by content), detections, data and seed."""
    det = hashlib.sha256()
    for d in detections.detections:
        det.update(np.asarray([d.scene_id, d.im_id, d.obj_id, d.score, *d.bbox_xywh], dtype=np.float64).tobytes())
    by_weights: dict[int, str] = {}
    fingerprints: dict[int, str] = {}
    for obj_id, network in sorted(networks.items()):
        key = id(network)  # one network may serve several objects: hash it once
        if key not in by_weights:
            by_weights[key] = _network_fingerprint(network)
        fingerprints[obj_id] = by_weights[key]
    # The device type, not its index: the ranks of a sharded run use cuda:0, cuda:1, ...
    device_type = str(device).split(":", 1)[0]
    return {"dataset": str(Path(dataset.path).resolve()), "split": split, "seed": int(seed), "device": device_type,
            "detections": det.hexdigest(), "networks": {str(k): v for k, v in fingerprints.items()}}


def _reset_if_stale(out_dir: Path, fingerprint: dict[str, object]) -> None:
    """Keep saved per-image predictions only if they were made from the same inputs (resume);
    otherwise remove them, so a new checkpoint or detection file is never answered from old files."""
    folder = out_dir / "predictions"
    stamp = folder / "inputs.json"
    if stamp.is_file() and load_json(stamp) == fingerprint:
        return
    if folder.is_dir():
        for path in list(folder.glob("*_*.npz")) + list(folder.glob("*_*.json")):
            path.unlink()
    folder.mkdir(parents=True, exist_ok=True)
    with atomic_write(stamp) as handle:
        handle.write(dumps_strict(fingerprint, where=str(stamp), indent=1))


def predict_split(
    dataset: BopDataset,
    split: str,
    detections: DetectionSet,
    networks: Mapping[int, TrainedNetwork],
    out_dir: str | Path,
    images: Iterable[tuple[int, int]] | None = None,
    seed: int = 0,
    device: str = "cpu",
    progress: bool = True,
    shard: DistInfo | None = None,
) -> list[ImagePredictions]:
    """Predict every detection of every image (default: the images of ``detections``) whose object
    has a network; resumes from ``out_dir/predictions`` when those files were made from the same
    weights, detections, dataset, split, seed and device type (``predictions/inputs.json``), else
    starts afresh. Returns all images' outputs, in order; under a sharded run (``shard`` with
    world_size > 1, its process group started) rank 0 returns all images, the others their share."""
    shard = shard or DistInfo()
    out_dir = Path(out_dir)
    empty = [d for d in detections.detections if d.obj_id in networks and not box_has_pixel(d.bbox_xywh)]
    if empty:  # load_run_detections drops them; a caller's own set is refused before anything is written
        d = empty[0]
        raise ValueError(f"{detections.source or 'detections'}: {len(empty)} detection(s) with a box under 1 px wide "
                         f"or high, nothing to crop (first: image {d.scene_id}/{d.im_id} object {d.obj_id}, box "
                         f"{d.bbox_xywh.tolist()}); read the file with load_detections(..., empty_boxes='drop')")
    fingerprint = _inputs_fingerprint(dataset, split, detections, networks, seed, device)
    if shard.is_main:
        _reset_if_stale(out_dir, fingerprint)
    barrier(shard)
    if not shard.is_main and load_json(out_dir / "predictions" / "inputs.json") != fingerprint:
        raise ValueError(f"{out_dir / 'predictions' / 'inputs.json'}: rank {shard.rank} has other inputs than "
                         "rank 0 (all ranks need the same checkpoints, detections, dataset and seed)")
    all_keys = sorted(set(images) if images is not None
                      else set(detections.image_times_s) | set(detections.by_image()))
    keys = shard_keys(all_keys, shard.rank, shard.world_size)
    builders = _builders(networks)
    by_image = detections.by_image()
    results = []
    desc = "predict" if not shard.enabled else f"predict rank {shard.rank}/{shard.world_size}"
    for scene_id, im_id in tqdm(keys, desc=desc, unit="im", disable=not progress):
        done = load_image_predictions(out_dir, scene_id, im_id)
        if done is not None:
            results.append(done)
            continue
        # Seeded per image so a resumed run samples the same points as an uninterrupted one.
        rng = np.random.default_rng([seed, scene_id, im_id])
        camera = dataset.camera(split, scene_id, im_id)
        rgb = dataset.rgb(split, scene_id, im_id)
        depth_mm = dataset.depth_mm(split, scene_id, im_id)
        predictions, times, skipped = [], [], 0
        for detection in by_image.get((scene_id, im_id), []):
            network = networks.get(detection.obj_id)
            if network is None:
                continue
            start = time.perf_counter()
            try:
                prediction = predict_detection(network, builders[detection.obj_id], rgb, depth_mm, camera.K,
                                               detection, rng, device)
            except EmptyCropError:
                skipped += 1
                continue
            times.append(time.perf_counter() - start)
            predictions.append(prediction)
        det_time = float(detections.image_times_s.get((scene_id, im_id), 0.0))
        item = ImagePredictions(scene_id, im_id, predictions, 0.0 if not np.isfinite(det_time) else det_time,
                                times, skipped)
        _save_image(out_dir, item)
        results.append(item)
    barrier(shard)
    if shard.enabled and shard.is_main:
        results = []
        for scene_id, im_id in all_keys:
            loaded = load_image_predictions(out_dir, scene_id, im_id)
            if loaded is None:
                raise ValueError(f"{out_dir / 'predictions'}: image {scene_id}/{im_id} was not predicted by any rank")
            results.append(loaded)
    return results
