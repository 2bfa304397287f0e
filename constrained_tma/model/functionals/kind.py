"""What solvers ask of a functional: its *kind*, one small interface, and the *forms* of its rows.

A built-in functional is ``q(x) = phi(u)`` of an affine map ``u = M x - c`` of the state (M is
n x 4). Its kind is ``phi`` and everything solvers need of it, in one module per kind
(:mod:`.norm`, :mod:`.angle`, :mod:`.linear`), as cvxpy's atoms own their canonicalization:

========================  =========================================================================
``value(u, q)``           ``phi(u)`` (``q``: the bound functional, for an angle's branch centre)
``gradient(u, q)``        ``d phi / du`` (n,), NaN at a singular point
``hessian(u, q)``         ``d2 phi / du2`` (n, n), NaN at a singular point; ``None``: not given
``singular(u, q)``        True where the gradient is undefined
``form(bound)``           its smooth rows for the NLP solvers (a :class:`Form`); ``None``: it has
                          none (``ipopt`` refuses it, ``scipy-slsqp`` takes ``q / scale`` as its row)
``cone(bound)``           True if ``sqp-soc`` keeps the bound exact as the cone ``|u| <= upper``
``vacuous_lower(bound)``  True if the lower side holds for every state (a norm's ``lower <= 0``)
``curvature_alone(...)``  its curvature rows when it is the only bound (:mod:`.norm`), or
                          ``NotImplemented``: the SQP's general eigen-decomposition
``code``                  its kernel in the compiled Gauss-Newton loop (:class:`PlanarKind`);
                          ``None``: the loop calls its Python methods back, and the Result's
                          ``extras["callbacks"]`` names the constraint
========================  =========================================================================

A kind is a ``str``, its name (``q.kind == "norm"`` reads as it always did), that carries these
methods. :class:`PlanarKind` is a kind of a 2-vector (or of one number: its second component is 0)
given by one scalar function of ``(u_0, u_1)`` (its value, gradient and Hessian), written once:
the Python methods call it and numba compiles the same source for the Gauss-Newton loop
(:func:`compiled`), so the two paths agree to round-off (the chain rule through M is summed in
another order). A new kind is one module: a
``Kind`` subclass, its forms, and the unbound functional that users write
(:class:`constrained_tma.model.constraints.Functional` with an affine map of its own);
``docs/constraints.md`` has an example.

Forms
    A :class:`Form` is a bound's rows ``lbg <= g(u) <= ubg``, each dimensionless, with the numbers
    ``coefficients_of`` gives (after M and c, in the bound's parameter block, see
    :mod:`constrained_tma.solvers.bound_forms`), written once for numpy floats and CasADi symbols
    (``values(u, d, ops)`` with ``ops`` the ``math`` or ``casadi`` module). Forms are singletons:
    ``ipopt`` keys its symbolic NLP on them.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from ...numerics.jit import JIT, njit

__all__ = ["DEG", "USER", "Form", "Kind", "PlanarKind", "ValueForm", "compiled", "kind_of"]

DEG = 180.0 / math.pi


class Form:
    """A bound's smooth rows for the NLP solvers (module docstring); a subclass per row set.

    ``rows``: how many; ``size``: the length of u; ``coefficients``: how many numbers follow M
    and c in the bound's block; ``curved``: ipopt's Gauss-Newton Hessian takes their curvature
    (an arc's atan2 is left out: indefinite for either sign of its multiplier); ``degenerate``:
    the sides phase one leaves out at a start where q is singular (``"lower"``, ``"all"`` or
    ``None``).
    """

    name = ""
    rows = 1
    size = 2
    coefficients = 1
    curved = True
    degenerate: str | None = None

    def __repr__(self) -> str:
        return f"<form {self.name}>"

    def coefficients_of(self, bound, window: float) -> list[float]:
        """The numbers after M and c in the block (default: ``1 / scale``); ``window``: T_w (s)."""
        return [1.0 / bound.scale]

    def limits(self, bound) -> tuple[list[float], list[float]]:
        """``(lbg, ubg)`` of the rows (default: ``lower / s .. upper / s``)."""
        w = 1.0 / bound.scale
        return [bound.lower * w], [bound.upper * w]

    def values(self, u, d, ops) -> list:
        """Row values at ``u`` (a sequence of ``size``) with the coefficients ``d``."""
        raise NotImplementedError

    def gradients(self, u: np.ndarray, d: np.ndarray) -> np.ndarray:
        """``d rows / d u`` (rows x size)."""
        raise NotImplementedError

    def nudge(self, bound, z: np.ndarray, column_scale: np.ndarray, step: float) -> np.ndarray:
        """A start moved off the rows' singular point (default: unchanged)."""
        return z


class Kind(str):
    """A functional kind (module docstring): a ``str``, its name, with the interface solvers use.

    The defaults suit a kind that only has a value and a gradient: no Hessian, no NLP form, no
    cone, no compiled kernel.
    """

    angular = False
    code: int | None = None

    def __reduce__(self):
        """Pickled by reference where the kind is a global of its class's module (the built-ins:
        ``norm.NORM``...), so that a Problem sent to another process keeps the very kind object,
        which the compiled Gauss-Newton loop recognizes by identity; else rebuilt from its name."""
        module = sys.modules.get(type(self).__module__)
        for name, value in vars(module).items() if module is not None else ():
            if value is self:
                return name
        return self._rebuild()

    def _rebuild(self):
        return type(self), (str(self),)

    def value(self, u: np.ndarray, q) -> float:
        raise NotImplementedError(f"functional kind {str(self)!r} has no value")

    def gradient(self, u: np.ndarray, q) -> np.ndarray:
        raise NotImplementedError(f"functional kind {str(self)!r} has no gradient")

    def hessian(self, u: np.ndarray, q) -> np.ndarray | None:
        return None

    def singular(self, u: np.ndarray, q) -> bool:
        return not bool(np.all(np.isfinite(self.gradient(u, q))))

    def form(self, bound) -> Form | None:
        return None

    def cone(self, bound) -> bool:
        return False

    def vacuous_lower(self, bound) -> bool:
        return False

    def curvature_alone(self, q, x: np.ndarray, mu: float):
        return NotImplemented


USER = Kind("user")   # a user-written functional's: its own callables, nothing else


def kind_of(q) -> Kind:
    """The kind of a bound's functional; :data:`USER` for one that is not a built-in kind."""
    kind = getattr(q, "kind", None)
    return kind if isinstance(kind, Kind) else USER


class PlanarKind(Kind):
    """A kind of ``u`` in R^2 (``size = 1``: R^1, its second component 0) from one scalar function,
    set by the subclass as a staticmethod and compiled for the Gauss-Newton loop:
    ``atom(u0, u1, center, cos_center, sin_center) -> (ok, phi, d0, d1, h00, h01, h11)``, the value,
    the gradient and the Hessian's three entries in u (``ok`` False at a singular point, where the
    derivatives are NaN)."""

    size = 2

    def __new__(cls, name: str, code: int):
        kind = super().__new__(cls, name)
        kind.code = code
        return kind

    def _rebuild(self):
        return type(self), (str(self), self.code)

    def _atom(self, u, q):
        u0, u1 = float(u[0]), float(u[1]) if self.size > 1 else 0.0
        return self.atom(u0, u1, q.center, q.cos_center, q.sin_center) if q is not None else \
            self.atom(u0, u1, 0.0, 1.0, 0.0)

    def value(self, u, q) -> float:
        return self._atom(u, q)[1]

    def gradient(self, u, q) -> np.ndarray:
        ok, _, d0, d1, *_ = self._atom(u, q)
        return np.array([d0, d1][: self.size]) if ok else np.full(self.size, np.nan)

    def hessian(self, u, q) -> np.ndarray:
        ok, _, _, _, h00, h01, h11 = self._atom(u, q)
        if not ok:
            return np.full((self.size, self.size), np.nan)
        return np.array([[h00, h01], [h01, h11]])[: self.size, : self.size]

    def singular(self, u, q) -> bool:
        return not self._atom(u, q)[0]


class ValueForm(Form):
    """The row ``q / scale`` of a kind that can write its value with ``ops`` (``kind.expression(u,
    ops)``): a form for a new kind that needs no reformulation (smooth where its gradient is)."""

    name = "value"

    def __init__(self, kind: Kind, size: int):
        self.kind, self.size = kind, size
        self.name = f"value-{kind}"

    def values(self, u, d, ops) -> list:
        return [d[0] * self.kind.expression(u, ops)]

    def gradients(self, u, d) -> np.ndarray:
        return d[0] * self.kind.gradient(np.asarray(u, dtype=float), None)[None, :]


def compiled(atom):
    """A :class:`PlanarKind`'s ``atom`` compiled by numba for the Gauss-Newton loop
    (:mod:`constrained_tma.solvers.gauss_newton.kernels`), inlined into its callers so that what
    a caller does not use (the Hessian, for a value) is not computed."""
    return njit(inline="always", **JIT)(atom)
