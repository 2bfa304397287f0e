"""Compiled (numba) kernels of :mod:`solvers.stacked`: the stacked residuals and Jacobian.

NumPy evaluates ``Problem.residuals_and_jacobian`` of B problems as a dozen whole-array
operations, each streaming (B, N, 3) or (B, 2N, 4) temporaries through memory: about 8 us per
problem at N = 100, the largest share of a batched Gauss-Newton iteration. The kernel below
computes each problem's residuals and Jacobian in one pass over its samples, gathering the
problems ``idx`` of the stack itself (no ``take``).

Bit for bit the same numbers as NumPy: every entry is the same sequence of IEEE additions,
subtractions, multiplications, divisions and square roots as in ``Problem.residuals_and_jacobian``
(correctly rounded on both sides), and numba compiles without ``fastmath``, so LLVM neither
contracts ``a * b + c`` into a fused multiply-add nor reorders anything. ``tests/test_batch.py``
checks the equality against the scalar residuals. ``cache=True``: the machine code is written
next to this file (or to numba's cache directory) on first use and reused by later processes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["gather_system", "residuals_and_jacobian"]


@njit(cache=True, nogil=True, error_model="numpy")   # IEEE division: x / 0 is inf or NaN, as in NumPy
def _fill(idx, x, times, delays, east, north, c, sigma, weight, f, jac):  # pragma: no cover - compiled
    samples = times.shape[1]
    for n in range(idx.shape[0]):
        p = idx[n]
        x0, x1, x2, x3 = x[n, 0], x[n, 1], x[n, 2], x[n, 3]
        cp, sp, wp = c[p], sigma[p], weight[p]
        for k in range(samples):
            t = times[p, k]
            px = x0 + t * x2            # contact position r(t_k) = r(0) + v t_k
            py = x1 + t * x3
            dx0, dy0 = px - east[p, k, 0], py - north[p, k, 0]
            dx1, dy1 = px - east[p, k, 1], py - north[p, k, 1]
            dx2, dy2 = px - east[p, k, 2], py - north[p, k, 2]
            d0 = math.sqrt(dx0 * dx0 + dy0 * dy0)
            d1 = math.sqrt(dx1 * dx1 + dy1 * dy1)
            d2 = math.sqrt(dx2 * dx2 + dy2 * dy2)
            f[n, 2 * k] = (delays[p, k, 0] - (d1 - d0) / cp) / sp
            f[n, 2 * k + 1] = (delays[p, k, 1] - (d2 - d1) / cp) / sp
            # rho = offset / distance (NaN for a contact on a sensor, caught by the loop)
            rx0, ry0 = dx0 / d0, dy0 / d0
            rx1, ry1 = dx1 / d1, dy1 / d1
            rx2, ry2 = dx2 / d2, dy2 / d2
            a, b = (rx0 - rx1) / wp, (ry0 - ry1) / wp
            jac[n, 2 * k, 0], jac[n, 2 * k, 1], jac[n, 2 * k, 2], jac[n, 2 * k, 3] = a, b, a * t, b * t
            a, b = (rx1 - rx2) / wp, (ry1 - ry2) / wp
            jac[n, 2 * k + 1, 0], jac[n, 2 * k + 1, 1] = a, b
            jac[n, 2 * k + 1, 2], jac[n, 2 * k + 1, 3] = a * t, b * t


def residuals_and_jacobian(idx, x, times, delays, east, north, c, sigma, weight):
    """``Problem.residuals_and_jacobian`` of problems ``idx`` of a stack at states ``x``
    (len(idx), 4): (n, 2N) and (n, 2N, 4); the stack's arrays as :class:`solvers.stacked.StackedData`
    holds them."""
    n, samples = len(idx), times.shape[1]
    f = np.empty((n, 2 * samples))
    jac = np.empty((n, 2 * samples, 4))
    _fill(np.asarray(idx, dtype=np.int64), np.ascontiguousarray(x, dtype=float), times, delays, east, north,
          c, sigma, weight, f, jac)
    return f, jac


@njit(cache=True, nogil=True)
def _gather_system(aug, first, where, f, jac):  # pragma: no cover - compiled
    for n in range(where.shape[0]):
        p = where[n]
        for r in range(f.shape[1]):
            row = aug[n, first + r]
            row[0], row[1], row[2], row[3], row[4] = jac[p, r, 0], jac[p, r, 1], jac[p, r, 2], jac[p, r, 3], f[p, r]


def gather_system(aug, first, where, f, jac) -> None:
    """``aug[:, first:first + 2N] = [jac | f][where]``: the data rows of the augmented systems of
    problems ``where`` (a copy, in one pass instead of two strided ``take`` calls)."""
    _gather_system(aug, first, np.asarray(where, dtype=np.int64), f, jac)
