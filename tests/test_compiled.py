"""The compiled Gauss-Newton loop (``kernel="compiled"``, the default) against the Python loop
(``kernel="python"``, :class:`solvers.gauss_newton._Iteration`), and its dense algebra against
NumPy's.

The two loops take the same decisions on different round-off (module docstring of
:mod:`solvers.gauss_newton_compiled`), so they are compared as two implementations of one
method, not bit for bit:

- the same status on every problem;
- where both converged: the same iterations to one, the cost to 1e-9 relative (or 1e-18 at the
  floor of a zero-residual problem, where the cost is round-off), and x to 1e-4 of the
  estimate's standard deviation (``diag((J^T J)^-1)`` at the Python x: J is whitened by the
  noise, so this is the scale on which x is known at all);
- most problems (80%; measured 86-100% on the sets below) with exactly the same number of
  iterations (the others differ by one, at the floor of the cost).

Evaluations are not compared: at the floor of the cost, whether the last full step decreases
the merit is a coin toss on the last bits, and a lost toss costs up to ``max_halvings``
evaluations before the loop stops (both loops stop there with the same status).

Excluded: ``max_halvings=0, rtol=1e-12`` (``test_batch``'s "no-halving" set). With no halving
and a tolerance at round-off, SUCCESS against STALLED is itself decided by the last bits
(9 of 90 fig8 problems differ).
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

import constrained_tma as ctma
from catalogue import straight_scenario
from constrained_tma import Constraint, course, range_at
from constrained_tma.bound_functional import BoundFunctional
from constrained_tma.solvers import compiled_algebra as algebra
from constrained_tma.solvers import gauss_newton_batch
from constrained_tma.solvers import gauss_newton_rows as rows
from test_batch import PAPER, catalogue_problems, general_problems, mixed_batch, monte_carlo

SIGMA_FRACTION = 1e-4
COST_RTOL, COST_FLOOR = 1e-9, 1e-18
SAME_ITERATIONS = 0.8


def sigma_units(problem, x, dx) -> float:
    """Largest |dx_i| over the standard deviation of x_i, ``sqrt(diag((J^T J)^-1))`` at x."""
    _, jac = problem.residuals_and_jacobian(x)
    return float(np.max(np.abs(dx) / np.sqrt(np.diag(np.linalg.inv(jac.T @ jac)))))


def assert_agree(problems, where, **options):
    compiled = ctma.solve_batch(problems, **options)
    python = [ctma.solve(p, kernel="python", **options) for p in problems]
    same_iterations = 0
    for k, (problem, c, p) in enumerate(zip(problems, compiled, python)):
        tag = f"{where} problem {k}"
        assert (c.extras["kernel"], p.extras["kernel"]) == ("compiled", "python"), tag   # not Python twice
        assert c.status is p.status, (tag, c.message, p.message)
        same_iterations += c.iterations == p.iterations
        if not p.success:
            continue
        assert abs(c.iterations - p.iterations) <= 1, tag
        assert abs(c.cost - p.cost) <= max(COST_RTOL * p.cost, COST_FLOOR), (tag, c.cost, p.cost)
        assert sigma_units(problem, p.x, c.x - p.x) <= SIGMA_FRACTION, tag
        assert c.extras["active"] == p.extras["active"], tag
    assert same_iterations >= SAME_ITERATIONS * len(problems), (where, same_iterations, len(problems))


@pytest.mark.parametrize("options", [{}, PAPER], ids=["default", "paper"])
def test_catalogue(options):
    assert_agree(list(catalogue_problems()), "catalogue", **options)


@pytest.mark.parametrize("options", [{}, PAPER, dict(max_halvings=2), dict(lambda_cap=10.0, lambda_growth=100.0),
                                     dict(max_iterations=3)],
                         ids=["default", "paper", "few-halvings", "low-cap", "three-iterations"])
def test_monte_carlo(options):
    assert_agree(list(monte_carlo()), "fig8", **options)


@pytest.mark.parametrize("options", [{}, PAPER], ids=["default", "paper"])
def test_general_constraints(options):
    assert_agree(general_problems(), "general", **options)


@pytest.mark.parametrize("options", [{}, dict(max_iterations=6)], ids=["default", "six-iterations"])
def test_mixed_outcomes(options):
    """Success on and off the bound, out of iterations, NaN residuals, a start at the optimum,
    a Jacobian of rank 2: the numerical failures with the Python loop's statuses and details."""
    problems = mixed_batch()
    assert_agree(problems, "mixed", **options)
    python = [ctma.solve(q, kernel="python", **options) for q in problems]
    for c, p in zip(ctma.solve_batch(problems, **options), python):
        assert c.extras.get("detail") == p.extras.get("detail")


# -- the dense algebra against NumPy ------------------------------------------------------------
RNG = np.random.default_rng(20261215)


