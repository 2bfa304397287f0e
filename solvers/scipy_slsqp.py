"""``scipy-slsqp``'s numerical core without ``scipy.optimize.minimize``'s per-call wrappers.

:class:`WhitenedProblem` is the problem SLSQP solves (:mod:`.scipy_` docstring): ``PI/2`` and
the bound rows in the whitened variable ``z = U (x - x0)``, with

- ``x(z) = x0 + U^-1 z``, computed once per z and shared by the cost, the gradient
  ``U^-T J^T f`` and the rows' Jacobian ``(dg/dx) U^-1`` (SLSQP asks for the cost and the rows
  at each trial point, and for their gradients at an accepted one: one ``x(z)``, one residual
  evaluation, one evaluation of the rows' values and of their Jacobian per point);
- the three triangular solves by LAPACK ``trtrs`` called as ``scipy.linalg.solve_triangular``
  calls it (:func:`solve_upper`), the same numbers without its wrapper (array validation, a
  batch decorator: some 20 us a call, three calls per point). ``solve_triangular``'s finite
  check is kept as a test that raises the same ``ValueError`` on a non-finite argument (a
  trial point where the residuals are NaN: the front door reports it as before);
- the start's residuals and Jacobian, computed once by the caller for the finite check and the
  whitening, serving SLSQP's first evaluation at ``z = 0`` (``x(0) = x0``);
- ``PI`` at the returned point, when it was the last one evaluated (:meth:`WhitenedProblem.cost_at`),
  handed to the front door (``Outcome.cost``), which then need not evaluate the residuals again.

:func:`slsqp` is ``minimize(method="SLSQP", jac=True)`` for inequality rows and no variable
bounds: the same reverse-communication loop around SciPy's compiled SLSQP step
(``scipy.optimize._slsqplib.slsqp``, private) as ``_minimize_slsqp``, with its memoization
(``ScalarFunction`` and ``MemoizeJac``: a point is evaluated when x changes, and ``nfev``
counts the cost evaluations) and workspace sizes, without the constraint standardization, the
``ScalarFunction`` object and its per-evaluation copies and checks. Because that function is
private, :func:`slsqp` first checks (once per process) that the loop gives ``minimize``'s
result bit for bit on a small constrained problem, and otherwise calls ``minimize`` itself.

Measured against the previous version in the same run, and with each change undone alone
(``python benchmarks/overhead_study.py --ablate``): the numbers are in the :mod:`.scipy_`
docstring; in short 0.40-0.51 of the time on the figures' sweeps, of which the direct loop and
the direct trtrs each buy about a third and :class:`FastRows` 2-4% with a bound.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.linalg import get_lapack_funcs
from scipy.optimize import minimize

_TRTRS, = get_lapack_funcs(("trtrs",), (np.zeros((4, 4)), np.zeros(4)))
NOT_FINITE = "array must not contain infs or NaNs"  # solve_triangular's check_finite error

# _minimize_slsqp's exit messages, by mode.
EXIT_MODES = {
    -1: "Gradient evaluation required (g & a)",
    0: "Optimization terminated successfully",
    1: "Function evaluation required (f & c)",
    2: "More equality constraints than independent variables",
    3: "More than 3*n iterations in LSQ subproblem",
    4: "Inequality constraints incompatible",
    5: "Singular matrix E in LSQ subproblem",
    6: "Singular matrix C in LSQ subproblem",
    7: "Rank-deficient equality constraint subproblem HFTI",
    8: "Positive directional derivative for linesearch",
    9: "Iteration limit reached",
}


def solve_upper(upper: np.ndarray, rhs: np.ndarray, trans: int = 0, finite: bool = False) -> np.ndarray:
    """``scipy.linalg.solve_triangular(upper, rhs, trans=trans)`` (``upper`` 4 x 4 upper
    triangular and finite, ``rhs`` (4,) or (4, k), float64): the same LAPACK call, and the same
    ``ValueError`` on a non-finite ``rhs`` (unless the caller says it checked: ``finite``) and
    ``LinAlgError`` on a zero diagonal entry."""
    if not (finite or np.isfinite(rhs).all()):
        raise ValueError(NOT_FINITE)
    if upper.flags.f_contiguous:
        x, info = _TRTRS(upper, rhs, lower=0, trans=trans)
    else:  # the transposed system, as solve_triangular solves it for C order
        x, info = _TRTRS(upper.T, rhs, lower=1, trans=int(not trans))
    if info > 0:
        raise np.linalg.LinAlgError(f"singular matrix: resolution failed at diagonal {info - 1}")
    if info < 0:
        raise ValueError(f"illegal value in {-info}-th argument of internal trtrs")
    return x


class WhitenedProblem:
    """``PI/2`` and the SLSQP inequality sides in ``z = U (x - x0)`` (module docstring).

    ``rows`` is a :class:`.bound_forms.NumericRows` (or ``None``); ``lower`` / ``upper`` mark
    the rows with a finite side: the sides are ``g - lbg`` of the first, then ``ubg - g`` of the
    second, as ``sign * g[index] + offset`` (a sign of +-1 and the negated limit: the same
    numbers as the subtractions).
    """

    def __init__(self, problem, x0, upper, start_residuals, start_jacobian, rows=None, lower=None,
                 upper_side=None):
        if not np.isfinite(upper).all():
            raise ValueError(NOT_FINITE)
        self.problem, self.x0, self.upper = problem, x0, upper
        self.rows = None if rows is None else FastRows(rows)
        # Each cache remembers its last z as a list: list equality is the elementwise == of
        # np.array_equal (NaN never equal, as tolist() makes new floats) at 1/20 of its cost.
        self._point_z = self._point_x = None
        self._cost_z, self._cost = None, None
        self._values_z = self._values = self._jac_z = self._jac = None
        if rows is not None:
            lo, hi = np.flatnonzero(lower), np.flatnonzero(upper_side)
            self.index = np.concatenate([lo, hi])
            self.sign = np.concatenate([np.ones(lo.size), -np.ones(hi.size)])
            self.offset = np.concatenate([-rows.lower[lo], rows.upper[hi]])
            self.size = self.index.size
        else:
            self.size = 0
        zero = np.zeros(x0.size)
        self.state(zero)  # x0 (+ 0): SLSQP's first point, evaluated by the caller already
        self._cost_z = zero.tolist()
        self._cost = self._cost_and_gradient(start_residuals, start_jacobian)

    def state(self, z) -> np.ndarray:
        """``x0 + U^-1 z``, the last one remembered."""
        key = z.tolist()
        if key != self._point_z:
            if not all(map(math.isfinite, key)):
                raise ValueError(NOT_FINITE)
            self._point_x = self.x0 + solve_upper(self.upper, z, finite=True)
            self._point_z = key
        return self._point_x

    def _cost_and_gradient(self, f, jac):
        gradient = jac.T @ f
        if not all(map(math.isfinite, gradient.tolist())):
            raise ValueError(NOT_FINITE)
        self._pi = float(f @ f)
        return 0.5 * self._pi, solve_upper(self.upper, gradient, trans=1, finite=True)

    def cost_at(self, z) -> float | None:
        """``PI = f . f`` at ``x(z)`` if z is the last point evaluated (else None): what
        ``problem.cost`` gives there, bit for bit, without another residual evaluation."""
        return self._pi if z.tolist() == self._cost_z else None

    def half_cost_and_gradient(self, z):
        """``(PI/2, U^-T J^T f)`` at ``x(z)``."""
        key = z.tolist()
        if key != self._cost_z:
            f, jac = self.problem.residuals_and_jacobian(self.state(z))
            self._cost = self._cost_and_gradient(f, jac)
            self._cost_z = key
        return self._cost

    def sides(self, z) -> np.ndarray:
        """Every finite side of every row, ``>= 0`` where it holds."""
        key = z.tolist()
        if key != self._values_z:
            g = self.rows.values(self.state(z))
            self._values = self.sign * g[self.index] + self.offset
            self._values_z = key
        return self._values

    def sides_jacobian(self, z) -> np.ndarray:
        """``d sides / d z = sign * (dg/dx) U^-1``."""
        key = z.tolist()
        if key != self._jac_z:
            jac = solve_upper(self.upper, self.rows.jacobian(self.state(z)).T, trans=1).T
            self._jac = self.sign[:, None] * jac[self.index]
            self._jac_z = key
        return self._jac


class FastRows:
    """:class:`.bound_forms.NumericRows`' values and Jacobian for bounds that are all norms or
    linear functionals (speed, range, offset: the figures' modes), with the same numpy
    operations on the same data (``u = M x - c``, then the row's expression and its gradient
    ``(dg/du) M``) and none of the generic loop's lists and conversions: the same numbers,
    0.10 ms a solve less on fig8 with the speed equality (2.68 -> 2.57 ms). Other forms:
    NumericRows' own methods."""

    def __init__(self, rows):
        self.lower, self.upper = rows.lower, rows.upper
        items = rows.items
        self.fast = bool(items) and all(form in ("norm", "linear") for _, form, *_ in items)
        if not self.fast:
            self.values, self.jacobian = rows.values, rows.jacobian
            return
        self.items = [(form == "norm", matrix, offset, d[0]) for _, form, matrix, offset, d, _ in items]

    def values(self, x) -> np.ndarray:
        out = np.empty(len(self.items))
        for i, (norm, matrix, offset, d) in enumerate(self.items):
            u = matrix @ x - offset
            out[i] = d * d * (u[0] * u[0] + u[1] * u[1]) if norm else d * u[0]
        return out

    def jacobian(self, x) -> np.ndarray:
        out = np.empty((len(self.items), 4))
        for i, (norm, matrix, offset, d) in enumerate(self.items):
            if norm:
                out[i] = (2.0 * d * d * (matrix @ x - offset))[None, :] @ matrix
            else:
                out[i] = np.array([[d]]) @ matrix
        return out


class SlsqpResult:
    """What the solver reads of SLSQP's result (the fields of scipy's OptimizeResult)."""

    __slots__ = ("x", "fun", "nit", "nfev", "status", "message")

    def __init__(self, x, fun, nit, nfev, status, message):
        self.x, self.fun, self.nit, self.nfev, self.status, self.message = x, fun, nit, nfev, status, message


def slsqp(fun_and_grad, z0, sides, sides_jacobian, m: int, maxiter: int, acc: float) -> SlsqpResult:
    """``minimize(fun_and_grad, z0, jac=True, method="SLSQP", constraints=[m "ineq" sides],
    options={"maxiter": maxiter, "ftol": acc})`` (module docstring)."""
    if _loop_matches_minimize():
        return _loop(fun_and_grad, z0, sides, sides_jacobian, m, maxiter, acc)
    return _by_minimize(fun_and_grad, z0, sides, sides_jacobian, m, maxiter, acc)


def _by_minimize(fun_and_grad, z0, sides, sides_jacobian, m, maxiter, acc) -> SlsqpResult:
    constraints = [{"type": "ineq", "fun": sides, "jac": sides_jacobian}] if m else []
    res = minimize(fun_and_grad, z0, jac=True, method="SLSQP", constraints=constraints,
                   options={"maxiter": maxiter, "ftol": acc})
    return SlsqpResult(res.x, res.fun, res.nit, res.nfev, res.status, res.message)


def _loop(fun_and_grad, z0, sides, sides_jacobian, m, maxiter, acc) -> SlsqpResult:
    """``_minimize_slsqp``'s loop for ``n`` variables, ``m`` inequalities, no equality, no bounds."""
    from scipy.optimize._slsqplib import slsqp as step

    x = np.array(z0, dtype=float).ravel()
    n = x.size
    if m:
        sides(x)  # _minimize_slsqp counts the rows by evaluating them at the start
    state = {"acc": acc, "alpha": 0.0, "f0": 0.0, "gs": 0.0, "h1": 0.0, "h2": 0.0, "h3": 0.0, "h4": 0.0,
             "t": 0.0, "t0": 0.0, "tol": 10.0 * acc, "exact": 0, "inconsistent": 0, "reset": 0, "iter": 0,
             "itermax": int(maxiter), "line": 0, "m": m, "meq": 0, "mode": 0, "n": n}
    indices = np.zeros([max(m + 2 * n + 2, 1)], dtype=np.int32)
    size = n * (n + 1) // 2 + 3 * m * n - (m + 5 * n + 7) * 0 + 9 * m + 8 * n * n + 35 * n + 28
    if m == 0:
        size += 2 * n * (n + 1)
    buffer = np.zeros(max(size, 1), dtype=np.float64)
    bound = np.full(n, np.nan)  # no variable bounds: NaN on both sides
    # ScalarFunction's memo: a cost evaluation (counted) when x changes; the gradient with it.
    last_x = x.tolist()  # compared as lists: np.array_equal's elementwise == (see WhitenedProblem)
    fx, g = fun_and_grad(x.copy())
    fresh_f = fresh_g = True
    nfev = 1
    mult = np.zeros([max(1, m + 2 * n + 2)], dtype=np.float64)
    c_matrix = np.zeros([max(1, m), n], dtype=np.float64, order="F")
    d = np.zeros([max(1, m)], dtype=np.float64)
    if m:
        c_matrix[:m, :] = sides_jacobian(x)
        d[:m] = sides(x)
    while True:
        step(state, fx, g, c_matrix, d, x, mult, bound, bound, buffer, indices)
        mode = state["mode"]
        if mode == 1:
            if x.tolist() != last_x:
                last_x, fresh_f, fresh_g = x.tolist(), False, False
            if not fresh_f:
                fx, g_new = fun_and_grad(x.copy())
                nfev += 1
                fresh_f = True
                pending = g_new
            if m:
                d[:m] = sides(x)
        if mode == -1:
            if x.tolist() != last_x:
                last_x, fresh_f, fresh_g = x.tolist(), False, False
                pending = fun_and_grad(x.copy())[1]  # MemoizeJac evaluates; nfev does not count
            if not fresh_g:
                g = pending
                fresh_g = True
            if m:
                c_matrix[:m, :] = sides_jacobian(x)
        if abs(mode) != 1:
            break
    return SlsqpResult(x, fx, state["iter"], nfev, mode, EXIT_MODES[mode])


@lru_cache(maxsize=1)
def _loop_matches_minimize() -> bool:
    """True when :func:`_loop` gives ``minimize``'s x, cost, counts and status bit for bit on a
    small problem with an active inequality (and one without rows), here."""
    def fun(z):
        r = np.array([10.0 * (z[1] - z[0] ** 2), 1.0 - z[0], z[2] - 0.5, 0.1 * z[3]])
        jac = np.array([[-20.0 * z[0], 10.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
                        [0.0, 0.0, 0.0, 0.1]])
        return 0.5 * float(r @ r), jac.T @ r

    def sides(z):
        return np.array([1.0 - z[0] ** 2 - z[1] ** 2, z[2] + 2.0])

    def sides_jacobian(z):
        return np.array([[-2.0 * z[0], -2.0 * z[1], 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])

    start = np.array([-1.2, 1.0, 3.0, 1.0])
    try:
        for m in (2, 0):
            for maxiter in (100, 3):
                a = _loop(fun, start, sides, sides_jacobian, m, maxiter, 1e-12)
                b = _by_minimize(fun, start, sides, sides_jacobian, m, maxiter, 1e-12)
                if not (np.array_equal(a.x, b.x) and a.fun == b.fun and (a.nit, a.nfev, a.status)
                        == (b.nit, b.nfev, b.status) and a.message == b.message):
                    return False
        return True
    except Exception:  # a SciPy whose private SLSQP step differs: minimize() itself
        return False
