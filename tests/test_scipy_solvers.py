"""The scipy baselines (``scipy-lsq``, ``scipy-slsqp``) and ipopt: the non-default option
variants on the shared straight-array catalogue (the defaults of every solver are held to the
catalogue in tests/test_solver_contract.py), fig6 agreement, family-specific checks, and the
general bounds of eq. (4.8): every built-in functional alone and mixed through ipopt and
scipy-slsqp against an independent trust-constr reference, the rows of
solvers/bound_forms.py against q.value, user functionals, and the refusals."""

from __future__ import annotations

import functools
import importlib.util
import warnings

import numpy as np
import pytest
from catalogue import STRAIGHT, AtMirror, assert_recovers, near, straight_problems, straight_scenario
from scipy.optimize import NonlinearConstraint, minimize

import constrained_tma as ctma
from constrained_tma import Constraint, bearing_at, course, offset_at, range_at, speed

HAS_CASADI = importlib.util.find_spec("casadi") is not None
NEEDS_CASADI = pytest.mark.skipif(not HAS_CASADI, reason="solver 'ipopt' needs the optional package casadi")

SOLVERS = {  # id -> (solver, options): the variants beyond each solver's defaults
    "lsq-lm": ("scipy-lsq", {"method": "lm"}),
    "lsq-dogbox": ("scipy-lsq", {"method": "dogbox"}),
    "ipopt-exact": ("ipopt", {"hessian": "exact"}),
    "ipopt-one-phase": ("ipopt", {"phase_one": False}),
}

# Known failures (strict: a change of behaviour shows up). IPOPT's exact Hessian is indefinite
# far from the optimum; its inertia-corrected steps cross the array axis to the (equally
# zero-residual) mirror solution. The default Gauss-Newton Hessian does not, here.
# Each pins its departure (``raises=``: catalogue.AtMirror, a success at the reflection of the
# truth across the observer's track to 1e-6; another departure fails the test).
KNOWN = {
    ("ipopt-exact", "short-range", "unconstrained"): (AtMirror, "ipopt (exact Hessian) jumps to the mirror solution"),
    ("ipopt-exact", "forward-quarter", "equality"): (AtMirror, "ipopt (exact Hessian) jumps to the mirror solution"),
}

# Tolerances: truth recovery is the catalogue's RECOVERY_RTOL (1e-6), in position and in
# velocity, each against its own norm (the velocity is 1e-4 of the position).
COST_RTOL = 1e-6           # ipopt and slsqp on fig6
FEASIBILITY_RTOL = ctma.tolerances.FEASIBILITY_RTOL  # max_violation is over each scale (speed: S_max)


def catalogue(*modes: str) -> list:
    """(solver, options, case, mode) parameters; scipy-lsq runs unconstrained only."""
    params = []
    for mode in modes:
        for solver_id, (solver, options) in SOLVERS.items():
            if solver == "scipy-lsq" and mode != "unconstrained":
                continue
            for case in STRAIGHT:
                marks = [NEEDS_CASADI] if solver == "ipopt" else []
                if (solver_id, case, mode) in KNOWN:
                    raises, reason = KNOWN[solver_id, case, mode]
                    marks.append(pytest.mark.xfail(reason=reason, strict=True, raises=raises))
                params.append(pytest.param(solver, options, case, mode, marks=marks,
                                           id=f"{solver_id}-{case}-{mode}"))
    return params


@pytest.fixture(scope="module")
def fig6():
    return ctma.load_scenario("fig6").realize(frequency=1.0, amplitude=1e-3)


# -- accuracy -------------------------------------------------------------------------------
@pytest.mark.parametrize("solver, options, case, mode", catalogue("unconstrained", "inequality"))
def test_recovers_truth_from_initial_fix(solver, options, case, mode):
    truth_case, problems = straight_problems(case)
    res = ctma.solve(problems[mode], solver, **options)
    assert_recovers(res, truth_case.truth, STRAIGHT[case]["heading"])


