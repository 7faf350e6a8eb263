"""Loading a trained network for inference, and the point-index builder that feeds it.

Inference (``hipose_bop.pipeline``) and training (``hipose_bop.train``) both use this module, so
inference needs nothing from ``train/``.

``model_final.pt`` / ``step_*.pt`` of ``hipose-bop train`` hold ``model_state_dict`` and ``meta``
(training config, network config, objects). A network trained for several objects has 17 head
channels per object; :meth:`TrainedNetwork.logits` returns the (B, 17, N) channels of the asked
object, so inference code does not care which kind it got. Files are read with
``weights_only=True`` (untrusted input).

A checkpoint is verified when it can be: against its model card beside it, or, when it claims to be a
shipped network without its card (named like one, or with the shipped ``format`` key), against the
package's own card (:mod:`hipose_bop.model.shipped`); an edited copy is refused with one line naming it.
Every other checkpoint loads as it is; :attr:`TrainedNetwork.sha256` and ``verification`` say which
file ran, for the run's metadata and printout.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import torch
from torch import nn

from hipose_bop.data.io import file_sha256
from hipose_bop.model.loss import select_object_outputs
from hipose_bop.model.network import network_from_meta
from hipose_bop.model.presets import NetworkConfig
from hipose_bop.model.randla import build_point_indices
from hipose_bop.model.shipped import (
    card_path,
    claims_shipped_format,
    package_cards,
    verify_claimed_shipped,
    verify_shipped_checkpoint,
)
from hipose_bop.model.torch_file import load_torch_file

__all__ = [
    "PointIndexBuilder",
    "TrainedNetwork",
    "load_torch_file",
    "load_trained_network",
    "make_point_index_builder",
    "network_from_meta",
]

# (xyz_map_m (H, W, 3), choose (N,)) -> the network's per-level coordinates and neighbour indices.
PointIndexBuilder = Callable[[torch.Tensor, torch.Tensor], dict[str, torch.Tensor]]


def make_point_index_builder(net_config: NetworkConfig) -> PointIndexBuilder:
    """:func:`hipose_bop.model.randla.build_point_indices` bound to a NetworkConfig."""
    return partial(build_point_indices, config=net_config)


@dataclass
class TrainedNetwork:
    """A trained HiPoseNet with what the input pipeline needs to feed it.

    obj_ids: objects it was trained on (head block i = obj_ids[i]); crop_size, n_points,
    padding and color_order: the input pipeline settings used in training.
    """

    model: nn.Module
    net_config: Any
    obj_ids: list[int]
    crop_size: int
    n_points: int
    padding: float
    color_order: str
    meta: dict[str, Any] = field(default_factory=dict)  # the checkpoint's 'meta' (config, backbone weights, ...)
    path: Path | None = None  # the checkpoint file
    sha256: str | None = None  # of the checkpoint file's bytes
    # "verified against the model card CARD" or "not verified: no model card"
    verification: str = "not verified: no model card"

    def logits(self, inputs: dict[str, torch.Tensor], obj_id: int) -> torch.Tensor:
        """Head logits (B, 1 + 16, N) of ``obj_id`` (channel 0 = mask, then bits MSB first)."""
        if obj_id not in self.obj_ids:
            raise ValueError(f"this network was trained for objects {self.obj_ids}, not {obj_id}")
        out = self.model(inputs)
        logits = out["logits"] if isinstance(out, dict) else out
        if len(self.obj_ids) > 1 and logits.shape[1] == 17 * len(self.obj_ids):  # per-object head blocks
            index = torch.full((logits.shape[0],), self.obj_ids.index(obj_id), device=logits.device)
            logits = select_object_outputs(logits, index, 17)
        return logits


def _verified_by(card_file: Path) -> str:
    return f"verified against the model card {card_file}"


def load_trained_network(path: str | Path, *, device: str | torch.device = "cpu") -> TrainedNetwork:
    """Rebuild the network of a training checkpoint (``model_final.pt`` or ``step_*.pt``) in eval mode.

    A file with a model card beside it, or named like a shipped network (``demo_network.pt``), is checked
    against that card (the package's own when the copy came alone) before anything is unpickled; a file
    whose ``format`` claims a shipped state dict must have the SHA-256 of a shipped network. Refusals are
    ShippedCheckpointError (one line naming the file). The result carries the file's SHA-256 and how it
    was verified (``verification``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint not found")
    sha256 = file_sha256(path)
    verification = "not verified: no model card"
    shipped_cards = package_cards()
    if card_path(path).is_file() or path.name in shipped_cards:
        # A shipped checkpoint (e.g. hipose_bop/assets/demo_network.pt) or a copy of one: its bytes must match
        # the SHA-256 of its model card before anything is unpickled; an edited file is refused, naming it.
        verify_shipped_checkpoint(path, sha256)
        verification = _verified_by(card_path(path) if card_path(path).is_file() else shipped_cards[path.name])
    data = load_torch_file(path)  # unreadable/foreign files -> one ValueError naming the file
    if verification.startswith("not verified") and claims_shipped_format(data):
        # Renamed and alone: torch.load(weights_only=True) runs no code, so the claim is read, then checked.
        verification = _verified_by(verify_claimed_shipped(path, sha256))
    if not isinstance(data, dict) or "model_state_dict" not in data or "meta" not in data:
        raise ValueError(f"{path}: not a hipose-bop training checkpoint (needs 'model_state_dict' and 'meta')")
    meta = data["meta"]
    if not isinstance(meta, dict) or not meta.get("net_config") or not meta.get("obj_ids"):
        raise ValueError(f"{path}: 'meta' lacks 'net_config' / 'obj_ids'")
    try:
        model, net_config, obj_ids = network_from_meta(meta, data["model_state_dict"])
    except (ValueError, RuntimeError, TypeError, AttributeError, KeyError) as error:  # a meta/state that does not fit
        reason = " ".join(str(error).split())[:200]
        raise ValueError(f"{path}: 'meta' / 'model_state_dict' do not describe a HiPose network ({reason})") from None
    model.to(device).eval()
    ds_cfg = meta.get("config", {}).get("dataset", {})
    return TrainedNetwork(
        model=model,
        net_config=net_config,
        obj_ids=obj_ids,
        crop_size=int(ds_cfg.get("crop_size", net_config.crop_size)),
        n_points=int(ds_cfg.get("n_points", net_config.n_points)),
        padding=float(ds_cfg.get("padding", 1.5)),
        color_order=str(ds_cfg.get("color_order", "bgr")),
        meta=meta,
        path=path,
        sha256=sha256,
        verification=verification,
    )
