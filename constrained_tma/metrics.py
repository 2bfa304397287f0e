"""Errors of an estimate against the truth (DESIGN section 3), and the mirror-solution flag."""

from __future__ import annotations

import numpy as np

from .geometry import bearing_deg, wrap_deg
from .problem import Problem

PARAMETERS = ("range", "bearing", "speed", "course")


def polar_state(x, problem: Problem) -> dict[str, float]:
    """Range (L) and true bearing (deg) from the middle sensor's assumed position at t = 0,
    speed (L/s) and course (deg); course is NaN for a zero velocity."""
    x = np.asarray(x, dtype=float)
    middle = problem.reference_frame()[0]
    offset = x[:2] - middle
    speed = float(np.hypot(x[2], x[3]))
    return {
        "range": float(np.hypot(*offset)),
        "bearing": float(bearing_deg(offset)),
        "speed": speed,
        "course": float(bearing_deg(x[2:])) if speed > 0.0 else float("nan"),
    }


def errors(x, truth, problem: Problem) -> dict[str, float]:
    """Signed errors, estimate minus truth: range (L), bearing (deg, wrapped to (-180, 180]),
    speed (L/s), course (deg, wrapped)."""
    est, true = polar_state(x, problem), polar_state(truth, problem)
    return {
        "range": est["range"] - true["range"],
        "bearing": wrap_deg(est["bearing"] - true["bearing"]),
        "speed": est["speed"] - true["speed"],
        "course": wrap_deg(est["course"] - true["course"]),
    }


def array_side(x, problem: Problem) -> int:
    """+1 if the position r(0) of ``x`` is to starboard of the assumed array axis at t = 0, else -1."""
    middle, _, normal, _ = problem.reference_frame()
    return 1 if float((np.asarray(x[:2], dtype=float) - middle) @ normal) >= 0.0 else -1


def is_mirror(x, problem: Problem) -> bool:
    """True when ``x`` lies on the other side of the array axis than the contact's known side."""
    return array_side(x, problem) != problem.side
