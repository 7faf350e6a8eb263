"""Exporting a trained network as a shipped checkpoint: fp16 weights, model card, learning curve.

The reading side (SHA-256 check against the card, loading, the package's own cards) is
:mod:`hipose_bop.model.shipped`, which inference needs; writing a shipped network is a step after
training, so it lives here with the other run-folder workflows (``train.csv`` / ``val.csv``, the git
commit of the code, matplotlib for the curve).

The card records no absolute path of the training machine: the folders of the config
(:data:`PATH_PLACEHOLDERS`, e.g. ``dataset.root`` -> ``DATASETS``, as the card's ``command`` spells
them) become placeholders and any other absolute path its file name (:func:`portable_config`). The
``.pt``'s ``meta`` carries the same portable config.
"""

from __future__ import annotations

import csv
import platform
import subprocess
import time
from collections.abc import Mapping
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any

import torch

from hipose_bop.data.io import atomic_write, dumps_strict, file_sha256
from hipose_bop.model.shipped import SHIPPED_FORMAT, card_path, verify_shipped_checkpoint
from hipose_bop.model.torch_file import load_torch_file

__all__ = [
    "PATH_PLACEHOLDERS",
    "export_shipped_checkpoint",
    "is_absolute_path",
    "plot_learning_curve",
    "portable_config",
    "read_learning_curve",
    "update_card_metrics",
]

# Config keys (dotted) that name a folder of the training machine -> what a card writes instead.
PATH_PLACEHOLDERS: dict[str, str] = {
    "dataset.root": "DATASETS",
    "logging.out_dir": "RUNS",
}


def is_absolute_path(value: str) -> bool:
    """A POSIX or Windows absolute path, or one from a home folder (``~``)."""
    return PurePosixPath(value).is_absolute() or PureWindowsPath(value).is_absolute() or value.startswith("~")


def portable_config(config: Any, prefix: str = "") -> Any:
    """``config`` (nested dicts / lists) without the training machine's absolute paths: the keys of
    :data:`PATH_PLACEHOLDERS` become their placeholder, any other absolute path string its file name;
    everything else is kept as it is."""
    if isinstance(config, Mapping):
        out = {}
        for key, value in config.items():
            dotted = f"{prefix}{key}"
            if dotted in PATH_PLACEHOLDERS and isinstance(value, str) and value:
                out[key] = PATH_PLACEHOLDERS[dotted]
            else:
                out[key] = portable_config(value, f"{dotted}.")
        return out
    if isinstance(config, (list, tuple)):
        return type(config)(portable_config(value, prefix) for value in config)
    if isinstance(config, str) and is_absolute_path(config):
        return PurePosixPath(config.replace("\\", "/")).name
    return config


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
    learning-curve PNG; returns the card. Neither records an absolute path of the training machine
    (:func:`portable_config`).

    ``checkpoint`` is a ``model_final.pt`` / ``step_*.pt`` of ``hipose-bop train``; ``run_dir`` (default:
    the checkpoint's grandparent, the run folder) supplies train.csv / val.csv; ``wall_time_s``
    defaults to an estimate from train.csv; ``machine`` should name the device that trained it
    (e.g. "CPU, 2 cores" or "NVIDIA H100"); ``commit`` defaults to ``git rev-parse HEAD``.
    """
    checkpoint, out_path = Path(checkpoint), Path(out_path)
    if out_path.suffix != ".pt":
        raise ValueError(f"export_shipped_checkpoint: {out_path} must end in .pt")
    data = load_torch_file(checkpoint)
    if not isinstance(data, dict) or "model_state_dict" not in data or "meta" not in data:
        raise ValueError(f"{checkpoint}: not a hipose-bop training checkpoint (needs 'model_state_dict' and 'meta')")
    # No folder of the training machine goes into the shipped files (card and meta alike).
    meta = {k: portable_config(data["meta"][k]) for k in ("config", "net_config", "obj_ids", "n_objects")
            if k in data["meta"]}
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