@pytest.mark.parametrize("rows", [5, 8, 201])
def test_householder_gives_numpys_r_and_projection(rows):
    aug = RNG.normal(size=(rows, 5)) * np.array([1.0, 1e3, 1e-3, 1.0, 10.0])
    work = aug.copy()
    algebra.householder(work, rows)
    reference = np.linalg.qr(aug, mode="r")[:4]
    signs = np.sign(np.diag(reference)) * np.sign(np.diag(work[:4, :4]))   # R is unique up to row signs
    np.testing.assert_allclose(signs[:, None] * np.triu(work[:4]), reference, rtol=1e-12,
                               atol=1e-12 * np.abs(aug).max())
    # the least-squares solution read off R: U g = Q^T f
    step = np.linalg.solve(np.triu(work[:4, :4]), work[:4, 4])
    np.testing.assert_allclose(step, np.linalg.lstsq(aug[:, :4], aug[:, 4], rcond=None)[0], rtol=1e-10)


def test_householder_of_a_tiny_and_a_zero_column():
    aug = RNG.normal(size=(9, 5))
    aug[:, 1] *= 1e-160                 # sum of squares underflows: the scaled norm
    aug[1:, 2] = 0.0
    work = aug.copy()
    algebra.householder(work, 9)
    np.testing.assert_allclose(np.abs(np.diag(work[:4, :4])), np.abs(np.diag(np.linalg.qr(aug, mode="r")[:4])),
                               rtol=1e-12)


def test_gaussian_elimination_and_a_singular_matrix():
    a = RNG.normal(size=(3, 3))
    b = RNG.normal(size=3)
    out = b.copy()
    assert algebra.solve_in_place(a.copy(), out, 3)
    np.testing.assert_allclose(out, np.linalg.solve(a, b), rtol=1e-12)
    singular = np.array([[1.0, 2.0], [2.0, 4.0]])
    assert not algebra.solve_in_place(singular, np.ones(2), 2)


def test_eigh4_against_numpy():
    for _ in range(20):
        m = RNG.normal(size=(4, 4))
        sym = m + m.T
        sym[0] *= 1e-6
        sym[:, 0] *= 1e-6
        w, v = np.empty(4), np.empty((4, 4))
        algebra.eigh4(sym.copy(), w, v)
        reference = np.linalg.eigvalsh(sym)
        np.testing.assert_allclose(w, reference, atol=1e-13 * np.abs(reference).max())
        np.testing.assert_allclose(sym @ v, v * w, atol=1e-12 * np.abs(reference).max())
        np.testing.assert_allclose(v.T @ v, np.eye(4), atol=1e-13)


@pytest.mark.parametrize("count", [1, 2, 3])
def test_basis_and_multipliers_against_lstsq(count):
    grads = RNG.normal(size=(count, 4))
    rhs = RNG.normal(size=4)
    basis, mu = np.empty((4, 4)), np.empty(count)
    rank = algebra.basis_and_multipliers(grads, count, rhs, basis, mu)
    assert rank == count
    np.testing.assert_allclose(mu, np.linalg.lstsq(grads.T, rhs, rcond=None)[0], rtol=1e-12)
    q = np.linalg.qr(grads.T)[0]
    np.testing.assert_allclose(basis[:rank].T @ basis[:rank], q @ q.T, atol=1e-14)    # the same projector
    python_basis, python_mu = rows.basis_and_multipliers(grads, rhs)                   # the Python loop's
    np.testing.assert_allclose(python_mu, mu, rtol=1e-12)
    np.testing.assert_allclose(python_basis.T @ python_basis, q @ q.T, atol=1e-14)


def test_dependent_gradient_gets_no_multiplier():
    grads = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 2.0, 0.0], [0.0, 1.0, 0.0, 1.0]])
    rhs = RNG.normal(size=4)
    basis, mu = np.empty((4, 4)), np.empty(3)
    assert algebra.basis_and_multipliers(grads, 3, rhs, basis, mu) == 2
    assert mu[1] == 0.0
    python_basis, python_mu = rows.basis_and_multipliers(grads, rhs)
    assert len(python_basis) == 2 and python_mu[1] == 0.0
    np.testing.assert_allclose(python_mu, mu, rtol=1e-12, atol=1e-15)
    fitted = grads.T @ mu
    np.testing.assert_allclose(fitted, grads.T @ np.linalg.lstsq(grads.T, rhs, rcond=None)[0], atol=1e-12)


@pytest.mark.parametrize("angle", [1e-4, 1e-6, 1e-8])
def test_nearly_dependent_gradients_keep_both_multipliers(angle):
    """Two gradients an angle apart (range and offset near broadside): above DEPENDENT_RTOL
    (1e-10) both are independent and the multipliers are the exact ones, (a, b) for a rhs
    a g1 + b g2; the condition number is ~1/angle, so the error is ~eps/angle."""
    g1, g2 = np.array([0.0, 0.0, 1.0, 0.0]), np.array([0.0, angle, 1.0, 0.0])
    grads = np.array([g1, g2])
    a, b = 0.75, -1.25
    rhs = a * g1 + b * g2
    basis, mu = np.empty((4, 4)), np.empty(2)
    assert algebra.basis_and_multipliers(grads, 2, rhs, basis, mu) == 2
    python_basis, python_mu = rows.basis_and_multipliers(grads, rhs)
    assert len(python_basis) == 2
    tol = 1e2 * np.finfo(float).eps / angle
    np.testing.assert_allclose(mu, [a, b], rtol=tol)
    np.testing.assert_allclose(python_mu, [a, b], rtol=tol)


