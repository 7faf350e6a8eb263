"""Sharding the images of a split across ``torchrun`` ranks (one machine or ``--nnodes`` machines).

Rank r of W predicts the images ``sorted(keys)[r::W]`` (round robin: neighbouring images, which
cost about the same, go to different ranks) and writes their per-image prediction files into the
shared ``<out>/predictions`` folder; after a barrier, rank 0 reads every image's files back and
alone solves, writes the CSVs and evaluates. Predictions are seeded per image, so the files, and
hence the CSV, do not depend on W. The process group is a ``gloo`` one used only for barriers
(works on CPU and GPU nodes alike; no tensors are exchanged). See ``docs/multi_gpu.md``.
"""

from __future__ import annotations

import datetime
from collections.abc import Sequence
from typing import TypeVar

import torch.distributed as dist

from hipose_bop.model.placement import DistInfo, distributed_from_env

__all__ = ["DistInfo", "shard_from_env", "shard_keys", "start_group", "barrier", "end_group", "rank_device"]

Key = TypeVar("Key")


def shard_from_env(env: dict[str, str] | None = None) -> DistInfo:
    """Rank placement from torchrun's RANK / WORLD_SIZE / LOCAL_RANK (unset: one process)."""
    return distributed_from_env(env)


def shard_keys(keys: Sequence[Key], rank: int, world_size: int) -> list[Key]:
    """The keys of ``rank``: ``sorted(keys)[rank::world_size]``; the shards of all ranks partition
    the keys, whatever their input order."""
    if world_size < 1 or not 0 <= rank < world_size:
        raise ValueError(f"bad shard: rank {rank} of {world_size}")
    return sorted(keys)[rank::world_size]  # type: ignore[type-var]  # Key is unbounded; image keys sort


def rank_device(device: str, shard: DistInfo) -> str:
    """``cuda`` (no index) -> ``cuda:<LOCAL_RANK>`` under torchrun; anything else unchanged."""
    return f"cuda:{shard.local_rank}" if device == "cuda" and shard.enabled else device


def start_group(shard: DistInfo) -> bool:
    """Join the barrier-only gloo group of a sharded run; True when this call created it."""
    if not shard.enabled:
        return False
    if dist.is_initialized():
        return False
    # A shard may take hours on a slow rank: the barrier waits that long.
    dist.init_process_group("gloo", timeout=datetime.timedelta(hours=24))
    return True


def barrier(shard: DistInfo) -> None:
    """Wait for every rank (no-op for one process)."""
    if shard.enabled:
        dist.barrier()


def end_group(created: bool) -> None:
    """Leave the group created by :func:`start_group`."""
    if created:
        dist.destroy_process_group()
