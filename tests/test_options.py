"""Every option of every registered solver is validated before solving.

For each solver and each option of its ``defaults``: bad values (wrong type, out of range,
unknown enum value, a non-bool for a bool, a non-dict for a dict) are refused with a
``ValueError`` naming the option and the value, both through the front door
(:func:`constrained_tma.solve`) and by the solver's own ``check()``, which also names the
solver; the default value is accepted. And ``max_iterations=1`` stops after one iteration with
``MAX_ITERATIONS`` (scipy's contract for its iteration limits: the limit reached is not a success).

Solvers that are not installed are skipped with the install hint (catalogue.solver_param).
"""

from __future__ import annotations

import math
import re

import pytest
from catalogue import solver_param

import constrained_tma as ctma
from constrained_tma import solvers

# Bad values by kind of option; each list has a wrong type and an out-of-range value.
ITERATION_LIMIT = [0, -1, 2.5, True, "10", None]
POSITIVE = [0.0, -1.0, math.nan, math.inf, True, "1e-8", None]
BOOL = [1, 0, "yes", None]
FACTOR_AT_LEAST_ONE = [0.5, 0.0, -1.0, math.nan, True, "10"]   # gauss-newton's lambda growth and cap

BAD = {  # solver -> option -> bad values; every option of every solver's defaults is here
    "gauss-newton": {
        "max_iterations": ITERATION_LIMIT, "rtol": POSITIVE, "xtol": POSITIVE, "feas_rtol": POSITIVE,
        "lambda_init": POSITIVE, "lambda_growth": FACTOR_AT_LEAST_ONE, "lambda_cap": FACTOR_AT_LEAST_ONE,
        "max_halvings": [-1, 2.5, True, "40", None], "slack": ["paper-ish", "", 1, None],
        "curvature": BOOL, "second_order_correction": BOOL, "feasibility_step": BOOL,
        "kernel": ["numba", "", 1, None], "record": BOOL,
    },
    "ipopt": {
        "max_iterations": ITERATION_LIMIT, "tol": POSITIVE, "hessian": ["bfgs", "", 1, None],
        "phase_one": BOOL, "record": BOOL,
    },
    "sqp-box": {
        "max_iterations": ITERATION_LIMIT, "tol": POSITIVE, "feas_rtol": POSITIVE,
        "initial_trust_radius": POSITIVE, "qp_options": ["tight", [("eps_abs", 1e-9)], 1],
        "qp_solver": ["no-such-qp", "", 1], "record": BOOL,
    },
    "sqp-soc": {
        "max_iterations": ITERATION_LIMIT, "tol": POSITIVE, "feas_rtol": POSITIVE,
        "initial_trust_radius": POSITIVE, "qp_options": ["tight", [("eps_abs", 1e-9)], 1],
        "via": ["mosek", "", 1, None], "record": BOOL,
    },
    "scipy-lsq": {
        "max_iterations": ITERATION_LIMIT, "method": ["newton", "", 1, None], "ftol": POSITIVE,
        "xtol": POSITIVE, "gtol": POSITIVE, "x_scale": ["auto", -1.0, 0.0, [1.0, 2.0, 3.0], [1.0, math.nan]],
        "record": BOOL,
    },
    "scipy-slsqp": {"max_iterations": ITERATION_LIMIT, "ftol": POSITIVE, "record": BOOL},
}

# The front door refuses max_iterations itself before check() (constrained_tma/dispatch.py,
# whose message names the option and value but not the solver); gauss-newton's check() leaves
# it to the front door, every other check() refuses it too, naming the solver.
CHECKED_BY_FRONT_DOOR_ONLY = {("gauss-newton", "max_iterations")}


def _bad_params():
    return [solver_param(name, option, value)
            for name, options in BAD.items() for option, values in options.items() for value in values]


def _message(option, value) -> str:
    """The option's name and the value's repr, in that order, in the refusal."""
    return rf"\b{re.escape(option)}\b.*{re.escape(repr(value))}"


@pytest.fixture(scope="module")
def fig6():
    return ctma.load_scenario("fig6").realize(frequency=1.0)


def test_every_option_of_every_solver_is_covered():
    # a variant (gauss-newton-paper) has its family's options: its family's cases cover them
    assert sorted(BAD) == sorted(solvers.families())
    for name in solvers.families():
        if solvers.is_installed(name):
            assert sorted(BAD[name]) == sorted(solvers.get_solver(name).defaults), name


