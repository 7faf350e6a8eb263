"""The training loop: ``train(config) -> Path`` (docs/method.md §11, issue #6 item 3).

- One network per object (paper, ``dataset.per_object: true``; the objects are trained one after
  the other into ``<run>/obj_XXXXXX``) or one network for all objects (``per_object: false``; the
  head gets 17 channels per object and the loss reads the sample's own object's channels).
- Adam, constant lr; batch ``schedule.batch_size`` (split over the DDP ranks); mixed precision
  on CUDA (bf16 where supported, else fp16 with a GradScaler); DistributedDataParallel when
  ``torchrun`` sets ``WORLD_SIZE`` > 1 (RANK / LOCAL_RANK / WORLD_SIZE env vars; NCCL on GPU,
  gloo on CPU); single process otherwise.
- Checkpoints every ``schedule.checkpoint_every`` steps (atomic; the newest ``keep_last`` kept);
  ``resume=True`` continues from the newest one. Batches are a pure function of (seed, step),
  the model, optimiser and RNG states are restored, so on CPU the resumed run is bitwise the
  uninterrupted one.
- Validation every ``schedule.val_every`` steps on held-out *training* images (never the test
  split; the original validated and picked checkpoints on the test split, docs/method.md §17.9): loss, mask
  accuracy and bit accuracy on the visible object points.
- Logs: ``train.csv``, ``val.csv``, TensorBoard under ``tensorboard/``, a tqdm bar with loss and
  samples/s.

One network is trained by a :class:`Trainer`: its constructor sets everything up (process group,
device, seeded model, data, optimiser); :meth:`Trainer.run` resumes, steps, validates, saves.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import random
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader
from tqdm import tqdm

from hipose_bop.atomic import atomic_write, save_torch_atomic
from hipose_bop.data import BopDataset
from hipose_bop.model.loading import make_point_index_builder
from hipose_bop.model.loss import LossTerms, hipose_loss, select_object_outputs, split_head_output
from hipose_bop.model.network import HiPoseNet
from hipose_bop.model.placement import DistInfo, distributed_from_env
from hipose_bop.model.presets import NetworkConfig
from hipose_bop.model.torch_file import load_torch_file
from hipose_bop.train import recipe
from hipose_bop.train.checkpoint import (
    dict_to_rng_state,
    latest_checkpoint,
    load_checkpoint,
    prune_checkpoints,
    rng_state_to_dict,
    save_checkpoint,
)
from hipose_bop.train.config import TrainConfig, save_config
from hipose_bop.train.dataset import (
    BopFrameSource,
    CropDataset,
    FrameSource,
    StepSampler,
    collate_samples,
    split_train_val,
)

__all__ = [
    "Trainer",
    "training_device",
    "build_model",
    "batch_to_loss",
    "train_step",
    "evaluate",
    "run_dir_for",
    "train",
    "train_objects",
]

TARGET_KEYS = ("mask_gt", "code_gt", "obj_index")
TRAIN_LOG_FIELDS = ("step", "loss", "loss_mask", "loss_code", "lr", "samples_per_s")
VAL_LOG_FIELDS = (
    "step", "loss", "loss_mask", "loss_code", "mask_acc", "bit_acc", "bit0_acc", "bits0_3_acc", "code_acc",
    "bits0_5_acc", "bits6_9_acc", "bits10_15_acc",
)
# The bit groups the recipe study reports (issue #22): the coarse levels, the fine levels the
# milestone is about, and the finest ones.
BIT_GROUPS = {"bits0_5_acc": slice(0, 6), "bits6_9_acc": slice(6, 10), "bits10_15_acc": slice(10, 16)}
ModelFactory = Callable[[TrainConfig, int], tuple[nn.Module, Any]]


def training_device(name: str, dist: DistInfo) -> torch.device:
    """The torch device of this training process: "auto" -> ``cuda:<local_rank>`` if CUDA is present
    else cpu; "cuda" (no index) -> ``cuda:<local_rank>``; anything else ``torch.device(name)``."""
    if name == "auto":
        return torch.device(f"cuda:{dist.local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    device = torch.device(name)
    if device.type == "cuda" and device.index is None:
        device = torch.device(f"cuda:{dist.local_rank}")
    return device


def build_model(config: TrainConfig, n_objects: int) -> tuple[nn.Module, Any]:
    """HiPoseNet from ``config.model`` (preset + overrides); for one network over K > 1 objects
    with ``model.head: per_object`` the head is widened to 17*K channels (``n_code_bits = 17*K - 1``),
    read per object by :func:`select_object_outputs`; ``model.head: shared`` keeps one 17-channel
    head for all objects. Returns (model, NetworkConfig of the input pipeline)."""
    overrides = dict(config.model.overrides)
    if config.model.backbone_weights:
        overrides["backbone_weights"] = config.model.backbone_weights  # "timm", "none" or a file path
    overrides.setdefault("crop_size", config.dataset.crop_size)
    overrides.setdefault("n_points", config.dataset.n_points)
    net_config = NetworkConfig.preset(config.model.preset, **overrides)
    widen = n_objects > 1 and config.model.head == "per_object"
    head_config = net_config.replace(n_code_bits=17 * n_objects - 1) if widen else net_config
    return HiPoseNet(head_config, allow_download=config.model.allow_download), net_config


def _network_inputs(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v for k, v in batch.items() if k not in TARGET_KEYS}


def batch_to_loss(
    model: nn.Module, batch: dict[str, torch.Tensor], *, config: TrainConfig, n_objects: int,
    bit_weights: torch.Tensor | None = None,
) -> tuple[LossTerms, torch.Tensor, torch.Tensor]:
    """Forward + loss (``bit_weights``: the recipe's per-bit weights of this step, None = the
    config's fixed ``bit_weight_decay``). Returns (terms, mask_logit (B, 1, N), code_logit (B, 16, N))."""
    out = model(_network_inputs(batch))
    logits = out["logits"] if isinstance(out, dict) and "logits" in out else out
    if n_objects > 1 and isinstance(logits, torch.Tensor) and logits.shape[1] == 17 * n_objects:
        logits = select_object_outputs(logits, batch["obj_index"], 17)
    mask_logit, code_logit = split_head_output(logits, batch["code_gt"].shape[1])
    terms = hipose_loss(
        mask_logit,
        code_logit,
        batch["mask_gt"],
        batch["code_gt"],
        kind=config.loss.kind,  # type: ignore[arg-type]  # a str checked by LossConfig, not a Literal
        alpha=config.loss.alpha,
        code_mask=config.loss.code_mask,  # type: ignore[arg-type]  # as kind
        bit_weight_decay=float(config.loss.bit_weight_decay),
        mask_kind=config.loss.mask_kind,
        bit_weights=bit_weights,
    )
    return terms, mask_logit, code_logit


def _amp_dtype(device: torch.device, enabled: bool) -> torch.dtype | None:
    if not enabled or device.type != "cuda":
        return None
    return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16


def train_step(
    model: nn.Module,
    batch: dict[str, torch.Tensor],
    *,
    optimizer: torch.optim.Optimizer,
    scaler: torch.amp.GradScaler,
    config: TrainConfig,
    n_objects: int,
    device: torch.device,
    bit_weights: torch.Tensor | None = None,
) -> LossTerms:
    """One optimisation step on a batch already on ``device``; returns the detached loss terms."""
    amp_dtype = _amp_dtype(device, config.optim.amp)
    optimizer.zero_grad(set_to_none=True)
    with torch.autocast(device_type=device.type, dtype=amp_dtype or torch.float32, enabled=amp_dtype is not None):
        terms, _, _ = batch_to_loss(model, batch, config=config, n_objects=n_objects, bit_weights=bit_weights)
    scaler.scale(terms.total).backward()
    if config.optim.grad_clip_norm:
        scaler.unscale_(optimizer)
        nn.utils.clip_grad_norm_(model.parameters(), config.optim.grad_clip_norm)
    scaler.step(optimizer)
    scaler.update()
    return LossTerms(terms.total.detach(), terms.mask.detach(), terms.code.detach())


@torch.no_grad()
def evaluate(
    model: nn.Module,
    loader: DataLoader,
    *,
    config: TrainConfig,
    n_objects: int,
    device: torch.device,
    max_batches: int,
) -> dict[str, float]:
    """Validation metrics: loss terms, mask accuracy (threshold 0.5), bit accuracy over the bits of
    the visible GT object points (all bits, bit 0, bits 0-3), and the share of those points with
    all bits right (``code_acc``). Chance level of the bit accuracies is 0.5."""
    was_training = model.training
    model.eval()
    sums = {"loss": 0.0, "loss_mask": 0.0, "loss_code": 0.0, "mask_acc": 0.0}
    bit_hits = bit_total = full_hits = 0.0
    per_bit_hits: torch.Tensor | None = None  # (n_bits,) hits over visible points
    n_vis = 0.0
    n_batches = 0
    for batch in loader:
        if n_batches >= max_batches:
            break
        batch = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
        terms, mask_logit, code_logit = batch_to_loss(model, batch, config=config, n_objects=n_objects)
        mask_gt = batch["mask_gt"].view_as(mask_logit)
        sums["loss"] += float(terms.total)
        sums["loss_mask"] += float(terms.mask)
        sums["loss_code"] += float(terms.code)
        sums["mask_acc"] += float(((mask_logit > 0).float() == mask_gt).float().mean())
        right = ((code_logit > 0).float() == batch["code_gt"]).float()  # (B, bits, N)
        vis = mask_gt  # (B, 1, N)
        bit_hits += float((right * vis).sum())
        bit_total += float(vis.sum()) * right.shape[1]
        full_hits += float((right.prod(dim=1, keepdim=True) * vis).sum())
        hits = (right * vis).sum(dim=(0, 2)).cpu()
        per_bit_hits = hits if per_bit_hits is None else per_bit_hits + hits
        n_vis += float(vis.sum())
        n_batches += 1
    if was_training:
        model.train()
    out = {k: v / max(n_batches, 1) for k, v in sums.items()}
    n_bits = float(batch["code_gt"].shape[1]) if n_batches else 1.0
    out["bit_acc"] = bit_hits / bit_total if bit_total else math.nan
    out["code_acc"] = full_hits * n_bits / bit_total if bit_total else math.nan
    # The coarse bits matter most for the hierarchical solver: report bit 0 and bits 0-3 alone.
    out["bit0_acc"] = float(per_bit_hits[0]) / n_vis if n_vis and per_bit_hits is not None else math.nan
    out["bits0_3_acc"] = float(per_bit_hits[:4].mean()) / n_vis if n_vis and per_bit_hits is not None else math.nan
    for key, bits in BIT_GROUPS.items():
        group = per_bit_hits[bits] if per_bit_hits is not None else None
        out[key] = float(group.mean()) / n_vis if n_vis and group is not None and len(group) else math.nan
    return out


class _CsvLog:
    """Append-only CSV with a header; on resume, rows after the resumed step are dropped."""

    def __init__(self, path: Path, fields: Sequence[str], resume_step: int | None) -> None:
        self.path, self.fields = path, list(fields)
        rows: list[dict[str, str]] = []
        if resume_step is not None and path.is_file():
            with path.open(newline="") as handle:
                rows = [r for r in csv.DictReader(handle) if int(float(r["step"])) <= resume_step]
        with atomic_write(path, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=self.fields)
            writer.writeheader()
            writer.writerows(rows)

    def write(self, row: dict[str, float | int]) -> None:
        # One appended row per call: a killed run loses at most the row being written, and a
        # resumed run drops the rows after its checkpoint anyway.
        with self.path.open("a", newline="") as handle:
            csv.DictWriter(handle, fieldnames=self.fields).writerow({k: row.get(k, "") for k in self.fields})


class _Throughput:
    """Samples per second since the previous :meth:`rate` call."""

    def __init__(self) -> None:
        self.t_last_s, self.n_samples = time.perf_counter(), 0

    def add(self, n_samples: int) -> None:
        self.n_samples += n_samples

    def rate(self) -> float:
        now_s = time.perf_counter()
        speed = self.n_samples / max(now_s - self.t_last_s, 1e-9)
        self.t_last_s, self.n_samples = now_s, 0
        return speed


def run_dir_for(config: TrainConfig) -> Path:
    """``<logging.out_dir>/<logging.run_name or name>``."""
    return Path(config.logging.out_dir) / (config.logging.run_name or config.name)


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 (third-party code may use the global RNG)
    torch.manual_seed(seed)


def _all_obj_ids(config: TrainConfig) -> list[int]:
    if config.dataset.obj_ids:
        return [int(o) for o in config.dataset.obj_ids]
    return [int(o) for o in BopDataset(Path(config.dataset.root), config.dataset.name).params.obj_ids]


def _due(step: int, every: int, last: int) -> bool:
    """True at every ``every``-th step and at the last one."""
    return step % every == 0 or step == last


class Trainer:
    """Trains one network on ``obj_ids`` into :func:`run_dir_for` (config).

    The constructor does the set-up: process group and device, the seeded model, the training and
    validation data, optimiser and grad scaler. :meth:`run` then :meth:`resume`\\ s (if asked), opens
    the logs, loops over :meth:`step`, :meth:`validate` and :meth:`save_checkpoint`, and ends with
    :meth:`save_final`. The order of the set-up is the order of the random draws, so keep it.
    ``model_factory(config, n_objects) -> (model, net_config)`` and ``source`` replace HiPoseNet
    and the BOP reader (tests, custom data).
    """

    def __init__(
        self,
        config: TrainConfig,
        obj_ids: Sequence[int],
        *,
        model_factory: ModelFactory | None = None,
        source: FrameSource | None = None,
    ) -> None:
        self.config, self.sched = config, config.schedule
        self.obj_ids, self.n_objects = list(obj_ids), len(obj_ids)
        self.dist = distributed_from_env()
        self.device = training_device(config.device, self.dist)
        self._start_processes()
        if self.sched.batch_size % self.dist.world_size:
            raise ValueError(
                f"schedule.batch_size {self.sched.batch_size} must be divisible by WORLD_SIZE {self.dist.world_size}"
            )
        self.local_batch = self.sched.batch_size // self.dist.world_size
        self.run_dir = run_dir_for(config)
        self.ckpt_dir = self.run_dir / "checkpoints"

        _seed_everything(self.sched.seed)
        self.model, self.net_config = (model_factory or build_model)(config, self.n_objects)
        self.model.to(self.device)
        self.train_model: nn.Module = self.model  # the DDP wrapper once :meth:`run` has resumed
        self._build_data(source if source is not None else BopFrameSource(config.dataset, self.obj_ids))

        opt_cls = torch.optim.AdamW if config.optim.name == "adamw" else torch.optim.Adam
        self.optimizer = opt_cls(self.model.parameters(), lr=config.optim.lr, weight_decay=config.optim.weight_decay)
        amp_dtype = _amp_dtype(self.device, config.optim.amp)
        self.scaler = torch.amp.GradScaler(self.device.type, enabled=amp_dtype == torch.float16)
        self.meta = self._meta()
        self.train_log: _CsvLog | None = None
        self.val_log: _CsvLog | None = None
        self.writer: Any = None  # TensorBoard SummaryWriter

    # --- set-up ---------------------------------------------------------------------------------

    def _start_processes(self) -> None:
        """Torch threads, the DDP process group (NCCL on GPU, gloo on CPU), the current CUDA device."""
        if self.config.torch_threads is not None:
            torch.set_num_threads(self.config.torch_threads)
        if self.dist.enabled and not torch.distributed.is_initialized():
            torch.distributed.init_process_group(backend="nccl" if self.device.type == "cuda" else "gloo")
        if self.device.type == "cuda":
            torch.cuda.set_device(self.device)

    def _build_data(self, source: FrameSource) -> None:
        """Seeded train/validation split of the instances, the training crops and what validates."""
        config, seed = self.config, self.sched.seed
        self.source = source
        self.train_records, self.val_records = split_train_val(source.instances(), config.dataset.val_fraction, seed)
        net_config = self.net_config
        self.point_index_builder = make_point_index_builder(net_config) if net_config is not None else None
        self.n_bits = int(getattr(net_config, "n_code_bits", 16)) if net_config is not None else 16
        self.train_set = CropDataset(
            source, self.train_records, config.dataset, self.obj_ids,
            train=True, seed=seed, point_index_builder=self.point_index_builder, n_bits=self.n_bits,
        )
        self.val_source: FrameSource = source
        if self.sched.select == "best_on_test_original":
            # The original rule (hipose/train.py): scores on the *test* split pick the weights. Optimistic.
            if not isinstance(source, BopFrameSource):
                raise ValueError(
                    "schedule.select=best_on_test_original needs a BOP dataset (validates on its test split)"
                )
            test_config = dataclasses.replace(config.dataset, split=source.ds.params.test_split)
            self.val_source = BopFrameSource(test_config, self.obj_ids)
            self.val_records = self.val_source.instances()

    def _meta(self) -> dict[str, Any]:
        """What every saved network carries: configs, objects, backbone weights, selection rule."""
        net_config, weights_info = self.net_config, getattr(self.model, "backbone_weights_info", None)
        return {
            "config": self.config.to_dict(),
            "net_config": net_config.to_dict() if hasattr(net_config, "to_dict") else None,
            "obj_ids": [int(o) for o in self.obj_ids],
            "n_objects": self.n_objects,
            # What the numbers of this network depend on (run metadata and table cells repeat them).
            "backbone_weights": (weights_info.to_dict()
                                 if weights_info is not None and hasattr(weights_info, "to_dict") else None),
            "selection": self.sched.select,
            "head": self.config.model.head,
        }

    def _loader(self, dataset: CropDataset, sampler: Any, batch_size: int) -> DataLoader:
        workers = self.config.dataset.num_workers
        # A private generator keeps the DataLoader from drawing on torch's global RNG (dropout),
        # which would make a resumed run differ from an uninterrupted one.
        return DataLoader(
            dataset,
            batch_size=batch_size,
            sampler=sampler,
            num_workers=workers,
            collate_fn=collate_samples,
            drop_last=True,
            pin_memory=self.device.type == "cuda",
            persistent_workers=False,
            generator=torch.Generator().manual_seed(self.sched.seed),
            prefetch_factor=2 if workers else None,
        )

    # --- resume -----------------------------------------------------------------------------------

    def resume(self) -> int:
        """Restore model, optimiser, grad scaler and RNG states from the newest checkpoint of the
        run; returns its step (0 when there is none)."""
        latest = latest_checkpoint(self.ckpt_dir)
        if latest is None:
            return 0
        state = load_checkpoint(latest, map_location="cpu")
        self.model.load_state_dict(state["model_state_dict"])
        self.optimizer.load_state_dict(state["optimizer_state_dict"])
        if "scaler_state_dict" in state and state["scaler_state_dict"]:
            self.scaler.load_state_dict(state["scaler_state_dict"])
        dict_to_rng_state(state["rng"])
        self._restore_best_score()
        return int(state["step"])

    def _restore_best_score(self) -> None:
        """The best validation score of the resumed run: ``model_best.pt``'s (its header only, memory
        mapped), read once here. The file may be from a validation after the checkpoint; the resumed
        run repeats those validations with the same scores, so it keeps the same file as an
        uninterrupted run (">=": a later equal score wins)."""
        best_path = self.run_dir / "model_best.pt"
        self.best_score = float(load_torch_file(best_path, mmap=True)["score"]) if best_path.is_file() else -math.inf

    def _wrap_ddp(self) -> None:
        """DistributedDataParallel around the (resumed) model; it broadcasts rank 0's weights."""
        if self.dist.enabled:
            self.train_model = nn.parallel.DistributedDataParallel(
                self.model, device_ids=[self.device.index] if self.device.type == "cuda" else None
            )

    def _open_logs(self, resume_step: int | None) -> None:
        """config.yaml, train.csv / val.csv (rows after ``resume_step`` dropped), TensorBoard (rank 0)."""
        if not self.dist.is_main:
            return
        self.run_dir.mkdir(parents=True, exist_ok=True)
        save_config(self.config, self.run_dir / "config.yaml")
        if self.config.logging.csv:
            self.train_log = _CsvLog(self.run_dir / "train.csv", TRAIN_LOG_FIELDS, resume_step)
            self.val_log = _CsvLog(self.run_dir / "val.csv", VAL_LOG_FIELDS, resume_step)
        if self.config.logging.tensorboard:
            # Lazy: tensorboard is heavy and needed only when this log is asked for.
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(self.run_dir / "tensorboard"), purge_step=resume_step)

    # --- step ---------------------------------------------------------------------------------------

    def step(self, batch: dict[str, torch.Tensor], steps_done: int = 0) -> LossTerms:
        """One optimisation step on a collated batch (moved to the device here); ``steps_done``
        (steps already taken) sets the recipe's learning rate and bit weights of this step."""
        batch = {k: v.to(self.device, non_blocking=True) for k, v in batch.items()}
        return train_step(
            self.train_model, batch, optimizer=self.optimizer, scaler=self.scaler, config=self.config,
            n_objects=self.n_objects, device=self.device, bit_weights=self._apply_recipe(steps_done),
        )

    def _apply_recipe(self, steps_done: int) -> torch.Tensor | None:
        """Set this step's learning rate (a scheduled one only: the constant lr is left untouched, so
        the shipped recipe runs exactly as before) and return its per-bit weights (None = fixed)."""
        optim, iterations = self.config.optim, self.sched.iterations
        if optim.lr_schedule != "constant":
            lr = recipe.lr_at(steps_done, iterations, optim)
            for group in self.optimizer.param_groups:
                group["lr"] = lr
        weights = recipe.bit_weights_at(steps_done, iterations, self.n_bits, self.config.loss)
        return None if weights is None else torch.from_numpy(weights).to(self.device)

    def _log_train(self, step: int, terms: LossTerms, samples_per_s: float) -> None:
        row = {
            "step": step,
            "loss": float(terms.total),
            "loss_mask": float(terms.mask),
            "loss_code": float(terms.code),
            "lr": self.optimizer.param_groups[0]["lr"],
            "samples_per_s": samples_per_s,
        }
        if self.train_log is not None:
            self.train_log.write(row)
        if self.writer is not None:
            for key in ("loss", "loss_mask", "loss_code", "samples_per_s"):
                self.writer.add_scalar(f"train/{key}", row[key], step)

    # --- validate -------------------------------------------------------------------------------

    def validate(self, step: int) -> dict[str, float] | None:
        """Rank 0: :func:`evaluate` on the validation instances, logged; with a ``best_*`` selection
        the weights go to ``model_best.pt`` when ``code_acc`` is at least the best so far. Returns
        the metrics (None on other ranks or without validation instances)."""
        if not self.val_records or not self.dist.is_main:
            return None
        n_val = min(len(self.val_records), self.config.dataset.val_max_samples)
        val_set = CropDataset(
            self.val_source, self.val_records, self.config.dataset, self.obj_ids,
            train=False, seed=self.sched.seed, point_index_builder=self.point_index_builder, n_bits=self.n_bits,
            length=n_val,
        )
        metrics = evaluate(
            self.model, self._loader(val_set, range(n_val), min(self.local_batch, n_val)),
            config=self.config, n_objects=self.n_objects, device=self.device, max_batches=self.sched.val_batches,
        )
        if self.sched.select != "last":
            self._keep_if_best(step, metrics["code_acc"])
        if self.val_log is not None:
            self.val_log.write({"step": step, **metrics})
        if self.writer is not None:
            for key, value in metrics.items():
                self.writer.add_scalar(f"val/{key}", value, step)
        return metrics

    # The score of ``model_best.pt`` so far (-inf: none yet), kept here so that a validation does not
    # reload the whole file to read one number; :meth:`resume` restores it.
    best_score: float = -math.inf

    def _keep_if_best(self, step: int, score: float) -> None:
        if score >= self.best_score:  # ">=" as the original: a later equal score wins
            save_torch_atomic(self.run_dir / "model_best.pt",
                              {"model_state_dict": self.model.state_dict(), "step": int(step), "score": score,
                               "meta": {**self.meta, "selected_step": int(step)}})
            self.best_score = score

    # --- save -------------------------------------------------------------------------------------

    def save_checkpoint(self, step: int) -> Path:
        """``checkpoints/step_XXXXXXXX.pt`` (everything :meth:`resume` needs); the newest
        ``schedule.keep_last`` are kept."""
        payload = {
            "model_state_dict": self.model.state_dict(),
            "optimizer_state_dict": self.optimizer.state_dict(),
            "scaler_state_dict": self.scaler.state_dict(),
            "step": int(step),
            "rng": rng_state_to_dict(),
            "meta": self.meta,
        }
        path = save_checkpoint(self.ckpt_dir / f"step_{step:08d}.pt", payload)
        prune_checkpoints(self.ckpt_dir, self.sched.keep_last)
        return path

    def save_final(self, step: int) -> Path:
        """``model_final.pt``: the last weights, or ``model_best.pt``'s under a ``best_*`` selection
        (when this run, or the run it resumed, kept one: a stale file of an earlier run is ignored)."""
        final = {"model_state_dict": self.model.state_dict(), "step": step, "meta": self.meta}
        best_path = self.run_dir / "model_best.pt"
        if self.sched.select != "last" and self.best_score > -math.inf and best_path.is_file():
            best = load_torch_file(best_path)
            final = {"model_state_dict": best["model_state_dict"], "step": int(best["step"]), "meta": best["meta"]}
        return save_torch_atomic(self.run_dir / "model_final.pt", final)

    # --- the loop ---------------------------------------------------------------------------------

    def run(self, *, resume: bool = False) -> Path:
        """Train to ``schedule.iterations`` (from the newest checkpoint when ``resume``); returns the run folder."""
        sched, dist = self.sched, self.dist
        start_step = self.resume() if resume else 0
        self._wrap_ddp()
        self._open_logs(start_step if resume else None)
        sampler = StepSampler(start_step, sched.iterations, self.local_batch, dist.rank, dist.world_size)
        bar = tqdm(
            total=sched.iterations,
            initial=start_step,
            disable=not (dist.is_main and self.config.logging.progress),
            desc=self.run_dir.name,
            dynamic_ncols=True,
        )
        self.model.train()
        step = start_step
        throughput = _Throughput()
        if step < sched.iterations:
            for batch in self._loader(self.train_set, sampler, self.local_batch):
                terms = self.step(batch, step)
                step += 1
                throughput.add(self.local_batch * dist.world_size)
                if dist.is_main and _due(step, sched.log_every, sched.iterations):
                    speed = throughput.rate()
                    self._log_train(step, terms, speed)
                    bar.set_postfix(loss=f"{float(terms.total):.4f}", sps=f"{speed:.1f}")
                bar.update(1)
                if _due(step, sched.val_every, sched.iterations):
                    self.validate(step)
                if _due(step, sched.checkpoint_every, sched.iterations):
                    if dist.is_main:
                        self.save_checkpoint(step)
                    if dist.enabled:
                        torch.distributed.barrier()
                if step >= sched.iterations:
                    break
        bar.close()
        if self.writer is not None:
            self.writer.close()
        if dist.is_main:
            self.save_final(step)
        return self.run_dir


