"""Starts for a multi-start solve (``ctma.solve(problem, solver, starts=K)``): which states, in order.

The list, cut at K (``starts=1`` is the fix alone, the paper's start):

1. the fix (``problem.x0``, eqs. 3.1-3.2; or the caller's ``x0``);
2. where the Problem has constraints, the *anchor*: the unconstrained estimate the front door
   computes (one ``gauss-newton`` solve without constraints); with a speed bound that it
   violates, instead of it, its velocity rescaled onto that bound and turned by ``+-BRANCH_DEG``:
   the two course branches where the speed circle crosses the unconstrained cost's valley (on
   figure 8's equality mode the wrong minima are such a branch, about 7 deg of course from the
   best);
3. the fix's mirror across the array axis at t = 0 (through sensors 1 and 3), where no
   constraint fixes the side (no ``offset_at`` functional);
4. seeded spreads about the anchor (else the fix): range scaled by ``exp(0.2 N)``, bearing turned
   by ``3 N`` deg, each velocity component moved by ``0.3 S N`` (S: the speed bound, else the
   anchor's speed, else the observer's), N standard normal from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["BRANCH_DEG", "MAX_STARTS", "mirror", "start_points", "starts_reason"]

BRANCH_DEG = 8.0    # the course branches' turn (module docstring, item 2)
MAX_STARTS = 1000   # the most starts a solve takes


def starts_reason(value) -> str | None:
    """Why ``value`` is not a number of starts (an integer from 1 to :data:`MAX_STARTS`), or None."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        return f"expected an integer from 1 to {MAX_STARTS}, got {type(value).__name__}"
    if not 1 <= value <= MAX_STARTS:
        return f"expected an integer from 1 to {MAX_STARTS}"
    return None


def mirror(problem, x) -> np.ndarray:
    """``x`` reflected across the assumed array axis at t = 0 (through sensors 1 and 3)."""
    a1, _, a3 = problem.sensors[0]
    axis = (a1 - a3) / np.linalg.norm(a1 - a3)
    reflect = 2.0 * np.outer(axis, axis) - np.eye(2)
    x = np.asarray(x, dtype=float)
    return np.concatenate([a3 + reflect @ (x[:2] - a3), reflect @ x[2:]])


def _turned(v, degrees: float) -> np.ndarray:
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])   # clockwise: the course grows


def _branches(problem, anchor) -> list[np.ndarray]:
    """The anchor's velocity rescaled onto the speed bound it violates, turned both ways."""
    bounds = problem.speed_bounds
    speed = float(np.hypot(*anchor[2:]))
    if not bounds or speed == 0.0:
        return []
    low, high = bounds
    target = low if speed < low else high if speed > high else None
    if target is None or target <= 0.0:
        return []
    v = anchor[2:] * (target / speed)
    return [np.concatenate([anchor[:2], _turned(v, sign * BRANCH_DEG)]) for sign in (1.0, -1.0)]


def _side_known(problem) -> bool:
    return any(str(getattr(c.q, "name", "")).startswith("offset_at") for c in problem.constraints)


def _reference_speed(problem, center) -> float:
    """S of the spreads: the speed bound's upper side, else the centre's speed, else the observer's
    (its middle sensor's mean speed over the window)."""
    bounds = problem.speed_bounds
    if bounds and math.isfinite(bounds[1]) and bounds[1] > 0.0:
        return float(bounds[1])
    speed = float(np.hypot(*center[2:]))
    if speed > 0.0:
        return speed
    moved = float(np.hypot(*(problem.sensors[-1][1] - problem.sensors[0][1])))
    return moved / max(float(problem.times[-1] - problem.times[0]), 1e-300)


def _spread(problem, center, rng) -> np.ndarray:
    """A seeded spread about ``center`` (module docstring, item 4)."""
    middle = problem.sensors[0][1]
    offset = (center[:2] - middle) * math.exp(0.2 * rng.standard_normal())
    position = middle + _turned(offset, 3.0 * rng.standard_normal())
    return np.concatenate([position, center[2:] + 0.3 * _reference_speed(problem, center) * rng.standard_normal(2)])


def start_points(problem, count: int, x0=None, anchor=None, seed: int = 0) -> list[np.ndarray]:
    """The first ``count`` starts of the module docstring's list (``x0``: the fix; ``anchor``: the
    unconstrained estimate, where the caller has one), each a finite state."""
    fix = problem.x0 if x0 is None else np.asarray(x0, dtype=float)
    starts = [fix]
    if anchor is not None and np.all(np.isfinite(anchor)):
        anchor = np.asarray(anchor, dtype=float)
        starts += _branches(problem, anchor) or [anchor]
    if not _side_known(problem):
        starts.append(mirror(problem, fix))
    rng = np.random.default_rng(seed)
    center = anchor if anchor is not None and np.all(np.isfinite(anchor)) else fix
    while len(starts) < count:
        point = _spread(problem, center, rng)
        if np.all(np.isfinite(point)):
            starts.append(point)
    return [np.array(s, dtype=float) for s in starts[:count]]
