"""General bounds of eq. (4.8) through every solver, against an independent reference optimum.

Each case puts one or more built-in functionals (alone and mixed; lower, upper, equality,
arcs, an arc across north, the known side) on a geometry beyond figure 3 with the bound
*active* at the optimum: on the noise-free straight-array cases the unconstrained estimate is
the truth, so the bound is put a few percent (or degrees) off the truth; on the perturbed fig7
points it is put between the unconstrained estimate and the truth (both computed here by the
reference, see ``test_fig7_bounds_lie_between_the_unconstrained_estimate_and_the_truth``).

The reference (``tests/reference.py``) is a multi-start of scipy's trust-constr on residuals
and constraints written from scratch, polished by Newton on the KKT system; it is not one of
the solvers. Every constrained solver must reach success, a cost within COST_RTOL of it (or
lower: a point feasible within the front door's tolerance may sit just outside the bound),
feasibility, and first-order optimality (:func:`reference.first_order`); scipy-lsq must refuse.

Tolerances (next to the cases)

===================  ===========  ===============================================================
check                tolerance    why
===================  ===========  ===============================================================
cost                 1e-6 rel.    ``res.cost <= ref.cost (1 + 1e-6)``: the issue's "best cost
                                  (1e-6 relative)"; one-sided because a point feasible to 1e-6
                                  of the scale gains up to ``|mu| 1e-6 scale`` (measured: up to
                                  6e-6 relative at range_at(T_end) >= ...)
feasibility          1e-6         ``res.max_violation <= ctma.tolerances.FEASIBILITY_RTOL``
active set           1e-5 of the  ``reference.ON_BOUND``: IPOPT's barrier iterates stop inside a
                     scale        bound (measured: up to 1.1e-6 of the scale, fig7 course arc);
                                  a constraint farther inside counts as inactive
multiplier sign      1e-6         normalized ``mu |grad q| / |grad PI|``; upper >= 0, lower
                                  <= 0 in ``L = PI + sum mu q``; equality free
stationarity         0.1          ``|grad PI + G^T mu| / |grad PI|``. Not tighter: the reduced
                                  Hessian's condition number reaches 1e9 here (range_at(0) <=
                                  on port-side: a point 1.5e-7 L from the optimum shows 2.5e-2);
                                  it catches a wrong active set or an unconverged point
decrement            1e-8         ``0.5 g_Z^T H_Z^-1 g_Z / PI``, the cost a Newton step on the
                                  active surface would still gain: scale-free, and 100 times
                                  below the cost tolerance so that the cost check measures which
                                  minimum was found, not how far the iteration ran; with a
                                  positive definite reduced Hessian (a minimum, not a saddle);
                                  converged solvers measured <= 3e-10
===================  ===========  ===============================================================
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pytest

import constrained_tma as ctma
import reference
from catalogue import figure_scenario, near, solver_param, straight_scenario
from constrained_tma import Constraint, UserFunctional, bearing_at, course, offset_at, range_at, solvers, speed

COST_RTOL = 1e-6
FEASIBILITY_RTOL = ctma.tolerances.FEASIBILITY_RTOL


def _true(problem, truth, q) -> float:
    """The truth's value of functional q, from the reference's own formulas (angles in [0, 360))."""
    probe = Constraint(q, 0.0, 360.0) if getattr(q, "angular", False) else Constraint(q, 0.0, None)
    return reference.value(probe, problem, truth)


def _origin_distance(x):
    return float(np.hypot(x[0], x[1]))


def _origin_distance_hessian(x):
    r = np.hypot(x[0], x[1])
    H = np.zeros((4, 4))
    H[:2, :2] = (np.eye(2) - np.outer(x[:2], x[:2]) / r**2) / r
    return H


# A user-written functional (not a built-in): the distance of r(0) from the observer's position
# at t = 0 (the origin), with its own gradient and Hessian.
ORIGIN_DISTANCE = UserFunctional("origin distance", value=_origin_distance,
                                 gradient=lambda x: np.array([x[0], x[1], 0.0, 0.0]) / np.hypot(x[0], x[1]),
                                 hessian=_origin_distance_hessian, unit="L")


@dataclass(frozen=True)
class Case:
    """A geometry, and constraints built from the truth's values (``v(q)``) and T_end."""

    geometry: str                                   # a catalogue.STRAIGHT name, or "fig7-f1"
    constraints: Callable                           # (v, T) -> tuple of Constraint
    active: tuple                                   # labels active at the optimum
    known_side: bool = False


