"""A new functional kind written in this one file, and every constrained solver honouring it.

The kind is the *range rate* at a sample time, ``q = p . v / |p|`` with ``p = r(t) - a_2(t)``
(the contact's position relative to the middle sensor's assumed position) and v the contact's
velocity: a function of the affine map ``u = (p, v) = M x - c`` (M 4 x 4), not of a planar u, so
it has no compiled kernel in the Gauss-Newton loop (which calls it back in Python and says so in
``extras["callbacks"]``), no cone, and as its NLP form the value itself over its scale
(:class:`~constrained_tma.model.functionals.ValueForm`, written once for numpy and CasADi), which
``ipopt`` takes as a symbolic row. ``docs/constraints.md`` shows the same example.

The reference is independent of it: the range rate written again straight from x, the sample
time and the sensor (not through M and c), as a user-written functional in the problem handed to
``tests/reference.py``'s multi-start of trust-constr (with its Newton polish and first-order check).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

import constrained_tma as ctma
import reference
from catalogue import figure_scenario, near, straight_scenario
from constrained_tma import Constraint, UserFunctional, solvers, speed
from constrained_tma.model.constraints import Functional
from constrained_tma.model.functionals import Kind, ValueForm


# -- the new kind: everything solvers need of it --------------------------------------------------
class RangeRate(Kind):
    """``q(p, v) = p . v / |p|`` (L/s), singular at ``p = 0``."""

    def value(self, u, q):
        p, v = u[:2], u[2:]
        return float(p @ v) / math.hypot(p[0], p[1])

    def expression(self, u, ops):
        """The value on numpy floats or CasADi symbols (its NLP row, through ValueForm)."""
        return (u[0] * u[2] + u[1] * u[3]) / ops.sqrt(u[0] * u[0] + u[1] * u[1])

    def gradient(self, u, q):
        p, v = u[:2], u[2:]
        r = math.hypot(p[0], p[1])
        if r == 0.0:
            return np.full(4, np.nan)
        return np.concatenate([v / r - float(p @ v) * p / r**3, p / r])

    def hessian(self, u, q):
        p, v = u[:2], u[2:]
        r = math.hypot(p[0], p[1])
        if r == 0.0:
            return np.full((4, 4), np.nan)
        s = float(p @ v)
        pp = (-(np.outer(v, p) + np.outer(p, v)) - s * np.eye(2)) / r**3 + 3.0 * s * np.outer(p, p) / r**5
        pv = np.eye(2) / r - np.outer(p, p) / r**3     # d2q / dp dv
        return np.block([[pp, pv], [pv.T, np.zeros((2, 2))]])

    def form(self, bound):
        return FORM


RANGE_RATE = RangeRate("range-rate")
FORM = ValueForm(RANGE_RATE, size=4)


def _relative_state(problem, k):
    """``u = (r(t_k) - a_2(t_k), v)``: ``M = [[I, t_k I], [0, I]]``, ``c = (a_2(t_k), 0)``."""
    t = float(problem.times[k])
    matrix = np.block([[np.eye(2), t * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])
    return matrix, np.concatenate([problem.sensors[k][1], [0.0, 0.0]])


def range_rate_at(t: float = 0.0) -> Functional:
    """The range rate (L/s) of the contact from the middle sensor's assumed position at sample time t."""
    return Functional(f"range_rate_at({t:g})", RANGE_RATE, "L/s", time=float(t), scale_floor=1e-12,
                      affine=_relative_state)