@pytest.mark.parametrize("solver, options, case, mode", catalogue("equality"))
def test_recovers_truth_with_speed_fixed(solver, options, case, mode):
    # Started off the truth, not from the zero-velocity fix: with the speed fixed, the
    # straight-array problem has other local minima (e.g. course 255 instead of 45 at
    # "forward-60", cost 0.68) that the zero-velocity start reaches for some geometries,
    # with every constrained solver here and with gauss-newton.
    truth_case, problems = straight_problems(case)
    res = ctma.solve(problems[mode], solver, x0=near(truth_case.truth), **options)
    assert_recovers(res, truth_case.truth, STRAIGHT[case]["heading"])


@pytest.mark.skipif(not HAS_CASADI, reason="the comparison needs ipopt (casadi)")
@pytest.mark.parametrize("frequency", [0.25, 1.0, 5.0])
@pytest.mark.parametrize("mode", ["equality", "inequality", "lower-active"])
def test_ipopt_and_slsqp_agree_on_fig6(frequency, mode):
    case = ctma.load_scenario("fig6").realize(frequency=frequency, amplitude=1e-3)
    problem, start = case.modes.get(mode), {}
    if mode == "lower-active":
        # S in [1.2, 1.5] times the unconstrained estimate: S_min > 0 binds. From the
        # zero-velocity start ipopt often reaches another, worse local minimum here (and
        # slsqp and gauss-newton agree on a better one), so both start from the estimate.
        unconstrained = ctma.solve(case.problem, "scipy-lsq")
        speed = case.problem.speed(unconstrained.x)
        problem, start = case.problem.with_speed_bounds(1.2 * speed, 1.5 * speed), {"x0": unconstrained.x}
    ipopt = ctma.solve(problem, "ipopt", **start)
    slsqp = ctma.solve(problem, "scipy-slsqp", **start)
    for res in (ipopt, slsqp):
        assert res.success, res.message
        assert res.max_violation <= FEASIBILITY_RTOL
    assert slsqp.cost == pytest.approx(ipopt.cost, rel=COST_RTOL)


# -- contract -------------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["lm", "dogbox"])   # trf, the default: the contract tests
def test_lsq_max_iterations_one(fig6, method):
    res = ctma.solve(fig6.problem, "scipy-lsq", max_iterations=1, method=method)
    assert not res.success
    assert res.status is ctma.Status.MAX_ITERATIONS
    assert res.iterations == 1


@pytest.mark.parametrize("solver, options", [
    ("scipy-lsq", {"bogus": 1}), ("scipy-lsq", {"method": "newton"}), ("scipy-lsq", {"ftol": -1.0}),
    ("scipy-lsq", {"max_iterations": 0}), ("scipy-lsq", {"x_scale": "auto"}),
    ("scipy-lsq", {"x_scale": [1.0, -1.0]}), ("scipy-slsqp", {"bogus": 1}), ("scipy-slsqp", {"ftol": 0.0}),
    ("scipy-slsqp", {"maxiter": 5}),
])
def test_bad_options_raise(fig6, solver, options):
    with pytest.raises(ValueError):
        ctma.solve(fig6.problem, solver, **options)


@pytest.mark.parametrize("solver, mode", [("scipy-lsq", "unconstrained"), ("scipy-slsqp", "unconstrained"),
                                          ("scipy-slsqp", "equality")])
def test_counts(fig6, solver, mode):
    # scipy-lsq's iterations are Jacobian evaluations, each at an evaluated point: at most nfev.
    # SLSQP's nit may exceed its nfev (a step that returns to a point already evaluated is not
    # evaluated again by SciPy's memoization), so only both counts are checked there.
    res = ctma.solve(fig6.modes[mode], solver)
    assert res.success, res.message
    assert res.iterations > 1 and res.evaluations > 1
    if solver == "scipy-lsq":
        assert res.evaluations >= res.iterations


