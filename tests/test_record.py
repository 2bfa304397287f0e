"""``record=True``: a solve's iterates in ``Result.extras["history"]`` (docs/solvers.md,
"Recording the iterates"), for ipopt, sqp-box, sqp-soc, scipy-lsq and scipy-slsqp; gauss-newton
at the end (its compiled loop records in place and reads no clock: NaN times).

Row 0 is the start x0 at time 0, the last row the returned x, the times the seconds since the
run began; recording changes nothing else (every one of these solvers is bit-reproducible:
the same x, iterations and evaluations, bit for bit). Rows against ``Result.iterations``, per
solver (the rule of the docs):

- ipopt, sqp-box, sqp-soc: ``n - 1 == iterations`` (ipopt: every phase and every repeated
  solve of the run, in order; one row more when the one-phase retry after phase one failed and
  the first attempt's x is returned);
- scipy-lsq: ``n == iterations`` (``njev``: the start's Jacobian and one per accepted step,
  a row each); with ``method="lm"``, one row more when MINPACK's last step ended the solve
  before a Jacobian there;
- scipy-slsqp: ``n - 1`` is the iterations that took a step, ``nit`` less those that took none
  (restarts of SLSQP's BFGS matrix, a final one converged at its start): at most 5 a
  ``minimize`` call.

Solvers that are not installed are skipped with the install hint (catalogue.solver_param).
"""

from __future__ import annotations

import math
import pickle
import re

import numpy as np
import pytest
from catalogue import solver_param, straight_scenario

import constrained_tma as ctma
from constrained_tma import Constraint, solvers

SOLVERS = ("ipopt", "sqp-box", "sqp-soc", "scipy-lsq", "scipy-slsqp")
SLSQP_IDLE_PER_CALL = 5   # SLSQP's iterations without a step, at most, per minimize call


def _params(*options):
    return [solver_param(name, mode, *options) for name in SOLVERS
            for mode in ("unconstrained", "equality", "inequality") if name != "scipy-lsq" or mode == "unconstrained"]


@pytest.fixture(scope="module")
def fig6():
    return ctma.load_scenario("fig6").realize(frequency=1.0, amplitude=1e-3, seed=0)


def _rule(result, rows: int) -> None:
    """The rows against the iterations, by the rule of the module docstring."""
    if result.solver in ("ipopt", "sqp-box", "sqp-soc"):
        assert rows - 1 == result.iterations
    elif result.solver == "scipy-lsq":
        assert rows == result.iterations
    else:
        calls = 2 if "ftol_floor" in result.extras else 1
        assert result.iterations - SLSQP_IDLE_PER_CALL * calls <= rows - 1 <= result.iterations


def _check(problem, plain, recorded) -> dict:
    """The contract of the module docstring for one solve without and one with ``record``."""
    assert "history" not in plain.extras
    history = recorded.extras["history"]
    x, times = history["x"], history["time"]
    assert isinstance(x, np.ndarray) and isinstance(times, np.ndarray)
    assert x.dtype == np.float64 and times.dtype == np.float64
    n = x.shape[0]
    assert x.shape == (n, 4) and times.shape == (n,) and n >= 2
    assert np.array_equal(x[0], problem.x0) and times[0] == 0.0
    assert np.array_equal(x[-1], recorded.x)
    assert np.all(np.isfinite(times)) and np.all(np.diff(times) >= 0.0)
    assert times[-1] <= recorded.solve_time
    # Recording changes nothing: the same solve, bit for bit.
    assert recorded.x.tobytes() == plain.x.tobytes()
    assert (recorded.iterations, recorded.evaluations, recorded.status) == (plain.iterations, plain.evaluations,
                                                                            plain.status)
    assert problem.cost(x[-1]) == pytest.approx(recorded.cost, rel=1e-13, abs=0.0)
    _rule(recorded, n)
    return history


