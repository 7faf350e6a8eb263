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
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader
from tqdm import tqdm

from hipose_bop.model.loss import LossTerms, hipose_loss, select_object_outputs, split_head_output
from hipose_bop.train.checkpoint import (
    dict_to_rng_state,
    latest_checkpoint,
    load_checkpoint,
    prune_checkpoints,
    rng_state_to_dict,
    save_checkpoint,
)
from hipose_bop.train.config import TrainConfig, config_to_dict, save_config
from hipose_bop.train.dataset import (
    BopFrameSource,
    CropDataset,
    FrameSource,
    StepSampler,
    collate_samples,
    make_point_index_builder,
    split_train_val,
)

__all__ = [
    "DistInfo",
    "distributed_from_env",
    "resolve_device",
    "build_model",
    "batch_to_loss",
    "train_step",
    "evaluate",
    "run_dir_for",
    "train",
    "train_objects",
]

TARGET_KEYS = ("mask_gt", "code_gt", "obj_index")
ModelFactory = Callable[[TrainConfig, int], tuple[nn.Module, Any]]


@dataclass(frozen=True)
class DistInfo:
    """Process placement from torchrun's env vars (defaults: one process)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def distributed_from_env(env: dict[str, str] | None = None) -> DistInfo:
    """Read RANK / WORLD_SIZE / LOCAL_RANK (unset -> single process); ValueError on bad values."""
    env = dict(os.environ) if env is None else env
    try:
        world = int(env.get("WORLD_SIZE", "1"))
        rank = int(env.get("RANK", "0"))
        local = int(env.get("LOCAL_RANK", str(rank)))
    except ValueError:
        raise ValueError("RANK, WORLD_SIZE and LOCAL_RANK must be integers (as torchrun sets them)") from None
    if world < 1 or not 0 <= rank < world:
        raise ValueError(f"bad torchrun placement: RANK={rank}, WORLD_SIZE={world}")
    return DistInfo(rank, world, local)


def resolve_device(name: str, dist: DistInfo) -> torch.device:
    """ "auto" -> cuda:<local_rank> if CUDA is present else cpu; otherwise ``torch.device(name)``."""
    if name == "auto":
        return torch.device(f"cuda:{dist.local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    device = torch.device(name)
    if device.type == "cuda" and device.index is None:
        device = torch.device(f"cuda:{dist.local_rank}")
    return device


def build_model(config: TrainConfig, n_objects: int) -> tuple[nn.Module, Any]:
    """HiPoseNet from ``config.model`` (preset + overrides); for one network over K > 1 objects
    the head is widened to 17*K channels (``n_code_bits = 17*K - 1``), read per object by
    :func:`select_object_outputs`. Returns (model, NetworkConfig of the input pipeline)."""
    from hipose_bop.model.network import HiPoseNet
    from hipose_bop.model.presets import get_preset

    overrides = dict(config.model.overrides)
    if config.model.backbone_weights:
        overrides["backbone_weights"] = config.model.backbone_weights  # "timm", "none" or a file path
    overrides.setdefault("crop_size", config.dataset.crop_size)
    overrides.setdefault("n_points", config.dataset.n_points)
    net_config = get_preset(config.model.preset, **overrides)
    head_config = net_config.replace(n_code_bits=17 * n_objects - 1) if n_objects > 1 else net_config
    return HiPoseNet(head_config, allow_download=config.model.allow_download), net_config


def _network_inputs(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v for k, v in batch.items() if k not in TARGET_KEYS}


def batch_to_loss(
    model: nn.Module, batch: dict[str, torch.Tensor], config: TrainConfig, n_objects: int
) -> tuple[LossTerms, torch.Tensor, torch.Tensor]:
    """Forward + loss. Returns (terms, mask_logit (B, 1, N), code_logit (B, 16, N))."""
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
        kind=config.loss.kind,
        alpha=config.loss.alpha,
        code_mask=config.loss.code_mask,  # type: ignore[arg-type]
        bit_weight_decay=float(config.loss.bit_weight_decay),
        mask_kind=config.loss.mask_kind,
    )
    return terms, mask_logit, code_logit


def _amp_dtype(device: torch.device, enabled: bool) -> torch.dtype | None:
    if not enabled or device.type != "cuda":
        return None
    return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16


def train_step(
    model: nn.Module,
    batch: dict[str, torch.Tensor],
    optimizer: torch.optim.Optimizer,
    scaler: torch.amp.GradScaler,
    config: TrainConfig,
    n_objects: int,
    device: torch.device,
) -> LossTerms:
    """One optimisation step on a batch already on ``device``; returns the detached loss terms."""
    amp_dtype = _amp_dtype(device, config.optim.amp)
    optimizer.zero_grad(set_to_none=True)
    with torch.autocast(device_type=device.type, dtype=amp_dtype or torch.float32, enabled=amp_dtype is not None):
        terms, _, _ = batch_to_loss(model, batch, config, n_objects)
    scaler.scale(terms.total).backward()
    if config.optim.grad_clip_norm:
        scaler.unscale_(optimizer)
        nn.utils.clip_grad_norm_(model.parameters(), config.optim.grad_clip_norm)
    scaler.step(optimizer)
    scaler.update()
    return LossTerms(terms.total.detach(), terms.mask.detach(), terms.code.detach())


@torch.no_grad()
def evaluate(
    model: nn.Module, loader: DataLoader, config: TrainConfig, n_objects: int, device: torch.device, max_batches: int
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
        terms, mask_logit, code_logit = batch_to_loss(model, batch, config, n_objects)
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
    return out


class _CsvLog:
    """Append-only CSV with a header; on resume, rows after the resumed step are dropped."""

    def __init__(self, path: Path, fields: Sequence[str], resume_step: int | None) -> None:
        self.path, self.fields = path, list(fields)
        rows: list[dict[str, str]] = []
        if resume_step is not None and path.is_file():
            with path.open(newline="") as handle:
                rows = [r for r in csv.DictReader(handle) if int(float(r["step"])) <= resume_step]
        with path.open("w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=self.fields)
            writer.writeheader()
            writer.writerows(rows)

    def write(self, row: dict[str, float | int]) -> None:
        with self.path.open("a", newline="") as handle:
            csv.DictWriter(handle, fieldnames=self.fields).writerow({k: row.get(k, "") for k in self.fields})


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
    from hipose_bop.data import BopDataset

    return [int(o) for o in BopDataset(Path(config.dataset.root), config.dataset.name).params.obj_ids]


def train(
    config: TrainConfig,
    resume: bool = False,
    *,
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
            train_objects(sub, [obj_id], resume, model_factory=model_factory, source=source)
        return run_dir
    return train_objects(config, obj_ids, resume, model_factory=model_factory, source=source)


def train_objects(
    config: TrainConfig,
    obj_ids: Sequence[int],
    resume: bool = False,
    *,
    model_factory: ModelFactory | None = None,
    source: FrameSource | None = None,
) -> Path:
    """Train one network on ``obj_ids`` into :func:`run_dir_for` (config); returns that folder."""
    dist = distributed_from_env()
    device = resolve_device(config.device, dist)
    if config.torch_threads is not None:
        torch.set_num_threads(config.torch_threads)
    if dist.enabled and not torch.distributed.is_initialized():
        backend = "nccl" if device.type == "cuda" else "gloo"
        torch.distributed.init_process_group(backend=backend)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    sched = config.schedule
    if sched.batch_size % dist.world_size:
        raise ValueError(f"schedule.batch_size {sched.batch_size} must be divisible by WORLD_SIZE {dist.world_size}")
    local_batch = sched.batch_size // dist.world_size
    run_dir = run_dir_for(config)
    ckpt_dir = run_dir / "checkpoints"
    n_objects = len(obj_ids)

    _seed_everything(sched.seed)
    model, net_config = (model_factory or build_model)(config, n_objects)
    model.to(device)
    source = source if source is not None else BopFrameSource(config.dataset, obj_ids)
    train_records, val_records = split_train_val(source.instances(), config.dataset.val_fraction, sched.seed)
    builder = make_point_index_builder(net_config) if net_config is not None else None
    n_bits = int(getattr(net_config, "n_code_bits", 16)) if net_config is not None else 16
    train_set = CropDataset(source, train_records, config.dataset, obj_ids, True, sched.seed, builder, n_bits)
    val_source = source
    if sched.select == "best_on_test_original":
        # The original rule (hipose/train.py): scores on the *test* split pick the weights. Optimistic.
        if not isinstance(source, BopFrameSource):
            raise ValueError("schedule.select=best_on_test_original needs a BOP dataset (validates on its test split)")
        val_source = BopFrameSource(dataclasses.replace(config.dataset, split=source.ds.params.test_split), obj_ids)
        val_records = val_source.instances()

    opt_cls = torch.optim.AdamW if config.optim.name == "adamw" else torch.optim.Adam
    optimizer = opt_cls(model.parameters(), lr=config.optim.lr, weight_decay=config.optim.weight_decay)
    amp_dtype = _amp_dtype(device, config.optim.amp)
    scaler = torch.amp.GradScaler(device.type, enabled=amp_dtype == torch.float16)

    start_step = 0
    latest = latest_checkpoint(ckpt_dir) if resume else None
    if latest is not None:
        state = load_checkpoint(latest, map_location="cpu")
        model.load_state_dict(state["model_state_dict"])
        optimizer.load_state_dict(state["optimizer_state_dict"])
        if "scaler_state_dict" in state and state["scaler_state_dict"]:
            scaler.load_state_dict(state["scaler_state_dict"])
        dict_to_rng_state(state["rng"])
        start_step = int(state["step"])
    train_model: nn.Module = model
    if dist.enabled:
        train_model = nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None
        )

    weights_info = getattr(model, "backbone_weights_info", None)
    meta = {
        "config": config_to_dict(config),
        "net_config": net_config.to_dict() if hasattr(net_config, "to_dict") else None,
        "obj_ids": [int(o) for o in obj_ids],
        "n_objects": n_objects,
        # What the numbers of this network depend on (run metadata and table cells repeat them).
        "backbone_weights": weights_info.to_dict() if hasattr(weights_info, "to_dict") else None,
        "selection": sched.select,
    }
    writer = None
    train_log = val_log = None
    if dist.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
        save_config(config, run_dir / "config.yaml")
        resume_step = start_step if resume else None
        train_log = (
            _CsvLog(
                run_dir / "train.csv", ["step", "loss", "loss_mask", "loss_code", "lr", "samples_per_s"], resume_step
            )
            if config.logging.csv
            else None
        )
        val_log = (
            _CsvLog(
                run_dir / "val.csv",
                [
                    "step",
                    "loss",
                    "loss_mask",
                    "loss_code",
                    "mask_acc",
                    "bit_acc",
                    "bit0_acc",
                    "bits0_3_acc",
                    "code_acc",
                ],
                resume_step,
            )
            if config.logging.csv
            else None
        )
        if config.logging.tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(str(run_dir / "tensorboard"), purge_step=start_step if resume else None)

    def loader_for(dataset: CropDataset, sampler: Any, batch_size: int) -> DataLoader:
        workers = config.dataset.num_workers
        # A private generator keeps the DataLoader from drawing on torch's global RNG (dropout),
        # which would make a resumed run differ from an uninterrupted one.
        return DataLoader(
            dataset,
            batch_size=batch_size,
            sampler=sampler,
            num_workers=workers,
            collate_fn=collate_samples,
            drop_last=True,
            pin_memory=device.type == "cuda",
            persistent_workers=False,
            generator=torch.Generator().manual_seed(sched.seed),
            prefetch_factor=2 if workers else None,
        )

    def save(step: int) -> None:
        payload = {
            "model_state_dict": model.state_dict(),
            "optimizer_state_dict": optimizer.state_dict(),
            "scaler_state_dict": scaler.state_dict(),
            "step": int(step),
            "rng": rng_state_to_dict(),
            "meta": meta,
        }
        save_checkpoint(ckpt_dir / f"step_{step:08d}.pt", payload)
        prune_checkpoints(ckpt_dir, sched.keep_last)

    def validate(step: int) -> None:
        if not val_records or not dist.is_main:
            return
        n_val = min(len(val_records), config.dataset.val_max_samples)
        val_set = CropDataset(
            val_source, val_records, config.dataset, obj_ids, False, sched.seed, builder, n_bits, length=n_val
        )
        val_batch = min(local_batch, n_val)
        metrics = evaluate(
            model, loader_for(val_set, range(n_val), val_batch), config, n_objects, device, sched.val_batches
        )
        if sched.select != "last":
            best_path = run_dir / "model_best.pt"
            previous = torch.load(best_path, map_location="cpu", weights_only=True)["score"] if best_path.is_file() \
                else -math.inf
            if metrics["code_acc"] >= previous:  # ">=" as the original: a later equal score wins
                payload = {"model_state_dict": model.state_dict(), "step": int(step), "score": metrics["code_acc"],
                           "meta": {**meta, "selected_step": int(step)}}
                from hipose_bop.data.io import atomic_write

                with atomic_write(best_path, "wb") as handle:
                    torch.save(payload, handle)
        if val_log is not None:
            val_log.write({"step": step, **metrics})
        if writer is not None:
            for key, value in metrics.items():
                writer.add_scalar(f"val/{key}", value, step)

    sampler = StepSampler(start_step, sched.iterations, local_batch, dist.rank, dist.world_size)
    bar = tqdm(
        total=sched.iterations,
        initial=start_step,
        disable=not (dist.is_main and config.logging.progress),
        desc=run_dir.name,
        dynamic_ncols=True,
    )
    model.train()
    step = start_step
    t_last, n_last = time.perf_counter(), 0
    if step < sched.iterations:
        for batch in loader_for(train_set, sampler, local_batch):
            batch = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
            terms = train_step(train_model, batch, optimizer, scaler, config, n_objects, device)
            step += 1
            n_last += local_batch * dist.world_size
            if dist.is_main and (step % sched.log_every == 0 or step == sched.iterations):
                now = time.perf_counter()
                speed = n_last / max(now - t_last, 1e-9)
                t_last, n_last = now, 0
                row = {
                    "step": step,
                    "loss": float(terms.total),
                    "loss_mask": float(terms.mask),
                    "loss_code": float(terms.code),
                    "lr": optimizer.param_groups[0]["lr"],
                    "samples_per_s": speed,
                }
                if train_log is not None:
                    train_log.write(row)
                if writer is not None:
                    for key in ("loss", "loss_mask", "loss_code", "samples_per_s"):
                        writer.add_scalar(f"train/{key}", row[key], step)
                bar.set_postfix(loss=f"{row['loss']:.4f}", sps=f"{speed:.1f}")
            bar.update(1)
            if step % sched.val_every == 0 or step == sched.iterations:
                validate(step)
            if step % sched.checkpoint_every == 0 or step == sched.iterations:
                if dist.is_main:
                    save(step)
                if dist.enabled:
                    torch.distributed.barrier()
            if step >= sched.iterations:
                break
    bar.close()
    if writer is not None:
        writer.close()
    if dist.is_main:
        final = {"model_state_dict": model.state_dict(), "step": step, "meta": meta}
        if sched.select != "last" and (run_dir / "model_best.pt").is_file():
            best = torch.load(run_dir / "model_best.pt", map_location="cpu", weights_only=True)
            final = {"model_state_dict": best["model_state_dict"], "step": int(best["step"]), "meta": best["meta"]}
        tmp = run_dir / ".model_final.pt.tmp"
        torch.save(final, tmp)
        os.replace(tmp, run_dir / "model_final.pt")
    return run_dir
