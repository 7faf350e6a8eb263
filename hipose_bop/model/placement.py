"""Process placement under ``torchrun``: which rank this process is, of how many.

Training (DistributedDataParallel) and sharded inference (``hipose_bop.pipeline.shard``) read the
same RANK / WORLD_SIZE / LOCAL_RANK environment variables through :func:`distributed_from_env`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

__all__ = ["DistInfo", "distributed_from_env"]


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
