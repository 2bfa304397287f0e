"""Errors of an estimate against the truth (DESIGN section 3), the mirror flag and reflection
(DESIGN section 5.2).

Mirror solutions
    With a collinear assumed array whose axis is one line over the whole window (a straight
    observer track), reflecting the contact track across that line leaves every modelled delay
    unchanged: the problem has two equal minima and the known side of the contact (the
    Problem's ``side``) chooses one. :func:`errors` evaluates an estimate on the known side:
    an exact mirror is reflected back before its errors are taken (the harness still counts it
    as a mirror through :func:`is_mirror`). For an assumed array that is not collinear on one
    line the reflection is no symmetry and nothing is reflected.
"""

from __future__ import annotations

import numpy as np

from .model.covariance import POLAR
from .model.geometry import bearing_deg, wrap_deg
from .model.problem import Problem

PARAMETERS = POLAR
# Sensors within this distance (in L) of the t = 0 axis line count as collinear on it.
COLLINEAR_ATOL = 1e-9


def polar_state(x, problem: Problem, at: float = 0.0) -> dict[str, float]:
    """Range (L) and true bearing (deg) of ``r(at) = r(0) + at v`` from the middle sensor's
    assumed position at sample time ``at`` (default t = 0, DESIGN section 3), speed (L/s) and
    course (deg); course is NaN for a zero velocity."""
    x = np.asarray(x, dtype=float)
    k = problem.sample_index(at, what="at")
    offset = x[:2] + problem.times[k] * x[2:] - problem.sensors[k, 1]
    speed = float(np.hypot(x[2], x[3]))
    return {
        "range": float(np.hypot(*offset)),
        "bearing": float(bearing_deg(offset)),
        "speed": speed,
        "course": float(bearing_deg(x[2:])) if speed > 0.0 else float("nan"),
    }


def mirror_symmetric(problem: Problem) -> bool:
    """True when every assumed sensor, at every sample, lies on the t = 0 array axis line: the
    mirror reflection across it is then an exact symmetry of the modelled delays."""
    middle, _, normal, _ = problem.reference_frame()
    return bool(np.max(np.abs((problem.sensors - middle) @ normal)) <= COLLINEAR_ATOL)


def reflect(x, problem: Problem) -> np.ndarray:
    """The mirror state: r(0) reflected across the t = 0 array axis line, v reflected as a
    direction, so that the whole track ``r(t)`` is reflected."""
    x = np.asarray(x, dtype=float)
    middle, _, normal, _ = problem.reference_frame()
    d = x[:2] - middle
    return np.concatenate([middle + d - 2.0 * (d @ normal) * normal, x[2:] - 2.0 * (x[2:] @ normal) * normal])


def known_side_state(x, problem: Problem) -> np.ndarray:
    """``x`` on the known side: reflected back if it is an exact mirror (collinear assumed
    array), unchanged otherwise."""
    if is_mirror(x, problem) and mirror_symmetric(problem):
        return reflect(x, problem)
    return np.asarray(x, dtype=float)


def errors(x, truth, problem: Problem, at: float = 0.0, known_side: bool = True) -> dict[str, float]:
    """Signed errors, estimate minus truth: range (L), bearing (deg, wrapped to (-180, 180]),
    speed (L/s), course (deg, wrapped); range and bearing of ``r(at)`` from the middle sensor's
    assumed position at sample time ``at`` (default 0). With ``known_side`` (default) an exact
    mirror estimate is reflected back first (module docstring)."""
    if known_side:
        x = known_side_state(x, problem)
    return polar_errors(polar_state(x, problem, at), polar_state(truth, problem, at))


def polar_errors(est: dict, true: dict) -> dict[str, float]:
    """Signed errors between two :func:`polar_state` dicts, estimate minus truth (angles wrapped
    to (-180, 180]): what :func:`errors` returns, for callers that have the polar states."""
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