CASES = {
    # speed alone: upper, lower, equality
    "speed-upper": Case("port-side", lambda v, T: (Constraint(speed(), None, 0.8 * v(speed())),), ("speed",)),
    "speed-lower": Case("closing", lambda v, T: (Constraint(speed(), 1.2 * v(speed()), None),), ("speed",)),
    "speed-equality": Case("aft-crossing", lambda v, T: (Constraint(speed(), 1.1 * v(speed()), 1.1 * v(speed())),),
                           ("speed",)),
    # course arcs: the upper end active (truth 300); an arc across north, its lower end active (truth 315)
    "course-upper": Case("aft-crossing", lambda v, T: (Constraint(course(), 270.0, 295.0),), ("course",)),
    "course-across-north": Case("closing", lambda v, T: (Constraint(course(), 320.0, 10.0),), ("course",)),
    # range at the first and the last sample, upper and lower
    "range0-upper": Case("port-side", lambda v, T: (Constraint(range_at(0.0), None, 0.98 * v(range_at(0.0))),),
                         ("range_at(0)",)),
    "range0-lower": Case("short-range", lambda v, T: (Constraint(range_at(0.0), 1.02 * v(range_at(0.0)), None),),
                         ("range_at(0)",)),
    "rangeT-upper": Case("closing", lambda v, T: (Constraint(range_at(T), None, 0.98 * v(range_at(T)), label="R(T)"),),
                         ("R(T)",)),
    "rangeT-lower": Case("aft-crossing", lambda v, T: (Constraint(range_at(T), 1.02 * v(range_at(T)), None,
                                                                  label="R(T)"),), ("R(T)",)),
    # bearing arc across north (truth 330), lower end active: 0.5 deg off moves the optimum's
    # range from 40 to 46 L; 2 deg off (a stress case) to 83.5 L, at 11 times the true speed
    "bearing0-across-north": Case("port-side", lambda v, T: (Constraint(bearing_at(0.0), 330.5, 10.0),),
                                  ("bearing_at(0)",)),
    "bearing0-across-north-far": Case("port-side", lambda v, T: (Constraint(bearing_at(0.0), 332.0, 10.0),),
                                      ("bearing_at(0)",)),
    # offset from the axis: starboard, a lower bound (the mirror, at negative offset, is excluded);
    # port with the known side (inactive) and an upper bound farther to port
    "offsetT-lower": Case("short-range", lambda v, T: (Constraint(offset_at(T), 1.03 * v(offset_at(T)), None,
                                                                  label="offset(T)"),), ("offset(T)",)),
    "offsetT-port-known-side": Case("port-side", lambda v, T: (Constraint(offset_at(T), None, 1.03 * v(offset_at(T)),
                                                                          label="offset(T)"),),
                                    ("offset(T)",), known_side=True),
    # mixed
    "speed+course": Case("aft-crossing", lambda v, T: (Constraint(speed(), None, 0.9 * v(speed())),
                                                       Constraint(course(), 302.0, 320.0)), ("speed", "course")),
    "speed+range+known-side": Case("closing", lambda v, T: (Constraint(speed(), None, 0.9 * v(speed())),
                                                            Constraint(range_at(0.0), 1.01 * v(range_at(0.0)), None)),
                                   ("speed", "range_at(0)"), known_side=True),
    # a user-written functional (ipopt refuses it: no symbolic form)
    "user-upper": Case("closing", lambda v, T: (Constraint(ORIGIN_DISTANCE, None, 0.98 * v(ORIGIN_DISTANCE)),),
                       ("origin distance",)),
    # figure 7a's rotation (theta0 = 0.005, f_n = 1): PI ~ 1.1e4 at the unconstrained optimum, whose
    # speed is 0.01149, course 33.9, range 80.66 against the truth's 0.01, 45, 80
    "fig7-speed-upper": Case("fig7-f1", lambda v, T: (Constraint(speed(), None, 0.0107),), ("speed",),
                             known_side=True),
    "fig7-course+range": Case("fig7-f1", lambda v, T: (Constraint(course(), 40.0, 60.0),
                                                       Constraint(range_at(0.0), None, 80.2)),
                              ("course", "range_at(0)"), known_side=True),
}


