"""Baselines from ``scipy.optimize``: ``least_squares`` (``scipy-lsq``) and SLSQP (``scipy-slsqp``).

Both minimize the performance index of eq. (4.2), ``PI = sum f^2`` with the residuals of
eq. (4.3), using the Problem's analytic Jacobian (eqs. A.2-A.5); both start from the x0 the
front door passes (``problem.x0`` unless given).

scipy-lsq
    ``least_squares(problem.residuals, x0, jac=problem.jacobian, method=...)`` with
    ``method`` "trf" (default), "lm" or "dogbox" and scipy's own tolerances. It has no
    nonlinear constraints, so :meth:`ScipyLeastSquares.check` refuses a Problem with any
    constraint before solving (naming them, and pointing at ``with_constraints()`` and the
    constrained solvers), as scipy refuses bounds for "lm". ``max_iterations`` is passed as
    ``max_nfev``, scipy's only limit: at most that many residual evaluations (the start
    included; MINPACK's "lm" may count one more); ``max_iterations=1`` evaluates the start
    (and its Jacobian) only and stops with status 0.

scipy-slsqp
    ``minimize(method="SLSQP")`` on ``PI/2`` with its analytic gradient ``J^T f`` and every
    bound of ``problem.bounds`` as smooth rows ``lbg <= g(x) <= ubg``
    (:mod:`constrained_tma.solvers.bound_forms`, the rows ipopt uses, each dimensionless:
    normalized by the bound's feasibility scale ``s``): a norm (speed, range) as
    ``|u|^2 / s^2`` with squared bounds, a lower bound ``<= 0`` left out; a linear one
    (offset) as ``u / s``; an angle (course, bearing) as the wedge of two linear inequalities
    in u for arcs up to 180 deg (``e_lo x u = 0`` and ``e_lo . u >= 0`` for an equality), the
    relative angle about the arc's centre for wider arcs. Every finite side of every row is
    one SLSQP inequality, ``g - lbg >= 0`` or ``ubg - g >= 0``, with its analytic Jacobian::

        e.g. speed in [S_min, S_max]:   (S_max^2 - S^2) / s^2 >= 0,   (S^2 - S_min^2) / s^2 >= 0

    A user-written functional is one row ``q(x) / s`` through its value and gradient
    callables (its Hessian is not used).

    Singular points: the norm, wedge and ray rows are smooth everywhere, so the fix (v = 0)
    is an ordinary start; there ``|u|^2`` has a zero gradient, so a lower speed side is
    linearized as ``0 . d >= S_min^2``, inconsistent, and SLSQP relaxes the subproblem and
    goes on. The relative-angle row (arcs wider than 180 deg) and a user functional whose
    gradient is not finite take a zero gradient at that iterate (the arc row is 0 there,
    inside the arc): left out of that step's linearization.

    An equality (a norm with ``S_min == S_max``, the ray's ``e_lo x u = 0``) is a pair of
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
    beyond ``PI ~ 1e3`` (bounds far from the data) a goal of 1e-12 is below the round-off
    of ``PI/2`` and SLSQP's line search fails at the optimum ("Positive directional
    derivative for linesearch", mode 8). After such a stop SLSQP goes on once from its point
    with ``acc`` raised to :data:`SLSQP_ROUNDOFF` (1e-13) times ``PI/2`` there, for the
    iterations left (``extras["ftol_floor"]``); it then converges, to ~1e-10 of the
    reference on the general-bounds catalogue. fig6's own modes (``PI ~ 1e2-1e3``) converge
    at 1e-12 directly.

    Per-solve overhead (:mod:`.slsqp`): SLSQP's own step is small on 4 variables
    (~10 us), so what surrounds it is most of the time. The solver calls SciPy's public
    ``minimize(method="SLSQP")``, its overhead included (the baseline a user runs); around it
    one ``x(z)`` per point is shared by the cost and the rows, the start's residuals and
    Jacobian are reused, and LAPACK ``trtrs`` is called as ``solve_triangular`` calls it
    (measured by ``python benchmarks/overhead_study.py --ablate``). The rows are every
    kind's own form (:class:`~constrained_tma.solvers.bound_forms.NumericRows`); issue 20 removed
    the special case of norm and linear rows (``FastRows``). The copy of ``_minimize_slsqp``'s loop
    around SciPy's private step that issue 11 added (0.62 / 1.14 / 0.79 ms a solve less on
    fig8 unconstrained / equality / inequality) was removed by issue 18.

Recording (option ``record``, docs/solvers.md "Recording the iterates")
    With ``record=True``, ``extras["history"]``: the start, then for scipy-lsq each new point at
    which ``least_squares`` evaluates the Jacobian (it is handed ``problem.jacobian`` wrapped:
    each accepted step of "trf" and "dogbox", each outer iteration of MINPACK's "lm"), for
    scipy-slsqp each point a line search accepted (where SLSQP asks for the gradient,
    :class:`.slsqp.Accepted`), in x; last the returned x. Not the libraries' ``callback``:
    ``least_squares`` has none for "lm" and calls it after an iteration without a step too,
    and SLSQP's sees the first trial point of an iteration's line search, once a return to Python.

Status codes are mapped through :data:`LSQ_STATUS` and :data:`SLSQP_STATUS` (fallback
``SOLVER_ERROR``); scipy's message goes to ``extras["detail"]`` when not a success.

| solver      | iterations                                       | evaluations                   |
|-------------|--------------------------------------------------|-------------------------------|
| scipy-lsq   | Jacobian evaluations ``njev`` (start + accepted) | residual evaluations ``nfev`` |
| scipy-slsqp | SLSQP major iterations ``nit``                   | cost+gradient ``nfev``        |
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from constrained_tma.model.result import Status

from ..base import History, Outcome, Solver, check_record
from ..bound_forms import NumericRows
from .slsqp import Accepted, WhitenedProblem, slsqp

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

# Relative round-off of PI/2 (~500 machine epsilons): SLSQP's precision goal is floored at this
# times PI/2 after a failed line search (module docstring).
SLSQP_ROUNDOFF = 1e-13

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


def _iteration_limit(solver: str, value) -> None:
    """``max_iterations`` (scipy's ``max_nfev`` / ``maxiter``) must be an integer >= 1 (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{solver}: max_iterations must be an integer >= 1, got {value!r}")


def _valid_x_scale(x_scale) -> bool:
    if x_scale is None or (isinstance(x_scale, str) and x_scale == "jac"):
        return True
    try:
        values = np.asarray(x_scale, dtype=float).ravel()
    except (TypeError, ValueError):
        return False
    return values.size in (1, 4) and bool(np.all(np.isfinite(values) & (values > 0)))


def _start(problem, x0) -> tuple[Outcome | None, np.ndarray, np.ndarray]:
    """``(failed, f, J)`` at x0: a failed Outcome when the residuals or Jacobian are not
    finite, else None."""
    with np.errstate(invalid="ignore", divide="ignore"):  # checked just below, not warned about
        f, jac = problem.residuals_and_jacobian(x0)
    if np.isfinite(f).all() and np.isfinite(jac).all():
        return None, f, jac
    return Outcome(x=x0, status=Status.NUMERICAL_ERROR, iterations=0, evaluations=1,
                   extras={"detail": "non-finite residuals or Jacobian at x0"}), f, jac


def _outcome(x, code: int, table: dict[int, Status], message: str, iterations: int, evaluations: int,
             cost: float | None = None, **extras) -> Outcome:
    status = table.get(int(code), Status.SOLVER_ERROR)
    extras = {"scipy_status": int(code), **extras}
    if not status.success:
        extras["detail"] = f"scipy: {message}"
    return Outcome(x=np.asarray(x, dtype=float), status=status, iterations=int(iterations),
                   evaluations=int(evaluations), extras=extras, cost=cost)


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
        "record": False,        # extras["history"]: the start and each point of a Jacobian (module docstring)
    }

    def check(self, problem, options) -> None:
        if problem.constraints:
            described = "; ".join(c.describe() for c in problem.constraints)
            raise ValueError(f"Method {self.name!r} doesn't support constraints (speed bounds or any "
                             f"bound of eq. 4.8); got: {described}. Use problem.with_constraints() for "
                             "none, or a constrained solver such as 'scipy-slsqp', 'ipopt' or 'gauss-newton'.")
        _iteration_limit(self.name, options["max_iterations"])
        if not isinstance(options["method"], str) or options["method"] not in LSQ_METHODS:
            raise ValueError(f"{self.name}: method must be one of {', '.join(map(repr, LSQ_METHODS))}, "
                             f"got {options['method']!r}")
        for key in ("ftol", "xtol", "gtol"):
            _positive_number(self.name, key, options[key])
        if not _valid_x_scale(options["x_scale"]):
            raise ValueError(f"{self.name}: x_scale must be None, 'jac', or 1 or 4 positive numbers, "
                             f"got {options['x_scale']!r}")
        check_record(self.name, options["record"])

    def kernel(self, options) -> str:
        return f"scipy.optimize.least_squares(method={options['method']!r})"

    def run(self, problem, x0, options) -> Outcome:
        history = History(x0) if options["record"] else None   # the clock starts here
        failed, _, _ = _start(problem, x0)
        if failed:
            return _recorded(failed, history)
        jac = problem.jacobian if history is None else _recording(problem.jacobian, history)
        res = least_squares(problem.residuals, x0, jac=jac, method=options["method"],
                            ftol=options["ftol"], xtol=options["xtol"], gtol=options["gtol"],
                            x_scale=options["x_scale"], max_nfev=options["max_iterations"])
        # "lm" counts no Jacobian evaluation when it stops before its first one.
        njev = res.njev if res.njev is not None else 0
        return _recorded(_outcome(res.x, res.status, LSQ_STATUS, res.message, max(njev, 1), res.nfev,
                                  optimality=float(res.optimality)), history)


