"""The one bisection of the simulator's calibration (``calibrate_error_scale``, ``scale_to_precision``)."""

from __future__ import annotations

from hipose_bop.solvers.bisection import bisect_decreasing


def test_bisection_finds_the_crossing_of_a_falling_function():
    calls = []

    def value_at(x: float) -> float:
        calls.append(x)
        return 1.0 - x * x  # falls on [0, 2]

    found = bisect_decreasing(value_at, 0.5, 0.0, 2.0, 30)
    assert abs(found - 0.5**0.5) < 2.0 / 2**30
    assert len(calls) == 30 and calls[0] == 1.0  # midpoints only, one per halving


def test_zero_iterations_give_the_midpoint_without_a_call():
    def never(x: float) -> float:
        raise AssertionError("not called")

    assert bisect_decreasing(never, 0.0, 1.0, 3.0, 0) == 2.0
