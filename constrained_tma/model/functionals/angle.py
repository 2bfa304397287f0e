"""The angle kind: ``q`` = the direction of u in degrees, clockwise from north (course, bearing),
on the branch centred at the bound's arc centre ``m``, and everything solvers need of it
(:mod:`.kind`).

Value ``m + atan2(sin(a - m), cos(a - m))`` with ``a = atan2(u_x, u_y)``, computed as
``m + DEG atan2(u_x cos m - u_y sin m, u_x sin m + u_y cos m)``; gradient ``DEG (u_y, -u_x) /
|u|^2`` and Hessian ``DEG [[-2ab, a^2 - b^2], [a^2 - b^2, 2ab]] / |u|^4``, singular at ``u = 0``.

NLP forms
    An arc ``[lower, upper]`` of width ``w`` is written as rows that are smooth everywhere
    (except the wide arc):

    ==========  ===================================================  =============================
    form        rows ``g``                                           ``lbg .. ubg``
    ==========  ===================================================  =============================
    wedge       ``k e_lo x u``,  ``k u x e_hi`` (``0 < w < 180``)    ``0 .. inf`` each
    half-plane  ``k e_lo x u`` (``w = 180``)                         ``0 .. inf``
    ray         ``k e_lo x u``,  ``k e_lo . u`` (``w = 0``)          ``0 .. 0``, ``0 .. inf``
    arc         ``DEG atan2(e_m x u, e_m . u) / s`` (``w > 180``)    ``(lower - m)/s .. (upper - m)/s``
    free        none (``w = 360``)                                   --
    ==========  ===================================================  =============================

    with ``e_a = (sin a, cos a)`` the unit vector of bearing a and ``e x u = e_y u_x - e_x u_y``
    (positive when u is clockwise of e). The wedge is the cone between ``e_lo`` and ``e_hi``
    (exact for ``w < 180``); an arc wider than 180 degrees is not convex, and its relative
    angle is the only form that is singular (at ``u = 0``: :meth:`ArcForm.nudge`, and its
    curvature is left out of ipopt's Gauss-Newton Hessian). The wedge, half-plane and ray rows
    are linear in x, so they have no singular point: at v = 0 the course rows are 0 with a
    nonzero gradient. ``u = 0`` is their apex, though, feasible (``q`` reads the arc's centre
    there) and a stationary point of the rows: when the data pull u outside the arc the cost
    rises along every feasible direction from the apex, so a solver started there may stop
    there (``ipopt`` leaves these rows out of its phase one at such a start: ``degenerate``).
    ``k = (DEG / s) / |M D^-1|_2``, with ``D = diag(1, 1, T_w, T_w)`` (T_w the window), makes a
    row the signed distance of the state from the row's boundary line in the window-scaled
    state ``z = D x`` (velocity as the displacement over the window, in L), in units of ``s``
    per radian: about the angular violation times ``|u|`` in z units, so that a tolerance on a
    row means about the same angle for any ``|u| >~ 1 L``.
"""

from __future__ import annotations

import math

import numpy as np

from .kind import DEG, Form, PlanarKind, compiled

__all__ = ["ANGLE", "FORMS"]


def atom(u0, u1, center, cos_center, sin_center):
    """``(ok, phi, dphi/du0, dphi/du1, d2phi/du0^2, d2phi/du0du1, d2phi/du1^2)`` (:class:`.kind.PlanarKind`)."""
    value = center + DEG * math.atan2(u0 * cos_center - u1 * sin_center, u0 * sin_center + u1 * cos_center)
    r2 = u0 * u0 + u1 * u1
    if r2 == 0.0:
        return False, value, math.nan, math.nan, math.nan, math.nan, math.nan
    s = DEG / (r2 * r2)     # d atan2(u_x, u_y) = (u_y, -u_x) / |u|^2, in degrees
    return True, value, DEG * u1 / r2, -DEG * u0 / r2, -2.0 * u0 * u1 * s, (u0 * u0 - u1 * u1) * s, 2.0 * u0 * u1 * s


ATOM = compiled(atom)


