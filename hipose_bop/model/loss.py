"""HiPose training loss (docs/method.md §7, §14.4): mask loss + alpha * code loss.

Two variants, chosen with ``kind``:

- ``"bce"`` (original code, parity default): the code logits are multiplied by the *predicted*
  hard mask (sigmoid(mask) > 0.5, detached), BCE-with-logits against the GT bits is averaged
  over **all** B*n_bits*N entries (masked-out entries contribute the constant ln 2 and no
  gradient); mask loss = L1 between sigmoid(mask) and the visible mask.
- ``"l1"`` (paper §4.1): L1 for both terms; the code term is the mean of
  |sigmoid(code) - bit| over the entries of the points inside the predicted mask (0 when
  the predicted mask is empty).

``bit_weight_decay`` gamma < 1 weights bit j by gamma^j (normalised to mean 1): the coarse bits,
which the hierarchical solver needs first, get most of the gradient early in training, and the
fine bits (noise to a young network) inflate Adam's second moments less. 1.0 (default) is the
original's uniform BCE.

``mask_kind`` "l1" (both sources: L1 between sigmoid(mask) and the visible mask) or "bce"
(BCE with logits): L1 on a sigmoid has almost no gradient once a logit saturates, and a network
trained from scratch at a high learning rate can lose an object's mask that way for good.

``code_mask`` chooses the points of the code loss: ``"predicted"`` (both sources),
``"gt"`` (the visible GT mask, a fix that helps early training, ZebraPose issue #30) or
``"none"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F

__all__ = ["LossTerms", "hipose_loss", "split_head_output", "select_object_outputs"]

LossKind = Literal["bce", "l1"]
CodeMask = Literal["predicted", "gt", "none"]


@dataclass
class LossTerms:
    """Scalar tensors: total = mask + alpha * code."""

    total: torch.Tensor
    mask: torch.Tensor
    code: torch.Tensor


def split_head_output(out: torch.Tensor | dict | tuple, n_bits: int = 16) -> tuple[torch.Tensor, torch.Tensor]:
    """Network output -> (mask_logit (B, 1, N), code_logit (B, n_bits, N)).

    Accepts the raw head tensor (B, 1 + n_bits, N) (channel 0 = mask, then bit 0..n_bits-1, MSB
    first), a (mask, code) tuple, HiPoseNet's dict (``logits`` (B, 1 + n_bits, N)) or a dict with
    ``mask``/``code``."""
    if isinstance(out, dict) and "logits" in out:
        out = out["logits"]
    if isinstance(out, dict):
        if "mask" not in out or "code" not in out:
            raise ValueError(f"network output dict needs 'logits' or 'mask' and 'code' keys; got {sorted(out)}")
        mask = out["mask"]
        return (mask[:, None] if mask.ndim == 2 else mask), out["code"]
    if isinstance(out, tuple | list):
        if len(out) != 2:
            raise ValueError(f"network output tuple must be (mask, code); got {len(out)} items")
        return out[0], out[1]
    if out.ndim != 3 or out.shape[1] != 1 + n_bits:
        raise ValueError(f"network output must have shape (B, {1 + n_bits}, N); got {tuple(out.shape)}")
    return out[:, :1], out[:, 1:]


def select_object_outputs(logits: torch.Tensor, obj_index: torch.Tensor, per_object: int = 17) -> torch.Tensor:
    """For one network over K objects: logits (B, K*per_object, N), obj_index (B,) in [0, K) ->
    the object's own head channels (B, per_object, N)."""
    B, C, N = logits.shape
    if C % per_object:
        raise ValueError(f"logits channels {C} are not a multiple of {per_object}")
    grouped = logits.view(B, C // per_object, per_object, N)
    idx = obj_index.long().view(B, 1, 1, 1).expand(B, 1, per_object, N)
    return grouped.gather(1, idx).squeeze(1)


def hipose_loss(
    mask_logit: torch.Tensor,
    code_logit: torch.Tensor,
    mask_gt: torch.Tensor,
    code_gt: torch.Tensor,
    kind: LossKind = "bce",
    alpha: float = 3.0,
    code_mask: CodeMask = "predicted",
    bit_weight_decay: float = 1.0,
    mask_kind: str = "l1",
    bit_weights: torch.Tensor | None = None,
) -> LossTerms:
    """Loss for mask_logit (B, 1, N), code_logit (B, n_bits, N), mask_gt (B, 1, N) or (B, N)
    in {0, 1}, code_gt (B, n_bits, N) in {0, 1}. Computed in float32 (safe under autocast).
    ``bit_weights`` (n_bits,), when given, weights the bits of the code loss instead of
    ``bit_weight_decay`` (a training-recipe schedule, :mod:`hipose_bop.train.recipe`)."""
    if mask_logit.ndim != 3 or mask_logit.shape[1] != 1:
        raise ValueError(f"mask_logit must have shape (B, 1, N); got {tuple(mask_logit.shape)}")
    B, _, N = mask_logit.shape
    if mask_gt.shape == (B, N):
        mask_gt = mask_gt[:, None]
    if tuple(mask_gt.shape) != (B, 1, N):
        raise ValueError(f"mask_gt must have shape ({B}, 1, {N}) or ({B}, {N}); got {tuple(mask_gt.shape)}")
    if code_logit.ndim != 3 or code_logit.shape[0] != B or code_logit.shape[2] != N:
        raise ValueError(f"code_logit must have shape ({B}, n_bits, {N}); got {tuple(code_logit.shape)}")
    if code_gt.shape != code_logit.shape:
        raise ValueError(f"code_gt must have shape {tuple(code_logit.shape)}; got {tuple(code_gt.shape)}")
    if kind not in ("bce", "l1"):
        raise ValueError(f"loss kind must be 'bce' or 'l1'; got {kind!r}")
    if code_mask not in ("predicted", "gt", "none"):
        raise ValueError(f"code_mask must be 'predicted', 'gt' or 'none'; got {code_mask!r}")
    if mask_kind not in ("l1", "bce"):
        raise ValueError(f"mask_kind must be 'l1' or 'bce'; got {mask_kind!r}")
    if not 0.0 < bit_weight_decay <= 1.0:
        raise ValueError(f"bit_weight_decay must be in (0, 1]; got {bit_weight_decay!r}")
    mask_logit, code_logit = mask_logit.float(), code_logit.float()
    mask_gt, code_gt = mask_gt.float(), code_gt.float()
    mask_prob = torch.sigmoid(mask_logit)
    if mask_kind == "l1":
        loss_mask = (mask_prob - mask_gt).abs().mean()
    else:
        loss_mask = F.binary_cross_entropy_with_logits(mask_logit, mask_gt)
    if code_mask == "predicted":
        sel = (mask_prob > 0.5).float().detach()
    elif code_mask == "gt":
        sel = mask_gt
    else:
        sel = torch.ones_like(mask_gt)
    bit_w = None
    if bit_weights is not None:
        n_bits = code_logit.shape[1]
        if tuple(bit_weights.shape) != (n_bits,):
            raise ValueError(f"bit_weights must have shape ({n_bits},); got {tuple(bit_weights.shape)}")
        bit_w = bit_weights.to(device=code_logit.device, dtype=torch.float32).view(1, n_bits, 1)
    elif bit_weight_decay != 1.0:
        n_bits = code_logit.shape[1]
        bit_w = bit_weight_decay ** torch.arange(n_bits, dtype=torch.float32, device=code_logit.device)
        bit_w = (bit_w * (n_bits / bit_w.sum())).view(1, n_bits, 1)
    if kind == "bce":
        loss_code = F.binary_cross_entropy_with_logits(sel * code_logit, code_gt, weight=bit_w)
    else:
        weights = sel.expand_as(code_logit)
        err = (torch.sigmoid(code_logit) - code_gt).abs() * weights
        if bit_w is not None:
            err = err * bit_w
        loss_code = err.sum() / weights.sum().clamp_min(1.0)
    return LossTerms(loss_mask + alpha * loss_code, loss_mask, loss_code)
