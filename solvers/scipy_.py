"""Baselines from ``scipy.optimize``: ``least_squares`` (``scipy-lsq``) and SLSQP (``scipy-slsqp``).

Both minimize the performance index of eq. (4.2), ``PI = sum f^2`` with the residuals of
eq. (4.3), using the Problem's analytic Jacobian (eqs. A.2-A.5); both start from the x0 the
front door passes (``problem.x0`` unless given).

scipy-lsq
    ``least_squares(problem.residuals, x0, jac=problem.jacobian, method=...)`` with
    ``method`` "trf" (default), "lm" or "dogbox" and scipy's own tolerances. It has no
    nonlinear constraints, so :meth:`ScipyLeastSquares.check` refuses a bounded Problem
    before solving, as scipy refuses bounds for "lm". ``max_iterations`` is passed as
    ``max_nfev``, scipy's only limit: at most that many residual evaluations (the start
    included; MINPACK's "lm" may count one more); ``max_iterations=1`` evaluates the start
    (and its Jacobian) only and stops with status 0.

scipy-slsqp
    ``minimize(method="SLSQP")`` on ``PI/2`` with its analytic gradient ``J^T f`` and the
    speed bound as inequality constraints on the squared speed, normalized by ``S_max^2``::

        1 - S^2 / S_max^2 >= 0,        S^2 / S_max^2 - (S_min / S_max)^2 >= 0  (if S_min > 0)

    with analytic constraint Jacobians. An equality bound ``S_min == S_max`` is this pair of
    inequalities, not an ``"eq"`` constraint: at the zero-velocity start the gradient of
    ``S^2`` vanishes, the linearized equality ``0 . d = S*^2`` is inconsistent and SLSQP
    stops at once with "Singular matrix C in LSQ subproblem" (status 6), whereas for an
    inconsistent linearized inequality SLSQP relaxes the subproblem and goes on.

    Preconditioning: SLSQP starts its quasi-Newton (BFGS) Hessian at the identity, which on
    this problem's scales (position ~10-100 L, velocity ~0.01 L/s) makes steps that are
    useless in velocity; unpreconditioned runs ended "successfully" far from the optimum.
    SLSQP therefore works in the whitened variable ``z = U (x - x0)`` where ``J(x0) = Q U``
    is the Householder QR of the start's Jacobian, in which the Gauss-Newton Hessian of
    ``PI/2`` at x0 is the identity: with no binding bound the first SLSQP step is the
    Gauss-Newton step. If ``J(x0)`` is rank-deficient, ``U`` is replaced by the diagonal of
    column norms.

    ``ftol`` is SLSQP's precision goal ``acc``, absolute, on ``PI/2``. No one value suits
    every cost scale: noise-free problems converge to ``PI = 0`` and need it small (1e-12
    recovers the truth to ~2e-7 relative, 1e-10 only to ~1e-6), while the round-off of
    ``PI`` grows with ``PI`` (the residuals are differences of delays ~1e3 sigma), and
    beyond ``PI ~ 1e4`` (speed bounds far from the data) SLSQP can stop near the optimum,
    ~1e-8 relative off, with "Positive directional derivative for linesearch" (STALLED);
    raise ``ftol`` there. fig6's own modes (``PI ~ 1e2-1e3``) converge at 1e-12.

Status codes are mapped through :data:`LSQ_STATUS` and :data:`SLSQP_STATUS` (fallback
``SOLVER_ERROR``); scipy's message goes to ``extras["detail"]`` when not a success.

| solver      | iterations                                       | evaluations                   |
|-------------|--------------------------------------------------|-------------------------------|
| scipy-lsq   | Jacobian evaluations ``njev`` (start + accepted) | residual evaluations ``nfev`` |
| scipy-slsqp | SLSQP major iterations ``nit``                   | cost+gradient ``nfev``        |
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular
from scipy.optimize import least_squares, minimize

from constrained_tma.result import Status

from .base import Outcome, Solver

LSQ_METHODS = ("trf", "lm", "dogbox")

# least_squares' OptimizeResult.status -> Status.
LSQ_STATUS: dict[int, Status] = {
    -2: Status.SOLVER_ERROR,      # stopped by a callback (none is passed)
    -1: Status.SOLVER_ERROR,      # "lm": improper input parameters
    0: Status.MAX_ITERATIONS,     # max_nfev reached
    1: Status.SUCCESS,            # gtol
    2: Status.SUCCESS,            # ftol
    3: Status.SUCCESS,            # xtol
    4: Status.SUCCESS,            # ftol and xtol
}

# SLSQP's exit mode -> Status.
SLSQP_STATUS: dict[int, Status] = {
    0: Status.SUCCESS,            # optimization terminated successfully
    2: Status.SOLVER_ERROR,       # more equality constraints than variables
    3: Status.NUMERICAL_ERROR,    # more than 3n iterations in the LSQ subproblem
    4: Status.INFEASIBLE,         # inequality constraints incompatible
    5: Status.NUMERICAL_ERROR,    # singular matrix E in the LSQ subproblem
    6: Status.NUMERICAL_ERROR,    # singular matrix C in the LSQ subproblem
    7: Status.NUMERICAL_ERROR,    # rank-deficient equality constraint subproblem (HFTI)
    8: Status.STALLED,            # positive directional derivative in the line search
    9: Status.MAX_ITERATIONS,     # iteration limit reached
}


def _positive_number(solver: str, name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not (
            np.isfinite(value) and value > 0):
        raise ValueError(f"{solver}: {name} must be a positive number, got {value!r}")


def _valid_x_scale(x_scale) -> bool:
    if x_scale is None or (isinstance(x_scale, str) and x_scale == "jac"):
        return True
    try:
        values = np.asarray(x_scale, dtype=float).ravel()
    except (TypeError, ValueError):
        return False
    return values.size in (1, 4) and bool(np.all(np.isfinite(values) & (values > 0)))


def _non_finite_start(problem, x0) -> Outcome | None:
    """A failed Outcome when the residuals or Jacobian at x0 are not finite, else None."""
    with np.errstate(invalid="ignore", divide="ignore"):  # checked just below, not warned about
        f, jac = problem.residuals_and_jacobian(x0)
    if np.all(np.isfinite(f)) and np.all(np.isfinite(jac)):
        return None
    return Outcome(x=x0, status=Status.NUMERICAL_ERROR, iterations=0, evaluations=1,
                   extras={"detail": "non-finite residuals or Jacobian at x0"})


def _outcome(x, code: int, table: dict[int, Status], message: str, iterations: int, evaluations: int,
             **extras) -> Outcome:
    status = table.get(int(code), Status.SOLVER_ERROR)
    extras = {"scipy_status": int(code), **extras}
    if not status.success:
        extras["detail"] = f"scipy: {message}"
    return Outcome(x=np.asarray(x, dtype=float), status=status, iterations=int(iterations),
                   evaluations=int(evaluations), extras=extras)


class ScipyLeastSquares(Solver):
    """``scipy.optimize.least_squares``, unconstrained; see the module docstring."""

    name = "scipy-lsq"
    defaults = {
        "max_iterations": 400,  # max_nfev; scipy's own default is 100 n = 400 for the 4 states
        "method": "trf",
        "ftol": 1e-8,
        "xtol": 1e-8,
        "gtol": 1e-8,
        "x_scale": None,        # scipy's default per method (1 for trf/dogbox, "jac" for lm)
    }

    def check(self, problem, options) -> None:
        if problem.is_bounded:
            raise ValueError(f"Method {self.name!r} doesn't support speed bounds "
                             f"(got {problem.speed_bounds}); use with_speed_bounds(None), or a "
                             "constrained solver such as 'ipopt' or 'scipy-slsqp'.")
        if options["method"] not in LSQ_METHODS:
            raise ValueError(f"{self.name}: method must be one of {', '.join(map(repr, LSQ_METHODS))}, "
                             f"got {options['method']!r}")
        for key in ("ftol", "xtol", "gtol"):
            _positive_number(self.name, key, options[key])
        if not _valid_x_scale(options["x_scale"]):
            raise ValueError(f"{self.name}: x_scale must be None, 'jac', or 1 or 4 positive numbers, "
                             f"got {options['x_scale']!r}")

    def run(self, problem, x0, options) -> Outcome:
        failed = _non_finite_start(problem, x0)
        if failed:
            return failed
        res = least_squares(problem.residuals, x0, jac=problem.jacobian, method=options["method"],
                            ftol=options["ftol"], xtol=options["xtol"], gtol=options["gtol"],
                            x_scale=options["x_scale"], max_nfev=options["max_iterations"])
        # "lm" counts no Jacobian evaluation when it stops before its first one.
        njev = res.njev if res.njev is not None else 0
        return _outcome(res.x, res.status, LSQ_STATUS, res.message, max(njev, 1), res.nfev,
                        optimality=float(res.optimality))


class ScipySlsqp(Solver):
    """``scipy.optimize.minimize(method="SLSQP")`` with speed bounds; see the module docstring."""

    name = "scipy-slsqp"
    defaults = {
        "max_iterations": 100,  # maxiter, scipy's default
        "ftol": 1e-12,          # SLSQP's acc: absolute, on PI/2 (see the module docstring)
    }

    def check(self, problem, options) -> None:
        _positive_number(self.name, "ftol", options["ftol"])

    def run(self, problem, x0, options) -> Outcome:
        failed = _non_finite_start(problem, x0)
        if failed:
            return failed
        whitening = _whitening(problem.jacobian(x0))

        def state(z):
            return x0 + solve_triangular(whitening, z)

        def half_cost_and_gradient(z):
            f, jac = problem.residuals_and_jacobian(state(z))
            return 0.5 * float(f @ f), solve_triangular(whitening, jac.T @ f, trans="T")

        res = minimize(half_cost_and_gradient, np.zeros(x0.size), jac=True, method="SLSQP",
                       constraints=_speed_constraints(problem, state, whitening),
                       options={"maxiter": options["max_iterations"], "ftol": options["ftol"]})
        return _outcome(state(res.x), res.status, SLSQP_STATUS, res.message, res.nit, res.nfev)


def _whitening(jac: np.ndarray) -> np.ndarray:
    """Upper-triangular U of ``J = Q U``; the diagonal of column norms if U is near singular."""
    upper = np.linalg.qr(jac, mode="r")
    diag = np.abs(np.diag(upper))
    if diag.min() > 1e-12 * diag.max():
        return upper
    norms = np.linalg.norm(jac, axis=0)
    return np.diag(np.where(norms > 0.0, norms, 1.0))


def _speed_constraints(problem, state, whitening) -> list[dict]:
    """SLSQP inequality constraints ``S_min^2 <= S^2 <= S_max^2``, normalized by ``S_max^2``."""
    if not problem.is_bounded:
        return []
    lo, hi = problem.speed_bounds
    scale = hi**2 if hi > 0.0 else 1.0

    def ratio(z):  # S^2 / S_max^2
        x = state(z)
        return (x[2] ** 2 + x[3] ** 2) / scale

    def ratio_gradient(z):  # d(S^2 / S_max^2)/dz = U^-T [0, 0, 2 v] / S_max^2
        x = state(z)
        return solve_triangular(whitening, np.array([0.0, 0.0, 2.0 * x[2], 2.0 * x[3]]) / scale, trans="T")

    constraints = [{"type": "ineq", "fun": lambda z: np.array([hi**2 / scale - ratio(z)]),
                    "jac": lambda z: -ratio_gradient(z)[None, :]}]
    if lo > 0.0:
        constraints.append({"type": "ineq", "fun": lambda z: np.array([ratio(z) - lo**2 / scale]),
                            "jac": lambda z: ratio_gradient(z)[None, :]})
    return constraints