class _Sides(Form):
    """The wedge, half-plane and ray: rows linear in u, ``k`` and the arc ends' cosines and sines."""

    degenerate = "all"
    coefficients = 3

    def coefficients_of(self, bound, window):
        # The row's gradient in z is k e^T M diag(1, 1, 1/T_w, 1/T_w), of norm k |M diag(..)|_2
        # for the [aI bI] maps of course and bearing: the row is (DEG/s) times the distance to
        # its boundary line in z.
        matrix = np.asarray(bound.q.matrix, dtype=float)
        k = DEG * (1.0 / bound.scale) / float(np.linalg.norm(matrix / np.array([1.0, 1.0, window, window]), 2))
        ends = [bound.lower, bound.upper] if self.coefficients == 5 else [bound.lower]
        return [k] + [f(math.radians(a)) for a in ends for f in (math.cos, math.sin)]

    def values(self, u, d, ops):
        k, cos_lo, sin_lo = d[0], d[1], d[2]
        return [k * (u[0] * cos_lo - u[1] * sin_lo)]            # k e_lo x u: >= 0 clockwise of e_lo

    def gradients(self, u, d):
        return np.array([[d[0] * d[1], -d[0] * d[2]]])


class WedgeForm(_Sides):
    name, rows, coefficients = "wedge", 2, 5

    def limits(self, bound):
        return [0.0, 0.0], [math.inf, math.inf]

    def values(self, u, d, ops):
        k, cos_hi, sin_hi = d[0], d[3], d[4]
        return super().values(u, d, ops) + [k * (u[1] * sin_hi - u[0] * cos_hi)]  # k u x e_hi

    def gradients(self, u, d):
        return np.array([[d[0] * d[1], -d[0] * d[2]], [-d[0] * d[3], d[0] * d[4]]])


class HalfPlaneForm(_Sides):
    name = "half-plane"

    def limits(self, bound):
        return [0.0], [math.inf]


class RayForm(_Sides):
    name, rows = "ray", 2

    def limits(self, bound):
        return [0.0, 0.0], [0.0, math.inf]

    def values(self, u, d, ops):
        k, cos_lo, sin_lo = d[0], d[1], d[2]
        return super().values(u, d, ops) + [k * (u[0] * sin_lo + u[1] * cos_lo)]  # k e_lo . u: the ray

    def gradients(self, u, d):
        return np.array([[d[0] * d[1], -d[0] * d[2]], [d[0] * d[2], d[0] * d[1]]])


class ArcForm(Form):
    """The relative angle about the centre (module docstring), singular at ``u = 0``."""

    name, coefficients, curved = "arc", 3, False

    def coefficients_of(self, bound, window):
        c = math.radians(bound.q.center)
        return [1.0 / bound.scale, math.cos(c), math.sin(c)]

    def limits(self, bound):
        w, center = 1.0 / bound.scale, bound.q.center
        return [(bound.lower - center) * w], [(bound.upper - center) * w]

    def values(self, u, d, ops):
        return [d[0] * DEG * ops.atan2(u[0] * d[1] - u[1] * d[2], u[0] * d[2] + u[1] * d[1])]

    def gradients(self, u, d):
        r2 = u[0] * u[0] + u[1] * u[1]
        if r2 == 0.0:
            return np.zeros((1, 2))     # its singular point: left out of that linearization
        return (d[0] * DEG * np.array([u[1], -u[0]]) / r2)[None, :]   # rotation-invariant: centre drops out

    def nudge(self, bound, z, column_scale, step):
        """``z`` moved off ``u = 0`` toward the arc's centre: the least-norm ``dz`` with ``M D^-1 dz
        = step |M D^-1|_2 e_m`` (``step`` in the window-scaled state, e.g. for course a velocity of
        ``step`` L over the window along the arc's centre); unchanged away from ``u = 0``."""
        q = bound.q
        matrix = np.asarray(q.matrix, dtype=float) / column_scale
        u = matrix @ z - q.offset
        if np.hypot(*u) > 1e-9 * max(1.0, float(np.max(np.abs(q.offset)))):
            return z
        c = math.radians(q.center)
        target = step * np.linalg.norm(matrix, 2) * np.array([math.sin(c), math.cos(c)]) - u
        return z + np.linalg.lstsq(matrix, target, rcond=None)[0]


class FreeForm(Form):
    """A 360-degree arc: every direction, no row."""

    name, rows, coefficients = "free", 0, 0

    def limits(self, bound):
        return [], []

    def values(self, u, d, ops):
        return []

    def gradients(self, u, d):
        return np.zeros((0, 2))


FORMS = {form.name: form for form in (WedgeForm(), HalfPlaneForm(), RayForm(), ArcForm(), FreeForm())}


class AngleKind(PlanarKind):
    angular = True
    atom = staticmethod(atom)

    def form(self, bound):
        width = bound.upper - bound.lower
        if width == 0.0:
            return FORMS["ray"]
        if width < 180.0:
            return FORMS["wedge"]
        if width == 180.0:
            return FORMS["half-plane"]
        return FORMS["arc"] if width < 360.0 else FORMS["free"]


ANGLE = AngleKind("angle", 1)