@pytest.mark.parametrize("solver, mode", _params())
def test_history_on_request(solver, mode, fig6):
    problem = fig6.modes[mode]
    plain = ctma.solve(problem, solver)
    recorded = ctma.solve(problem, solver, record=True)
    assert recorded.success, recorded.message
    _check(problem, plain, recorded)


@pytest.mark.parametrize("solver, mode", _params())
def test_history_at_the_iteration_limit(solver, mode, fig6):
    # Stopped by max_iterations: the rows still end at the returned x, by the same rule.
    problem = fig6.modes[mode]
    plain = ctma.solve(problem, solver, max_iterations=3)
    recorded = ctma.solve(problem, solver, max_iterations=3, record=True)
    assert recorded.status == ctma.Status.MAX_ITERATIONS
    _check(problem, plain, recorded)


@pytest.mark.parametrize("method", ["dogbox", "lm"])
def test_scipy_lsq_methods(method, fig6):
    if not solvers.is_installed("scipy-lsq"):
        pytest.skip("scipy-lsq is not installed")
    problem = fig6.problem
    plain = ctma.solve(problem, "scipy-lsq", method=method)
    recorded = ctma.solve(problem, "scipy-lsq", method=method, record=True)
    if method == "dogbox":
        _check(problem, plain, recorded)
        return
    # lm: _check's rule is trf's and dogbox's; MINPACK's returned x may have had no Jacobian.
    x, times = recorded.extras["history"]["x"], recorded.extras["history"]["time"]
    assert x.shape[0] - recorded.iterations in (0, 1)
    assert np.array_equal(x[0], problem.x0) and np.array_equal(x[-1], recorded.x) and times[0] == 0.0
    assert np.all(np.diff(times) >= 0.0)
    assert recorded.x.tobytes() == plain.x.tobytes() and recorded.iterations == plain.iterations


def _needs(name):
    if not solvers.is_installed(name):
        pytest.skip(f"solver {name!r} is not installed: pip install {solvers.REGISTRY[name][3]}")


def test_ipopt_concatenates_a_rerun_with_the_exact_hessian():
    # A bearing arc 2 deg off the data (tests/test_ipopt.py): the Gauss-Newton Hessian runs off
    # to infinity, and the run solves again from x0 with the exact Hessian: one history.
    _needs("ipopt")
    problem = straight_scenario("port-side").realize().problem.with_constraints(
        Constraint(ctma.bearing_at(0.0), 332.0, 10.0))
    plain = ctma.solve(problem, "ipopt")
    recorded = ctma.solve(problem, "ipopt", record=True)
    assert "exact Hessian from x0" in recorded.extras["fallback"]
    history = _check(problem, plain, recorded)
    # The first attempt's rows (out to a velocity ~1e12 L/s), then the rerun's from x0 (back in range).
    speed = np.hypot(history["x"][:, 2], history["x"][:, 3])
    assert speed.max() > 1e6 * problem.speed(recorded.x)


def test_ipopt_concatenates_phase_one_and_phase_two():
    # fig7 equality at f = 0.25: phase one ends below the speed, phase two runs.
    _needs("ipopt")
    problem = ctma.load_scenario("fig7").realize(frequency=0.25, seed=0).modes["equality"]
    plain = ctma.solve(problem, "ipopt")
    recorded = ctma.solve(problem, "ipopt", record=True)
    assert recorded.extras["phases"] == 2 and 0 < recorded.extras["phase_one_iterations"] < recorded.iterations
    _check(problem, plain, recorded)


