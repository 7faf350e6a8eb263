"""A shipped (committed) network: an fp16 state dict with a model card that records its SHA-256.

Files: ``<name>.pt`` holds ``{"model_state_dict": fp16 tensors, "meta": {...}, "format": ...}`` — the
layout of a training checkpoint, so ``hipose_bop.model.loading.load_trained_network`` rebuilds it —
and ``<name>.card.json`` the model card: SHA-256 and size of the ``.pt``, the command, config,
commit, steps, wall time and machine of the training run, the learning curve (``<name>.curve.png``,
matplotlib) and held-out metrics.

Reading is checked before anything is unpickled: the file's SHA-256 must equal the card's, so a
corrupt or edited file is refused with one line naming it; then the file is read with
``torch.load(weights_only=True)`` (``model.convert.load_checkpoint_file``, untrusted input).

A copy without its card is still checked: the cards of the package's own assets (``hipose_bop/assets``)
are always there, so a file named like a shipped one (``demo_network.pt``) is checked against the
package's card of that name (:func:`verify_shipped_checkpoint`), and a file whose ``format`` says it is a
shipped state dict must have the SHA-256 of one of them (:func:`verify_claimed_shipped`).
"""

from __future__ import annotations

import csv
import json
import platform
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from hipose_bop.data.io import atomic_write, dumps_strict, file_sha256
from hipose_bop.model.convert import load_checkpoint_file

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
    "export_shipped_checkpoint",
    "update_card_metrics",
    "read_learning_curve",
    "plot_learning_curve",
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
    data = load_checkpoint_file(path)
    if not isinstance(data, dict) or not isinstance(data.get("model_state_dict"), dict) or "meta" not in data:
        raise ShippedCheckpointError(f"{path}: not a shipped checkpoint (needs 'model_state_dict' and 'meta')")
    state = {k: (v.float() if v.is_floating_point() else v) for k, v in data["model_state_dict"].items()}
    return ShippedCheckpoint(path, state, dict(data["meta"]), card)


def build_shipped_network(shipped: ShippedCheckpoint, device: str | torch.device = "cpu") -> torch.nn.Module:
    """The HiPoseNet of a shipped checkpoint, weights loaded, in eval mode (one head block per object)."""
    # Lazy: model.loading imports this module (its loader checks a shipped file against its card).
    from hipose_bop.model.loading import network_from_meta

    try:
        model, _, _ = network_from_meta(shipped.meta, shipped.state_dict)
    except (KeyError, ValueError, RuntimeError, TypeError, AttributeError) as error:
        reason = " ".join(str(error).split())[:200]
        raise ShippedCheckpointError(
            f"{shipped.path}: meta / weights do not describe a HiPose network ({reason})") from None
    return model.to(device).eval()


def read_learning_curve(run_dir: str | Path) -> dict[str, list[dict[str, float]]]:
    """Rows of ``train.csv`` and ``val.csv`` of a training run (numbers as floats; missing files: [])."""
    out: dict[str, list[dict[str, float]]] = {}
    for name in ("train", "val"):
        path = Path(run_dir) / f"{name}.csv"
        rows: list[dict[str, float]] = []
        if path.is_file():
            with open(path, newline="") as handle:
                for row in csv.DictReader(handle):
                    try:
                        rows.append({k: float(v) for k, v in row.items() if v not in ("", None)})
                    except ValueError as error:
                        raise ValueError(f"{path}: row {len(rows) + 1} is not numeric ({error})") from None
        out[name] = rows
    return out


def plot_learning_curve(curve: dict[str, list[dict[str, float]]], out_png: str | Path) -> Path:
    """Training loss and validation bit accuracy against the step, as a PNG (matplotlib, Agg)."""
    import matplotlib  # lazy: heavy (~1 s with pyplot), only for this figure

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_loss, ax_acc) = plt.subplots(1, 2, figsize=(9, 3.5))
    train = curve.get("train", [])
    if train:
        ax_loss.plot([r["step"] for r in train], [r["loss"] for r in train], label="train loss")
    val = curve.get("val", [])
    if val:
        ax_loss.plot([r["step"] for r in val], [r["loss"] for r in val], "o-", label="val loss")
        for key in ("bit_acc", "bit0_acc", "mask_acc"):
            if key in val[0]:
                ax_acc.plot([r["step"] for r in val], [r[key] for r in val], "o-", label=key)
    ax_loss.set_xlabel("step")
    ax_acc.set_xlabel("step")
    ax_acc.set_ylabel("validation accuracy")
    ax_acc.set_ylim(0.4, 1.0)
    for ax in (ax_loss, ax_acc):
        if ax.lines:
            ax.legend()
    fig.tight_layout()
    out_png = Path(out_png)
    with atomic_write(out_png, "wb") as handle:
        fig.savefig(handle, format="png", dpi=100)
    plt.close(fig)
    return out_png


