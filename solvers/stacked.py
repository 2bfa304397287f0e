"""Stacked pieces of :mod:`solvers.gauss_newton_batch`: residuals, Jacobians and built-in
functionals of B same-shape problems at once, and the constraint rows of the Gauss-Newton
iteration (multipliers, curvature rows, second-order correction), each computed with the same
floating-point operations, in the same order, as the scalar code it mirrors
(``Problem.residuals_and_jacobian``, ``BoundFunctional``, ``gauss_newton._Iteration``,
``gauss_newton_rows``), so that each row of a stacked result equals the scalar result bit for bit. Small products go through
``numpy.matmul`` on stacks (the same BLAS call per matrix as the scalar ``@``) and the small
factorizations through NumPy's stacked LAPACK gufuncs (``qr``, ``eigh``, ``solve``, and the
gufunc behind ``lstsq``), which run the scalar call's LAPACK routine matrix by matrix.

Functions are called with ``idx`` (which problems of the stack, an index array) and their
states ``x`` (len(idx), 4). The scalar ``math.atan2`` of the angle functionals is not always
equal to NumPy's ``arctan2`` in the last bit, so it is applied element by element here; the
norms and squares are IEEE products, sums and square roots on both sides (the scalar code
writes ``sqrt(a*a + b*b)`` and ``t*t``, not ``hypot`` and ``t**2``), so they are vectorized.
"""

from __future__ import annotations

import math

import numpy as np

from .stacked_kernels import residuals_and_jacobian

DEG = 180.0 / math.pi


def dots(v) -> np.ndarray:
    """``v_b @ v_b`` for each row b of a (B, n) stack, through the BLAS call of the scalar ``@``."""
    return np.matmul(v[:, None, :], v[:, :, None])[:, 0, 0]


def squares(v) -> np.ndarray:
    """``t * t``, as the scalar solver squares its slacks."""
    v = np.asarray(v, dtype=float)
    return v * v


class StackedData:
    """Times (B, N), delays (B, N, 2), assumed sensors (B, N, 3, 2), sigma and c (B,).

    The sensors are kept as east and north components (B, N, 3), contiguous, as the compiled
    kernel reads them.
    """

    def __init__(self, problems):
        sensors = np.stack([p.sensors for p in problems])
        self.size = len(problems)
        self.times = np.stack([p.times for p in problems])
        self.delays = np.stack([p.delays for p in problems])
        self.east, self.north = np.ascontiguousarray(sensors[..., 0]), np.ascontiguousarray(sensors[..., 1])
        self.sigma = np.array([p.sigma for p in problems])
        self.sound_speed = np.array([p.sound_speed for p in problems])
        self.weight = self.sound_speed * self.sigma
        self.residual_count = 2 * self.times.shape[1]

    def residuals_and_jacobian(self, idx, x) -> tuple[np.ndarray, np.ndarray]:
        """``Problem.residuals_and_jacobian`` of problems ``idx`` (distinct) at states ``x``:
        (n, 2N) and (n, 2N, 4), by the compiled kernel of :mod:`solvers.stacked_kernels` (the
        same operations in the same order, one pass per problem)."""
        return residuals_and_jacobian(idx, x, self.times, self.delays, self.east, self.north,
                                      self.sound_speed, self.sigma, self.weight)


