"""What the Gauss-Newton loop (:mod:`.loop`) evaluates: residuals and Jacobian, the
constraint functionals, and a few sums, as numba kernels over preallocated arrays.

Residuals and Jacobian
    ``Problem.residuals_and_jacobian``'s kernel (:mod:`constrained_tma.model.residuals`, the one
    residual evaluation), problem p of a stack, into one (2N, 5) array ``[J | f]``;
    :func:`numpy_residuals` is ``Problem.residuals``, for the cost that is reported.

Functionals (``kind``: an index into :data:`KINDS`)
    A functional of a built-in planar kind (:class:`constrained_tma.model.functionals.PlanarKind`:
    norm, angle, linear, indexed by ``kind.code``) is ``phi(u)`` of ``u = M x - c``, M padded to
    2 x 4 (a ``linear`` functional's second row is zero): ``phi`` and its derivatives in u are
    the kind's own compiled function (``ATOM`` of its module), the chain rule through M is
    here. Any other functional (``user``: a user-written one, or a kind without a compiled
    kernel) is evaluated by calling back into Python (``numba.objmode``) with the Problem's own
    Bound, found through a token the loop is given (:func:`user_functionals`); its Hessian is
    optional.
"""

from __future__ import annotations

import itertools
import math
from contextlib import contextmanager

import numpy as np
from numba import objmode

from constrained_tma.model.functionals import angle, linear, norm
from constrained_tma.model.residuals import fill_residuals, fill_residuals_and_jacobian
from constrained_tma.numerics.jit import JIT, njit

__all__ = ["BUILT_IN", "KINDS", "column_products", "copy_rows", "cost_and_check", "dot4", "finite", "finite_vector",
           "numpy_residuals", "q_gradient", "q_hessian", "q_value", "residuals", "user_functionals"]

BUILT_IN = (norm.NORM, angle.ANGLE, linear.LINEAR)   # by their code
KINDS = (*BUILT_IN, "user")
NORM, ANGLE, LINEAR, USER = range(4)
# The functionals call back into Python (objmode, which takes the GIL) for a user-written one;
# numba warns about nogil on such a function, so they are compiled without it (their callers
# release the GIL as before).
_CALLBACK = {**JIT, "nogil": False}


# -- residuals and Jacobian ----------------------------------------------------------------------
@njit(**JIT)
def residuals(p, x, data, fj):  # pragma: no cover - compiled
    """Residuals of problem p at x and their Jacobian into fj (2N, 5): row r is ``[J_r | f_r]``
    (:func:`constrained_tma.model.residuals.fill_residuals_and_jacobian`)."""
    times, delays, sensors, c, sigma = data
    fill_residuals_and_jacobian(x, times[p], delays[p], sensors[p], c[p], sigma[p], fj)


@njit(**JIT)
def numpy_residuals(p, x, data, f):  # pragma: no cover - compiled
    """``Problem.residuals(x)`` of problem p into f (2N,), so that ``f @ f`` is ``problem.cost(x)``."""
    times, delays, sensors, c, sigma = data
    fill_residuals(x, times[p], delays[p], sensors[p], c[p], sigma[p], f)


@njit(**JIT)
def column_products(fj, rows, c):  # pragma: no cover - compiled
    """``sum_r fj[r, c] fj[r, 4]`` (c = 4: ``f @ f``; c < 4: ``(J^T f)_c``), in two partial sums."""
    s0 = s1 = 0.0
    r = 0
    while r + 2 <= rows:
        s0 += fj[r, c] * fj[r, 4]
        s1 += fj[r + 1, c] * fj[r + 1, 4]
        r += 2
    if r < rows:
        s0 += fj[r, c] * fj[r, 4]
    return s0 + s1


@njit(**JIT)
def cost_and_check(fj, rows):  # pragma: no cover - compiled
    """``(f @ f, all of fj[:rows] finite)``: a finite ``f @ f`` and a finite sum of J imply
    finite entries (NaN and inf propagate), so only when one is not are the entries looked at."""
    cost = column_products(fj, rows, 4)
    total = 0.0
    for r in range(rows):
        total += (fj[r, 0] + fj[r, 1]) + (fj[r, 2] + fj[r, 3])
    if math.isfinite(cost) and math.isfinite(total):
        return cost, True
    return cost, finite(fj, rows, 5)


@njit(**JIT)
def dot4(a, b):  # pragma: no cover - compiled
    """``a @ b`` of two 4-vectors, as two pairs: ``(a0 b0 + a1 b1) + (a2 b2 + a3 b3)``."""
    return (a[0] * b[0] + a[1] * b[1]) + (a[2] * b[2] + a[3] * b[3])


@njit(inline="always", **JIT)
def copy_rows(dst, at, src, start, rows, cols):  # pragma: no cover - compiled
    """``dst[at:at + rows, :cols] = src[start:start + rows, :cols]`` by loops (a slice assignment
    compiles its shape checks and their messages: seconds)."""
    for r in range(rows):
        for c in range(cols):
            dst[at + r, c] = src[start + r, c]


@njit(**JIT)
def finite(a, rows, cols):  # pragma: no cover - compiled
    """All of a[:rows, :cols] finite."""
    for i in range(rows):
        for j in range(cols):
            if not math.isfinite(a[i, j]):
                return False
    return True


