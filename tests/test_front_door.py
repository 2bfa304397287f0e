"""The front door: dispatch by name, option validation, Result contract, failure containment."""

import dataclasses

import numpy as np
import pytest

import constrained_tma as ctma
from catalogue import solver_param, straight_scenario
from constrained_tma import solvers


@pytest.fixture
def problem():
    return straight_scenario("paper-fig3").realize().problem


def test_registry_lists_the_design_names_without_importing_them():
    assert solvers.names() == ["gauss-newton", "gauss-newton-paper", "ipopt", "sqp-box", "sqp-soc", "scipy-lsq",
                               "scipy-slsqp"]
    assert solvers.families() == [n for n in solvers.names() if n != "gauss-newton-paper"]
    assert "gauss-newton" in ctma.available_solvers()


def test_unknown_solver_names_the_available_ones(problem):
    with pytest.raises(ValueError, match="unknown solver 'newton'.*gauss-newton"):
        ctma.solve(problem, "newton")


def test_unknown_option_names_the_valid_ones(problem):
    with pytest.raises(ValueError, match="no option 'tolerance'.*max_iterations"):
        ctma.solve(problem, "gauss-newton", tolerance=1e-3)
    with pytest.raises(ValueError, match="max_iterations"):
        ctma.solve(problem, "gauss-newton", max_iterations=0)
    with pytest.raises(ValueError, match="x0"):
        ctma.solve(problem, "gauss-newton", x0=[1.0, 2.0])


# Solvers' run() is patched on the class: patching the registry's instance leaves a bound method
# on the instance after the undo with pytest 8.0, which then hides a later test's class patch.


def test_missing_dependency_raises_import_error_with_hint(monkeypatch):
    monkeypatch.setitem(solvers.REGISTRY, "phantom", ("gauss_newton", "GaussNewton", ("no_such_pkg_xyz",), "no-such-pkg"))
    solvers.get_solver.cache_clear()
    assert "phantom" not in ctma.available_solvers()
    with pytest.raises(ImportError, match="requires that the optional package `no_such_pkg_xyz`.*pip install no-such-pkg"):
        solvers.get_solver("phantom")
    solvers.get_solver.cache_clear()


def test_result_is_frozen_with_recomputed_cost_and_derived_success(problem):
    res = ctma.solve(problem, "gauss-newton")
    assert res.success and res.status is ctma.Status.SUCCESS and res.message == "Converged."
    assert res.cost == problem.cost(res.x) and res.max_violation == 0.0
    assert res.solver == "gauss-newton" and res.solve_time > 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.cost = 0.0
    assert not res.x.flags.writeable


def test_one_iteration_is_not_a_success(problem):
    res = ctma.solve(problem, "gauss-newton", max_iterations=1)
    assert not res.success and res.status is ctma.Status.MAX_ITERATIONS and res.iterations == 1


def test_x0_option_overrides_the_fix(problem):
    start = problem.x0 + np.array([1.0, -1.0, 0.001, 0.0])
    res = ctma.solve(problem, "gauss-newton", x0=start, max_iterations=1)
    assert not np.allclose(res.x, ctma.solve(problem, "gauss-newton", max_iterations=1).x)


def test_numerical_failure_returns_a_failed_result(problem):
    on_sensor = np.concatenate([problem.sensors[0, 0], [0.0, 0.0]])     # zero range: rho undefined
    res = ctma.solve(problem, "gauss-newton", x0=on_sensor)
    assert not res.success and res.status is ctma.Status.NUMERICAL_ERROR


