"""The norm kind: ``q = |u|`` (speed ``|v|``, range ``|r(t) - a_2(t)|``), everything solvers
need of it (:mod:`.kind`).

Value, gradient ``u / |u|`` and Hessian ``(I - u u^T / |u|^2) / |u|`` in u, singular at
``u = 0``; the norm is written ``sqrt(a*a + b*b)`` (not ``hypot``), in Python and compiled alike.

NLP form
    The row ``|u|^2 / s^2`` (smooth everywhere, also where speed starts, at v = 0) with limits
    ``lower^2 / s^2 .. upper^2 / s^2``, ``-inf`` below when ``lower <= 0`` (s: the bound's scale).
    At a singular start phase one leaves its lower side out (:mod:`constrained_tma.solvers.ipopt.solver`).
Cone
    An upper bound that is not an equality is the second-order cone ``|u| <= upper``, which
    ``sqp-soc`` keeps exact; a lower bound ``<= 0`` holds for every state.
Curvature alone
    For one norm bound the SQP's curvature term ``(mu / 2) Hess q`` is rank one, positive for
    ``mu > 0`` and orthogonal to the gradient (``M M^T`` is a multiple of I for speed and range):
    the single row ``sqrt(mu / 2|u|) (t^T M)``, t the unit tangent of u; none for ``mu < 0``.
"""

from __future__ import annotations

import math

import numpy as np

from .kind import Form, PlanarKind, compiled

__all__ = ["FORM", "NORM"]


def atom(u0, u1, center, cos_center, sin_center):
    """``(ok, phi, dphi/du0, dphi/du1, d2phi/du0^2, d2phi/du0du1, d2phi/du1^2)`` (:class:`.kind.PlanarKind`)."""
    r2 = u0 * u0 + u1 * u1
    r = math.sqrt(r2)
    if r2 == 0.0:
        return False, r, math.nan, math.nan, math.nan, math.nan, math.nan
    return True, r, u0 / r, u1 / r, (1.0 - u0 * u0 / r2) / r, -(u0 * u1 / r2) / r, (1.0 - u1 * u1 / r2) / r


ATOM = compiled(atom)


class NormForm(Form):
    """``|u|^2 / s^2`` (module docstring)."""

    name = "norm"
    degenerate = "lower"

    def limits(self, bound):
        w = 1.0 / bound.scale
        lower = (bound.lower * w) ** 2 if bound.lower > 0.0 else -math.inf
        return [lower], [(bound.upper * w) ** 2 if bound.has_upper else math.inf]

    def values(self, u, d, ops):
        return [d[0] * d[0] * (u[0] * u[0] + u[1] * u[1])]

    def gradients(self, u, d):
        return (2.0 * d[0] * d[0] * u)[None, :]


FORM = NormForm()


class NormKind(PlanarKind):
    atom = staticmethod(atom)

    def form(self, bound):
        return FORM

    def cone(self, bound) -> bool:
        return bound.has_upper and not bound.is_equality

    def vacuous_lower(self, bound) -> bool:
        return bound.lower <= 0.0 and not bound.is_equality

    def curvature_alone(self, q, x, mu):
        if mu < 0.0:
            return None
        ux, uy = q.affine(x).tolist()
        length = math.hypot(ux, uy)
        return (math.sqrt(mu / (2.0 * length)) / length * (np.array([-uy, ux]) @ q.matrix))[None, :]


NORM = NormKind("norm", 0)
