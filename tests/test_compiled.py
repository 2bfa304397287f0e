"""The Gauss-Newton loop compiled against the same loop run wholly by Python, and its LAPACK
binding against NumPy's.

There is one loop (:mod:`solvers.gauss_newton_loop`). numba reads ``NUMBA_DISABLE_JIT`` at
import, so the interpreted reference runs in a subprocess with ``NUMBA_DISABLE_JIT=1``: every
function of the package is plain Python there (the residual kernel, the functionals, the loop)
and LAPACK is called through ``scipy.linalg.lapack``. The two runs make the same IEEE
operations (numba compiles without ``fastmath``) and call the same LAPACK, so they are
compared as one method on round-off: per problem the same status, iterations and evaluations,
x to ``ROUND_OFF`` relative, and the cost to what that x difference and the cost's own
rounding allow (:func:`cost_resolution`: the residuals are differences of ranges over
``c sigma``, which cancels some ten digits on the catalogue's short arrays). Measured: the paper's iteration bit for bit; the default one
bit for bit on about two problems in three, the others 1e-14 relative in x (LAPACK's
``syevd`` and ``geqrf`` reached through two bindings that size their workspace differently,
and NumPy's array expressions against numba's loops in the curvature rows).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import constrained_tma as ctma
from catalogue import straight_scenario
from constrained_tma import Constraint, course, range_at
from constrained_tma.model.functionals import BoundFunctional
from constrained_tma.numerics import lapack
from constrained_tma.solvers.gauss_newton import batch as gauss_newton_batch, kernels as gauss_newton_kernels, rows as gauss_newton_rows

EPS = np.finfo(float).eps
ROUND_OFF = 1e3 * EPS
HERE = Path(__file__).parent

# name -> (problems, options): built identically here and in the interpreted subprocess.
SETS = """
import test_batch as tb
from test_compiled import dependent_problems, user_problems
SETS = {
    "catalogue": (tb.catalogue_problems(), {}),
    "catalogue-paper": (tb.catalogue_problems(), tb.PAPER),
    "fig8": (tb.monte_carlo(frequencies=(0.1, 1.0, 10.0), runs=2), {}),
    "fig8-paper": (tb.monte_carlo(frequencies=(0.1, 1.0, 10.0), runs=2), tb.PAPER),
    "fig8-low-cap": (tb.monte_carlo(frequencies=(1.0,), runs=2), dict(lambda_cap=10.0, lambda_growth=100.0)),
    "general": (tb.general_problems(), {}),
    "mixed": (tb.mixed_batch(), dict(max_iterations=6)),
    "user": (user_problems(), {}),
    "dependent": (dependent_problems(), {}),
}
"""

SOLVE = SETS + """
import json, sys
import constrained_tma as ctma
out = {}
for name, (problems, options) in SETS.items():
    out[name] = [dict(status=r.status.name, iterations=r.iterations, evaluations=r.evaluations, x=r.x.tolist(),
                      cost=r.cost, kernel=r.extras["kernel"]) for r in (ctma.solve(p, **options) for p in problems)]