@pytest.mark.parametrize("solver, mode", [("scipy-lsq", "unconstrained"), ("scipy-slsqp", "equality")])
def test_numerical_failure_is_reported_silently(fig6, solver, mode, capfd):
    # A contact on the first sensor: the range derivative 0/0 is NaN at the start.
    x0 = np.array([*fig6.problem.sensors[0, 0], 0.0, 0.0])
    with np.errstate(all="raise"):  # a numpy warning would be an error here
        res = ctma.solve(fig6.modes[mode], solver, x0=x0)
    assert res.status is ctma.Status.NUMERICAL_ERROR
    assert capfd.readouterr() == ("", "")


# -- general bounds (eq. 4.8): every built-in functional, ipopt and scipy-slsqp ----------------
# Reference: a multi-start of scipy's trust-constr on problem.cost with each constraint written
# from q.value (lower <= q.value(x) <= upper, q.gradient as its Jacobian), in variables of one
# length unit [r, v T_end]; then Newton's method on the KKT system of the active set (within
# 1e-4 of a scale; the cost Hessian by central differences, each q.hessian), kept when it stays
# feasible to 1e-12. No row form of the solvers is used.
REFERENCE_COST_RTOL = 1e-8      # the solvers against the reference (brief: 1e-8 relative)
REFERENCE_COST_ATOL = 1e-10     # PI is ~0 when no bound is active (noise-free straight arrays)
IPOPT_REFERENCE_OPTIONS = {"tol": 1e-12}  # IPOPT's tol is on its gradient-scaled cost: on PI ~ 1
# (straight arrays, course arcs) the default 1e-10 leaves ~1e-7 relative; 1e-12 reaches 1e-10.

GENERAL_CASES = {   # name -> scenario factory: the figures' grids at one point, straight arrays
    "fig6": lambda: ctma.load_scenario("fig6").realize(frequency=1.0, amplitude=1e-3),
    "fig7": lambda: ctma.load_scenario("fig7").realize(frequency=1.0, amplitude=5e-3),
    "northbound": lambda: straight_scenario("paper-fig3", course_deg=10.0).realize(),  # course arcs cross north
    "port-side": lambda: straight_scenario("port-side").realize(),
}


def _arc(center: float, lo: float, hi: float) -> tuple[float, float]:
    return (center + lo) % 360.0, (center + hi) % 360.0