class StackedBound:
    """Constraint i of every problem of a stack: one kind, stacked ``M``, ``c``, centre and bounds."""

    def __init__(self, bounds):
        self.kind = bounds[0].q.kind
        self.matrix = np.stack([np.asarray(b.q.matrix, dtype=float) for b in bounds])
        self.offset = np.stack([np.asarray(b.q.offset, dtype=float) for b in bounds])
        self.center = np.array([b.q.center for b in bounds], dtype=float)
        radians = [math.radians(b.q.center) for b in bounds]
        self.cos = np.array([math.cos(r) for r in radians])
        self.sin = np.array([math.sin(r) for r in radians])
        self.lower = np.array([b.lower for b in bounds], dtype=float)
        self.upper = np.array([b.upper for b in bounds], dtype=float)
        self.scale = np.array([b.scale for b in bounds], dtype=float)
        self.is_equality = self.lower == self.upper
        self.both = np.isfinite(self.lower) & np.isfinite(self.upper)
        self.has_lower = np.isfinite(self.lower)

    def affine(self, idx, x) -> np.ndarray:
        """``u = M x - c`` (n, 2) or (n, 1)."""
        return np.matmul(self.matrix[idx], x[:, :, None])[..., 0] - self.offset[idx]

    def value(self, idx, x) -> np.ndarray:
        u = self.affine(idx, x)
        if self.kind == "linear":
            return u[:, 0].copy()
        if self.kind == "norm":
            return np.sqrt(u[:, 0] * u[:, 0] + u[:, 1] * u[:, 1])
        s = u[:, 0] * self.cos[idx] - u[:, 1] * self.sin[idx]
        c = u[:, 0] * self.sin[idx] + u[:, 1] * self.cos[idx]
        angle = np.array([DEG * math.atan2(a, b) for a, b in zip(s.tolist(), c.tolist())], dtype=float)
        return self.center[idx] + angle

    def violation(self, idx, x) -> np.ndarray:
        """``max(0, lower - q, q - upper)``; NaN where q is not finite."""
        q = self.value(idx, x)
        with np.errstate(invalid="ignore"):
            v = np.maximum(np.maximum(0.0, self.lower[idx] - q), q - self.upper[idx])
        return np.where(np.isfinite(q), v, np.nan)

    def slack(self, idx, q, paper: bool):
        """``(b, k)`` of ``solvers.gauss_newton.paper_slack`` (``paper``) or ``single_root_slack``
        at values q of problems idx."""
        lo, hi = self.lower[idx], self.upper[idx]
        with np.errstate(invalid="ignore"):
            if paper:
                both, has_lower = self.both[idx], self.has_lower[idx]
                b = np.where(both, (hi - q) * (q - lo), np.where(has_lower, q - lo, hi - q))
                k = np.where(both, hi + lo - 2.0 * q, np.where(has_lower, 1.0, -1.0))
            else:
                b = np.where(q > hi, q - hi, np.where((q < lo) | (lo == hi), q - lo, 0.0))
                k = np.ones_like(q)
        return b, k

    def gradient(self, idx, x) -> np.ndarray:
        """``dq/dx`` (n, 4); NaN rows at singular points."""
        if self.kind == "linear":
            return self.matrix[idx][:, 0, :].copy()
        u = self.affine(idx, x)
        r2 = u[:, 0] * u[:, 0] + u[:, 1] * u[:, 1]
        with np.errstate(invalid="ignore", divide="ignore"):
            if self.kind == "norm":
                du = u / np.sqrt(r2)[:, None]
            else:
                du = DEG * np.stack([u[:, 1], -u[:, 0]], axis=1) / r2[:, None]
        g = np.matmul(du[:, None, :], self.matrix[idx])[:, 0, :]
        g[r2 == 0.0] = np.nan
        return g

    def hessian(self, idx, x) -> np.ndarray:
        """``d2q/dx2`` (n, 4, 4); NaN at singular points."""
        n = len(idx)
        if self.kind == "linear":
            return np.zeros((n, 4, 4))
        u = self.affine(idx, x)
        r2 = u[:, 0] * u[:, 0] + u[:, 1] * u[:, 1]
        with np.errstate(invalid="ignore", divide="ignore"):
            if self.kind == "norm":
                r = np.sqrt(r2)
                hu = (np.eye(2) - u[:, :, None] * u[:, None, :] / r2[:, None, None]) / r[:, None, None]
            else:
                a, b = u[:, 0], u[:, 1]
                hu = np.empty((n, 2, 2))
                hu[:, 0, 0] = -2.0 * a * b
                hu[:, 0, 1] = hu[:, 1, 0] = a * a - b * b
                hu[:, 1, 1] = 2.0 * a * b
                hu = DEG * hu / (r2 * r2)[:, None, None]
        matrix = self.matrix[idx]
        h = np.matmul(np.matmul(matrix.transpose(0, 2, 1), hu), matrix)
        h[r2 == 0.0] = np.nan
        return h


def lstsq(a, b) -> np.ndarray:
    """``numpy.linalg.lstsq(a_j, b_j, rcond=None)[0]`` for each matrix of a (n, 4, k) stack: the
    gufunc behind ``lstsq`` (which takes stacks; its wrapper does not), called as the wrapper
    calls it, or one matrix at a time where that gufunc is not there."""
    gufunc = getattr(getattr(np.linalg, "_umath_linalg", None), "lstsq", None)
    if gufunc is None or not len(a):
        return np.array([np.linalg.lstsq(m, r, rcond=None)[0] for m, r in zip(a, b)]).reshape(len(a), -1)
    m, k = a.shape[1:]
    with np.errstate(over="ignore", divide="ignore", under="ignore", invalid="ignore"):
        x = gufunc(a, b[:, :, None], np.finfo(float).eps * max(m, k), signature="ddd->ddid")[0]
    return x[..., 0]


