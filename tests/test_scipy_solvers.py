"""The scipy baselines (``scipy-lsq``, ``scipy-slsqp``) and ipopt: the non-default option
variants on the shared straight-array catalogue (the defaults of every solver are held to the
catalogue in tests/test_solver_contract.py), fig6 agreement, and family-specific checks."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from catalogue import STRAIGHT, near, recovered, straight_problems

import constrained_tma as ctma

HAS_CASADI = importlib.util.find_spec("casadi") is not None
NEEDS_CASADI = pytest.mark.skipif(not HAS_CASADI, reason="solver 'ipopt' needs the optional package casadi")

SOLVERS = {  # id -> (solver, options): the variants beyond each solver's defaults
    "lsq-lm": ("scipy-lsq", {"method": "lm"}),
    "lsq-dogbox": ("scipy-lsq", {"method": "dogbox"}),
    "ipopt-gn": ("ipopt", {"hessian": "gauss-newton"}),
}

# Known failures (strict: a change of behaviour shows up). With the Gauss-Newton Hessian,
# IPOPT's non-monotone filter line search accepts cost increases and ends at a stationary
# point at infinity (range ~1e17 L), which it reports as Solve_Succeeded.
KNOWN = {
    ("ipopt-gn", "port-side", "inequality"): "ipopt runs off to a stationary point at infinity",
}

# Tolerances: truth recovery is the catalogue's RECOVERY_RTOL (1e-6), in position and in
# velocity, each against its own norm (the velocity is 1e-4 of the position).
COST_RTOL = 1e-6           # ipopt and slsqp on fig6
FEASIBILITY_RTOL = 1e-6    # of S_max, the front door's acceptance rule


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
                    marks.append(pytest.mark.xfail(reason=KNOWN[solver_id, case, mode], strict=True))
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
    assert res.success, res.message
    assert recovered(res.x, truth_case.truth)


@pytest.mark.parametrize("solver, options, case, mode", catalogue("equality"))
def test_recovers_truth_with_speed_fixed(solver, options, case, mode):
    # Started off the truth, not from the zero-velocity fix: with the speed fixed, the
    # straight-array problem has other local minima (e.g. course 255 instead of 45 at
    # "forward-60", cost 0.68) that the zero-velocity start reaches for some geometries,
    # with every constrained solver here and with gauss-newton.
    truth_case, problems = straight_problems(case)
    res = ctma.solve(problems[mode], solver, x0=near(truth_case.truth), **options)
    assert res.success, res.message
    assert recovered(res.x, truth_case.truth)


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
        assert res.max_violation <= FEASIBILITY_RTOL * problem.speed_bounds[1]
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
    res = ctma.solve(fig6.modes[mode], solver)
    assert res.success, res.message
    assert res.evaluations >= res.iterations > 1


@pytest.mark.parametrize("solver, mode", [("scipy-lsq", "unconstrained"), ("scipy-slsqp", "equality")])
def test_numerical_failure_is_reported_silently(fig6, solver, mode, capfd):
    # A contact on the first sensor: the range derivative 0/0 is NaN at the start.
    x0 = np.array([*fig6.problem.sensors[0, 0], 0.0, 0.0])
    with np.errstate(all="raise"):  # a numpy warning would be an error here
        res = ctma.solve(fig6.modes[mode], solver, x0=x0)
    assert res.status is ctma.Status.NUMERICAL_ERROR
    assert capfd.readouterr() == ("", "")
