"""The sample clock, defined once: the paper's step of 0.4 s, m = 12 history and n = 15
future steps (4.8 s observed, 6 s predicted).

Future step k (0-based) lies (k + 1) * STEP_S after the last history step, so the step at t
seconds ahead has index round(t / STEP_S) - 1: 4 s -> 9, 6 s -> 14.
"""

from __future__ import annotations

STEP_S = 0.4
"""Time between two samples of a trajectory, seconds (history and future alike)."""

HISTORY_STEPS = 12
"""m: observed steps of a sample, the last one at the sample's time."""

FUTURE_STEPS = 15
"""n: predicted steps after the last observed one."""

WINDOW_STEPS = HISTORY_STEPS + FUTURE_STEPS
"""Consecutive records one sample spans (27)."""


def future_index(seconds_ahead: float) -> int:
    """Index of the future step `seconds_ahead` after the last history step (4.0 -> 9)."""
    index = round(seconds_ahead / STEP_S) - 1
    if abs((index + 1) * STEP_S - seconds_ahead) > 1e-9 or not 0 <= index < FUTURE_STEPS:
        raise ValueError(
            f"{seconds_ahead} s is not a future step of {STEP_S} s up to "
            f"{FUTURE_STEPS * STEP_S:g} s"
        )
    return index


STEP_4S = future_index(4.0)
STEP_6S = future_index(6.0)

__all__ = [
    "FUTURE_STEPS",
    "HISTORY_STEPS",
    "STEP_4S",
    "STEP_6S",
    "STEP_S",
    "WINDOW_STEPS",
    "future_index",
]