def curvature_rows(bounds, idx, x, f, jac, pattern, grads, values):
    """``gauss_newton_rows.curvature_rows`` of problems idx, which have the same slack rows
    present (the constraints ``pattern``; their gradients (n, k, 4) and values, one (n,) array
    per constraint).

    Returns rows (n, 4, 4) and counts (n,): the first ``counts[j]`` rows of problem j are its
    curvature rows ``sqrt(w) e^T`` (0: none, the scalar's ``None``). Multipliers
    ``mu = -lstsq(A, 2 J^T f)``, the tangent-space reduction, ``eigh`` and the kept eigenvalues
    (those above 1e-12 of the largest, i.e. the last ``counts`` of ``eigh``'s ascending order)
    as in the scalar method."""
    n = len(idx)
    jtf = 2.0 * np.matmul(jac.transpose(0, 2, 1), f[:, :, None])[..., 0]
    mu = -lstsq(grads.transpose(0, 2, 1), jtf)
    total = np.zeros((n, 4, 4))
    for j, i in enumerate(pattern):
        bound = bounds[i]
        pulls = bound.is_equality[idx] | ((mu[:, j] > 0.0) == (values[j] > bound.upper[idx]))
        h = bound.hessian(idx, x)
        use = pulls & np.all(np.isfinite(h), axis=(1, 2))
        total[use] += (0.5 * mu[use, j])[:, None, None] * h[use]
    counts = np.zeros(n, dtype=int)
    rows = np.zeros((n, 4, 4))
    has = np.any(total, axis=(1, 2))
    if not np.any(has):
        return rows, counts
    g = grads[has]
    basis = np.linalg.qr(g.transpose(0, 2, 1))[0]
    tangent = np.eye(4) - np.matmul(basis, basis.transpose(0, 2, 1))
    reduced = np.matmul(np.matmul(tangent, total[has]), tangent)
    weights, vectors = np.linalg.eigh(0.5 * (reduced + reduced.transpose(0, 2, 1)))
    floor = 1e-12 * np.maximum(np.max(np.abs(weights), axis=1), 1e-300)
    keep = weights > floor[:, None]      # eigh sorts ascending: the kept ones are the last
    count = np.where(np.any(keep, axis=1) & (np.max(weights, axis=1) > 0.0), keep.sum(axis=1), 0)
    where = np.flatnonzero(has)
    for c in range(1, 5):
        sel = count == c
        if np.any(sel):
            w, v = weights[sel][:, 4 - c:], vectors[sel][:, :, 4 - c:]
            rows[where[sel], :c] = np.sqrt(w)[:, :, None] * v.transpose(0, 2, 1)
    counts[where] = count
    return rows, counts


def second_order_correction(bounds, idx, x, trial, pattern, grads, values):
    """``gauss_newton_rows.second_order_correction`` of problems idx with the same rows present
    (``pattern``, gradients and values at x (n, k)): trial points moved onto the rows' linearized values by
    ``d = A (A^T A)^-1 (q_lin - q(trial))``. Returns the trials and which were corrected (a
    non-finite gradient or value, or a singular Gram matrix, leaves a trial as it is)."""
    targets = values + np.matmul(grads, (trial - x)[:, :, None])[..., 0]
    now = np.stack([bounds[i].value(idx, trial) for i in pattern], axis=1)
    at = np.stack([bounds[i].gradient(idx, trial) for i in pattern], axis=1)
    ok = np.all(np.isfinite(at), axis=(1, 2)) & np.all(np.isfinite(now), axis=1)
    corrected = np.zeros(len(idx), dtype=bool)
    if not np.any(ok):
        return trial, corrected
    a, r = at[ok], (targets - now)[ok]
    gram = np.matmul(a, a.transpose(0, 2, 1))
    try:
        sol = np.linalg.solve(gram, r[:, :, None])[..., 0]
        solved = np.ones(len(a), dtype=bool)
    except np.linalg.LinAlgError:  # one singular Gram matrix: solve one at a time
        sol, solved = np.zeros_like(r), np.zeros(len(a), dtype=bool)
        for j in range(len(a)):
            try:
                sol[j] = np.linalg.solve(gram[j], r[j])
                solved[j] = True
            except np.linalg.LinAlgError:
                pass
    shift = np.matmul(a.transpose(0, 2, 1), sol[:, :, None])[..., 0]
    rows = np.flatnonzero(ok)[solved]
    trial = trial.copy()
    trial[rows] = trial[rows] + shift[solved]
    corrected[rows] = True
    return trial, corrected
