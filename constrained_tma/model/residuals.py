"""The residuals and Jacobian of eqs. (4.3) and (A.2)-(A.5), compiled (numba): the one residual
evaluation of every solver but ipopt (which has its own CasADi expressions).

``Problem.residuals``, ``Problem.residuals_and_jacobian`` and the Gauss-Newton loop
(:mod:`constrained_tma.solvers.gauss_newton.kernels`) all call these kernels. Written as NumPy
array expressions they cost about 15 and 25 us per call at N = 100, nearly all of it the overhead
of a dozen small array operations; the kernels compute them sample by sample in one pass, in
about 1-2 us.

The residuals are NumPy's bit for bit: each is the same sequence of IEEE operations in the same
order as the array expressions (``measurement.delays``: ranges ``sqrt(dx dx + dy dy)`` from
``r(t_k) = r(0) + v t_k``, their differences over c, the residual over sigma;
:func:`_delay_residuals`, the one formula), and numba compiles without ``fastmath``: no fused
multiply-adds, nothing reordered. The Jacobian's ``(rho_j - rho_{j+1}) / (c sigma)`` and its
product with t_k multiply by reciprocals (three divisions a sample instead of fourteen): the
array expressions' numbers to round-off. ``tests/test_problem.py`` checks both against the array
expressions. Division follows IEEE (``error_model="numpy"``): a contact on a sensor gives NaN,
which the solvers catch.
"""

from __future__ import annotations

import math

import numpy as np

from ..numerics.jit import JIT, njit

__all__ = ["fill_residuals", "fill_residuals_and_jacobian", "residuals", "residuals_and_jacobian", "sample_ranges",
           "warm_up"]


@njit(**JIT)
def sample_ranges(k, x, times, sensors):  # pragma: no cover - compiled
    """Sample k: the offsets from each sensor to the contact ``r(t_k) = r(0) + v t_k`` and their
    lengths, as ``Problem.contact_positions`` and ``measurement.ranges`` compute them."""
    t = times[k]
    px = x[0] + t * x[2]
    py = x[1] + t * x[3]
    dx0, dy0 = px - sensors[k, 0, 0], py - sensors[k, 0, 1]
    dx1, dy1 = px - sensors[k, 1, 0], py - sensors[k, 1, 1]
    dx2, dy2 = px - sensors[k, 2, 0], py - sensors[k, 2, 1]
    d0 = math.sqrt(dx0 * dx0 + dy0 * dy0)
    d1 = math.sqrt(dx1 * dx1 + dy1 * dy1)
    d2 = math.sqrt(dx2 * dx2 + dy2 * dy2)
    return dx0, dy0, dx1, dy1, dx2, dy2, d0, d1, d2


@njit(inline="always", **JIT)
def _delay_residuals(k, delays, d0, d1, d2, c, sigma):  # pragma: no cover - compiled
    """Sample k's two residuals ``(tau - tau_model) / sigma`` (sigma (N, 2): each delay's own
    std), as ``measurement.delays`` and the array expressions compute them: the one formula of
    every residual evaluation."""
    return (delays[k, 0] - (d1 - d0) / c) / sigma[k, 0], (delays[k, 1] - (d2 - d1) / c) / sigma[k, 1]


@njit(**JIT)
def fill_residuals(x, times, delays, sensors, c, sigma, f):  # pragma: no cover - compiled
    """``Problem.residuals(x)`` into f (2N,)."""
    for k in range(times.shape[0]):
        d0, d1, d2 = sample_ranges(k, x, times, sensors)[6:]
        f[2 * k], f[2 * k + 1] = _delay_residuals(k, delays, d0, d1, d2, c, sigma)


@njit(**JIT)
def fill_residuals_and_jacobian(x, times, delays, sensors, c, sigma, fj):  # pragma: no cover - compiled
    """The residuals and their Jacobian into fj (2N, 5): row r is ``[J_r | f_r]``, the layout the
    Gauss-Newton loop factors. The residuals are :func:`fill_residuals`' bit for bit; the
    Jacobian's ``(rho_j - rho_{j+1}) / (c sigma)`` is computed with five divisions per sample
    (the reciprocals of the ranges and of each delay's ``c sigma``) instead of fourteen: the
    array expressions' numbers to round-off."""
    for k in range(times.shape[0]):
        t = times[k]
        dx0, dy0, dx1, dy1, dx2, dy2, d0, d1, d2 = sample_ranges(k, x, times, sensors)
        i0, i1, i2 = 1.0 / d0, 1.0 / d1, 1.0 / d2    # rho = offset / range: unit vectors toward the contact
        w0, w1 = 1.0 / (c * sigma[k, 0]), 1.0 / (c * sigma[k, 1])
        r = 2 * k
        a, b = (dx0 * i0 - dx1 * i1) * w0, (dy0 * i0 - dy1 * i1) * w0
        fj[r, 0], fj[r, 1], fj[r, 2], fj[r, 3] = a, b, a * t, b * t
        a, b = (dx1 * i1 - dx2 * i2) * w1, (dy1 * i1 - dy2 * i2) * w1
        fj[r + 1, 0], fj[r + 1, 1], fj[r + 1, 2], fj[r + 1, 3] = a, b, a * t, b * t
        fj[r, 4], fj[r + 1, 4] = _delay_residuals(k, delays, d0, d1, d2, c, sigma)


def _state(x) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.shape != (4,):
        raise ValueError(f"the state must have 4 entries [x, y, vx, vy], got shape {x.shape}")
    return x


def residuals(problem, x) -> np.ndarray:
    """``Problem.residuals`` (2N,)."""
    f = np.empty(2 * problem.times.size)
    fill_residuals(_state(x), problem.times, problem.delays, problem.sensors, problem.sound_speed,
                   problem.delay_sigma, f)
    return f


def residuals_and_jacobian(problem, x) -> tuple[np.ndarray, np.ndarray]:
    """``Problem.residuals_and_jacobian``: (2N,) and (2N, 4), from :func:`fill_residuals_and_jacobian`."""
    fj = np.empty((2 * problem.times.size, 5))
    fill_residuals_and_jacobian(_state(x), problem.times, problem.delays, problem.sensors, problem.sound_speed,
                                problem.delay_sigma, fj)
    return np.ascontiguousarray(fj[:, 4]), np.ascontiguousarray(fj[:, :4])


def warm_up() -> None:
    """Compile the kernels for a Problem's arrays (read-only, which numba compiles apart from
    writable ones), or load them from numba's cache: see ``gauss_newton_batch.warm_up``."""
    samples = 3
    times, delays, sensors = np.arange(samples, dtype=float), np.zeros((samples, 2)), np.zeros((samples, 3, 2))
    sigma = np.ones((samples, 2))
    sensors[..., 0] = [-1.0, 0.0, 1.0]
    for a in (times, delays, sensors, sigma):
        a.setflags(write=False)
    x = np.array([5.0, 5.0, 0.1, 0.1])
    fill_residuals(x, times, delays, sensors, 1.0, sigma, np.empty(2 * samples))
    fill_residuals_and_jacobian(x, times, delays, sensors, 1.0, sigma, np.empty((2 * samples, 5)))