# -- the independent reference ------------------------------------------------------------------
def independent(problem, t: float) -> UserFunctional:
    """The range rate from x directly (position at t, middle sensor, velocity), its gradient by
    hand in x and its Hessian by central differences of that gradient: nothing of the kind above."""
    k = int(np.argmin(np.abs(problem.times - t)))
    time, sensor = float(problem.times[k]), problem.sensors[k][1]

    def parts(x):
        d = np.array([x[0] + time * x[2] - sensor[0], x[1] + time * x[3] - sensor[1]])
        return d, np.asarray(x[2:], dtype=float), math.sqrt(d[0] * d[0] + d[1] * d[1])

    def value(x):
        d, v, length = parts(x)
        return float(d[0] * v[0] + d[1] * v[1]) / length

    def gradient(x):
        d, v, length = parts(x)
        by_position = v / length - float(d @ v) * d / length**3
        return np.concatenate([by_position, time * by_position + d / length])

    steps = np.array([1e-3, 1e-3, 1e-7, 1e-7])

    def hessian(x):
        x = np.asarray(x, dtype=float)
        h = np.column_stack([(gradient(x + e) - gradient(x - e)) / (2.0 * e[i]) for i, e in enumerate(np.diag(steps))])
        return 0.5 * (h + h.T)

    return UserFunctional(f"range rate at {t:g} (independent)", value=value, gradient=gradient, hessian=hessian,
                          unit="L/s", scale=1e-12)


# Cases: (geometry, constraints from the truth's range rate v_t and speed S, labels active). The
# straight arrays are noise-free: a bound that cuts the truth off is active. "fig7" is the paper's
# rotated array, where the estimate held at 1.2 times the true speed has a range rate of 0.004 L/s
# against the truth's 0.
CASES = {
    "upper": ("forward-quarter", lambda T, v, s: [(0.0, None, 0.8 * v(0.0))], ["rr"]),
    "lower": ("closing", lambda T, v, s: [(T, 0.9 * v(T), None)], ["rr"]),
    "band+speed": ("port-side", lambda T, v, s: [(0.0, 0.9 * v(0.0), 0.7 * v(0.0)), ("speed", None, 0.9 * s)],
                   ["rr", "speed"]),
    "fig7": ("fig7", lambda T, v, s: [(0.0, -1e-3, 1e-3), ("speed", 1.2 * s, 1.2 * s)], ["rr", "speed"]),
}


def _realize(geometry):
    if geometry == "fig7":
        return figure_scenario("rotation", 5e-3).realize(frequency=1.0)
    return straight_scenario(geometry).realize()


@functools.lru_cache(maxsize=None)
def case(name: str):
    """``(problem with the new kind, the reference problem, truth, the reference optimum)``."""
    geometry, make, active = CASES[name]
    realized = _realize(geometry)
    base, truth = realized.problem.with_constraints(), realized.truth
    T = float(base.times[-1])

    def truth_rate(t):
        return independent(base, t).value(truth)

    specs = make(T, truth_rate, float(np.hypot(*truth[2:])))
    ours, theirs = [], []
    for spec in specs:
        if spec[0] == "speed":
            ours.append(Constraint(speed(), spec[1], spec[2]))
            theirs.append(Constraint(speed(), spec[1], spec[2]))
            continue
        t, lo, hi = spec
        lo, hi = sorted((lo, hi)) if lo is not None and hi is not None else (lo, hi)
        ours.append(Constraint(range_rate_at(t), lo, hi, label="rr"))
        theirs.append(Constraint(independent(base, t), lo, hi, label="rr"))
    problem, reference_problem = base.with_constraints(*ours), base.with_constraints(*theirs)
    starts = [truth, near(truth), base.x0, reference.mirror(base, truth)]
    return problem, reference_problem, truth, reference.reference_optimum(reference_problem, starts)


def test_the_kind_agrees_with_the_independent_formula_and_its_differences():
    problem, reference_problem, truth, _ = case("band+speed")
    mine, theirs = problem.bounds[0].q, reference_problem.bounds[0].q
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = truth + rng.normal(size=4) * np.array([2.0, 2.0, 2e-3, 2e-3])
        assert mine.value(x) == pytest.approx(theirs.value(x), rel=1e-12, abs=1e-15)
        # The gradients are two closed forms (in u and M, and in x): to round-off. The Hessian
        # against central differences of the gradient: their truncation error, O(h^2) relative.
        np.testing.assert_allclose(mine.gradient(x), theirs.gradient(x), rtol=1e-12, atol=1e-15)
        hessian = theirs.hessian(x)
        np.testing.assert_allclose(mine.hessian(x), hessian, rtol=1e-5, atol=1e-6 * np.abs(hessian).max())
    # The NLP row, on CasADi symbols, is the value over the scale.
    casadi = pytest.importorskip("casadi")
    bound = problem.bounds[0]
    u = casadi.SX.sym("u", 4)
    row = casadi.Function("row", [u], FORM.values([u[i] for i in range(4)], [1.0 / bound.scale], casadi))
    x = truth + 0.5
    assert float(row(bound.q.affine(x))) == pytest.approx(bound.value(x) / bound.scale, rel=1e-12)


