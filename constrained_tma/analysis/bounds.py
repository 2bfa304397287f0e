"""Linearized least-squares bias and Cramer-Rao bounds of a Problem (any presumed and true arrays).

Linearized least-squares bias
    The first-order bias of the least-squares estimate of a Problem whose assumed array
    differs from the true one: the Gauss-Newton step from the truth (:func:`linearized_bias`),
    the paper's "smoothed" prediction.

Cramer-Rao bounds
    ``(J^T J)^-1`` and its speed-constrained counterpart (Stoica and Ng 1998), and standard
    deviations of range, bearing, speed and course (:func:`crlb`, :func:`crlb_std`; the
    propagation, :func:`polar_jacobian` and :func:`polar_std`, is
    :mod:`constrained_tma.model.covariance`'s, re-exported here).

Both take the arrays from the Problem: its delays were measured on the true array, its
``sensors`` are the presumed one; ``sensors=`` evaluates the model on another array (see
:mod:`constrained_tma.analysis`). Part of :mod:`constrained_tma.analysis`, which re-exports
every name.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.linalg import solve_triangular

from ..model.covariance import SINGULAR_RTOL, polar_jacobian, polar_std, projected_inverse
from ..model.problem import STATE_SIZE, Problem

__all__ = [
    "linearized_bias", "predicted_speed_error", "crlb", "polar_jacobian", "polar_std", "crlb_std",
]


# -- linearized least-squares bias ---------------------------------------------------------------
def _speed_tangent_basis(x) -> np.ndarray:
    """Orthonormal basis (4, 3) of the null space of ``grad S = [0, 0, v_x/S, v_y/S]`` at x."""
    x = np.asarray(x, dtype=float)
    speed = float(np.hypot(x[2], x[3]))
    if not speed > 0.0:
        raise ValueError("the speed constraint has no gradient at zero velocity (v = 0)")
    basis = np.zeros((STATE_SIZE, STATE_SIZE - 1))
    basis[0, 0] = basis[1, 1] = 1.0
    basis[2:, 2] = x[3] / speed, -x[2] / speed
    return basis


def _state_basis(x, speed_fixed: bool) -> np.ndarray:
    return _speed_tangent_basis(x) if speed_fixed else np.eye(STATE_SIZE)


def _householder(matrix) -> tuple[np.ndarray, np.ndarray]:
    """Householder QR ``matrix = Q U`` (LAPACK geqrf), refusing a (numerically) singular U."""
    q, upper = np.linalg.qr(matrix)
    diag = np.abs(np.diag(upper))
    if not np.all(np.isfinite(upper)) or diag.min() <= SINGULAR_RTOL * diag.max():
        raise ValueError("the Jacobian is rank-deficient: no information along some direction of the state")
    return q, upper


def _on_array(problem: Problem, sensors) -> Problem:
    """``problem`` with its model on ``sensors`` (N, 3, 2) instead (None: unchanged); the same
    delays and x0, no constraints (neither the bias nor the bound reads them)."""
    if sensors is None:
        return problem
    return dataclasses.replace(problem, sensors=sensors, x0=problem.x0, constraints=(), speed_bounds=None)


def linearized_bias(problem: Problem, truth, speed_fixed: bool = False, sensors=None) -> np.ndarray:
    """First-order bias of the least-squares estimate: the Gauss-Newton step from the truth.

    With ``r`` the residuals of ``problem`` at the true state (delays measured on the true
    array, model on the assumed one) and ``J`` their Jacobian there,
    ``dx = argmin ||J dx + r||`` (Householder QR, eq. 4.6, not an inverse). With
    ``speed_fixed`` the step is restricted to the tangent space of the speed constraint at the
    truth, ``grad S(truth) . dx = 0``: the first-order bias of the estimate under the equality
    bound ``S = |v_true|``. Returns the 4-vector ``dx``; the predicted estimate is ``truth + dx``.

    This is the paper's "smoothed" prediction; ``problem.speed_bounds`` is ignored.
    ``sensors``: the presumed array to model the delays on, default ``problem.sensors``.

    Regime: first order in the mismodelling, i.e. in ``r``. The range is weakly observed
    (the curvature term), so second-order effects show early: in the paper's geometry
    (fig. 6 scenario, noise-free) the predicted speed error is within 3% of the largest
    solved one over the frequency grid for d/L = 1e-4 and theta0 = 3e-4, but 46% off for
    theta0 = 1e-3, where the solved range error is quadratic in theta0. With ``speed_fixed``
    and a bias that the unconstrained problem puts along ``grad S`` (zero relative motion,
    the paper's case), the constrained estimate turns the course instead, through the
    curvature of the speed circle, not linearly: the tangent step then holds only for tiny
    perturbations (d/L ~ 1e-7); for a crossing contact it is within 2% at d/L = 1e-4.
    """
    truth = np.asarray(truth, dtype=float)
    residuals, jac = _on_array(problem, sensors).residuals_and_jacobian(truth)
    basis = _state_basis(truth, speed_fixed)
    q, upper = _householder(jac @ basis)
    return basis @ solve_triangular(upper, -(q.T @ residuals))


def predicted_speed_error(truth, dx, linear: bool = False) -> float:
    """Speed error of ``truth + dx``: ``|v + dv| - |v|``, or ``grad S . dx`` if ``linear`` (L/s)."""
    truth, dx = np.asarray(truth, dtype=float), np.asarray(dx, dtype=float)
    if linear:
        return float(Problem.speed_gradient(truth) @ dx)
    return Problem.speed(truth + dx) - Problem.speed(truth)


# -- Cramer-Rao bounds ---------------------------------------------------------------------------
def crlb(problem: Problem, x, speed_fixed: bool = False, noise_std: float | None = None, sensors=None
         ) -> np.ndarray:
    """Cramer-Rao lower bound (4, 4) on the covariance of an unbiased estimate of x.

    Unconstrained: ``(J^T J)^-1`` with ``J`` the Jacobian of the weighted residuals at x
    (Householder QR ``J = Q U``, then ``U^-1 U^-T``: :func:`constrained_tma.model.covariance.projected_inverse`,
    the formula of every Result's covariance). ``J`` is weighted by the Problem's
    ``sigma``, which is the delays' noise std for a noisy scenario (``weight_std_s`` defaults
    to ``delay_std_s``): then ``J^T J`` is the Fisher information. When the weighting std
    differs from the noise std (noise-free scenarios weight with 5e-5 s, or an explicit
    ``weight_std_s``), pass the noise std as ``noise_std`` (s): the bound is scaled by
    ``(noise_std / sigma)^2``.

    ``speed_fixed``: the bound under the equality constraint ``|v| = |v(x)|`` (Stoica and Ng
    1998), ``B (B^T I B)^-1 B^T`` with ``B`` an orthonormal basis of the null space of
    ``grad S = [0, 0, v_x/S, v_y/S]``; it has zero variance along ``grad S`` and is no larger
    than the unconstrained bound. ``problem.speed_bounds`` is ignored: ``speed_fixed`` chooses.
    ``sensors``: the array ``J`` is evaluated on, default the presumed ``problem.sensors`` (pass
    ``Case.true_sensors`` for the array that measured the delays). Raises ``ValueError`` at ``v = 0`` (with ``speed_fixed``), for a non-positive
    ``noise_std``, or when the Fisher information is singular; ``noise_std`` with a per-delay
    ``sigma`` (:attr:`~constrained_tma.model.problem.Problem.delay_sigma`) is refused.
    """
    if noise_std is not None and not float(noise_std) > 0.0:
        raise ValueError(f"noise_std must be positive (s), got {noise_std!r}")
    if noise_std is not None and not problem.uniform_sigma:
        raise ValueError("noise_std rescales one weighting std: this Problem has one sigma per delay, "
                         "so pass noise_std=None (its sigma is then the delays' std)")
    bound = projected_inverse(_on_array(problem, sensors).jacobian(x), _state_basis(x, speed_fixed))
    if not np.all(np.isfinite(bound)):
        raise ValueError("the Jacobian is rank-deficient: no information along some direction of the state")
    scale = 1.0 if noise_std is None else (float(noise_std) / problem.sigma) ** 2
    return scale * bound


def crlb_std(problem: Problem, x, speed_fixed: bool = False, noise_std: float | None = None,
             sensors=None) -> dict[str, float]:
    """Cramer-Rao standard deviations of range, bearing (deg), speed and course (deg) at x.

    :func:`polar_std` of :func:`crlb` (``sensors`` as there); with ``speed_fixed`` the speed std is zero.
    """
    return polar_std(problem, x, crlb(problem, x, speed_fixed=speed_fixed, noise_std=noise_std, sensors=sensors))