@functools.lru_cache(maxsize=None)
def geometry(name: str):
    if name == "fig7-f1":
        return figure_scenario("rotation", 5e-3).realize(frequency=1.0)
    return straight_scenario(name).realize()


def build(case_id: str):
    case = CASES[case_id]
    realized = geometry(case.geometry)
    base, truth = realized.problem, realized.truth
    T = float(base.times[-1])
    problem = base.with_constraints(*case.constraints(lambda q: _true(base, truth, q), T))
    if case.known_side:
        problem = problem.with_known_side()
    return problem, truth


def starts(problem, truth):
    """The reference's starts: it may see the truth (it is a test tool, not a solver)."""
    return [truth, near(truth), problem.x0, reference.mirror(problem, truth)]


@functools.lru_cache(maxsize=None)
def reference_for(case_id: str):
    problem, truth = build(case_id)
    return problem, truth, reference.reference_optimum(problem, starts(problem, truth))


def start_for(problem, truth):
    """problem.x0 (the fix, v = 0), except with a positive speed lower bound (speed-lower,
    speed-equality): there v = 0 is infeasible with no usable speed gradient, and the straight
    problem held at a speed above the truth's has other local minima (as in
    test_solver_contract.start_for), so those cases start near the truth."""
    if problem.speed_bounds and problem.speed_bounds[0] > 0.0:
        return near(truth)
    return problem.x0


CONSTRAINED = [name for name in solvers.families() if name != "scipy-lsq"]   # a variant: its family with other defaults


# Each check raises its own exception type, and a non-success its status's, so that a strict
# xfail pins *how* a solver departs (``raises=``): another failure mode is a failure.
class Departure(AssertionError):
    """A solver's result failing one check of the catalogue."""


class Infeasible(Departure):
    pass


class AboveReference(Departure):
    pass


class NotFirstOrder(Departure):
    pass


STATUS = {s: type(f"Status{s.name.title().replace('_', '')}", (Departure,), {}) for s in ctma.Status if not s.success}

# Known departures: (solver, case) -> (exception it raises, reason). Measured on the working tree
# while the solvers were being rewritten for general bounds; see the report of that change.
KNOWN: dict[tuple[str, str], tuple[type, str]] = {}


# -- the cases themselves ----------------------------------------------------------------------------
@pytest.mark.parametrize("case_id", list(CASES))
def test_reference_is_feasible_optimal_and_the_bound_is_active(case_id):
    problem, truth, ref = reference_for(case_id)
    assert ref.check.ok, str(ref.check)
    assert set(ref.check.active) == set(CASES[case_id].active), str(ref.check)
    # the reference's own violation and the project's agree (both ~0 here)
    assert problem.max_violation(ref.x) <= 1e-10 and ref.check.max_violation <= 1e-10
    # the bound pulls: the unconstrained estimate violates it (on straight arrays, the truth)
    unconstrained = truth if CASES[case_id].geometry != "fig7-f1" else fig7_unconstrained()
    assert reference.max_violation(problem, unconstrained) > 1e-3


@functools.lru_cache(maxsize=None)
def fig7_unconstrained():
    realized = geometry("fig7-f1")
    problem = realized.problem
    return reference.reference_optimum(problem, starts(problem, realized.truth)).x


def test_fig7_bounds_lie_between_the_unconstrained_estimate_and_the_truth():
    realized = geometry("fig7-f1")
    x_hat, truth = fig7_unconstrained(), realized.truth
    for case_id in ("fig7-speed-upper", "fig7-course+range"):
        problem, _ = build(case_id)
        for c in problem.constraints:
            if c.label == "known side":
                continue
            assert reference.violation(c, problem, x_hat) > 0.0, (case_id, c.label)
            assert reference.violation(c, problem, truth) == 0.0, (case_id, c.label)


