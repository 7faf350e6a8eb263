"""Session cache of built networks: building ConvNeXt-base/large costs seconds on two cores."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import torch  # noqa: E402

# One intra-op thread: on the shared 2-core machine two OpenMP threads spin-wait on each other and
# make the small test networks 10-40x slower (measured 0.3 s vs 5-14 s per training step).
torch.set_num_threads(1)

# The original network's checkpoint key lists (docs/method.md §6.6) live in tests/fixtures/specs.
SPECS = Path(__file__).resolve().parents[1] / "fixtures" / "specs"


@pytest.fixture(scope="session")
def key_list_path() -> Callable[[str], Path]:
    def path(preset: str) -> Path:
        p = SPECS / f"hipose_checkpoint_keys_{preset}.txt"
        if not p.is_file():
            raise FileNotFoundError(f"spec key list {p} is missing from the repository")
        return p

    return path


@pytest.fixture(scope="session")
def network_cache() -> Callable[[str], object]:
    import torch

    from hipose_bop.model import build_network

    cache: dict[str, object] = {}

    def get(preset: str) -> object:
        if preset not in cache:
            torch.manual_seed(0)
            cache[preset] = build_network(preset).eval()
        return cache[preset]

    return get


@pytest.fixture(scope="session")
def meta_network() -> Callable[[str], object]:
    """Networks built on the meta device: exact structure, no memory or init cost (counts, keys)."""
    import torch

    from hipose_bop.model import build_network

    cache: dict[str, object] = {}

    def get(preset: str) -> object:
        if preset not in cache:
            with torch.device("meta"):
                cache[preset] = build_network(preset)
        return cache[preset]

    return get


@pytest.fixture
def empty_network() -> Callable[[str], object]:
    """A fresh zero-filled network (meta build + to_empty, no init cost): for loading tests."""
    from hipose_bop.model import build_network

    def get(preset: str) -> object:
        with torch.device("meta"):
            net = build_network(preset)
        net = net.to_empty(device="cpu")
        with torch.no_grad():
            for value in net.state_dict().values():
                value.zero_()  # defined contents (uninitialised memory may hold NaNs)
        return net

    return get