def general_constraints(case) -> dict[str, list]:
    """Each built-in functional alone (bounds about the truth so that they bind), and mixed.

    The truth's values are written here from DESIGN section 3 (r(t) = r(0) + v t, from the
    middle sensor; the axis through sensors 1 and 3, starboard normal), not from the
    functionals.
    """
    problem, truth = case.problem, case.truth
    end, last = float(problem.times[-1]), problem.samples - 1
    true_speed = float(np.hypot(truth[2], truth[3]))
    true_course = float(np.degrees(np.arctan2(truth[2], truth[3])))

    def from_middle(t, k):
        return truth[:2] + t * truth[2:] - problem.sensors[k, 1]

    def offset(t, k):
        a1, a3 = problem.sensors[k, 0], problem.sensors[k, 2]
        axis = (a1 - a3) / np.linalg.norm(a1 - a3)
        return float(np.array([axis[1], -axis[0]]) @ (truth[:2] + t * truth[2:] - 0.5 * (a1 + a3)))

    def away_from_axis(value):   # a bound 5 % farther from the axis than the truth
        return (1.05 * value, None) if value > 0 else (None, 1.05 * value)

    range0, range_end = (float(np.linalg.norm(from_middle(t, k))) for t, k in ((0.0, 0), (end, last)))
    bearing0, bearing_end = (float(np.degrees(np.arctan2(*from_middle(t, k)))) for t, k in ((0.0, 0), (end, last)))
    offset0, offset_end = offset(0.0, 0), offset(end, last)
    side = (0.0, None) if problem.side > 0 else (None, 0.0)
    return {
        "speed-upper": [Constraint(speed(), None, 0.8 * true_speed)],
        "speed-lower": [Constraint(speed(), 1.2 * true_speed, None)],
        "speed-equality": [Constraint(speed(), 1.1 * true_speed, 1.1 * true_speed)],
        "course-arc": [Constraint(course(), *_arc(true_course, -20.0, -5.0))],
        "course-equality": [Constraint(course(), *_arc(true_course, 5.0, 5.0))],
        "course-half-plane": [Constraint(course(), *_arc(true_course, 10.0, 190.0))],   # 180 deg: one row
        "course-wide-arc": [Constraint(course(), *_arc(true_course, 20.0, 220.0))],     # > 180: relative angle
        "bearing0-arc": [Constraint(bearing_at(0.0), *_arc(bearing0, 0.05, 0.2))],
        "bearing-end-arc": [Constraint(bearing_at(end), *_arc(bearing_end, -0.2, -0.05))],
        "range-end-upper": [Constraint(range_at(end), None, 0.95 * range_end)],
        "range0-lower": [Constraint(range_at(0.0), 1.05 * range0, None)],
        "offset0": [Constraint(offset_at(0.0), *away_from_axis(offset0))],
        "offset-end-upper": [Constraint(offset_at(end), None, 0.95 * offset_end) if offset_end > 0
                             else Constraint(offset_at(end), 0.95 * offset_end, None)],
        "mixed": [Constraint(speed(), None, 0.9 * true_speed), Constraint(course(), *_arc(true_course, -10.0, 10.0)),
                  Constraint(range_at(end), None, 0.97 * range_end), Constraint(offset_at(0.0), *side)],
    }


def _reference_starts(truth) -> list[np.ndarray]:
    starts = []
    for turn in (0.0, 120.0, 240.0):
        c, s = np.cos(np.radians(turn)), np.sin(np.radians(turn))
        starts.append(np.array([1.01 * truth[0], 1.01 * truth[1], c * truth[2] + s * truth[3],
                                -s * truth[2] + c * truth[3]]))
    return starts


@functools.lru_cache(maxsize=None)
def general_reference(case_name: str, constraints_name: str):
    """(problem, reference optimum) of one general-bounds case (see the comment above)."""
    case = GENERAL_CASES[case_name]()
    problem = case.problem.with_constraints(*general_constraints(case)[constraints_name])
    end = float(problem.times[-1])
    unit = np.array([1.0, 1.0, end, end])

    def cost(y):
        f, jac = problem.residuals_and_jacobian(y / unit)
        return float(f @ f), 2.0 * (jac.T @ f) / unit

    def hessian(y):
        jac = problem.jacobian(y / unit) / unit
        return 2.0 * jac.T @ jac

    def row(bound, lower, upper):
        return NonlinearConstraint(lambda y: [bound.q.value(y / unit)], lower, upper,
                                   jac=lambda y: (bound.q.gradient(y / unit) / unit)[None, :])

    best = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for start in _reference_starts(case.truth):
            res = minimize(cost, start * unit, jac=True, hess=hessian, method="trust-constr",
                           constraints=[row(b, b.lower, b.upper) for b in problem.bounds],
                           options={"gtol": 1e-10, "xtol": 1e-12, "barrier_tol": 1e-10, "maxiter": 300})
            x = res.x / unit
            if problem.max_violation(x) <= 1e-6 and (best is None or problem.cost(x) < problem.cost(best)):
                best = x
    near_bound = lambda b, value: min((abs(value - b.lower), b.lower), (abs(value - b.upper), b.upper))  # noqa: E731
    active = [(b, near_bound(b, b.q.value(best))[1]) for b in problem.bounds
              if near_bound(b, b.q.value(best))[0] <= 1e-4 * b.scale]
    polished = _newton_kkt(cost, best * unit, [(lambda y, b=b: b.q.value(y / unit),
                                                lambda y, b=b: b.q.gradient(y / unit) / unit,
                                                lambda y, b=b: b.q.hessian(y / unit) / np.outer(unit, unit), edge)
                                               for b, edge in active]) / unit
    if problem.max_violation(polished) <= 1e-12 and problem.cost(polished) <= problem.cost(best) * (1 + 1e-6):
        best = polished
    return problem, best


