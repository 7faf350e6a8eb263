"""A shipped (committed) network: an fp16 state dict with a model card that records its SHA-256.

Files: ``<name>.pt`` holds ``{"model_state_dict": fp16 tensors, "meta": {...}, "format": ...}`` — the
layout of a training checkpoint, so ``hipose_bop.model.loading.load_trained_network`` rebuilds it —
and ``<name>.card.json`` the model card: SHA-256 and size of the ``.pt``, the command, config,
commit, steps, wall time and machine of the training run, the learning curve (``<name>.curve.png``,
matplotlib) and held-out metrics. This module reads and verifies them; writing them (export, learning
curve, metrics) is :mod:`hipose_bop.train.export`.

Reading is checked before anything is unpickled: the file's SHA-256 must equal the card's, so a
corrupt or edited file is refused with one line naming it; then the file is read with
``torch.load(weights_only=True)`` (``model.torch_file.load_torch_file``, untrusted input).

A copy without its card is still checked: the cards of the package's own assets (``hipose_bop/assets``)
are always there, so a file named like a shipped one (``demo_network.pt``) is checked against the
package's card of that name (:func:`verify_shipped_checkpoint`), and a file whose ``format`` says it is a
shipped state dict must have the SHA-256 of one of them (:func:`verify_claimed_shipped`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from hipose_bop.data.io import file_sha256
from hipose_bop.model.network import network_from_meta
from hipose_bop.model.torch_file import load_torch_file

__all__ = [
    "SHIPPED_ASSETS",
    "SHIPPED_FORMAT",
    "package_cards",
    "claims_shipped_format",
    "verify_claimed_shipped",
    "ShippedCheckpointError",
    "ShippedCheckpoint",
    "card_path",
    "verify_shipped_checkpoint",
    "load_shipped_checkpoint",
    "build_shipped_network",
]

SHIPPED_FORMAT = "hipose-bop shipped fp16 state dict v1"
SHIPPED_ASSETS = Path(__file__).resolve().parents[1] / "assets"  # the package's own shipped files and cards


class ShippedCheckpointError(ValueError):
    """A shipped checkpoint or its card is missing, corrupt or edited; the message names the file."""


@dataclass(frozen=True)
class ShippedCheckpoint:
    """A verified shipped checkpoint: state_dict (fp32 tensors), meta (net_config, obj_ids, config), card."""

    path: Path
    state_dict: dict[str, torch.Tensor]
    meta: dict[str, Any]
    card: dict[str, Any]


def card_path(path: str | Path) -> Path:
    """``<name>.card.json`` beside ``<name>.pt``."""
    path = Path(path)
    return path.with_name(path.stem + ".card.json")


def _read_card(card_file: Path) -> tuple[dict[str, Any], str]:
    try:
        card = json.loads(card_file.read_text())
        return card, str(card["sha256"]).lower()
    except (OSError, json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError) as error:
        raise ShippedCheckpointError(f"{card_file}: not a model card with a 'sha256' field ({error})") from None


def package_cards() -> dict[str, Path]:
    """{file name of a shipped checkpoint: its model card} of the package's own assets."""
    cards: dict[str, Path] = {}
    for card_file in sorted(SHIPPED_ASSETS.glob("*.card.json")):
        card, _ = _read_card(card_file)
        cards[str(card.get("file") or card_file.name.replace(".card.json", ".pt"))] = card_file
    return cards


def verify_shipped_checkpoint(path: str | Path, sha256: str | None = None) -> dict[str, Any]:
    """Check the file against the SHA-256 of its model card; return the card.

    The card is ``<name>.card.json`` beside the file or, when the copy came without it, the package's
    own card of that file name (``hipose_bop/assets``). ``sha256``: the file's, when the caller has it.
    Raises ShippedCheckpointError (one line naming the file) for a missing file, a missing card that
    the package does not have either, an unreadable card, or a hash mismatch (corrupt or edited file)."""
    path = Path(path)
    card_file = card_path(path)
    if not path.is_file():
        raise ShippedCheckpointError(f"{path}: shipped checkpoint not found")
    beside = card_file.is_file()
    if not beside:
        packaged = package_cards().get(path.name)
        if packaged is None:
            raise ShippedCheckpointError(f"{path}: its model card {card_file.name} is missing "
                                         "(needed for the SHA-256)")
        card_file = packaged
    card, expected = _read_card(card_file)
    actual = sha256 or file_sha256(path)
    if actual != expected:
        if beside:
            raise ShippedCheckpointError(f"{path}: SHA-256 {actual[:16]}... does not match its model card "
                                         f"{card_file.name} ({expected[:16]}...): the file is corrupt or was edited")
        raise ShippedCheckpointError(
            f"{path}: its model card {card_path(path).name} is missing and its SHA-256 {actual[:16]}... does not "
            f"match the package's model card {card_file} ({expected[:16]}...) of the shipped {path.name}: the file "
            "is corrupt or was edited (another network must not take a shipped network's name)")
    return card


def claims_shipped_format(data: Any) -> bool:
    """Whether loaded checkpoint data says it is a shipped state dict (``format`` at the top or in ``meta``)."""
    if not isinstance(data, dict):
        return False
    meta = data.get("meta")
    formats = [data.get("format"), meta.get("format") if isinstance(meta, dict) else None]
    return any(isinstance(f, str) and f.startswith("hipose-bop shipped") for f in formats)


def verify_claimed_shipped(path: str | Path, sha256: str) -> Path:
    """A checkpoint whose ``format`` claims a shipped state dict, without a card of its own: its SHA-256
    must be one of the package's shipped checkpoints; returns that card, else ShippedCheckpointError."""
    cards = package_cards()
    for card_file in cards.values():
        if _read_card(card_file)[1] == sha256:
            return card_file
    known = ", ".join(f"{name} ({_read_card(c)[1][:16]}...)" for name, c in cards.items()) or "none"
    raise ShippedCheckpointError(
        f"{path}: claims to be a shipped network (its 'format' is a shipped state dict) but has no model card "
        f"{card_path(path).name} and its SHA-256 {sha256[:16]}... is none of the package's shipped networks "
        f"[{known}]: the file is corrupt or was edited (an exported network needs its card beside it)")


def load_shipped_checkpoint(path: str | Path) -> ShippedCheckpoint:
    """Verify (``verify_shipped_checkpoint``), then read with ``weights_only=True`` and cast to fp32."""
    path = Path(path)
    card = verify_shipped_checkpoint(path)
    data = load_torch_file(path)
    if not isinstance(data, dict) or not isinstance(data.get("model_state_dict"), dict) or "meta" not in data:
        raise ShippedCheckpointError(f"{path}: not a shipped checkpoint (needs 'model_state_dict' and 'meta')")
    state = {k: (v.float() if v.is_floating_point() else v) for k, v in data["model_state_dict"].items()}
    return ShippedCheckpoint(path, state, dict(data["meta"]), card)


def build_shipped_network(shipped: ShippedCheckpoint, device: str | torch.device = "cpu") -> torch.nn.Module:
    """The HiPoseNet of a shipped checkpoint, weights loaded, in eval mode (one head block per object)."""
    try:
        model, _, _ = network_from_meta(shipped.meta, shipped.state_dict)
    except (KeyError, ValueError, RuntimeError, TypeError, AttributeError) as error:
        reason = " ".join(str(error).split())[:200]
        raise ShippedCheckpointError(
            f"{shipped.path}: meta / weights do not describe a HiPose network ({reason})") from None
    return model.to(device).eval()
