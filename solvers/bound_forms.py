"""Smooth rows for the bounds of eq. (4.8), shared by ``ipopt``, ``scipy-slsqp`` and the
feasibility of the SQP solvers' starts: the parameter blocks of every bound and its rows' values.

Each bound ``lower <= q <= upper`` is written as the rows its functional's kind gives (its
:class:`~constrained_tma.model.functionals.Form`, ``kind.form(bound)``: for a norm ``|u|^2 /
s^2``, for an angle a wedge of two half-planes, see :mod:`constrained_tma.model.functionals.angle`),
``lbg <= g(u) <= ubg``, each dimensionless, with ``u = M x - c`` and s the bound's feasibility
scale. A functional without a form (a user-written one) is the single row ``q(x) / s``.

Parameters
    The numbers of a row set are one flat *block* per bound: ``[M D^-1 (row-major), c,
    coefficients]`` (:func:`block`), so that the symbolic rows are built once per form and
    reused for any matrix, offset, centre or scale (``ipopt`` passes the blocks in its parameter
    vector). ``D`` is the solver's column scaling of the state (identity for ``scipy-slsqp``).
"""

from __future__ import annotations

import math

import numpy as np

from constrained_tma.model.functionals import Form, kind_of

__all__ = ["NumericRows", "block", "block_size", "form_of", "nudge_off_singular", "split", "window_of"]


def form_of(bound) -> Form | None:
    """The rows of a bound (its kind's form); ``None`` for a functional that has none."""
    return kind_of(bound.q).form(bound)


def block_size(form: Form) -> int:
    """How many numbers a bound of this form has in a parameter vector (none without rows)."""
    return 0 if form.rows == 0 else 5 * form.size + form.coefficients


def block(bound, form: Form, column_scale: np.ndarray, window: float) -> np.ndarray:
    """The numbers of one bound's rows: ``[M D^-1 (row-major), c, coefficients]``, with ``D`` =
    ``diag(column_scale)`` the solver's scaling of the state and ``window`` T_w (s)."""
    if form.rows == 0:
        return np.zeros(0)
    q = bound.q
    matrix = np.asarray(q.matrix, dtype=float)
    return np.concatenate([(matrix / column_scale).ravel(), np.asarray(q.offset, dtype=float),
                           form.coefficients_of(bound, window)])


def window_of(problem) -> float:
    """T_w = max |t_k| (s), the window when t_0 = 0 (1 s for a degenerate time axis)."""
    return float(np.max(np.abs(problem.times))) or 1.0


def split(form: Form, data):
    """``(M, c, coefficients)`` of a block (numpy array or CasADi vector) as flat slices."""
    n = form.size
    return data[: 4 * n], data[4 * n: 5 * n], data[5 * n:]


class NumericRows:
    """Every bound of a Problem as numeric rows ``g(x)`` with ``(lbg, ubg)`` and ``dg/dx``.

    ``items`` holds per bound ``(bound, form, M, c, coefficients, rows)``. A functional without a
    form is one row ``q(x) / s`` with ``lower/s .. upper/s``, its gradient its own; a non-finite
    gradient counts as zero (the row is left out of that iterate's linearization).
    """

    def __init__(self, problem):
        scale, window = np.ones(4), window_of(problem)
        self.items = []
        lower, upper = [], []
        for bound in problem.bounds:
            form = form_of(bound)
            if form is None:
                w = 1.0 / bound.scale
                lo, hi = [bound.lower * w], [bound.upper * w]
                self.items.append((bound, None, None, None, w, 1))
            else:
                matrix, offset, d = split(form, block(bound, form, scale, window))
                self.items.append((bound, form, matrix.reshape(-1, 4), offset, d, form.rows))
                lo, hi = form.limits(bound)
            lower += lo
            upper += hi
        self.lower, self.upper = np.array(lower, dtype=float), np.array(upper, dtype=float)

    def values(self, x) -> np.ndarray:
        out, at = np.empty(self.lower.size), 0
        for bound, form, matrix, offset, d, rows in self.items:
            if form is None:
                out[at] = d * float(bound.q.value(x))
            elif rows:
                out[at: at + rows] = form.values(matrix @ x - offset, d, math)
            at += rows
        return out

    def jacobian(self, x) -> np.ndarray:
        out, at = np.empty((self.lower.size, 4)), 0
        for bound, form, matrix, offset, d, rows in self.items:
            if form is None:
                grad = d * np.asarray(bound.q.gradient(x), dtype=float)
                out[at] = grad if np.all(np.isfinite(grad)) else 0.0
            elif rows:
                out[at: at + rows] = form.gradients(matrix @ x - offset, d) @ matrix
            at += rows
        return out


def nudge_off_singular(problem, z0: np.ndarray, column_scale: np.ndarray, step: float = 0.1) -> np.ndarray:
    """``z0`` moved off the singular point of every row form that has one (an angle's wide arc,
    ``Form.nudge``); ``step`` in the window-scaled state (0.1 L). Other starts come back unchanged."""
    z = np.array(z0, dtype=float)
    for bound in problem.bounds:
        form = form_of(bound)
        if form is not None:
            z = form.nudge(bound, z, column_scale, step)
    return z