def _newton_kkt(cost, y, active, steps: int = 30):
    """Newton's method on the KKT system of ``min cost s.t. q_i(y) = edge_i`` (the active set):
    the cost Hessian by central differences of its analytic gradient, each q's own Hessian."""
    lam = np.zeros(len(active))
    for _ in range(steps):
        _, g = cost(y)
        h = 1e-6 * np.maximum(1.0, np.abs(y))
        hess = np.array([(cost(y + h[i] * e)[1] - cost(y - h[i] * e)[1]) / (2 * h[i]) for i, e in enumerate(np.eye(4))])
        hess = 0.5 * (hess + hess.T)
        a = np.array([grad(y) for _, grad, _, _ in active]).reshape(-1, 4)
        r = np.array([value(y) - edge for value, _, _, edge in active])
        for (_, _, hq, _), m in zip(active, lam):
            hess = hess + m * hq(y)
        kkt = np.block([[hess, a.T], [a, np.zeros((len(active), len(active)))]])
        step = np.linalg.lstsq(kkt, -np.concatenate([g + a.T @ lam, r]), rcond=None)[0]
        y, lam = y + step[:4], lam + step[4:]
        if np.linalg.norm(step[:4]) <= 1e-13 * np.linalg.norm(y):
            break
    return y


# Outside the slow studies: one case per functional kind on the northbound straight array
# (the references take ~1 s each).
FAST_GENERAL = {("northbound", name) for name in ("speed-equality", "course-arc", "course-wide-arc",
                                                   "bearing-end-arc", "range-end-upper", "offset0", "mixed")}
class AboveReference(AssertionError):
    """A feasible, non-mirror success whose cost is above the reference's."""


# Strict, pinned: a success, feasible, not at the mirror, and its relative cost gap to the
# reference is the one given (to 2 digits, asserted inside the test) before AboveReference is
# raised; any other departure is a plain AssertionError, which fails the test.
GENERAL_KNOWN = {  # (solver, case, constraints) -> (cost gap over the reference's cost, reason)
    ("scipy-slsqp", "fig7", "speed-lower"): (1.9e-3, "slsqp: another local minimum, 1.9e-3 above the reference"),
}
GENERAL = [pytest.param(solver, case, name, id=f"{solver}-{case}-{name}",
                        marks=([NEEDS_CASADI] if solver == "ipopt" else [])
                        + ([pytest.mark.xfail(strict=True, reason=GENERAL_KNOWN[solver, case, name][1],
                                              raises=AboveReference)]
                           if (solver, case, name) in GENERAL_KNOWN else [])
                        + ([] if (case, name) in FAST_GENERAL else [pytest.mark.slow]))
           for case in GENERAL_CASES for name in general_constraints(GENERAL_CASES[case]())
           for solver in ("ipopt", "scipy-slsqp")]


@pytest.mark.parametrize("solver, case, constraints", GENERAL)
def test_general_bounds_reach_the_reference_optimum(solver, case, constraints):
    problem, reference = general_reference(case, constraints)
    assert problem.max_violation(reference) <= 1e-9
    options = IPOPT_REFERENCE_OPTIONS if solver == "ipopt" else {}
    res = ctma.solve(problem, solver, **options)
    assert res.success, res.message
    assert res.max_violation <= FEASIBILITY_RTOL
    assert not ctma.is_mirror(res.x, problem)
    best = problem.cost(reference)
    if (solver, case, constraints) in GENERAL_KNOWN:
        gap = GENERAL_KNOWN[solver, case, constraints][0]
        assert (res.cost - best) / best == pytest.approx(gap, abs=0.05 * gap), f"{(res.cost - best) / best:+.2e}"
    if abs(res.cost - best) > REFERENCE_COST_RTOL * best + REFERENCE_COST_ATOL:
        raise AboveReference(f"cost {res.cost!r} vs reference {best!r}: {(res.cost - best) / best:+.1e}")