json.dump(out, sys.stdout)
"""


def user_problems():
    """Range from the origin as a user-written functional (callbacks), upper-bounded near the truth."""
    case = straight_scenario("closing").realize()
    distance = ctma.UserFunctional("origin distance", value=lambda x: float(np.hypot(x[0], x[1])),
                                   gradient=lambda x: np.array([x[0], x[1], 0.0, 0.0]) / np.hypot(x[0], x[1]),
                                   unit="L")
    reach = float(np.hypot(*case.truth[:2]))
    return [case.problem.with_constraints(Constraint(distance, None, share * reach)) for share in (0.95, 0.98)]


def dependent_problems():
    """Two bounds on one functional, both violated: parallel gradients."""
    case = straight_scenario("closing").realize()
    reach = float(np.hypot(*(case.truth[:2] - case.problem.sensors[0, 1])))
    return [case.problem.with_constraints(Constraint(range_at(0.0), None, 0.9 * reach),
                                          Constraint(range_at(0.0), None, share * reach, label="again"))
            for share in (0.9, 0.95)]


def cost_resolution(problem, x, dx) -> float:
    """How far two evaluations of the cost at x and x + dx may differ: the first-order change
    ``|2 J^T f| . |dx|`` plus the cost's own rounding, ``2 sum_k |f_k| |df_k|`` with each residual
    a difference of two ranges (up to R, the largest) over c sigma, rounded to a few eps R."""
    f, jac = problem.residuals_and_jacobian(x)
    positions = x[:2] + problem.times[:, None] * x[2:]
    reach = float(np.max(np.hypot(*(positions[:, None, :] - problem.sensors).transpose(2, 0, 1))))
    rounding = 4.0 * EPS * reach / (problem.sound_speed * problem.sigma)
    return float(np.abs(2.0 * jac.T @ f) @ np.abs(dx)) + 2.0 * float(np.abs(f).sum()) * rounding


@pytest.fixture(scope="module")
def interpreted():
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONPATH": str(HERE)}
    done = subprocess.run([sys.executable, "-c", SOLVE], capture_output=True, text=True, env=env, cwd=HERE,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout)


def built_sets():
    namespace: dict = {}
    exec(SETS, namespace)       # the same definitions the subprocess runs
    return namespace["SETS"]


@pytest.mark.parametrize("name", ["catalogue", "catalogue-paper", "fig8", "fig8-paper", "fig8-low-cap", "general",
                                  "mixed", "user", "dependent"])
def test_compiled_loop_is_the_interpreted_loop(name, interpreted):
    problems, options = built_sets()[name]
    reference = interpreted[name]
    assert len(reference) == len(problems)
    for k, (problem, ref) in enumerate(zip(problems, reference)):
        res = ctma.solve(problem, **options)
        tag = f"{name} problem {k}"
        assert res.extras["kernel"] == "compiled" and ref["kernel"] == "compiled", tag   # the option, not the JIT
        assert res.status.name == ref["status"], (tag, res.message)
        if res.status is ctma.Status.NUMERICAL_ERROR:
            continue    # Python's float division raises where IEEE's gives inf: the same status, fewer counts
        assert (res.iterations, res.evaluations) == (ref["iterations"], ref["evaluations"]), tag
        x_ref = np.array(ref["x"])
        if np.all(np.isfinite(x_ref)):
            np.testing.assert_allclose(res.x, x_ref, rtol=ROUND_OFF, atol=ROUND_OFF * np.abs(x_ref).max(), err_msg=tag)
            assert abs(res.cost - ref["cost"]) <= cost_resolution(problem, x_ref, res.x - x_ref), tag
    assert {r["kernel"] for r in reference} == {"compiled"}


def test_the_interpreted_run_is_interpreted():
    """Under NUMBA_DISABLE_JIT=1 the loop is a plain function (no machine code ran)."""
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    code = ("from constrained_tma.numerics import lapack as l\nfrom constrained_tma.solvers.gauss_newton import loop as g\n"
            "import types; print(isinstance(g._solve_one, types.FunctionType), isinstance(l.geqrf, types.FunctionType))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert done.stdout.split() == ["True", "True"], done.stderr


# -- LAPACK through numba against NumPy ----------------------------------------------------------
RNG = np.random.default_rng(20261224)


def fortran(a, rows=None):
    """a in a Fortran-ordered array with ``rows`` rows (more than a's: a leading dimension)."""
    out = np.zeros((rows or a.shape[0], a.shape[1]), order="F")
    out[:a.shape[0]] = a
    return out


@pytest.mark.parametrize("rows", [5, 8, 201])
def test_geqrf_and_trtrs_give_numpys_r_and_the_least_squares_step(rows):
    aug = RNG.normal(size=(rows, 5)) * np.array([1.0, 1e3, 1e-3, 1.0, 10.0])
    work, tau = fortran(aug, rows + 7), np.empty(5)
    assert lapack.geqrf(work, rows, 5, tau) == 0
    reference = np.linalg.qr(aug, mode="r")
    signs = np.sign(np.diag(reference)) * np.sign(np.diag(work[:5, :5]))   # R is unique up to row signs
    np.testing.assert_allclose(signs[:, None] * np.triu(work[:5]), reference, rtol=0, atol=1e2 * EPS * np.abs(aug).max())
    step = work[:4, 4].copy()
    assert lapack.trtrs(work, 4, step) == 0
    np.testing.assert_allclose(step, np.linalg.lstsq(aug[:, :4], aug[:, 4], rcond=None)[0], rtol=1e-10)
    back = work[:4, 4].copy()
    assert lapack.trtrs(work, 4, back, True) == 0      # U^T y = b
    np.testing.assert_allclose(np.triu(work[:4, :4]).T @ back, work[:4, 4], rtol=1e-12)


def test_orgqr_gives_an_orthonormal_q_of_the_factor():
    a = RNG.normal(size=(4, 2))
    work, tau = fortran(a), np.empty(4)
    lapack.geqrf(work, 4, 2, tau)
    upper = np.triu(work[:2, :2])
    q = np.zeros((4, 4), order="F")
    q[:, :2] = work[:, :2]
    assert lapack.orgqr(q, 4, 4, 2, tau) == 0
    np.testing.assert_allclose(q.T @ q, np.eye(4), atol=10 * EPS)
    np.testing.assert_allclose(q[:, :2] @ upper, a, atol=10 * EPS * np.abs(a).max())


def test_syevd_against_numpy():
    for _ in range(20):
        m = RNG.normal(size=(4, 4))
        sym = m + m.T
        sym[0] *= 1e-6
        sym[:, 0] *= 1e-6
        work, w = fortran(sym), np.empty(4)
        assert lapack.syevd(work, 4, w) == 0
        reference = np.linalg.eigvalsh(sym)
        np.testing.assert_allclose(w, reference, atol=1e2 * EPS * np.abs(reference).max())
        np.testing.assert_allclose(sym @ work, work * w, atol=1e2 * EPS * np.abs(reference).max())


def test_gesv_and_a_singular_matrix():
    a, b = RNG.normal(size=(3, 3)), RNG.normal(size=3)
    out = b.copy()
    assert lapack.gesv(fortran(a), 3, out) == 0
    np.testing.assert_allclose(out, np.linalg.solve(a, b), rtol=1e-12)
    assert lapack.gesv(fortran(np.array([[1.0, 2.0], [2.0, 4.0]])), 2, np.ones(2)) > 0


# -- the loop's pieces ------------------------------------------------------------------------------
@pytest.mark.parametrize("count", [1, 2, 3])
def test_basis_and_multipliers_against_lstsq(count):
    grads, rhs = RNG.normal(size=(count, 4)), RNG.normal(size=4)
    basis, mu = np.empty((4, 4)), np.empty(count)
    rank = gauss_newton_rows.basis_and_multipliers(grads, count, rhs, basis, mu)
    assert rank == count
    np.testing.assert_allclose(mu, np.linalg.lstsq(grads.T, rhs, rcond=None)[0], rtol=1e-12)
    q = np.linalg.qr(grads.T)[0]
    np.testing.assert_allclose(basis[:rank].T @ basis[:rank], q @ q.T, atol=1e2 * EPS)    # the same projector


def test_dependent_gradient_gets_no_multiplier():
    grads = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 2.0, 0.0], [0.0, 1.0, 0.0, 1.0]])
    rhs = RNG.normal(size=4)
    basis, mu = np.empty((4, 4)), np.empty(3)
    assert gauss_newton_rows.basis_and_multipliers(grads, 3, rhs, basis, mu) == 2
    assert mu[1] == 0.0
    np.testing.assert_allclose(grads.T @ mu, grads.T @ np.linalg.lstsq(grads.T, rhs, rcond=None)[0], atol=1e-12)


