"""The uncertainty of an estimate: its covariance and the standard deviations of range, bearing,
speed and course.

The covariance (:func:`covariance`)
    With ``f`` the whitened residuals (each delay over its std, :attr:`Problem.delay_sigma`) and
    ``J`` their Jacobian at the estimate, the Gauss-Newton information is ``J^T J``; its inverse
    is the covariance of the least-squares estimate to first order in the noise, when the
    Problem's sigma is the delays' noise std and the model (the presumed array) is right. A
    constraint active at the estimate (:func:`~constrained_tma.numerics.rank.active_gradients`:
    every equality, every inequality on a bound within ``ON_BOUND_RTOL`` of its scale) holds the
    estimate on its surface, so the estimate moves only in the tangent space of the active
    constraints: with ``Z`` a basis of the null space of their gradients,
    ``C = Z (Z^T J^T J Z)^-1 Z^T`` (the constrained Cramer-Rao form of Stoica and Ng 1998, here
    at the estimate). ``C`` does not depend on the basis chosen; it is computed by Householder QR
    of ``J Z`` (``J Z = Q U``, ``C = Z U^-1 U^-T Z^T``, no normal equations), ``Z`` from an SVD of
    the column-scaled gradients (``D = diag(1 / ||J e_j||)``, so that positions in L and
    velocities in L/s weigh alike in the rank). Where the information is singular on the tangent
    space (a pivot ``|U_jj|`` at or below ``SINGULAR_RTOL`` of the largest) or J is not finite,
    every entry is NaN.

    An active inequality is treated as an equality: the first-order covariance of an estimate
    that stays on the bound. Near a bound the estimate's distribution is cut by it, which a
    covariance cannot say.

Polar standard deviations (:func:`polar_jacobian`, :func:`polar_std`)
    First-order propagation ``G C G^T`` through the Jacobian ``G`` of (range L, bearing deg,
    speed L/s, course deg): range and true bearing of ``r(at) = r(0) + at v`` from the middle
    sensor's assumed position at sample time ``at`` (default t = 0, DESIGN section 3), speed and
    course. Valid while the spread is small against the state; the speed is the first to break:
    with a course std ``s_c`` (rad) the velocity spread across the track adds about
    ``S s_c^2 / 2`` to the speed error at second order. In the paper's geometry at sigma = 5e-5 s
    (course std ~9 deg) the first-order speed std is 1e-5 L/s while the Monte Carlo spread of
    ``|v|`` is 1.7e-4 L/s; range, bearing and course agree with Monte Carlo to a few percent.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular

from ..numerics.rank import active_gradients
from .certificate import DEPENDENT_RTOL

__all__ = ["POLAR", "SINGULAR_RTOL", "covariance", "polar_jacobian", "polar_std", "projected_inverse",
           "tangent_basis", "transport"]

POLAR = ("range", "bearing", "speed", "course")   # the polar parameters, in order (also ctma.PARAMETERS)
SINGULAR_RTOL = 1e-13   # a pivot |U_jj| at or below this fraction of the largest: singular information


def tangent_basis(gradients, scale) -> np.ndarray:
    """A basis (4, 4 - rank) of the null space of the rows ``gradients`` (k, 4): from the SVD of
    the column-scaled rows ``gradients D`` (``D = diag(scale)``), each of unit length, mapped back
    (``D Z``; ``D`` itself without rows), so that the singularity test of
    :func:`projected_inverse` sees the columns scaled. Rows below ``DEPENDENT_RTOL`` of the
    largest singular value are dependent (:mod:`constrained_tma.model.certificate`'s rule)."""
    gradients = np.asarray(gradients, dtype=float).reshape(-1, 4)
    scale = np.asarray(scale, dtype=float)
    if not gradients.shape[0]:
        return np.diag(scale)
    rows = gradients * scale
    rows = rows / np.maximum(np.linalg.norm(rows, axis=1, keepdims=True), 1e-300)
    _, singular, vt = np.linalg.svd(rows)
    rank = int(np.sum(singular > DEPENDENT_RTOL * max(float(singular.max(initial=0.0)), 1e-300)))
    return scale[:, None] * vt[rank:].T


def projected_inverse(jacobian, basis) -> np.ndarray:
    """``Z (Z^T J^T J Z)^-1 Z^T`` (4, 4) by Householder QR of ``J Z`` (module docstring); NaN
    everywhere where the reduced information is singular or not finite."""
    jz = np.asarray(jacobian, dtype=float) @ basis
    if not np.all(np.isfinite(jz)):
        return np.full((4, 4), np.nan)
    upper = np.linalg.qr(jz, mode="r")
    diag = np.abs(np.diag(upper))
    if basis.shape[1] and not diag.min() > SINGULAR_RTOL * diag.max():
        return np.full((4, 4), np.nan)
    root = basis @ solve_triangular(upper, np.eye(upper.shape[0])) if basis.shape[1] else np.zeros((4, 0))
    return root @ root.T


def covariance(problem, x) -> np.ndarray:
    """The covariance (4, 4) of the estimate ``x`` of ``problem``: the inverse Gauss-Newton
    information on the tangent space of the constraints active at x (module docstring), in the
    state's units (L, L/s). NaN where x or J(x) is not finite or the information is singular."""
    x = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(x)):
        return np.full((4, 4), np.nan)
    jac = problem.jacobian(x)
    norms = np.linalg.norm(jac, axis=0)
    if not (np.all(np.isfinite(norms)) and np.all(norms > 0.0)):
        return np.full((4, 4), np.nan)
    gradients = active_gradients(problem, x) if problem.bounds else np.zeros((0, 4))
    return projected_inverse(jac, tangent_basis(gradients, 1.0 / norms))


