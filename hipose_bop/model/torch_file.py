"""The one reader of torch files (checkpoints, weights): untrusted input, ``weights_only=True`` always.

Every ``.pt`` / ``.pth`` the package opens goes through :func:`load_torch_file`: training checkpoints
(``train.checkpoint``, the best-weights file of the loop), trained and shipped networks
(``model.loading``, ``model.shipped``), original HiPose checkpoints (``model.convert``), backbone
weights (``model.backbone_weights``) and the checkpoint headers of ``reproduce --check-real`` (memory
mapped). Every failure becomes one line naming the file: :class:`CheckpointError` (a ValueError) or
FileNotFoundError. This module imports nothing of the package, so any module of ``model/`` and above
can use it without an import circle.
"""

from __future__ import annotations

import os
import pickle
import warnings
from pathlib import Path
from typing import Any

import torch

__all__ = [
    "CheckpointError",
    "CHECKPOINT_FORM",
    "describe_load_failure",
    "load_torch_file",
    "torch_load_untrusted",
]

# What a caller expects by default, for the message of a refused file.
CHECKPOINT_FORM = ("a torch checkpoint (.pt / .pth: a state dict or {'model_state_dict': ...}, "
                   "as `hipose-bop train` writes)")


class CheckpointError(ValueError):
    """A checkpoint is unreadable or does not match the network; the message names file and keys."""


def torch_load_untrusted(path: str | os.PathLike[str], map_location: str | torch.device = "cpu", *,
                         mmap: bool = False) -> Any:
    """``torch.load(weights_only=True)``, torch's warnings about odd pickle protocols silenced.
    Raises what torch raises; :func:`load_torch_file` turns that into one line."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return torch.load(path, map_location=map_location, weights_only=True, mmap=mmap)


def describe_load_failure(error: BaseException) -> str:
    """Short reason of a ``torch.load`` failure (torch's own messages are long, may be empty, and
    suggest ``weights_only=False``, which must never be done with untrusted files)."""
    text = str(error).strip()
    if isinstance(error, EOFError) or (isinstance(error, IndexError) and not text):
        return "empty or truncated file"
    if isinstance(error, pickle.UnpicklingError):
        return "foreign or unsafe pickle content, refused"
    if isinstance(error, RuntimeError) and "zip archive" in text:
        return "truncated or corrupt zip archive"
    first = text.splitlines()[0] if text else ""
    return f"{type(error).__name__}: {first[:160]}" if first else type(error).__name__


def load_torch_file(
    path: str | os.PathLike[str],
    *,
    map_location: str | torch.device = "cpu",
    mmap: bool = False,
    expected: str = CHECKPOINT_FORM,
) -> Any:
    """``torch.load(weights_only=True)`` of an untrusted file.

    ``mmap``: map the file instead of reading it (tensors are paged in when touched: reading a large
    checkpoint's ``meta`` costs no memory). ``expected`` says what the caller wanted, for the message.
    A missing file raises FileNotFoundError; a folder or any parser failure (empty, truncated, a foreign
    or malicious pickle: UnpicklingError, EOFError, RuntimeError, IndexError, ...) one
    :class:`CheckpointError` naming the file."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"{path}: is a folder; expected {expected}")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file (checkpoint not found)")
    try:
        return torch_load_untrusted(path, map_location, mmap=mmap)
    except Exception as error:  # untrusted bytes: any parser failure
        raise CheckpointError(f"{path}: not a readable checkpoint, cannot be read as a weights-only torch file "
                              f"({describe_load_failure(error)}); expected {expected}") from None