# -- the rows of bound_forms against q.value ------------------------------------------------------
ROW_CONSTRAINTS = [   # one per row form, on fig6's Problem
    Constraint(speed(), 0.005, 0.02), Constraint(offset_at(60.0), -5.0, 50.0),
    Constraint(course(), 350.0, 20.0), Constraint(course(), 100.0, 280.0), Constraint(course(), 30.0, 30.0),
    Constraint(bearing_at(594.0), 300.0, 200.0), Constraint(course(), 0.0, 360.0),
]


def random_states(problem, count: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-100, 100, (count, 2)), rng.uniform(-0.05, 0.05, (count, 2))])


def test_rows_match_the_functional_values():
    # Each row is a closed-form function of q.value: (q/s)^2, q/s, k |u| sin(q - lower),
    # k |u| sin(upper - q), k |u| cos(q - lower), (q - centre)/s; so a state is feasible for the
    # rows exactly when lower <= q.value <= upper.
    from constrained_tma.solvers import bound_forms as forms

    problem = ctma.load_scenario("fig6").realize(frequency=1.0).problem.with_constraints(*ROW_CONSTRAINTS)
    rows = forms.NumericRows(problem)
    assert [forms.form_of(b).name for b in problem.bounds] == ["norm", "linear", "wedge", "half-plane", "ray", "arc",
                                                             "free"]
    for x in random_states(problem, 200):
        g, at = rows.values(x), 0
        for bound, form, matrix, offset, d, n in rows.items:
            form = form.name
            if form == "free":
                assert n == 0
                continue
            q, r, k, s = bound.q.value(x), np.linalg.norm(matrix @ x - offset), d[0], bound.scale
            expected = {"norm": [(q / s) ** 2], "linear": [q / s], "arc": [(q - bound.q.center) / s],
                        "wedge": [k * r * np.sin(np.radians(q - bound.lower)),
                                  k * r * np.sin(np.radians(bound.upper - q))],
                        "half-plane": [k * r * np.sin(np.radians(q - bound.lower))],
                        "ray": [k * r * np.sin(np.radians(q - bound.lower)),
                                k * r * np.cos(np.radians(q - bound.lower))]}[form]
            np.testing.assert_allclose(g[at: at + n], expected, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(expected).max()))
            inside = (rows.lower[at: at + n] <= g[at: at + n]).all() and (g[at: at + n] <= rows.upper[at: at + n]).all()
            if form != "ray" and min(abs(q - bound.lower), abs(q - bound.upper)) > 1e-6:
                assert inside == (bound.lower <= q <= bound.upper), (bound.label, x)
            at += n


def test_row_jacobians_match_finite_differences():
    from constrained_tma.solvers import bound_forms as forms

    problem = ctma.load_scenario("fig6").realize(frequency=1.0).problem.with_constraints(*ROW_CONSTRAINTS)
    rows = forms.NumericRows(problem)
    step = np.array([1e-4, 1e-4, 1e-8, 1e-8])
    for x in random_states(problem, 20, seed=1):
        numeric = np.column_stack([(rows.values(x + h) - rows.values(x - h)) / (2 * h[i])
                                   for i, h in enumerate(np.diag(step))])
        np.testing.assert_allclose(rows.jacobian(x), numeric, rtol=1e-6, atol=1e-6 * np.abs(numeric).max())


