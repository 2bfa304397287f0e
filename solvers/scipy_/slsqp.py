"""``scipy-slsqp``'s problem in the whitened variable, and the public ``minimize`` call that solves it.

:class:`WhitenedProblem` is the problem SLSQP solves (:mod:`.solver` docstring): ``PI/2`` and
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

:func:`slsqp` is ``scipy.optimize.minimize(method="SLSQP", jac=True)`` itself, SciPy's public
call with its per-call overhead (its ``ScalarFunction`` memoization and constraint
standardization): the baseline a user runs. (Until issue 18 a copy of ``_minimize_slsqp``'s
loop drove SciPy's private compiled step; it gave the same iterates and is gone.)

What the whitening and the direct trtrs buy: the :mod:`.solver` docstring
(``python benchmarks/overhead_study.py --ablate``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import get_lapack_funcs
from scipy.optimize import minimize

_TRTRS, = get_lapack_funcs(("trtrs",), (np.zeros((4, 4)), np.zeros(4)))
NOT_FINITE = "array must not contain infs or NaNs"  # solve_triangular's check_finite error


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

    ``rows`` is a :class:`..bound_forms.NumericRows` (or ``None``); ``lower`` / ``upper`` mark
    the rows with a finite side: the sides are ``g - lbg`` of the first, then ``ubg - g`` of the
    second, as ``sign * g[index] + offset`` (a sign of +-1 and the negated limit: the same
    numbers as the subtractions).
    """

    def __init__(self, problem, x0, upper, start_residuals, start_jacobian, rows=None, lower=None,
                 upper_side=None):
        if not np.isfinite(upper).all():
            raise ValueError(NOT_FINITE)
        self.problem, self.x0, self.upper = problem, x0, upper
        self.rows = rows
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


class Accepted:
    """SLSQP's gradient that records ``x(z)`` into a :class:`~..base.History` at every point it
    is asked at but the start of a call: SLSQP asks for it at its start and at each point a
    line search accepted (:func:`slsqp` with ``accepted``)."""

    def __init__(self, state, history):
        self.state, self.history, self.fresh = state, history, True

    def gradient(self, fun_and_grad):
        """The gradient callable of one ``minimize`` call."""
        self.fresh = True

        def gradient(z):
            value = fun_and_grad(z)[1]
            if self.fresh:        # the call's start: its row is there already
                self.fresh = False
            else:
                self.history.add(self.state(z))
            return value
        return gradient


def slsqp(fun_and_grad, z0, sides, sides_jacobian, m: int, maxiter: int, acc: float, accepted: Accepted | None = None):
    """``scipy.optimize.minimize(fun_and_grad, z0, jac=True, method="SLSQP")`` with the ``m``
    sides as one ``"ineq"`` constraint (none when ``m == 0``): SciPy's public call, its
    overhead included, as a user would run it. Returns SciPy's ``OptimizeResult``.

    With ``accepted`` the cost and its gradient are handed over as two callables (the same
    numbers from ``fun_and_grad``'s cache of its last point, the same iterates: SciPy's
    ``jac=True`` splits them the same way), the gradient recording each accepted point."""
    constraints = [{"type": "ineq", "fun": sides, "jac": sides_jacobian}] if m else []
    options = {"maxiter": maxiter, "ftol": acc}
    if accepted is None:
        return minimize(fun_and_grad, z0, jac=True, method="SLSQP", constraints=constraints, options=options)
    return minimize(lambda z: fun_and_grad(z)[0], z0, jac=accepted.gradient(fun_and_grad), method="SLSQP",
                    constraints=constraints, options=options)