def _estimated_wall_time_s(train_rows: list[dict[str, float]], batch_size: int) -> float | None:
    """Sum over the logged intervals of (steps x batch size / samples per second)."""
    total, last = 0.0, 0.0
    for row in train_rows:
        if row.get("samples_per_s", 0) > 0:
            total += (row["step"] - last) * batch_size / row["samples_per_s"]
        last = row["step"]
    return total if train_rows else None


def _git_commit(cwd: Path) -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True,
                              check=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def export_shipped_checkpoint(
    checkpoint: str | Path,
    out_path: str | Path,
    *,
    command: str,
    run_dir: str | Path | None = None,
    machine: str | None = None,
    commit: str | None = None,
    wall_time_s: float | None = None,
    held_out_metrics: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write a training checkpoint's weights as fp16 to ``out_path`` (``.pt``) with its model card and
    learning-curve PNG; returns the card.

    ``checkpoint`` is a ``model_final.pt`` / ``step_*.pt`` of ``hipose-bop train``; ``run_dir`` (default:
    the checkpoint's grandparent, the run folder) supplies train.csv / val.csv; ``wall_time_s``
    defaults to an estimate from train.csv; ``machine`` should name the device that trained it
    (e.g. "CPU, 2 cores" or "NVIDIA H100"); ``commit`` defaults to ``git rev-parse HEAD``.
    """
    checkpoint, out_path = Path(checkpoint), Path(out_path)
    if out_path.suffix != ".pt":
        raise ValueError(f"export_shipped_checkpoint: {out_path} must end in .pt")
    data = load_checkpoint_file(checkpoint)
    if not isinstance(data, dict) or "model_state_dict" not in data or "meta" not in data:
        raise ValueError(f"{checkpoint}: not a hipose-bop training checkpoint (needs 'model_state_dict' and 'meta')")
    meta = {k: data["meta"][k] for k in ("config", "net_config", "obj_ids", "n_objects") if k in data["meta"]}
    state = {k: (v.detach().half() if v.is_floating_point() else v.detach()) for k, v in
             data["model_state_dict"].items()}
    with atomic_write(out_path, "wb") as handle:
        torch.save({"model_state_dict": state, "meta": meta, "format": SHIPPED_FORMAT}, handle)
    run_dir = Path(run_dir) if run_dir is not None else checkpoint.parent.parent
    curve = read_learning_curve(run_dir)
    steps = int(data.get("step", curve["train"][-1]["step"] if curve["train"] else -1))
    # A checkpoint taken while the run goes on: keep the curve up to its own step.
    curve = {k: [r for r in rows if r.get("step", 0) <= steps] for k, rows in curve.items()}
    png = plot_learning_curve(curve, out_path.with_name(out_path.stem + ".curve.png")) if curve["train"] else None
    batch = int(meta.get("config", {}).get("schedule", {}).get("batch_size", 1))
    estimated = wall_time_s is None
    wall = _estimated_wall_time_s(curve["train"], batch) if wall_time_s is None else float(wall_time_s)
    card = {
        "file": out_path.name,
        "sha256": file_sha256(out_path),
        "bytes": out_path.stat().st_size,
        "format": SHIPPED_FORMAT,
        "dtype": "float16",
        "n_parameters": int(sum(v.numel() for v in state.values() if v.is_floating_point())),
        "obj_ids": meta.get("obj_ids"),
        "command": command,
        "config": meta.get("config"),
        "net_config": meta.get("net_config"),
        "commit": commit or _git_commit(Path(__file__).resolve().parent),
        "steps": steps,
        "wall_time_s": wall,
        "wall_time_estimated_from_train_csv": estimated,
        "machine": machine or f"unknown (exported on {platform.node() or 'a host'}, "
                              f"{platform.processor() or platform.machine()})",
        "learning_curve_png": png.name if png else None,
        "learning_curve": curve,
        "held_out_metrics": held_out_metrics or {},
        "source_checkpoint": checkpoint.name,
        "exported_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    with atomic_write(card_path(out_path)) as handle:
        handle.write(dumps_strict(card, where=str(card_path(out_path)), indent=1))
    return card


def update_card_metrics(path: str | Path, held_out_metrics: dict[str, Any]) -> dict[str, Any]:
    """Set the card's ``held_out_metrics`` (measured with the shipped weights themselves); the SHA-256
    covers the ``.pt`` only, so it is checked first and left as it is."""
    card = verify_shipped_checkpoint(path)
    card["held_out_metrics"] = held_out_metrics
    with atomic_write(card_path(path)) as handle:
        handle.write(dumps_strict(card, where=str(card_path(path)), indent=1))
    return card