def train(
    config: TrainConfig,
    *,
    resume: bool = False,
    model_factory: ModelFactory | None = None,
    source: FrameSource | None = None,
) -> Path:
    """Train as configured; returns the run directory (per-object runs: the parent of the
    ``obj_XXXXXX`` folders). ``model_factory(config, n_objects) -> (model, net_config)`` and
    ``source`` replace HiPoseNet and the BOP reader (tests, custom data)."""
    obj_ids = _all_obj_ids(config)
    run_dir = run_dir_for(config)
    if config.dataset.per_object and len(obj_ids) > 1:
        for obj_id in obj_ids:
            sub = dataclasses.replace(
                config,
                dataset=dataclasses.replace(config.dataset, obj_ids=[obj_id]),
                logging=dataclasses.replace(config.logging, out_dir=str(run_dir), run_name=f"obj_{obj_id:06d}"),
            )
            train_objects(sub, [obj_id], resume=resume, model_factory=model_factory, source=source)
        return run_dir
    return train_objects(config, obj_ids, resume=resume, model_factory=model_factory, source=source)


def train_objects(
    config: TrainConfig,
    obj_ids: Sequence[int],
    *,
    resume: bool = False,
    model_factory: ModelFactory | None = None,
    source: FrameSource | None = None,
) -> Path:
    """Train one network on ``obj_ids`` into :func:`run_dir_for` (config); returns that folder."""
    return Trainer(config, obj_ids, model_factory=model_factory, source=source).run(resume=resume)