@pytest.mark.parametrize("error, status", [
    (np.linalg.LinAlgError("boom"), ctma.Status.NUMERICAL_ERROR),   # LAPACK: the arithmetic failed
    (FloatingPointError("boom"), ctma.Status.NUMERICAL_ERROR),
    (RuntimeError("boom"), ctma.Status.SOLVER_ERROR),               # CasADi's error type
    (ValueError("boom"), ctma.Status.SOLVER_ERROR),                 # SciPy refusing non-finite numbers
])
def test_a_numerical_failure_becomes_a_failed_result(problem, monkeypatch, error, status):
    impl = solvers.get_solver("gauss-newton")

    def explode(*args, **kwargs):
        raise error

    monkeypatch.setattr(type(impl), "run", explode)
    res = ctma.solve(problem, "gauss-newton")
    assert res.status is status and f"{type(error).__name__}: boom" in res.message
    assert res.extras["kernel"] == "compiled"   # the implementation that was running


@pytest.mark.parametrize("solver", [solver_param(name) for name in solvers.names()])
def test_a_failed_run_records_the_kernel_a_run_records(problem, monkeypatch, solver):
    """The kernel of a run that raised (``Solver.kernel``) is the one a normal run records."""
    impl = solvers.get_solver(solver)
    ran = ctma.solve(problem, solver).extras["kernel"]

    def explode(*args, **kwargs):
        raise ValueError("boom")

    monkeypatch.setattr(type(impl), "run", explode)
    assert ctma.solve(problem, solver).extras["kernel"] == ran


@pytest.mark.parametrize("error", [TypeError("boom"), AttributeError("boom"), NameError("boom"), KeyError("boom"),
                                   ImportError("boom"), NotImplementedError("boom"), RecursionError("boom")])
def test_a_programming_error_raises(problem, monkeypatch, error):
    impl = solvers.get_solver("gauss-newton")

    def explode(*args, **kwargs):
        raise error

    monkeypatch.setattr(type(impl), "run", explode)
    with pytest.raises(type(error), match="boom"):
        ctma.solve(problem, "gauss-newton")


def test_success_beyond_the_feasibility_tolerance_is_downgraded(problem, monkeypatch):
    impl = solvers.get_solver("gauss-newton")
    from constrained_tma.solvers.base import Outcome

    truth = straight_scenario("paper-fig3").truth()
    monkeypatch.setattr(type(impl), "run", lambda self, p, x0, o: Outcome(truth, ctma.Status.SUCCESS, 1, 1))
    bounded = problem.with_speed_bounds(0.0, 0.005)          # the truth's speed 0.01 violates it
    res = ctma.solve(bounded, "gauss-newton")
    # max_violation is dimensionless: violation 0.005 L/s over the speed scale S_max = 0.005 L/s;
    # extras["violations"] gives it per label in the constraint's own unit.
    assert res.status is ctma.Status.INFEASIBLE and res.max_violation == pytest.approx(1.0)
    assert res.extras["violations"] == {"speed": pytest.approx(0.005)}


def test_violations_are_reported_per_label_over_each_scale(problem, monkeypatch):
    impl = solvers.get_solver("gauss-newton")
    from constrained_tma.solvers.base import Outcome

    truth = straight_scenario("paper-fig3").truth()      # speed 0.01 L/s, course 45 deg
    monkeypatch.setattr(type(impl), "run", lambda self, p, x0, o: Outcome(truth, ctma.Status.SUCCESS, 1, 1))
    bounded = problem.with_constraints(ctma.Constraint(ctma.speed(), 0.0, 0.02),
                                       ctma.Constraint(ctma.course(), 50.0, 60.0, label="heading band"))
    res = ctma.solve(bounded, "gauss-newton")
    # speed feasible; course 5 deg below the arc, over the angular scale of 1 deg
    assert res.status is ctma.Status.INFEASIBLE and res.max_violation == pytest.approx(5.0)
    assert res.extras["violations"] == {"speed": 0.0, "heading band": pytest.approx(5.0)}
    feasible = problem.with_constraints(ctma.Constraint(ctma.course(), 40.0, 50.0))
    res = ctma.solve(feasible, "gauss-newton")
    assert res.success and res.max_violation == 0.0 and res.extras["violations"] == {"course": 0.0}