@njit(**JIT)
def finite_vector(v, n):  # pragma: no cover - compiled
    """All of v[:n] finite."""
    for i in range(n):
        if not math.isfinite(v[i]):
            return False
    return True


# -- user-written functionals: called back in Python ---------------------------------------------
_USER_BOUNDS: dict[int, list] = {}
_TOKENS = itertools.count(1)


@contextmanager
def user_functionals(problems):
    """A token under which the loop finds the Bounds of ``problems`` (by problem, then constraint)."""
    token = next(_TOKENS)
    _USER_BOUNDS[token] = [problem.bounds for problem in problems]
    try:
        yield token
    finally:
        del _USER_BOUNDS[token]


def user_value(token, p, i, x) -> float:
    return float(_USER_BOUNDS[token][p][i].value(x))


def user_derivative(order, token, p, i, x, out) -> bool:
    """The gradient (order 1) or Hessian (2) of a user-written functional into out; False where
    it is not finite or (a Hessian) not given."""
    q = _USER_BOUNDS[token][p][i].q
    method = q.gradient if order == 1 else getattr(q, "hessian", None)
    value = None if method is None else method(x)
    if value is None:
        return False
    out[...] = np.asarray(value, dtype=float)
    return bool(np.isfinite(out).all())


# -- the functionals -------------------------------------------------------------------------------
@njit(**JIT)
def _affine(matrix, offset, x):  # pragma: no cover - compiled
    """``u = M x - c`` (two components; the second is 0 for a linear functional). The sums start
    from +0, as BLAS's do: a zero u is +0, so that the angle of a zero velocity (atan2 of
    signed zeros) is the one ``BoundFunctional`` gives."""
    u0 = 0.0 + matrix[0, 0] * x[0] + matrix[0, 1] * x[1] + matrix[0, 2] * x[2] + matrix[0, 3] * x[3] - offset[0]
    u1 = 0.0 + matrix[1, 0] * x[0] + matrix[1, 1] * x[1] + matrix[1, 2] * x[2] + matrix[1, 3] * x[3] - offset[1]
    return u0, u1


@njit(**_CALLBACK)
def _user_derivative(order, cons, p, i, x, out):  # pragma: no cover - compiled
    token = cons[10]
    with objmode(ok="boolean"):
        ok = user_derivative(order, token, p, i, x, out)
    return ok


@njit(inline="always", **JIT)
def _atom(kind, u0, u1, center, cos_c, sin_c):  # pragma: no cover - compiled
    """The built-in kind's own compiled ``atom`` (its module's ``ATOM``): ``(ok, phi, d0, d1, h00,
    h01, h11)`` of u."""
    if kind == NORM:
        return norm.ATOM(u0, u1, center, cos_c, sin_c)
    if kind == ANGLE:
        return angle.ATOM(u0, u1, center, cos_c, sin_c)
    return linear.ATOM(u0, u1, center, cos_c, sin_c)


@njit(**_CALLBACK)
def q_value(cons, p, i, x):  # pragma: no cover - compiled
    """``q_i(x)`` of problem p."""
    kinds, matrix, offset, center, cos_c, sin_c = cons[:6]
    kind = kinds[i]
    if kind == USER:
        token = cons[10]
        with objmode(out="float64"):
            out = user_value(token, p, i, x)
        return out
    u0, u1 = _affine(matrix[p, i], offset[p, i], x)
    return _atom(kind, u0, u1, center[p, i], cos_c[p, i], sin_c[p, i])[1]


@njit(**_CALLBACK)
def q_gradient(cons, p, i, x, out):  # pragma: no cover - compiled
    """dq_i/dx = ``phi'(u) M`` into out (4,); False where it is not finite (a singular point)."""
    kind, matrix = cons[0][i], cons[1][p, i]
    if kind == USER:
        return _user_derivative(np.int64(1), cons, p, i, x, out)
    u0, u1 = _affine(matrix, cons[2][p, i], x)
    ok, _, du0, du1, _, _, _ = _atom(kind, u0, u1, 0.0, 1.0, 0.0)
    if not ok:
        for j in range(4):
            out[j] = math.nan
        return False
    for j in range(4):
        out[j] = du0 * matrix[0, j] + du1 * matrix[1, j]
        ok = ok and math.isfinite(out[j])
    return ok


@njit(**_CALLBACK)
def q_hessian(cons, p, i, x, out):  # pragma: no cover - compiled
    """d2q_i/dx2 = ``M^T phi''(u) M`` into out (4, 4); False where it is not finite or not given."""
    kind, matrix = cons[0][i], cons[1][p, i]
    if kind == USER:
        return _user_derivative(np.int64(2), cons, p, i, x, out)
    a, b = _affine(matrix, cons[2][p, i], x)
    ok, _, _, _, h00, h01, h11 = _atom(kind, a, b, 0.0, 1.0, 0.0)
    if not ok:
        return False
    for r in range(4):
        m0, m1 = matrix[0, r], matrix[1, r]
        for c in range(4):
            n0, n1 = matrix[0, c], matrix[1, c]
            out[r, c] = m0 * (h00 * n0 + h01 * n1) + m1 * (h01 * n0 + h11 * n1)
            ok = ok and math.isfinite(out[r, c])
    return ok
