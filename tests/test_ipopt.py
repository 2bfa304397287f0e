"""The ``ipopt`` solver (CasADi nlpsol + IPOPT): accuracy, build cache, contract."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi", reason="solver 'ipopt' needs the optional package casadi (pip install casadi)")

import constrained_tma as ctma  # noqa: E402
from constrained_tma.solvers import casadi_  # noqa: E402

# Tolerances (the straight-array truth recovery of every solver of this family is in
# test_scipy_solvers.py, with its catalogue of geometries).
HESSIAN_COST_RTOL = 1e-8   # exact and Gauss-Newton Hessians reach the same KKT point
FEASIBILITY_RTOL = 1e-6    # of S_max, the front door's acceptance rule


@pytest.fixture(scope="module")
def fig6():
    return ctma.load_scenario("fig6").realize(frequency=1.0, amplitude=1e-3)


@pytest.mark.parametrize("mode", ["equality", "inequality"])
def test_hessians_agree_on_fig6(fig6, mode):
    problem = fig6.modes[mode]
    exact = ctma.solve(problem, "ipopt", hessian="exact")
    gauss_newton = ctma.solve(problem, "ipopt", hessian="gauss-newton")
    assert exact.success and gauss_newton.success
    for res in (exact, gauss_newton):
        assert res.max_violation <= FEASIBILITY_RTOL * problem.speed_bounds[1]
    assert gauss_newton.cost == pytest.approx(exact.cost, rel=HESSIAN_COST_RTOL)


def test_builds_once_per_shape():
    raw = ctma.load_scenario("fig6").to_dict()
    raw["sampling"]["samples"] = 37
    scenario = ctma.Scenario.from_dict(raw)
    casadi_.clear_cache()
    before = casadi_.build_count()
    bounded = [scenario.realize(frequency=f, amplitude=1e-3).modes[m]
               for f in np.geomspace(0.2, 8.0, 10) for m in ("equality", "inequality")]
    results = [ctma.solve(p, "ipopt") for p in bounded]
    assert len(results) == 20 and all(r.success for r in results)
    assert casadi_.build_count() == before + 1  # bounds and data are per-solve inputs
    ctma.solve(bounded[0].with_speed_bounds(None), "ipopt")
    assert casadi_.build_count() == before + 2  # unbounded: no constraint, another NLP


@pytest.mark.parametrize("hessian", casadi_.HESSIANS)
@pytest.mark.parametrize("mode", ["unconstrained", "equality", "inequality"])
def test_max_iterations_one(fig6, mode, hessian):
    res = ctma.solve(fig6.modes[mode], "ipopt", max_iterations=1, hessian=hessian)
    assert not res.success
    assert res.status is ctma.Status.MAX_ITERATIONS
    assert res.iterations == 1


@pytest.mark.parametrize("options", [{"bogus": 1}, {"hessian": "bfgs"}, {"tol": 0.0}, {"tol": "small"},
                                     {"max_iterations": 0}])
def test_bad_options_raise(fig6, options):
    with pytest.raises(ValueError):
        ctma.solve(fig6.problem, "ipopt", **options)


def test_reports_counts_and_casadi_timing(fig6):
    res = ctma.solve(fig6.modes["inequality"], "ipopt")
    assert res.extras["return_status"] == "Solve_Succeeded"
    assert res.evaluations == res.extras["n_call_nlp_f"] >= res.iterations > 0
    assert res.extras["n_call_nlp_hess_l"] == res.iterations
    assert 0.0 < res.extras["t_wall_total"] <= res.solve_time
    # The bound S <= 3 S_true is active at fig6's optimum (speed error +3 unconstrained):
    # its multiplier is positive (CasADi's sign: upper bound active).
    assert res.extras["lam_g"] > 0.0


def test_numerical_failure_is_reported_silently(fig6, capfd):
    # A contact on the first sensor: the range derivative 0/0 is NaN at the start.
    x0 = np.array([*fig6.problem.sensors[0, 0], 0.0, 0.0])
    res = ctma.solve(fig6.modes["equality"], "ipopt", x0=x0)
    assert res.status is ctma.Status.NUMERICAL_ERROR
    assert "Invalid_Number_Detected" in res.message
    out, err = capfd.readouterr()
    assert out == "" and err == ""