class ScipySlsqp(Solver):
    """``scipy.optimize.minimize(method="SLSQP")`` with every bound of eq. (4.8); see the module docstring."""

    name = "scipy-slsqp"
    defaults = {
        "max_iterations": 100,  # maxiter, scipy's default
        "ftol": 1e-12,          # SLSQP's acc: absolute, on PI/2 (see the module docstring)
        "record": False,        # extras["history"]: the start and each point a line search accepted
    }

    def check(self, problem, options) -> None:
        _iteration_limit(self.name, options["max_iterations"])
        _positive_number(self.name, "ftol", options["ftol"])
        check_record(self.name, options["record"])

    def kernel(self, options) -> str:
        return "scipy.optimize.minimize(method='SLSQP')"

    def run(self, problem, x0, options) -> Outcome:
        history = History(x0) if options["record"] else None   # the clock starts here
        failed, f, jac = _start(problem, x0)
        if failed:
            return _recorded(failed, history)
        whitened = _whitened_problem(problem, x0, f, jac)
        fun, m = whitened.half_cost_and_gradient, whitened.size
        accepted = None if history is None else Accepted(whitened.state, history)
        res = slsqp(fun, np.zeros(x0.size), whitened.sides, whitened.sides_jacobian, m,
                    options["max_iterations"], options["ftol"], accepted)
        nit, nfev, extras = res.nit, res.nfev, {}
        # A precision goal below the round-off of PI/2 makes the line search fail at the optimum
        # (mode 8): go on from there once with acc at that floor (module docstring).
        floor = SLSQP_ROUNDOFF * float(res.fun) if np.isfinite(res.fun) else 0.0
        remaining = options["max_iterations"] - res.nit
        if res.status == 8 and floor > options["ftol"] and remaining > 0:
            if history is not None:
                history.add_new(whitened.state(res.x))   # where the first call stopped
            res = slsqp(fun, res.x, whitened.sides, whitened.sides_jacobian, m, remaining, floor, accepted)
            nit, nfev, extras = nit + res.nit, nfev + res.nfev, {"ftol_floor": floor}
        return _recorded(_outcome(whitened.state(res.x), res.status, SLSQP_STATUS, res.message, nit, nfev,
                                  cost=whitened.cost_at(res.x), **extras), history)


