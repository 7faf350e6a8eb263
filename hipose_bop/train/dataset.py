"""Training samples: instances of a BOP training split -> augmented crops with per-point targets.

Sampling is indexed by a global sample counter ``k`` (step, rank and slot in the batch), and every
random choice of sample ``k`` (which instance, box jitter, colour and depth augmentation, point
sampling) comes from ``np.random.default_rng([seed, k])``. A run resumed at step s therefore
draws exactly the batches an uninterrupted run draws, with no data-loader state to save, and the
result does not depend on the number of workers. (The original draws from the global numpy RNG in
8 workers, which is not reproducible.)

Original behaviour kept (docs/method.md §9.1-9.4): instances with ``visib_fract > 0.2``, GT ``bbox_visib``
jittered by ``aug_Bbox`` with the padding 1.5 inside, colour augmentation on the full image before
cropping, targets from the GT code image (object rendered alone) and ``mask_visib`` at the sampled
points. Fix: an instance whose crop has no valid depth is redrawn (the original crashed collation).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from numpy.typing import NDArray
from torch.utils.data import Dataset, Sampler

from hipose_bop.data import BopDataset
from hipose_bop.detections import jitter_boxes_xywh
from hipose_bop.encoding.labels import load_code_label_png
from hipose_bop.model.augment import augment_color, augment_depth_megapose
from hipose_bop.model.inputs import EmptyCropError, crop_inputs_to_network_dict, frame_to_crop_inputs
from hipose_bop.model.loading import PointIndexBuilder
from hipose_bop.train.config import DatasetConfig

__all__ = [
    "InstanceRecord",
    "FrameSource",
    "BopFrameSource",
    "split_train_val",
    "validation_image_keys",
    "CropDataset",
    "StepSampler",
    "collate_samples",
]


@dataclass(frozen=True)
class InstanceRecord:
    """One GT instance usable for training: image, index in scene_gt, object, visible box (x, y, w, h) px."""

    scene_id: int
    im_id: int
    gt_idx: int
    obj_id: int
    bbox_visib: tuple[int, int, int, int]
    visib_fract: float


class FrameSource(Protocol):
    """What the crop dataset reads; ``BopFrameSource`` implements it on a BOP split."""

    def instances(self) -> list[InstanceRecord]: ...
    def rgb(self, scene_id: int, im_id: int) -> NDArray[np.uint8]: ...
    def depth_mm(self, scene_id: int, im_id: int) -> NDArray[np.float32]: ...
    def K(self, scene_id: int, im_id: int) -> NDArray[np.float64]: ...
    def mask_visib(self, scene_id: int, im_id: int, gt_idx: int) -> NDArray[np.bool_]: ...
    def code_image(self, scene_id: int, im_id: int, gt_idx: int) -> NDArray[np.int64]: ...


class BopFrameSource:
    """A BOP split read through ``hipose_bop.data.BopDataset``, with the GT code-label PNGs at
    ``<root>/<name>/<code_labels_dir>/<scene:06d>/<im:06d>_<gt:06d>.png`` (original layout, read
    with ``hipose_bop.encoding.labels.load_code_label_png``: RGBA or the original's RGB)."""

    def __init__(self, config: DatasetConfig, obj_ids: Sequence[int] | None = None) -> None:
        self.config = config
        self.split = config.split
        self.ds = BopDataset(Path(config.root), config.name)
        self.obj_ids = None if obj_ids is None else {int(o) for o in obj_ids}
        self.labels_dir = self.ds.path / config.code_labels_dir.format(split=config.split)

    def instances(self) -> list[InstanceRecord]:
        """All GT instances of the wanted objects with visib_fract > ``visib_fract_min``."""
        out: list[InstanceRecord] = []
        scenes = self.ds.scene_ids(self.split)
        if self.config.max_scenes is not None:
            scenes = scenes[: self.config.max_scenes]
        for scene_id in scenes:
            for im_id in self.ds.image_ids(self.split, scene_id):
                gts = self.ds.gt(self.split, scene_id, im_id)
                infos = self.ds.gt_info(self.split, scene_id, im_id)
                for gt_idx, (gt, info) in enumerate(zip(gts, infos, strict=True)):
                    if self.obj_ids is not None and gt.obj_id not in self.obj_ids:
                        continue
                    if info.visib_fract <= self.config.visib_fract_min or min(info.bbox_visib[2:]) <= 0:
                        continue
                    out.append(InstanceRecord(scene_id, im_id, gt_idx, gt.obj_id, info.bbox_visib, info.visib_fract))
        return out

    def rgb(self, scene_id: int, im_id: int) -> NDArray[np.uint8]:
        return self.ds.rgb(self.split, scene_id, im_id)

    def depth_mm(self, scene_id: int, im_id: int) -> NDArray[np.float32]:
        return self.ds.depth_mm(self.split, scene_id, im_id)

    def K(self, scene_id: int, im_id: int) -> NDArray[np.float64]:
        return self.ds.camera(self.split, scene_id, im_id).K

    def mask_visib(self, scene_id: int, im_id: int, gt_idx: int) -> NDArray[np.bool_]:
        return self.ds.mask(self.split, scene_id, im_id, gt_idx, visible=True)

    def code_image(self, scene_id: int, im_id: int, gt_idx: int) -> NDArray[np.int64]:
        """(H, W) int64 codes; -1 (RGBA labels) or 0 (original RGB labels) on background."""
        path = self.labels_dir / f"{scene_id:06d}" / f"{im_id:06d}_{gt_idx:06d}.png"
        if not path.is_file():
            raise FileNotFoundError(
                f"{path}: GT code label not found; generate the code labels of split '{self.split}' first "
                "(hipose_bop.encoding.labels.cache_code_labels; layout <split>_GT/<scene>/<im>_<inst>.png)"
            )
        return load_code_label_png(path)


def split_train_val(
    records: Sequence[InstanceRecord], val_fraction: float, seed: int
) -> tuple[list[InstanceRecord], list[InstanceRecord]]:
    """Hold out a seeded share of the *images* (all their instances) for validation."""
    images = sorted({(r.scene_id, r.im_id) for r in records})
    n_val = int(round(val_fraction * len(images)))
    if val_fraction > 0 and len(images) > 1:
        n_val = min(max(n_val, 1), len(images) - 1)
    order = np.random.default_rng([seed, 7919]).permutation(len(images))
    val_images = {images[i] for i in order[:n_val]}
    train = [r for r in records if (r.scene_id, r.im_id) not in val_images]
    val = [r for r in records if (r.scene_id, r.im_id) in val_images]
    return train, val


def validation_image_keys(dataset_config: Any, obj_ids: Sequence[int], seed: int) -> list[tuple[int, int]]:
    """The sorted (scene_id, im_id) a training run of ``dataset_config`` and ``seed`` holds out for
    validation (:func:`split_train_val` over its instances): where its networks are scored unseen."""
    _, val = split_train_val(BopFrameSource(dataset_config, list(obj_ids)).instances(),
                             dataset_config.val_fraction, seed)
    return sorted({(r.scene_id, r.im_id) for r in val})


class CropDataset(Dataset):
    """Map-style dataset over sample counters ``k``: ``dataset[k]`` is a dict of tensors
    (network inputs under the original names, ``mask_gt`` (1, N), ``code_gt`` (n_bits, N),
    ``obj_index`` () int64 = position of the object in ``obj_ids``).

    train=True: instance drawn at random (with replacement) from ``records``, jittered box, colour
    and depth augmentation. train=False (validation): instance ``k mod len``, GT box padded x1.5
    (as test time), no augmentation.
    """

    def __init__(
        self,
        source: FrameSource,
        records: Sequence[InstanceRecord],
        config: DatasetConfig,
        obj_ids: Sequence[int],
        *,
        train: bool,
        seed: int,
        point_index_builder: PointIndexBuilder | None = None,
        n_bits: int = 16,
        length: int | None = None,
    ) -> None:
        if not records:
            raise ValueError(
                f"no training instances (dataset '{config.name}', split '{config.split}', objects {list(obj_ids)})"
            )
        self.source = source
        self.records = list(records)
        self.config = config
        self.obj_index = {int(o): i for i, o in enumerate(obj_ids)}
        self.train = train
        self.seed = int(seed)
        self.point_index_builder = point_index_builder
        self.n_bits = n_bits
        self.length = length if length is not None else (2**62 if train else len(self.records))

    def __len__(self) -> int:
        return self.length

    def _record(self, k: int, attempt: int, rng: np.random.Generator) -> InstanceRecord:
        if self.train:
            return self.records[int(rng.integers(len(self.records)))]
        return self.records[(k + attempt) % len(self.records)]

    def __getitem__(self, k: int) -> dict[str, torch.Tensor]:
        cfg = self.config
        last_error: Exception | None = None
        for attempt in range(10):
            rng = np.random.default_rng([self.seed, int(k), attempt, 1 if self.train else 0])
            rec = self._record(int(k), attempt, rng)
            rgb = self.source.rgb(rec.scene_id, rec.im_id)
            depth = self.source.depth_mm(rec.scene_id, rec.im_id)
            if self.train and cfg.box_jitter:
                box = tuple(int(v) for v in jitter_boxes_xywh(  # the original's aug_Bbox
                    rec.bbox_visib, rng, cfg.jitter_shift, cfg.jitter_scale, same_scale=True, padding=cfg.padding,
                    integer=True)[0])
                padding = None
            else:
                box, padding = rec.bbox_visib, cfg.padding
            if self.train and cfg.color_aug:
                rgb = augment_color(rgb, rng, cfg.color_aug_prob)
            if self.train and cfg.depth_aug == "megapose":
                depth = augment_depth_megapose(depth, rng, cfg.depth_aug_prob)
            try:
                inputs = frame_to_crop_inputs(
                    rgb,
                    depth,
                    self.source.K(rec.scene_id, rec.im_id),
                    box,
                    rng,
                    padding=padding,
                    n_points=cfg.n_points,
                    size=cfg.crop_size,
                    color_order=cfg.color_order,  # type: ignore[arg-type]  # a str checked by DatasetConfig
                    mask_visib=self.source.mask_visib(rec.scene_id, rec.im_id, rec.gt_idx),
                    code_image=self.source.code_image(rec.scene_id, rec.im_id, rec.gt_idx),
                    n_bits=self.n_bits,
                )
            except EmptyCropError as error:
                last_error = error
                continue
            sample = crop_inputs_to_network_dict(inputs, self.point_index_builder)
            sample["obj_index"] = torch.tensor(self.obj_index[rec.obj_id], dtype=torch.int64)
            return sample
        raise RuntimeError(f"10 draws for sample {k} gave crops without valid depth: {last_error}")


class StepSampler(Sampler[int]):
    """Yields the sample counters of steps ``start_step .. total_steps - 1`` for one rank:
    k = (step * world_size + rank) * batch_size + slot."""

    def __init__(self, start_step: int, total_steps: int, batch_size: int, rank: int = 0, world_size: int = 1) -> None:
        self.start_step, self.total_steps = int(start_step), int(total_steps)
        self.batch_size, self.rank, self.world_size = int(batch_size), int(rank), int(world_size)

    def __len__(self) -> int:
        return max(self.total_steps - self.start_step, 0) * self.batch_size

    def __iter__(self) -> Iterator[int]:
        for step in range(self.start_step, self.total_steps):
            base = (step * self.world_size + self.rank) * self.batch_size
            yield from range(base, base + self.batch_size)


def collate_samples(samples: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Stack per-sample dicts into a batch (all samples have the same keys and shapes)."""
    return {key: torch.stack([s[key] for s in samples]) for key in samples[0]}