def polar_jacobian(problem, x, at: float = 0.0) -> np.ndarray:
    """Jacobian (4, 4) of (range L, bearing deg, speed L/s, course deg) with respect to x.

    Range and true bearing (clockwise from north) of ``r(at) = r(0) + at v`` from the middle
    sensor's assumed position at sample time ``at`` (``Problem.sample_index``), speed and course:
    the quantities of :func:`constrained_tma.metrics.polar_state`. The speed and course rows
    are NaN at ``v = 0``.
    """
    x = np.asarray(x, dtype=float)
    k = problem.sample_index(at, what="at")
    t = float(problem.times[k])
    east, north = x[:2] + t * x[2:] - problem.sensors[k, 1]
    v_east, v_north = x[2], x[3]
    rng, speed = float(np.hypot(east, north)), float(np.hypot(v_east, v_north))
    deg = np.degrees(1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        position = np.array([[east / rng, north / rng],
                             [deg * north / rng**2, -deg * east / rng**2]])    # d atan2(east, north)
        velocity = np.array([[v_east / speed, v_north / speed],
                             [deg * v_north / speed**2, -deg * v_east / speed**2]])
    out = np.zeros((4, 4))
    out[:2] = position @ transport(t)
    out[2:, 2:] = velocity
    return out


def transport(at: float) -> np.ndarray:
    """``d r(at) / d [r(0), v] = [I, at I]`` (2, 4): a position at time ``at`` from the state."""
    return np.hstack([np.eye(2), float(at) * np.eye(2)])


def polar_std(problem, x, covariance_, at: float = 0.0) -> dict[str, float]:
    """Standard deviations of range (L), bearing (deg), speed (L/s), course (deg) at sample time
    ``at`` from a state covariance: ``G C G^T`` through :func:`polar_jacobian` (module docstring)."""
    g = polar_jacobian(problem, x, at)
    variance = np.einsum("ij,jk,ik->i", g, np.asarray(covariance_, dtype=float), g)
    return {name: float(np.sqrt(max(v, 0.0))) if np.isfinite(v) else float("nan")
            for name, v in zip(POLAR, variance)}