def test_first_order_check_catches_a_wrong_sign_a_wrong_point_and_an_interior_point():
    """The checker itself: at the speed-upper optimum it passes; the same point against a
    *lower* bound at the same speed has the wrong multiplier sign; a point moved along the
    bound (velocity turned 0.5 deg, speed kept) is not stationary; a point just inside the
    bound has no active set and a full gradient."""
    problem, truth, ref = reference_for("speed-upper")
    assert ref.check.ok and ref.check.normalized["speed"] > 0.0
    s_max = problem.speed_bounds[1]
    flipped = problem.with_constraints(Constraint(speed(), s_max, None))
    check = reference.first_order(flipped, ref.x)
    assert check.wrong_signs == ["speed"] and not check.ok
    c, s = np.cos(np.radians(0.5)), np.sin(np.radians(0.5))
    turned = np.concatenate([ref.x[:2], [c * ref.x[2] + s * ref.x[3], -s * ref.x[2] + c * ref.x[3]]])
    check = reference.first_order(problem, turned)
    assert check.active == {"speed": "upper"} and check.decrement > reference.DECREMENT and not check.ok
    inside = np.concatenate([ref.x[:2], 0.999 * ref.x[2:]])
    check = reference.first_order(problem, inside)
    assert check.active == {} and not check.ok


