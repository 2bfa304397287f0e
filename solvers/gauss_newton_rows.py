"""The rows the Gauss-Newton iteration adds beyond the paper's (:mod:`.gauss_newton`): curvature
rows of the constraints and Fletcher's second-order correction of trial points, one state at a
time (their compiled counterparts: :mod:`.gauss_newton_compiled`).

Curvature of the constraints (``curvature``, default on; not in the paper)
    The slack row linearizes q and drops its curvature. Near an active bound the term the
    Gauss-Newton model misses is ``(1/2) g^T (sum_i mu_i Hess q_i) g`` with ``mu_i`` the
    constraint's multiplier in ``L = PI + sum_i mu_i q_i`` (the pull of the data against the
    bound, which ``2 lambda_i b_i`` tends to). On figure 7a, where the rotation misfit pulls
    hard against the speed circle, that term is large, and without it step halving crawls
    along the circle (36 of 61 points ran out of iterations). The multipliers are estimated
    from the data gradient, ``mu = -lstsq(A, 2 J^T f)`` over the rows present (A = their
    gradients; by Gram-Schmidt, which also gives the tangent basis below: a gradient in the span
    of the earlier ones, to ``DEPENDENT_RTOL`` of its norm, gets mu = 0 and adds no direction),
    each set to zero where its sign contradicts the violated side (mu >= 0 above
    an upper bound, <= 0 below a lower one, free for an equality); the positive-semidefinite
    part of ``(1/2) sum_i mu_i Hess q_i`` (its eigen-decomposition, positive eigenvalues
    only) enters as extra least-squares rows ``sqrt(w) e^T`` with zero residual, so the step
    is still one Householder QR. For speed it is the single row
    ``sqrt(mu / 2S) [0, 0, t_x, t_y]``, t the unit tangent of the velocity.

Second-order correction (``second_order_correction``, default on; not in the paper)
    A step along a linearized bound leaves the curved constraint surface: across the tangent
    of the speed circle the speed rises by ``|dv_t|^2 / 2S``. While slack rows are present,
    each trial point of the halving is moved back onto the rows' linearized values,
    ``q_i(trial) -> q_i(x) + grad q_i . (trial - x)``, by the least-norm Newton correction
    ``d = A (A^T A)^-1 (q_lin - q(trial))`` with A the gradients at the trial point
    (Fletcher's second-order correction). For a norm functional (speed, range) one such step
    is exact: for speed it rescales the velocity, keeping the course.
"""

from __future__ import annotations

import math

import numpy as np

from .gauss_newton_linalg import eigh, solve

__all__ = ["DEPENDENT_RTOL", "basis_and_multipliers", "curvature_rows", "second_order_correction"]

# A constraint gradient whose part off the span of the earlier ones is below this fraction of its
# norm is dependent on them (two bounds on one functional, parallel gradients): it adds no
# direction to the tangent basis and gets no multiplier. The compiled loop uses the same rule.
DEPENDENT_RTOL = 1e-10

_IDENTITY = np.eye(4)
_IDENTITY.setflags(write=False)


def curvature_rows(bounds, x, f, jac, index, grads, values) -> np.ndarray | None:
    """Rows ``C`` with ``C^T C`` the PSD part of ``(1/2) sum_i mu_i Hess q_i`` (module docstring)
    at x, for the rows present (``index``: their constraints, ``grads`` their gradients,
    ``values`` every q_i at x); None when that part is zero."""
    basis, mu = basis_and_multipliers(grads, 2.0 * (jac.T @ f))
    mu = -mu
    total = np.zeros((4, 4))    # sum_i (mu_i / 2) Hess q_i over the rows that pull
    for i, mu_i in zip(index, mu.tolist()):
        bound, q = bounds[i], values[i]
        if not bound.is_equality and (mu_i > 0.0) != (q > bound.upper):
            continue  # the data do not pull against the violated side
        hessian = getattr(bound.q, "hessian", None)
        h = None if hessian is None else np.asarray(hessian(x), dtype=float)
        if h is None or not math.isfinite(h.sum()) and not np.isfinite(h).all():
            continue
        total += 0.5 * mu_i * h
    if not total.any():
        return None
    # Only the part in the tangent space of the rows present matters (their own rows fix the
    # step across them); for an angle the tangent part is zero, since its level sets are
    # rays, while its full Hessian is indefinite.
    tangent = _IDENTITY - basis.T @ basis
    reduced = tangent @ total @ tangent
    weights, vectors = eigh(0.5 * (reduced + reduced.T))
    listed = weights.tolist()   # eigh's ascending order: the largest is the last
    keep = weights > 1e-12 * max(max(map(abs, listed)), 1e-300)
    if listed[-1] <= 0.0 or not keep[-1]:
        return None
    return np.sqrt(weights[keep])[:, None] * vectors[:, keep].T

def basis_and_multipliers(grads, rhs) -> tuple[np.ndarray, np.ndarray]:
    """Gram-Schmidt (twice) on the gradients (rows of grads, k x 4): an orthonormal basis of their
    span (rows, rank x 4) and the least-squares ``mu`` of ``sum_j mu_j grads_j = rhs`` over the
    independent gradients, a dependent one (``DEPENDENT_RTOL``) getting mu_j = 0."""
    basis, kept, r = [], [], np.zeros((4, 4))
    for j, g in enumerate(np.asarray(grads, dtype=float)):
        v, coef = g.copy(), np.zeros(4)
        for _ in range(2):
            for q, e in enumerate(basis):
                c = float(e @ v)
                coef[q] += c
                v = v - c * e
        rest = math.sqrt(float(v @ v))
        if len(basis) == 4 or not rest > DEPENDENT_RTOL * math.sqrt(float(g @ g)):
            continue
        r[:len(basis), len(basis)] = coef[:len(basis)]
        r[len(basis), len(basis)] = rest
        basis.append(v / rest)
        kept.append(j)
    mu = np.zeros(len(grads))
    rank = len(basis)
    for q in range(rank - 1, -1, -1):       # R mu_kept = Q^T rhs
        total = float(basis[q] @ rhs) - sum(r[q, s] * mu[kept[s]] for s in range(q + 1, rank))
        mu[kept[q]] = total / r[q, q]
    return np.array(basis).reshape(rank, 4), mu


def second_order_correction(bounds, x, trial, index, grads, values) -> np.ndarray | None:
    """The trial point moved onto the rows' linearized values (module docstring); None when it
    cannot be (a non-finite value or gradient at the trial, a singular Gram matrix)."""
    targets = np.array([values[i] for i in index]) + grads @ (trial - x)
    now = np.array([bounds[i].value(trial) for i in index])
    at_trial = np.array([bounds[i].q.gradient(trial) for i in index], dtype=float)
    if not (np.isfinite(at_trial).all() and np.isfinite(now).all()):
        return None
    solution = solve(at_trial @ at_trial.T, targets - now)
    if solution is None:    # a singular Gram matrix
        return None
    return trial + at_trial.T @ solution
