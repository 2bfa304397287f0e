"""One catalogue of cases for every solver, and the tolerances next to it.

Straight-array cases: noise-free, true and assumed arrays straight, so the truth is the
exact zero-residual minimizer. Perturbed cases: points of the figure 6 and 7 grids, where
the constrained optimum is not the truth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import constrained_tma as ctma
from constrained_tma import solvers

# Geometries beyond the paper's figure 3: off-broadside bearings, crossing and closing
# courses, port side, several ranges and sample counts. Bearings are true (clockwise from
# north) from the middle sensor; the observer heading is given per case.
STRAIGHT = {
    "paper-fig3": dict(range=80.0, bearing_deg=135.0, speed=0.01, course_deg=45.0, heading=45.0, samples=100, interval=6.0),
    "forward-quarter": dict(range=50.0, bearing_deg=100.0, speed=0.01, course_deg=45.0, heading=45.0, samples=80, interval=6.0),
    "aft-crossing": dict(range=30.0, bearing_deg=170.0, speed=0.02, course_deg=300.0, heading=45.0, samples=60, interval=6.0),
    "closing": dict(range=60.0, bearing_deg=135.0, speed=0.015, course_deg=315.0, heading=45.0, samples=40, interval=10.0),
    "port-side": dict(range=40.0, bearing_deg=330.0, speed=0.015, course_deg=90.0, heading=0.0, samples=50, interval=8.0),
    "short-range": dict(range=20.0, bearing_deg=80.0, speed=0.012, course_deg=180.0, heading=350.0, samples=30, interval=10.0),
    "forward-60": dict(range=80.0, bearing_deg=60.0, speed=0.01, course_deg=45.0, heading=45.0, samples=100, interval=6.0),
}

# Speed-bound settings for the straight-array cases, as multiples of the true speed.
BOUNDS = {"equality": (1.0, 1.0), "inequality": (0.0, 3.0), "upper": (0.0, 1.0), "lower": (1.0, 3.0),
          "band": (0.5, 2.0)}

# Relative accuracy of the noise-free straight-array recovery (issue: 1e-6 in position and velocity).
RECOVERY_RTOL = 1e-6
# Jacobian against central finite differences.
JACOBIAN_RTOL = 1e-6


def straight_scenario(name: str, **overrides) -> ctma.Scenario:
    g = {**STRAIGHT[name], **overrides}
    return ctma.Scenario.from_dict({
        "name": name,
        "observer": {"speed": 0.01, "heading_deg": g["heading"]},
        "contact": {k: g[k] for k in ("range", "bearing_deg", "speed", "course_deg")},
        "sampling": {"samples": g["samples"], "interval_s": g["interval"]},
    }, source=f"<catalogue {name}>")


def figure_scenario(model: str, amplitude: float) -> ctma.Scenario:
    """The fig6 scenario with another perturbation model (fig7 is rotation, theta0 = 0.005)."""
    data = ctma.load_scenario("fig6").to_dict()
    data["perturbation"] = {**data["perturbation"], "model": model, "amplitude": amplitude}
    return ctma.Scenario.from_dict(data, source=f"<fig6 {model} {amplitude}>")


def straight_problems(name: str):
    """The case and its Problem per mode: unconstrained and each of BOUNDS about the true speed."""
    case = straight_scenario(name).realize()
    speed = case.problem.speed(case.truth)
    problems = {"unconstrained": case.problem}
    problems.update({mode: case.problem.with_speed_bounds(lo * speed, hi * speed) for mode, (lo, hi) in BOUNDS.items()})
    return case, problems


def near(truth) -> np.ndarray:
    """A start off the truth: position 2% out, velocity turned 20 deg and 20% fast."""
    c, s = np.cos(np.radians(20.0)), np.sin(np.radians(20.0))
    v = 1.2 * np.array([c * truth[2] + s * truth[3], -s * truth[2] + c * truth[3]])
    return np.concatenate([1.02 * np.asarray(truth[:2]), v])


def recovered(x, truth, rtol: float = RECOVERY_RTOL) -> bool:
    """Position and velocity each within ``rtol`` of the truth, relative to their own norms."""
    x, truth = np.asarray(x), np.asarray(truth)
    return bool(np.linalg.norm(x[:2] - truth[:2]) <= rtol * np.linalg.norm(truth[:2])
                and np.linalg.norm(x[2:] - truth[2:]) <= rtol * np.linalg.norm(truth[2:]))


def mirror_of(truth, heading_deg: float) -> np.ndarray:
    """The truth reflected across the observer's straight track (through the origin, heading
    clockwise from north): a straight array measures the same angles from both sides of its
    axis, so this is the other zero-residual point of a straight-array case."""
    d = np.array([np.sin(np.radians(heading_deg)), np.cos(np.radians(heading_deg))])
    reflect = 2.0 * np.outer(d, d) - np.eye(2)
    return np.concatenate([reflect @ np.asarray(truth[:2]), reflect @ np.asarray(truth[2:])])


# A success within this of the truth but not within RECOVERY_RTOL "stops short" of it (the
# largest measured: ipopt, 2.4e-4 at forward-60 "lower" from near the truth).
SHORT_RTOL = 1e-3


class Departure(AssertionError):
    """A straight-array result departing from the truth; each kind its own type so that a
    strict xfail pins *how* a solver departs (``raises=``) and another departure fails."""


class Unsuccessful(Departure):
    """A non-success status."""


class AtMirror(Departure):
    """A success at the mirror of the truth (:func:`mirror_of`)."""


class StopsShort(Departure):
    """A success off the truth by more than RECOVERY_RTOL and at most SHORT_RTOL."""


class ElsewhereMinimum(Departure):
    """A success at another point (neither the truth, nor short of it, nor its mirror)."""


def relative_error(x, truth) -> float:
    """The larger of the position and velocity errors, each relative to the truth's norm."""
    x, truth = np.asarray(x), np.asarray(truth)
    return float(max(np.linalg.norm(x[:2] - truth[:2]) / np.linalg.norm(truth[:2]),
                     np.linalg.norm(x[2:] - truth[2:]) / np.linalg.norm(truth[2:])))