@pytest.mark.parametrize("solver, option, value", _bad_params())
def test_bad_option_values_are_refused_before_solving(solver, option, value, fig6):
    with pytest.raises(ValueError, match=_message(option, value)):
        ctma.solve(fig6.problem, solver, **{option: value})
    if (solver, option) in CHECKED_BY_FRONT_DOOR_ONLY:
        return
    impl = solvers.get_solver(solver)
    with pytest.raises(ValueError, match=re.escape(solver) + ".*" + _message(option, value)):
        impl.check(fig6.problem, {**impl.defaults, option: value})


@pytest.mark.parametrize("solver", [solver_param(name) for name in solvers.names()])
def test_default_values_are_accepted(solver, fig6):
    impl = solvers.get_solver(solver)
    for option, default in impl.defaults.items():
        impl.check(fig6.problem, {**impl.defaults, option: default})
    # Every default passed explicitly through the front door: a solve, not a refusal.
    res = ctma.solve(fig6.problem, solver, **impl.defaults)
    assert res.success, res.message


@pytest.mark.parametrize("solver, mode", [solver_param(name, mode) for name in solvers.names()
                                          for mode in ("unconstrained", "equality", "inequality")
                                          if name != "scipy-lsq" or mode == "unconstrained"])  # lsq: no bounds
def test_one_iteration_stops_at_the_limit(solver, mode, fig6):
    # Every solver counts so that one iteration is possible (solvers/__init__.py's table):
    # gauss-newton and the SQPs one step, ipopt one IPOPT iteration (with phase one, its one
    # iteration is phase one's; its count includes it), scipy-slsqp one nit; scipy-lsq's limit
    # is max_nfev and its iterations are Jacobian evaluations: one evaluation, one Jacobian.
    res = ctma.solve(fig6.problem if mode == "unconstrained" else fig6.modes[mode], solver, max_iterations=1)
    assert (res.status, res.iterations) == (ctma.Status.MAX_ITERATIONS, 1)
    assert not res.success


# -- every option has an effect --------------------------------------------------------------
# For each option a value that changes the Result on figure 7a's hardest point (rotation
# theta0 = 0.005 rad, f_n = 1, the speed equality; scipy-lsq unconstrained) against the
# defaults: an option that a solver accepted and ignored would give the same Result and fail
# here. (max_iterations: test_one_iteration_stops_at_the_limit; record, which adds
# extras["history"] and changes nothing else: tests/test_record.py.) gtol of scipy-lsq is absolute
# on the gradient J^T f, ~7 at the default's optimum here: a value above that stops sooner.
EFFECT = {
    "gauss-newton": {"rtol": 1e-2, "xtol": 1e-2, "feas_rtol": 1e-2, "lambda_init": 1e-6, "lambda_growth": 2.0,
                     "lambda_cap": 10.0, "max_halvings": 0, "slack": "paper", "curvature": False,
                     "second_order_correction": False, "feasibility_step": False, "kernel": "python"},
    "ipopt": {"tol": 1e-3, "hessian": "exact", "phase_one": False},
    "sqp-box": {"tol": 1e-3, "feas_rtol": 1e-16, "initial_trust_radius": 1e-3, "qp_options": {"iter_limit": 3},
                "qp_solver": "quadprog"},
    "sqp-soc": {"tol": 1e-3, "feas_rtol": 1e-16, "initial_trust_radius": 1e-3,
                "qp_options": {"tol_gap_abs": 1e-3, "tol_gap_rel": 1e-3}, "via": "cvxpy"},
    "scipy-lsq": {"method": "lm", "ftol": 1e-2, "xtol": 1e-2, "gtol": 1e4, "x_scale": "jac"},
    "scipy-slsqp": {"ftol": 1e-3},
}


@pytest.fixture(scope="module")
def fig7a_hard():
    return ctma.load_scenario("fig7").realize(frequency=1.0, amplitude=5e-3)


def _outcome(result):
    return (result.x.tobytes(), result.iterations, result.evaluations, result.status, result.extras.get("kernel"))


def test_every_option_has_an_effect_case():
    for name in solvers.families():
        assert set(EFFECT[name]) == set(solvers.get_solver(name).defaults) - {"max_iterations", "record"}, name


@pytest.mark.parametrize("solver, option", [solver_param(s, o) for s in EFFECT for o in EFFECT[s]])
def test_every_option_changes_the_result(solver, option, fig7a_hard):
    value = EFFECT[solver][option]
    if option in ("qp_solver", "via"):
        pytest.importorskip({"quadprog": "quadprog", "cvxpy": "cvxpy"}[value])
    problem = fig7a_hard.problem if solver == "scipy-lsq" else fig7a_hard.modes["equality"]
    default = ctma.solve(problem, solver)
    changed = ctma.solve(problem, solver, **{option: value})
    assert _outcome(changed) != _outcome(default), (solver, option, value)