def test_reference_residuals_are_the_problems():
    """Own delay model (reference_formulas) against Problem.residuals / jacobian, and the
    assumed sensors against DESIGN section 3's straight array."""
    from catalogue import STRAIGHT

    for name in ("port-side", "closing"):
        g = STRAIGHT[name]
        sensors = reference.straight_sensors(geometry(name).problem.times, 0.01, g["heading"])
        np.testing.assert_allclose(geometry(name).problem.sensors, sensors, rtol=0, atol=1e-12)
    for name in ("port-side", "fig7-f1"):
        problem = geometry(name).problem
        x = geometry(name).truth + np.array([0.7, -0.4, 0.002, -0.001])
        np.testing.assert_allclose(reference.residuals(problem, x), problem.residuals(x), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(reference.jacobian(problem, x), problem.jacobian(x), rtol=1e-9,
                                   atol=1e-9 * np.max(np.abs(problem.jacobian(x))))


USER_CASES = [case_id for case_id, case in CASES.items() if "user" in case_id]
PARAMS = [solver_param(name, case_id, known=KNOWN.get((name, case_id), (None, None))[1],
                       raises=KNOWN.get((name, case_id), (None, None))[0])
          for name in CONSTRAINED for case_id in CASES if not (name == "ipopt" and case_id in USER_CASES)]


@pytest.mark.parametrize("solver, case_id", PARAMS)
def test_every_solver_reaches_the_reference_optimum(solver, case_id):
    problem, truth, ref = reference_for(case_id)
    res = ctma.solve(problem, solver, x0=start_for(problem, truth))
    if not res.success:
        raise STATUS[res.status](f"{res.message}, {res.iterations} iterations, cost {res.cost:.8g} "
                                 f"against the reference {ref.cost:.8g}")
    if not res.max_violation <= FEASIBILITY_RTOL:
        raise Infeasible(f"max violation {res.max_violation:.2e}: {res.extras.get('violations')}")
    assert set(res.extras["violations"]) == {c.label for c in problem.constraints}
    gap = (res.cost - ref.cost) / ref.cost
    if not gap <= COST_RTOL:
        raise AboveReference(f"cost gap {gap:.2e} over the reference {ref.cost:.8g}")
    check = reference.first_order(problem, res.x)
    if not check.ok:
        raise NotFirstOrder(str(check))


@pytest.mark.parametrize("case_id", USER_CASES)
def test_ipopt_refuses_a_user_functional_naming_it(case_id):
    if not solvers.is_installed("ipopt"):
        pytest.skip("ipopt is not installed: pip install casadi")
    problem, _ = build(case_id)
    with pytest.raises(ValueError, match="origin distance"):
        ctma.solve(problem, "ipopt")


@pytest.mark.parametrize("case_id", list(CASES))
def test_scipy_lsq_refuses_every_constraint(case_id):
    if not solvers.is_installed("scipy-lsq"):
        pytest.skip("scipy-lsq is not installed: pip install scipy")
    problem, _ = build(case_id)
    with pytest.raises(ValueError, match=re.escape(str(problem.constraints[0].q.name))):
        ctma.solve(problem, "scipy-lsq")


@pytest.mark.parametrize("case_id", ["speed+course", "speed+range+known-side", "bearing0-across-north",
                                     "offsetT-port-known-side", "rangeT-lower", "fig7-course+range"])
def test_reference_functionals_agree_with_the_project(case_id):
    """The reference's formulas (values, gradients, violations, scales) against the constraints
    module's, at random states: two independent writings of DESIGN section 5.1."""
    problem, truth = build(case_id)
    rng = np.random.default_rng(11)
    for x in [truth + rng.normal(size=4) * np.array([2.0, 2.0, 0.003, 0.003]) for _ in range(5)]:
        for c, b in zip(problem.constraints, problem.bounds):
            mine = reference.value(c, problem, x)
            if reference.angular(c):
                assert abs((b.value(x) - mine + 180.0) % 360.0 - 180.0) < 1e-9
            else:
                assert b.value(x) == pytest.approx(mine, rel=1e-12, abs=1e-12)
            np.testing.assert_allclose(b.q.gradient(x), reference.gradient(c, problem, x), rtol=1e-10, atol=1e-14)
            np.testing.assert_allclose(b.q.hessian(x), reference.hessian(c, problem, x), rtol=1e-8, atol=1e-12)
            assert b.violation(x) == pytest.approx(reference.violation(c, problem, x), rel=1e-9, abs=1e-12)
            assert b.scale == reference.scale(c)
        assert problem.max_violation(x) == pytest.approx(reference.max_violation(problem, x), rel=1e-9, abs=1e-15)


def test_reference_equality_optimum_is_the_global_one_of_a_course_scan():
    """Speed held at S: ``v = S unit(c)`` leaves (r(0), c); a scan of c every 2 deg, with r(0)
    fitted at each (scipy least_squares on the reference residuals, warm-started along the scan
    and from the fix), then a joint refinement at the best c, must find no lower cost than the
    reference's multi-start: a check of the reference by a different formulation."""
    from scipy.optimize import least_squares

    problem, truth, ref = reference_for("speed-equality")
    S = problem.speed_bounds[0]

    def state(r0, c):
        return np.array([r0[0], r0[1], S * np.sin(np.radians(c)), S * np.cos(np.radians(c))])

    best, r0 = (np.inf, None), problem.x0[:2]
    for c in np.arange(0.0, 360.0, 2.0):
        fits = [least_squares(lambda r: reference.residuals(problem, state(r, c)), start, method="lm")
                for start in (r0, problem.x0[:2])]
        fit = min(fits, key=lambda f: f.cost)
        r0 = fit.x
        if 2.0 * fit.cost < best[0]:
            best = (2.0 * fit.cost, (fit.x, c))
    r0, c = best[1]
    joint = least_squares(lambda z: reference.residuals(problem, state(z[:2], z[2])), [*r0, c], method="lm",
                          xtol=1e-15, ftol=1e-15, gtol=1e-15)
    scanned = 2.0 * joint.cost
    assert scanned >= ref.cost * (1 - 1e-9), (scanned, ref.cost)
    assert scanned <= ref.cost * (1 + 1e-9), (scanned, ref.cost)


# -- slow: more of the figure-7a grid ----------------------------------------------------------------
FIG7_GRID = (0.25, 2.0, 5.0, 8.0)


@functools.lru_cache(maxsize=None)
def fig7_grid_case(frequency: float):
    """fig7 at f_n with the speed bound half-way from the unconstrained estimate to the truth
    (an upper bound where the estimate is fast, a lower one where slow), plus the known side."""
    realized = figure_scenario("rotation", 5e-3).realize(frequency=frequency)
    base, truth = realized.problem, realized.truth
    x_hat = reference.reference_optimum(base, starts(base, truth)).x
    s_hat, s_true = float(np.hypot(*x_hat[2:])), float(np.hypot(*truth[2:]))
    middle = 0.5 * (s_hat + s_true)
    bound = Constraint(speed(), None, middle) if s_hat > s_true else Constraint(speed(), middle, None)
    problem = base.with_constraints(bound).with_known_side()
    return problem, truth, reference.reference_optimum(problem, starts(problem, truth))


@pytest.mark.slow
@pytest.mark.parametrize("solver, frequency", [solver_param(name, f) for name in CONSTRAINED for f in FIG7_GRID])
def test_fig7_grid_speed_bound_half_way(solver, frequency):
    problem, truth, ref = fig7_grid_case(frequency)
    assert "speed" in ref.check.active, str(ref.check)
    res = ctma.solve(problem, solver, x0=start_for(problem, truth))
    assert res.success, res.message
    assert res.max_violation <= FEASIBILITY_RTOL
    assert (res.cost - ref.cost) / ref.cost <= COST_RTOL
    check = reference.first_order(problem, res.x)
    assert check.ok, str(check)