@pytest.mark.parametrize("angle", [1e-4, 1e-6, 1e-8])
def test_nearly_dependent_gradients_keep_both_multipliers(angle):
    """Two gradients an angle apart (range and offset near broadside): above DEPENDENT_RTOL
    (1e-10) both are independent and the multipliers are the exact ones, (a, b) for a rhs
    a g1 + b g2; the condition number is ~1/angle, so the error is ~eps/angle."""
    g1, g2 = np.array([0.0, 0.0, 1.0, 0.0]), np.array([0.0, angle, 1.0, 0.0])
    a, b = 0.75, -1.25
    basis, mu = np.empty((4, 4)), np.empty(2)
    assert gauss_newton_rows.basis_and_multipliers(np.array([g1, g2]), 2, a * g1 + b * g2, basis, mu) == 2
    np.testing.assert_allclose(mu, [a, b], rtol=1e2 * EPS / angle)


def test_residuals_and_functionals_against_the_problem():
    """The packed stack's residuals, Jacobian, values, gradients and Hessians against the
    Problem's and BoundFunctional's own (NumPy) at points off the solution."""
    from test_batch import general_problems

    for problem in general_problems()[:9] + user_problems():
        data, cons = gauss_newton_batch.pack([problem])
        x = problem.x0 + np.array([1.0, -2.0, 0.003, 0.004])
        fj = np.empty((2 * problem.samples, 5))
        gauss_newton_kernels.residuals(0, x, data, fj)
        f, jac = problem.residuals_and_jacobian(x)
        np.testing.assert_allclose(fj[:, 4], f, rtol=1e-13, atol=1e-13 * np.abs(f).max())
        np.testing.assert_allclose(fj[:, :4], jac, rtol=1e-13, atol=1e-13 * np.abs(jac).max())
        with gauss_newton_kernels.user_functionals([problem]) as token:
            cons = (*cons[:10], np.int64(token))
            for i, bound in enumerate(problem.bounds):
                assert gauss_newton_kernels.q_value(cons, 0, i, x) == pytest.approx(bound.value(x), rel=1e-14,
                                                                                    abs=1e-12)
                grad, hess = np.empty(4), np.empty((4, 4))
                assert gauss_newton_kernels.q_gradient(cons, 0, i, x, grad)
                np.testing.assert_allclose(grad, bound.q.gradient(x), rtol=1e-13, atol=1e-15)
                if getattr(bound.q, "hessian", None) is None:
                    assert not gauss_newton_kernels.q_hessian(cons, 0, i, x, hess)     # none given: no curvature
                    continue
                assert gauss_newton_kernels.q_hessian(cons, 0, i, x, hess)
                np.testing.assert_allclose(hess, bound.q.hessian(x), rtol=1e-12, atol=1e-15 * np.abs(hess).max())


