"""Training-recipe schedules as pure functions of the step: the learning rate and the per-bit weights
of the code loss (issue #22's recipe study, ``docs/training_study.md``).

Each schedule is a function of ``(step, iterations, config)`` only, with no state of its own, so a
resumed run computes exactly what an uninterrupted one computes (the checkpoints need nothing new),
and a new schedule is one entry in :data:`LR_SCHEDULES` or :data:`BIT_WEIGHT_SCHEDULES`.

``step`` is the number of optimisation steps already taken (0 for the first step); ``progress`` is
``step / iterations`` in [0, 1).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = [
    "LR_SCHEDULES",
    "BIT_WEIGHT_SCHEDULES",
    "lr_at",
    "bit_weights_at",
    "decay_weights",
]


# --- learning rate ----------------------------------------------------------------------------------


def _lr_constant(step: int, iterations: int, optim: Any) -> float:
    return float(optim.lr)


def _warmup_factor(step: int, optim: Any) -> float:
    """Linear warm-up from lr/warmup_steps to lr over ``optim.warmup_steps`` steps (1 after it)."""
    warmup = int(optim.warmup_steps)
    return min(1.0, (step + 1) / warmup) if warmup > 0 else 1.0


def _lr_cosine(step: int, iterations: int, optim: Any) -> float:
    """Warm-up, then cosine from lr to ``lr * lr_min_fraction`` at the last step."""
    warmup = int(optim.warmup_steps)
    if step < warmup:
        return float(optim.lr) * _warmup_factor(step, optim)
    span = max(iterations - warmup, 1)
    progress = min(max(step - warmup, 0) / span, 1.0)
    floor = float(optim.lr) * float(optim.lr_min_fraction)
    return floor + (float(optim.lr) - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))


def _lr_step(step: int, iterations: int, optim: Any) -> float:
    """Warm-up, then lr multiplied by ``lr_step_gamma`` at each milestone (fractions of the run)."""
    n_passed = sum(step >= int(round(m * iterations)) for m in optim.lr_step_milestones)
    return float(optim.lr) * _warmup_factor(step, optim) * float(optim.lr_step_gamma) ** n_passed


LrSchedule = Callable[[int, int, Any], float]
LR_SCHEDULES: dict[str, LrSchedule] = {
    "constant": _lr_constant,
    "cosine": _lr_cosine,
    "step": _lr_step,
}


def lr_at(step: int, iterations: int, optim: Any) -> float:
    """Learning rate of step ``step`` under ``optim.lr_schedule`` (an :class:`OptimConfig`)."""
    return LR_SCHEDULES[optim.lr_schedule](step, iterations, optim)


# --- per-bit weights of the code loss -------------------------------------------------------------


def decay_weights(gamma: float, n_bits: int) -> np.ndarray:
    """(n_bits,) float32 weights gamma^j normalised to mean 1 (as ``hipose_loss``'s bit_weight_decay)."""
    weights = np.float32(gamma) ** np.arange(n_bits, dtype=np.float32)
    return (weights * (n_bits / weights.sum())).astype(np.float32)


def _schedule_progress(step: int, iterations: int, loss: Any) -> float:
    """Progress through the schedule's span (``bit_schedule_fraction`` of the run), clipped to 1."""
    span = max(float(loss.bit_schedule_fraction) * iterations, 1.0)
    return min(step / span, 1.0)


def _bits_fixed(step: int, iterations: int, n_bits: int, loss: Any) -> np.ndarray | None:
    """None: ``hipose_loss`` applies ``bit_weight_decay`` itself (the shipped recipe, unchanged)."""
    return None


def _bits_anneal(step: int, iterations: int, n_bits: int, loss: Any) -> np.ndarray:
    """gamma^j with gamma going linearly from ``bit_weight_decay`` to 1 (uniform) over the span."""
    progress = _schedule_progress(step, iterations, loss)
    gamma = float(loss.bit_weight_decay) + (1.0 - float(loss.bit_weight_decay)) * progress
    return decay_weights(gamma, n_bits)


def _bits_curriculum(step: int, iterations: int, n_bits: int, loss: Any) -> np.ndarray:
    """The levels open one after another over the span: bit j has weight once ``progress >= j /
    n_bits`` (bit 0 from the first step, all bits at the end of the span); the open bits share the
    weight equally, normalised to mean 1 over all bits as the other schedules."""
    progress = _schedule_progress(step, iterations, loss)
    n_open = min(n_bits, 1 + int(math.floor(progress * n_bits)))
    weights = np.zeros(n_bits, dtype=np.float32)
    weights[:n_open] = np.float32(n_bits / n_open)
    return weights


BitWeightSchedule = Callable[[int, int, int, Any], "np.ndarray | None"]
BIT_WEIGHT_SCHEDULES: dict[str, BitWeightSchedule] = {
    "fixed": _bits_fixed,
    "anneal": _bits_anneal,
    "curriculum": _bits_curriculum,
}


def bit_weights_at(step: int, iterations: int, n_bits: int, loss: Any) -> np.ndarray | None:
    """(n_bits,) weights of the code loss at step ``step`` under ``loss.bit_weight_schedule`` (a
    :class:`LossConfig`), or None where ``hipose_loss`` weights by ``bit_weight_decay`` itself."""
    return BIT_WEIGHT_SCHEDULES[loss.bit_weight_schedule](step, iterations, n_bits, loss)
