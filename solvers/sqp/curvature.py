"""The Lagrangian's curvature for the SQP solvers' model, as least-squares rows.

The Gauss-Newton model of :mod:`.model` lacks the bounds' curvature; :func:`curvature_rows`
gives it as rows ``C`` with ``||C g||^2 = g^T M_+ g / 2`` (the method is in the docstring of
:mod:`.solver`, "Curvature of the linearized bounds"), appended to the Jacobian's so that the step
subproblem stays a QR problem; :func:`curvature_rows_of` is the same from the ``(bound, mu)``
pairs it uses.
"""

from __future__ import annotations

import numpy as np

from constrained_tma.model.functionals import kind_of


def curvature_rows(bounds, x, multipliers, use) -> np.ndarray | None:
    """Rows ``C`` (in the state step g) with ``||C g||^2 = g^T M_+ g / 2``: the Lagrangian's
    curvature the Gauss-Newton model lacks.

    ``M = sum_i mu_i Hess q_i(x)`` over the bounds ``use`` marks with ``mu_i != 0`` (a user
    functional without a Hessian is skipped); ``mu_i`` is the signed multiplier of ``L = PI +
    sum_i mu_i q_i`` (positive at an active upper bound). Only the reduced Hessian ``Z^T M Z``
    on the null space of those bounds' gradients enters SQP's convergence (a term ``A^T B +
    B^T A`` with A the gradients changes nothing there), so M is first projected, ``P M P``
    with ``P = I - A^+ A``, and then its positive-semidefinite part ``M_+`` is kept
    (eigen-decomposition of the 4 x 4 symmetric matrix, positive eigenvalues only). The
    projection matters for angles: the Hessian of a course or bearing is indefinite, ``-(r t^T
    + t r^T) / |u|^2`` in the radial and tangential directions of u, but zero on the tangent
    space, and its unprojected positive part would stiffen the model along the very direction
    the bound leaves free (measured: a course equality then crawls, 100 iterations without
    converging, against 11). A norm's Hessian ``M^T t t^T M / |u|`` is orthogonal to its
    gradient ``M^T u / |u|`` (``M M^T`` is a multiple of I for every built-in), so it is left
    whole: for one speed bound ``C = sqrt(mu / 2S) [0, 0, t_x, t_y]``, t the unit tangent of v,
    and nothing for ``mu < 0`` (a lower bound holding the speed up). ``None`` when ``M_+`` is
    zero.
    """
    terms = [(b, mu) for b, mu, on in zip(bounds, np.asarray(multipliers, dtype=float).tolist(),
                                          np.asarray(use, dtype=bool).tolist()) if on and mu != 0.0]
    return curvature_rows_of(terms, x)


def curvature_rows_of(terms, x) -> np.ndarray | None:
    """:func:`curvature_rows` of the ``(bound, mu)`` pairs with ``mu != 0`` it uses."""
    if not any(getattr(b.q, "hessian", None) is not None for b, _ in terms):
        return None
    if len(terms) == 1:     # the kind's own rows where it has them (a norm's: rank one)
        b, mu = terms[0]
        alone = kind_of(b.q).curvature_alone(b.q, x, mu)
        if alone is not NotImplemented:
            return alone
    total = np.zeros((4, 4))
    gradients = []
    for b, mu in terms:
        gradient = np.asarray(b.q.gradient(x), dtype=float)
        if np.all(np.isfinite(gradient)):
            gradients.append(gradient)
        h = None if getattr(b.q, "hessian", None) is None else np.asarray(b.q.hessian(x), dtype=float)
        if h is not None and h.shape == (4, 4) and np.all(np.isfinite(h)):
            total += mu * 0.5 * (h + h.T)
    if not np.any(total):
        return None
    a = np.array(gradients)
    projector = np.eye(4) - np.linalg.pinv(a) @ a
    size = float(np.max(np.abs(total)))  # rounding of the projection is relative to M itself
    total = projector @ total @ projector
    eigenvalues, vectors = np.linalg.eigh(0.5 * (total + total.T))
    keep = eigenvalues > 1e-12 * size
    if not np.any(keep):
        return None
    return np.sqrt(0.5 * eigenvalues[keep])[:, None] * vectors[:, keep].T