def _recording(jacobian, history: History):
    """``jacobian`` that also gives ``history`` a row for each new point it is evaluated at
    (module docstring, Recording)."""
    def recorded(x):
        value = jacobian(x)
        history.add_new(x)
        return value
    return recorded


def _recorded(outcome: Outcome, history: History | None) -> Outcome:
    """``outcome`` with ``extras["history"]`` ending at its x, when recording."""
    if history is not None:
        outcome.extras["history"] = history.arrays(outcome.x)
    return outcome


def _whitening(jac: np.ndarray) -> np.ndarray:
    """Upper-triangular U of ``J = Q U``; the diagonal of column norms if U is near singular."""
    upper = np.linalg.qr(jac, mode="r")
    diag = np.abs(np.diag(upper))
    if diag.min() > 1e-12 * diag.max():
        return upper
    norms = np.linalg.norm(jac, axis=0)
    return np.diag(np.where(norms > 0.0, norms, 1.0))


def _whitened_problem(problem, x0, f, jac) -> WhitenedProblem:
    """SLSQP's problem in z (:class:`.slsqp.WhitenedProblem`): one inequality per finite
    side of every row of every bound (module docstring), ``g - lbg >= 0`` and ``ubg - g >= 0``,
    an equality row giving both."""
    upper = _whitening(jac)
    if problem.bounds:
        rows = NumericRows(problem)
        lower, upper_side = np.isfinite(rows.lower), np.isfinite(rows.upper)
        if lower.any() or upper_side.any():
            return WhitenedProblem(problem, x0, upper, f, jac, rows, lower, upper_side)
    return WhitenedProblem(problem, x0, upper, f, jac)