def test_ipopt_returns_the_first_attempt_after_a_failed_retry(monkeypatch):
    # Every IPOPT status a failure: the full problem fails after phase one, the one-phase retry
    # fails too, and the first attempt's x is returned; the counts are both attempts' (once
    # each), the rows both attempts' and then the returned x.
    _needs("ipopt")
    from constrained_tma.solvers.ipopt import solver as ipopt_solver

    problem = ctma.load_scenario("fig7").realize(frequency=0.25, seed=0).modes["equality"]
    two_phases = ctma.solve(problem, "ipopt")
    one_phase = ctma.solve(problem, "ipopt", phase_one=False)
    for status in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
        monkeypatch.setitem(ipopt_solver.IPOPT_STATUS, status, ctma.Status.STALLED)
    recorded = ctma.solve(problem, "ipopt", record=True)
    assert not recorded.success and recorded.x.tobytes() == two_phases.x.tobytes()
    assert recorded.iterations == two_phases.iterations + one_phase.iterations
    assert recorded.evaluations == two_phases.evaluations + one_phase.evaluations
    x = recorded.extras["history"]["x"]
    assert x.shape[0] - 1 == recorded.iterations + 1
    assert np.array_equal(x[0], problem.x0) and np.array_equal(x[-1], two_phases.x)
    assert np.array_equal(x[-2], one_phase.x)


@pytest.mark.parametrize("solver", [solver_param(name) for name in SOLVERS])
def test_history_through_solve_batch_and_pickles(solver, fig6):
    problems = [fig6.problem] if solver == "scipy-lsq" else [fig6.modes["equality"], fig6.modes["inequality"]]
    for problem, result in zip(problems, ctma.solve_batch(problems, solver, record=True)):
        history = pickle.loads(pickle.dumps(result.extras["history"]))
        assert np.array_equal(history["x"][0], problem.x0) and np.array_equal(history["x"][-1], result.x)
        assert history["time"].shape == (history["x"].shape[0],)


@pytest.mark.parametrize("solver", [solver_param(name) for name in SOLVERS])
@pytest.mark.parametrize("value", [1, 0, "yes", None, math.nan])
def test_a_non_bool_record_is_refused(solver, value, fig6):
    problem = fig6.problem
    with pytest.raises(ValueError, match=r"\brecord must be True or False, got " + re.escape(repr(value))):
        ctma.solve(problem, solver, record=value)
    impl = solvers.get_solver(solver)
    assert impl.defaults["record"] is False
    with pytest.raises(ValueError, match=re.escape(solver) + r".*\brecord\b.*" + re.escape(repr(value))):
        impl.check(problem, {**impl.defaults, "record": value})


# -- gauss-newton: the compiled loop records in place, with no clock ---------------------------
@pytest.mark.parametrize("mode", ["unconstrained", "equality", "inequality"])
def test_gauss_newton_records_its_iterates_in_place(mode, fig6):
    problem = fig6.modes[mode]
    plain = ctma.solve(problem, "gauss-newton")
    recorded = ctma.solve(problem, "gauss-newton", record=True)
    x, times = recorded.extras["history"]["x"], recorded.extras["history"]["time"]
    assert "history" not in plain.extras
    assert x.shape == (recorded.iterations + 1, 4) and np.isnan(times).all()
    assert np.array_equal(x[0], problem.x0) and np.array_equal(x[-1], recorded.x)
    assert recorded.x.tobytes() == plain.x.tobytes() and recorded.iterations == plain.iterations
    # Row k is where the loop is after k steps: a run stopped at max_iterations = k ends there
    # (the benchmark times the curve so), but for the last row, which follows the feasibility step.
    for k in range(1, recorded.iterations):
        stopped = ctma.solve(problem, "gauss-newton", max_iterations=k)
        assert stopped.x.tobytes() == x[k].tobytes()


def test_gauss_newton_records_through_solve_batch(fig6):
    problems = list(fig6.modes.values())
    alone = [ctma.solve(p, "gauss-newton", record=True).extras["history"]["x"] for p in problems]
    stacked = [r.extras["history"]["x"] for r in ctma.solve_batch(problems, "gauss-newton", record=True)]
    assert all(a.tobytes() == b.tobytes() for a, b in zip(alone, stacked))
    with pytest.raises(ValueError, match="record must be true or false, got 1"):
        ctma.solve(fig6.problem, "gauss-newton", record=1)