def assert_recovers(res, truth, heading_deg: float) -> None:
    """Success at the truth to RECOVERY_RTOL, else the :class:`Departure` naming how it fails."""
    if not res.success:
        raise Unsuccessful(f"{res.status.name}: {res.message}")
    if recovered(res.x, truth):
        return
    error = relative_error(res.x, truth)
    if recovered(res.x, mirror_of(truth, heading_deg)):
        raise AtMirror(f"success at the mirror of the truth (relative error {error:.1e})")
    if error <= SHORT_RTOL:
        raise StopsShort(f"success {error:.1e} relative off the truth")
    raise ElsewhereMinimum(f"success {error:.1e} relative off the truth, cost {res.cost:.3e}")


def solver_param(name: str, *values, known: str | None = None, raises=None, **kwargs):
    """A pytest param for one solver: skipped with the install hint when the solver is not
    installed (never silently absent), a strict xfail with ``known`` as its reason (and, with
    ``raises``, only that exception type counts as the expected failure)."""
    marks = []
    if not solvers.is_installed(name):
        hint = solvers.REGISTRY[name][3]
        marks.append(pytest.mark.skip(reason=f"solver {name!r} is not installed: pip install {hint}"))
    if known:
        marks.append(pytest.mark.xfail(strict=True, reason=known, raises=raises))
    return pytest.param(name, *values, marks=marks, id="-".join(str(v) for v in (name, *values)), **kwargs)


# -- rank-deficient by construction (tests/test_rank.py, benchmarks/rank_margin.py) ----------------
def one_time(samples: int = 100, index: int = 10, seed: int = 1, at=None):
    """fig8's realization with every sample at its sample ``index`` (or sample k at fig8's
    sample ``at[k]``): the sensors and noise-free delays there, fresh noise of fig8's level
    (``seed``). Returns (problem, truth). At one time the data see only r(0) + v t: the
    Jacobian's velocity columns are t times its position columns (zero at t = 0)."""
    case = ctma.load_scenario("fig8").realize(seed=0)
    p = case.problem
    at = np.full(samples, index) if at is None else np.asarray(at)
    delays = p.delays[at] + np.random.default_rng(seed).normal(0.0, 5e-5, size=(at.size, 2))
    problem = ctma.Problem(times=p.times[at], delays=delays, sensors=p.sensors[at], sigma=p.sigma,
                           sound_speed=p.sound_speed, side=p.side)
    return problem, case.truth


def fixing(truth, course: bool = True) -> tuple:
    """Equalities at the truth's speed and (``course``) its course: together they fix v."""
    speed = float(np.hypot(truth[2], truth[3]))
    out = [ctma.Constraint(ctma.speed(), speed, speed)]
    if course:
        heading = math.degrees(math.atan2(truth[2], truth[3])) % 360.0
        out.append(ctma.Constraint(ctma.course(), heading, heading))
    return tuple(out)
