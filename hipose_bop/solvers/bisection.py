"""The one bisection of the simulator's calibration knob: ``calibrate_error_scale`` (one instance,
several seeds) and ``scale_to_precision`` (many instances) both search the ``error_scale`` at which
a precision that falls with the scale meets its target."""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["bisect_decreasing"]


def bisect_decreasing(value_at: Callable[[float], float], target: float, lo: float, hi: float,
                      iterations: int) -> float:
    """Midpoint of [lo, hi] after ``iterations`` halvings towards where ``value_at`` crosses ``target``.

    ``value_at`` must fall with its argument (up to noise): each step keeps the upper half when the
    midpoint's value is still above the target, else the lower half. The caller checks that the
    target is bracketed (its own error message says what the bracket means); ``value_at`` is called
    exactly ``iterations`` times, at the midpoints only.
    """
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if value_at(mid) > target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
