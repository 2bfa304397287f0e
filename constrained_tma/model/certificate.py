"""Optimality certificates: how well a point meets the KKT conditions, one set of formulas for every solver.

The Lagrangian
    ``L(x, nu) = phi(x) + sum_i nu_i q_i(x)`` with ``phi = ||f||^2 / 2`` (f the whitened residuals;
    the cost is ``PI = ||f||^2 = 2 phi``, so a multiplier of PI is ``2 nu``) and one multiplier per
    bound on an active side: ``nu_i >= 0`` on an upper side, ``nu_i <= 0`` on a lower side, free on
    an equality. In the usual per-side form, ``mu_upper = max(nu, 0)`` and ``mu_lower = max(-nu, 0)``
    (one multiplier per finite side, nonnegative). A side is *active* where the bound's value is
    within :data:`~constrained_tma.numerics.tolerances.ON_BOUND_RTOL` of its scale from it, or
    beyond it.

Multipliers
    The solver's, where it reports them in this convention (``ipopt``: IPOPT's ``lam_g`` projected
    on each ``grad q``, halved from PI to phi; ``source`` says which), else least squares over the
    active sides, ``min || J^T f + G^T nu ||`` in the column-scaled state (G: the active bounds'
    gradients; a dependent gradient gets no multiplier).

The measures (dimensionless), with ``c_j = ||J[:, j]||`` (units of x cancel) and ``s = max(1, ||f||)``
    ============== ======================================================================
    stationarity   ``max_j |(J^T f + G^T nu)_j| / (c_j s)``
    violation      ``max_i viol_i / scale_i`` (``Result.max_violation``)
    complementarity ``max_i w_i |nu_i| gap_i / scale_i`` over the multipliers, ``gap_i`` the
                   distance of ``q_i`` from its side, ``w_i = max_j |G_ij| / (c_j s)``
    wrong_sign     ``max_i w_i |nu_i|`` over multipliers of the wrong sign (0 if none)
    curvature      the smallest eigenvalue of the Lagrangian's Hessian on the tangent space of
                   the active bounds, column-scaled (``D H D``, ``D = diag(1 / c_j)``) over the
                   largest of its Gauss-Newton part ``D J^T J D`` there (1 for a full-rank J);
                   NaN when nothing is left to check (no free direction)
    saddle         ``curvature < -SADDLE_RTOL``: the point is not a minimum
    ============== ======================================================================

Second order
    ``H = J^T J + sum_k f_k Hess f_k + sum_i nu_i Hess q_i``: the first two terms as central
    differences of the analytic gradient ``J^T f`` (steps ``FD_STEP`` of the column scale ``1 / c_j``),
    not ``J^T J`` alone, which is positive definite at a saddle when the residuals are large;
    each bound's own Hessian (``q.hessian``; a functional without one adds nothing). Reduced to
    the null space of the active gradients (an orthonormal basis from an SVD).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..numerics.tolerances import ON_BOUND_RTOL

__all__ = ["FD_STEP", "MEASURES", "SADDLE_RTOL", "Certificate", "certify"]

# Central-difference step of the cost's Hessian, in column-scaled units. 1e-5 was within the
# gradient's round-off where the delays cancel (crlb at sigma = 1e-7: reduced curvatures of
# 5.4e-6 read -1.1e-6, two false saddles in ctma reproduce); 1e-4 to 1e-2 agree to 1%, and the
# truncation error at 1e-3 is about 1e-6 of the curvature.
FD_STEP = 1e-3
SADDLE_RTOL = 1e-6      # a reduced curvature below -SADDLE_RTOL (relative, above) is a saddle
DEPENDENT_RTOL = 1e-10  # an active gradient this close to the span of the others gets no multiplier
MEASURES = ("stationarity", "complementarity", "wrong_sign", "curvature")   # the sweep table's kkt_* columns


@dataclass(frozen=True)
class Certificate:
    """The KKT measures of one point (module docstring); ``multipliers``: ``nu`` per label of an
    active bound, ``active``: its side (``"upper"``, ``"lower"``, ``"equality"``)."""

    stationarity: float
    violation: float
    complementarity: float
    wrong_sign: float
    curvature: float
    saddle: bool
    multipliers: dict
    active: dict
    source: str

    def as_dict(self) -> dict:
        return asdict(self)


def _active_sides(problem, values) -> dict[int, str]:
    """Bound index -> the side it is active on (module docstring)."""
    out = {}
    for i, (bound, q) in enumerate(zip(problem.bounds, values)):
        if not math.isfinite(q):
            continue
        near = ON_BOUND_RTOL * bound.scale
        if bound.is_equality:
            out[i] = "equality"
        elif bound.has_upper and q >= bound.upper - near:
            out[i] = "upper"
        elif bound.has_lower and q <= bound.lower + near:
            out[i] = "lower"
    return out


def _least_squares(gradient, grads, scale) -> np.ndarray:
    """``nu`` minimizing ``|| D (gradient + G^T nu) ||`` (D = diag(scale)), a dependent row of G
    getting 0 (Householder QR one row at a time, as the rank test does)."""
    nu = np.zeros(len(grads))
    if not len(grads):
        return nu
    columns = (np.asarray(grads) * scale).T     # 4 x k
    kept = []
    for j in range(columns.shape[1]):
        trial = columns[:, kept + [j]]
        r = np.linalg.qr(trial, mode="r")
        if abs(r[-1, -1]) > DEPENDENT_RTOL * max(np.linalg.norm(columns[:, j]), 1e-300):
            kept.append(j)
    if kept:
        nu[kept] = np.linalg.lstsq(columns[:, kept], -(gradient * scale), rcond=None)[0]
    return nu


def _weights(grads, scale, s) -> np.ndarray:
    return np.array([float(np.max(np.abs(g * scale))) / s for g in grads]) if len(grads) else np.zeros(0)


def _wrong_sign(sides, nu, weights) -> float:
    worst = 0.0
    for side, value, w in zip(sides, nu, weights):
        if (side == "upper" and value < 0.0) or (side == "lower" and value > 0.0):
            worst = max(worst, w * abs(value))
    return worst


def _cost_hessian(problem, x, scale) -> np.ndarray:
    """``D Hess(phi) D`` by central differences of the analytic ``J^T f`` (module docstring)."""
    columns = []
    for j in range(4):
        h = FD_STEP * scale[j]
        step = np.zeros(4)
        step[j] = h
        plus, minus = (problem.residuals_and_jacobian(x + step), problem.residuals_and_jacobian(x - step))
        columns.append((plus[1].T @ plus[0] - minus[1].T @ minus[0]) / (2.0 * h))
    hess = np.column_stack(columns) * scale[:, None] * scale[None, :]
    return 0.5 * (hess + hess.T)


def _curvature(problem, x, jac, scale, grads, nu, index) -> float:
    """The smallest reduced eigenvalue of ``D H D`` over the largest of ``D J^T J D`` there."""
    hess = _cost_hessian(problem, x, scale)
    for i, value in zip(index, nu):
        h = problem.bounds[i].q.hessian(x) if callable(getattr(problem.bounds[i].q, "hessian", None)) else None
        if h is not None and value != 0.0:
            h = np.asarray(h, dtype=float)
            if h.shape == (4, 4) and np.all(np.isfinite(h)):
                hess += value * h * scale[:, None] * scale[None, :]
    basis = np.eye(4)
    if len(grads):
        a = np.asarray(grads) * scale
        _, singular, vt = np.linalg.svd(a)
        rank = int(np.sum(singular > DEPENDENT_RTOL * max(float(singular.max(initial=0.0)), 1e-300)))
        basis = vt[rank:].T
    if basis.shape[1] == 0 or not np.all(np.isfinite(hess)):
        return math.nan     # nothing left to check, or a difference point where the residuals are not finite
    gauss = (jac * scale).T @ (jac * scale)
    top = float(np.max(np.abs(np.linalg.eigvalsh(basis.T @ gauss @ basis))))
    return float(np.linalg.eigvalsh(basis.T @ hess @ basis)[0]) / max(top, 1e-300)


def certify(problem, x, multipliers: dict | None = None, source: str = "least squares") -> Certificate | None:
    """The :class:`Certificate` of ``problem`` at ``x``; ``multipliers``: the solver's ``nu`` per
    label in this module's convention (else least squares). ``None`` where it cannot be judged
    (x, the residuals, the Jacobian or a column norm not finite, or a zero column)."""
    x = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(x)):
        return None
    f, jac = problem.residuals_and_jacobian(x)
    norms = np.linalg.norm(jac, axis=0)
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(norms)) and np.all(norms > 0.0)):
        return None
    scale, s = 1.0 / norms, max(1.0, float(np.linalg.norm(f)))
    gradient = jac.T @ f
    values = problem.constraint_values(x) if problem.bounds else np.zeros(0)
    sides = _active_sides(problem, values)
    every = {i: np.asarray(problem.bounds[i].q.gradient(x), dtype=float) for i in sides}
    active = {i: side for i, side in sides.items() if np.all(np.isfinite(every[i]))}
    index = list(active)
    grads = [every[i] for i in index]
    labels = [problem.bounds[i].label for i in index]
    if multipliers is not None and all(label in multipliers and math.isfinite(multipliers[label]) for label in labels):
        nu = np.array([float(multipliers[label]) for label in labels])
    else:
        nu, source = _least_squares(gradient, grads, scale), "least squares"
    residual = gradient + (np.asarray(grads).T @ nu if len(grads) else 0.0)
    weights = _weights(grads, scale, s)
    gaps = [abs(values[i] - (problem.bounds[i].upper if side == "upper" else problem.bounds[i].lower))
            / problem.bounds[i].scale for i, side in active.items()]
    violation = problem.max_violation(x, problem.violations(x, values)) if problem.bounds else 0.0
    curvature = _curvature(problem, x, jac, scale, grads, nu, index)
    return Certificate(
        stationarity=float(np.max(np.abs(residual * scale)) / s), violation=float(violation),
        complementarity=float(max([0.0, *(w * abs(v) * g for w, v, g in zip(weights, nu, gaps))])),
        wrong_sign=_wrong_sign(active.values(), nu, weights), curvature=curvature,
        saddle=bool(curvature < -SADDLE_RTOL), multipliers=dict(zip(labels, nu.tolist())),
        active={label: side for label, side in zip(labels, active.values())}, source=source)