# -- user functionals, refusals -------------------------------------------------------------------
def squared_speed(scale: float) -> ctma.UserFunctional:
    return ctma.UserFunctional("squared speed", value=lambda x: float(x[2] ** 2 + x[3] ** 2),
                               gradient=lambda x: np.array([0.0, 0.0, 2 * x[2], 2 * x[3]]),
                               hessian=lambda x: np.diag([0.0, 0.0, 2.0, 2.0]), unit="L2/s2", scale=scale)


def test_slsqp_takes_a_user_functional():
    # |v|^2 <= (0.8 S)^2 as a user functional is the feasible set of speed <= 0.8 S: the same optimum.
    problem, reference = general_reference("northbound", "speed-upper")
    limit = problem.bounds[0].upper
    user = problem.with_constraints(Constraint(squared_speed(limit ** 2), None, limit ** 2))
    res = ctma.solve(user, "scipy-slsqp")
    assert res.success, res.message
    assert res.max_violation <= FEASIBILITY_RTOL
    best = problem.cost(reference)
    assert abs(res.cost - best) <= REFERENCE_COST_RTOL * best


@NEEDS_CASADI
def test_ipopt_refuses_a_user_functional(fig6):
    problem = fig6.problem.with_constraints(Constraint(speed(), None, 0.03),
                                            Constraint(squared_speed(1e-4), None, 1e-4, label="kinetic"))
    with pytest.raises(ValueError, match="constraint 'kinetic'.*user-written functional"):
        ctma.solve(problem, "ipopt")


@pytest.mark.parametrize("constraints", [
    [Constraint(course(), 350.0, 20.0)],
    [Constraint(offset_at(0.0), 0.0, None, label="known side"), Constraint(range_at(0.0), None, 90.0)],
])
def test_lsq_refuses_any_constraint(fig6, constraints):
    problem = fig6.problem.with_constraints(*constraints)
    with pytest.raises(ValueError, match="doesn't support constraints") as error:
        ctma.solve(problem, "scipy-lsq")
    for c in problem.constraints:
        assert c.describe() in str(error.value)
    assert "with_constraints()" in str(error.value)


# -- scipy-slsqp's direct trtrs (solvers/scipy_/slsqp.py): scipy's solve_triangular is the reference --
@pytest.mark.parametrize("trans", [0, 1])
@pytest.mark.parametrize("columns", [None, 3])
@pytest.mark.parametrize("order", ["C", "F"])
def test_solve_upper_is_solve_triangular(trans, columns, order):
    from scipy.linalg import solve_triangular

    from constrained_tma.solvers.scipy_.slsqp import solve_upper

    rng = np.random.default_rng(7)
    upper = np.asarray(np.triu(rng.normal(size=(4, 4))) + 3.0 * np.eye(4), order=order)
    rhs = rng.normal(size=4 if columns is None else (4, columns))
    assert np.array_equal(solve_upper(upper, rhs, trans=trans), solve_triangular(upper, rhs, trans=trans))
    bad = rhs.copy()
    bad.flat[1] = np.nan
    with pytest.raises(ValueError) as ours:
        solve_upper(upper, bad, trans=trans)
    with pytest.raises(ValueError) as theirs:
        solve_triangular(upper, bad, trans=trans)
    assert str(ours.value) == str(theirs.value)


def test_slsqp_reported_cost_is_the_problems_cost_at_x():
    # PI from the last evaluation, when it was at the returned point (Outcome.cost), else the
    # front door's own: problem.cost(x) bit for bit either way.
    case = ctma.load_scenario("fig6").realize(frequency=8.0, amplitude=1e-3)
    for problem in (*case.modes.values(), case.problem.with_constraints(Constraint(speed(), 0.005, 0.005))):
        for options in ({}, {"max_iterations": 2}):
            res = ctma.solve(problem, "scipy-slsqp", **options)
            assert res.cost == problem.cost(res.x)