@pytest.mark.parametrize("name", list(CASES))
def test_the_reference_is_first_order_with_the_bounds_active(name):
    _, reference_problem, truth, ref = case(name)
    assert ref.check.ok, str(ref.check)
    assert set(ref.check.active) == set(CASES[name][2]), str(ref.check)


CONSTRAINED = [name for name in solvers.families() if name != "scipy-lsq"]   # a variant: its family with other defaults


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("solver", CONSTRAINED)
def test_every_constrained_solver_honours_the_new_kind(solver, name):
    problem, _, truth, ref = case(name)
    x0 = near(truth) if problem.speed_bounds and problem.speed_bounds[0] > 0.0 else problem.x0
    res = ctma.solve(problem, solver, x0=x0)
    assert res.success, f"{res.message} after {res.iterations} iterations, cost {res.cost:.10g} ({ref.cost:.10g})"
    assert res.max_violation <= ctma.tolerances.FEASIBILITY_RTOL, res.extras.get("violations")
    assert (res.cost - ref.cost) / ref.cost <= 1e-6, (res.cost, ref.cost)
    if solver == "gauss-newton":    # the kind has no compiled kernel: called back, and recorded
        assert res.extras["callbacks"] == ["rr"]
    assert reference.max_violation(ref_problem(name), res.x) <= ctma.tolerances.FEASIBILITY_RTOL


def ref_problem(name: str):
    return case(name)[1]


def test_the_built_in_kinds_are_compiled_and_not_called_back():
    problem = ctma.load_scenario("fig6").realize(frequency=1.0).problem.with_constraints(
        Constraint(speed(), 0.005, 0.02), Constraint(ctma.course(), 30.0, 60.0),
        Constraint(ctma.offset_at(0.0), 0.0, None))
    assert ctma.solve(problem, "gauss-newton").extras["callbacks"] == []


def test_the_one_second_order_correction_moves_onto_a_speed_circle_exactly():
    # solvers/correction.py serves gauss-newton and both SQPs: for speed, one Newton move from
    # velocity v onto |v| = S is v S / |v| (the gradient v / |v|, the gap S - |v|), closed form.
    from constrained_tma.solvers.correction import newton_move

    x = np.array([10.0, -4.0, 3e-3, -4e-3])
    gradient = np.array([[0.0, 0.0, 3e-3 / 5e-3, -4e-3 / 5e-3]])
    point = x.copy()
    assert newton_move(point, gradient, np.array([0.01 - 5e-3]), 1)
    np.testing.assert_allclose(point, [10.0, -4.0, 6e-3, -8e-3], rtol=4 * np.finfo(float).eps)
    # Two parallel gradients: a singular Gram system is no move.
    twice = np.vstack([gradient, gradient])
    point = x.copy()
    assert not newton_move(point, twice, np.array([1e-3, 2e-3]), 2)
    assert np.array_equal(point, x)


def test_kinds_pickle_by_reference_so_a_problem_in_another_process_keeps_the_compiled_path():
    import pickle

    from constrained_tma.model.functionals import ANGLE, NORM

    problem = ctma.load_scenario("fig6").realize(frequency=1.0).problem.with_constraints(
        Constraint(speed(), 0.005, 0.02), Constraint(ctma.course(), 30.0, 60.0),
        Constraint(range_rate_at(0.0), -1.0, 1.0))
    copied = pickle.loads(pickle.dumps(problem))
    assert [b.q.kind for b in copied.bounds][:2] == [NORM, ANGLE]
    kinds = [bound.q.kind for bound in copied.bounds]
    assert kinds[0] is NORM and kinds[1] is ANGLE and kinds[2] is RANGE_RATE
    assert ctma.solve(copied, "gauss-newton").extras["callbacks"] == ["range_rate_at(0)"]