def test_singular_functional_point():
    from test_batch import general_problems

    _, cons = gauss_newton_batch.pack([general_problems()[0]])
    grad, hess = np.empty(4), np.empty((4, 4))
    at_rest = np.array([10.0, 20.0, 0.0, 0.0])      # course at v = 0: no gradient
    assert not gauss_newton_kernels.q_gradient(cons, 0, 0, at_rest, grad)
    assert not gauss_newton_kernels.q_hessian(cons, 0, 0, at_rest, hess)


def test_warm_up_compiles_the_loop_without_error():
    from constrained_tma.solvers.gauss_newton import solver as gauss_newton

    gauss_newton.warm_up()


def test_dependent_constraint_gradients_keep_one_direction():
    curved = [r.extras["curvature_rows"] for r in ctma.solve_batch(dependent_problems())]
    assert min(curved) > 0


def test_zero_velocity_with_negative_zeros_reads_the_course_as_the_functional():
    """At v = (-0, -0) the course is atan2 of signed zeros; the compiled ``u = M x - c`` starts
    its sums from +0, as NumPy's matrix product does, so it reads the value ``BoundFunctional``
    reads (180 deg apart otherwise), on which the start's feasibility rests."""
    case = straight_scenario("closing").realize()
    x = np.array([-1.0, -1.0, -0.0, -0.0])
    for centre in (45.0, 225.0):
        problem = case.problem.with_constraints(Constraint(course(), centre - 30.0, centre + 30.0))
        _, cons = gauss_newton_batch.pack([problem])
        assert gauss_newton_kernels.q_value(cons, 0, 0, x) == problem.bounds[0].value(x), centre


def test_a_subclass_of_the_built_in_functional_is_called_back():
    """A user subclass may override value and gradient: the loop calls its methods (kind user)
    and solve_batch solves it on its own."""
    class Scaled(BoundFunctional):
        def value(self, x):
            return 2.0 * super().value(x)

    from test_batch import monte_carlo

    problem = monte_carlo()[1]
    q = problem.bounds[0].q
    twice = Scaled(q.name, q.kind, q.matrix, q.offset, q.unit)
    assert gauss_newton_batch.stack_key(problem) is not None
    changed = SimpleNamespace(**{key: getattr(problem, key) for key in
                                 ("samples", "sigma", "delay_sigma", "sound_speed", "times", "delays", "sensors")},
                              bounds=(dataclasses.replace(problem.bounds[0], q=twice),))
    assert gauss_newton_batch.stack_key(changed) is None
    _, cons = gauss_newton_batch.pack([changed])
    assert gauss_newton_kernels.KINDS[cons[0][0]] == "user"