def test_residuals_and_functionals_against_the_problem():
    """The packed stack's residuals, Jacobian, values, gradients and Hessians against the
    Problem's and BoundFunctional's own (NumPy) at points off the solution."""
    problems = general_problems()[:9]
    for problem in problems:
        data, cons = gauss_newton_batch.pack([problem])
        x = problem.x0 + np.array([1.0, -2.0, 0.003, 0.004])
        fj = np.empty((2 * problem.samples, 5))
        algebra.residuals(0, x, data, fj)
        f, jac = problem.residuals_and_jacobian(x)
        np.testing.assert_allclose(fj[:, 4], f, rtol=1e-13, atol=1e-13 * np.abs(f).max())
        np.testing.assert_allclose(fj[:, :4], jac, rtol=1e-13, atol=1e-13 * np.abs(jac).max())
        kinds, matrix, offset, center, cos_c, sin_c = cons[:6]
        for i, bound in enumerate(problem.bounds):
            args = (kinds[i], matrix[0, i], offset[0, i])
            value = algebra.value(*args, center[0, i], cos_c[0, i], sin_c[0, i], x)
            assert value == pytest.approx(bound.value(x), rel=1e-14, abs=1e-12)
            grad, hess = np.empty(4), np.empty((4, 4))
            assert algebra.gradient(*args, x, grad) and algebra.hessian(*args, x, hess)
            np.testing.assert_allclose(grad, bound.q.gradient(x), rtol=1e-13, atol=1e-15)
            np.testing.assert_allclose(hess, bound.q.hessian(x), rtol=1e-12, atol=1e-15 * np.abs(hess).max())


def test_singular_functional_point():
    problem = general_problems()[0]
    data, cons = gauss_newton_batch.pack([problem])
    kinds, matrix, offset = cons[:3]
    grad, hess = np.empty(4), np.empty((4, 4))
    at_rest = np.array([10.0, 20.0, 0.0, 0.0])      # course at v = 0: no gradient
    assert not algebra.gradient(kinds[0], matrix[0, 0], offset[0, 0], at_rest, grad)
    assert not algebra.hessian(kinds[0], matrix[0, 0], offset[0, 0], at_rest, hess)


def test_warm_up_compiles_the_loop_without_error():
    """What a process pool's parent runs before its workers start (its failures are swallowed
    there, so they must show here)."""
    gauss_newton_batch.warm_up()


def test_dependent_constraint_gradients():
    """Two bounds on one functional, both violated: parallel gradients. Both loops keep one
    direction out of the tangent space and give the second bound no multiplier."""
    case = straight_scenario("closing").realize()
    problem = case.problem
    reach = float(np.hypot(*(case.truth[:2] - problem.sensors[0, 1])))
    problems = [problem.with_constraints(Constraint(range_at(0.0), None, 0.9 * reach),
                                         Constraint(range_at(0.0), None, share * reach, label="again"))
                for share in (0.9, 0.95)]
    assert_agree(problems, "dependent")
    curved = [r.extras["curvature_rows"] for r in ctma.solve_batch(problems)]
    assert curved == [r.extras["curvature_rows"] for r in (ctma.solve(p, kernel="python") for p in problems)]
    assert min(curved) > 0


def test_zero_velocity_with_negative_zeros_reads_the_course_as_the_functional():
    """At v = (-0, -0) the course is atan2 of signed zeros; the compiled ``u = M x - c`` starts
    its sums from +0, as NumPy's matrix product does, so it reads the value ``BoundFunctional``
    reads (180 deg apart otherwise), on which the start's feasibility rests."""
    case = straight_scenario("closing").realize()
    x = np.array([-1.0, -1.0, -0.0, -0.0])
    for centre in (45.0, 225.0):
        problem = case.problem.with_constraints(Constraint(course(), centre - 30.0, centre + 30.0))
        data, cons = gauss_newton_batch.pack([problem])
        kinds, matrix, offset, center, cos_c, sin_c = cons[:6]
        value = algebra.value(kinds[0], matrix[0, 0], offset[0, 0], center[0, 0], cos_c[0, 0], sin_c[0, 0], x)
        assert value == problem.bounds[0].value(x), centre


def test_a_subclass_of_the_built_in_functional_runs_the_python_loop():
    """A user subclass may override value and gradient: it is not packed for the compiled loop."""
    class Scaled(BoundFunctional):
        def value(self, x):
            return 2.0 * super().value(x)

    problem = monte_carlo()[1]
    q = problem.bounds[0].q
    twice = Scaled(q.name, q.kind, q.matrix, q.offset, q.unit)
    assert gauss_newton_batch.stack_key(problem) is not None
    bound = dataclasses.replace(problem.bounds[0], q=twice)
    assert gauss_newton_batch.stack_key(SimpleNamespace(bounds=(bound,), samples=problem.samples)) is None
