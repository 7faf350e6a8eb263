"""Atomic, resumable training checkpoints.

A checkpoint is one ``torch.save`` file ``step_XXXXXXXX.pt`` (written to a temp file, then renamed,
so a kill never leaves a half-written checkpoint) holding ``model_state_dict`` (the key the
original uses), ``optimizer_state_dict``, ``scaler_state_dict``, ``step`` (= completed iterations),
``rng`` (python, numpy, torch CPU and CUDA generator states, as tensors / plain lists so that
``torch.load(weights_only=True)`` reads them) and ``meta`` (config dict, network config, objects).
Checkpoints are untrusted input: they are read with ``weights_only=True`` and their keys checked.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hipose_bop.atomic import save_torch_atomic
from hipose_bop.model.loading import load_torch_file

__all__ = [
    "CHECKPOINT_KEYS",
    "rng_state_to_dict",
    "dict_to_rng_state",
    "save_checkpoint",
    "load_checkpoint",
    "list_checkpoints",
    "latest_checkpoint",
    "prune_checkpoints",
]

CHECKPOINT_KEYS = ("model_state_dict", "optimizer_state_dict", "step", "rng", "meta")


def rng_state_to_dict() -> dict[str, Any]:
    """Current python / numpy (legacy global) / torch / CUDA RNG states in weights_only-safe form."""
    py = random.getstate()
    np_state = np.random.get_state(legacy=True)  # noqa: NPY002 (the legacy global RNG is what we save)
    assert isinstance(np_state, tuple)  # legacy=True: the (kind, key, pos, has_gauss, cached) tuple
    out: dict[str, Any] = {
        "python": [py[0], list(py[1]), py[2]],
        "numpy": {
            "kind": str(np_state[0]),
            "key": torch.from_numpy(np.asarray(np_state[1], dtype=np.int64)),
            "pos": int(np_state[2]),
            "has_gauss": int(np_state[3]),
            "cached_gaussian": float(np_state[4]),
        },
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        out["cuda"] = torch.cuda.get_rng_state_all()
    return out


def dict_to_rng_state(state: dict[str, Any]) -> None:
    """Restore the RNG states saved by :func:`rng_state_to_dict`."""
    py = state["python"]
    random.setstate((int(py[0]), tuple(int(v) for v in py[1]), py[2]))
    n = state["numpy"]
    np.random.set_state(  # noqa: NPY002 (restores the legacy global RNG)
        (n["kind"], n["key"].numpy().astype(np.uint32), int(n["pos"]), int(n["has_gauss"]), float(n["cached_gaussian"]))
    )
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` atomically (:func:`hipose_bop.atomic.save_torch_atomic`)."""
    missing = [k for k in CHECKPOINT_KEYS if k not in payload]
    if missing:
        raise ValueError(f"checkpoint payload lacks keys {missing}")
    return save_torch_atomic(path, payload)


def load_checkpoint(path: str | Path, *, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a training checkpoint safely (``weights_only=True``) and check its keys."""
    path = Path(path)
    data = load_torch_file(path, map_location=map_location)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: checkpoint must be a dict; got {type(data).__name__}")
    missing = [k for k in CHECKPOINT_KEYS if k not in data]
    if missing:
        raise ValueError(f"{path}: checkpoint lacks keys {missing}; expected {list(CHECKPOINT_KEYS)}")
    if not isinstance(data["step"], int) or data["step"] < 0:
        raise ValueError(f"{path}: 'step' must be a non-negative int; got {data['step']!r}")
    return data


def list_checkpoints(directory: str | Path) -> list[Path]:
    """``step_*.pt`` files of a folder, oldest step first."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    found = []
    for p in directory.glob("step_*.pt"):
        stem = p.stem[len("step_") :]
        if stem.isdigit():
            found.append((int(stem), p))
    return [p for _, p in sorted(found)]


def latest_checkpoint(directory: str | Path) -> Path | None:
    """The newest ``step_*.pt`` of a folder, or None."""
    found = list_checkpoints(directory)
    return found[-1] if found else None


def prune_checkpoints(directory: str | Path, keep_last: int) -> list[Path]:
    """Delete all but the ``keep_last`` newest step checkpoints; returns the deleted paths."""
    found = list_checkpoints(directory)
    doomed = found[: max(len(found) - keep_last, 0)]
    for p in doomed:
        p.unlink(missing_ok=True)
    return doomed
