"""The linear kind: ``q = u`` (M is 1 x 4; the offset from the array axis), everything solvers
need of it (:mod:`.kind`): gradient ``M``, no curvature, never singular; its NLP row ``u / s``
with limits ``lower / s .. upper / s`` (s: the bound's scale). The compiled Gauss-Newton loop
pads M to 2 x 4 with a zero row.
"""

from __future__ import annotations

import numpy as np

from .kind import Form, PlanarKind, compiled

__all__ = ["FORM", "LINEAR"]


def atom(u0, u1, center, cos_center, sin_center):
    """``(ok, phi, dphi/du0, dphi/du1, d2phi/du0^2, d2phi/du0du1, d2phi/du1^2)`` (:class:`.kind.PlanarKind`)."""
    return True, u0, 1.0, 0.0, 0.0, 0.0, 0.0


ATOM = compiled(atom)


class LinearForm(Form):
    """``u / s`` (module docstring)."""

    name = "linear"
    size = 1

    def values(self, u, d, ops):
        return [d[0] * u[0]]

    def gradients(self, u, d):
        return np.array([[d[0]]])


FORM = LinearForm()


class LinearKind(PlanarKind):
    size = 1
    atom = staticmethod(atom)

    def form(self, bound):
        return FORM


LINEAR = LinearKind("linear", 2)
