"""The bound functional: a functional of the state bound to one Problem, what solvers evaluate
(:mod:`constrained_tma.model.constraints`, whose docstring has the kinds, the arcs across north and
the singular points, re-exports it).

It is an affine map ``u = M x - c`` of the state and a kind (:mod:`.kind`): its value is the
kind's ``phi(u)``, its gradient ``phi'(u) M`` and its Hessian ``M^T phi''(u) M``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .kind import Kind

__all__ = ["BoundFunctional"]


@dataclass(frozen=True, eq=False)
class BoundFunctional:
    """A functional of the state bound to one Problem: ``u = M x - c`` and its kind.

    ``matrix`` and ``offset`` are public so that solvers can write the functional their own
    way (CasADi expressions, cones); ``center`` is an angle's branch centre (deg), with its
    cosine and sine.
    """

    name: str
    kind: Kind
    matrix: np.ndarray
    offset: np.ndarray
    unit: str
    center: float = 0.0
    scale_floor: float = 1.0
    cos_center: float = field(init=False, repr=False)
    sin_center: float = field(init=False, repr=False)

    def __post_init__(self):
        turn = math.radians(self.center)
        object.__setattr__(self, "cos_center", math.cos(turn))
        object.__setattr__(self, "sin_center", math.sin(turn))

    @property
    def angular(self) -> bool:
        return self.kind.angular

    def affine(self, x) -> np.ndarray:
        """``u = M x - c``."""
        return self.matrix @ np.asarray(x, dtype=float) - self.offset

    def value(self, x) -> float:
        return float(self.kind.value(self.affine(x), self))

    def singular(self, x) -> bool:
        """True where the gradient is undefined (``u = 0`` for norm and angle)."""
        return bool(self.kind.singular(self.affine(x), self))

    def gradient(self, x) -> np.ndarray:
        """``dq/dx`` (4,); NaN at a singular point."""
        return self.kind.gradient(self.affine(x), self) @ self.matrix

    def hessian(self, x) -> np.ndarray | None:
        """``d2q/dx2`` (4, 4); NaN at a singular point; ``None`` if the kind gives none."""
        h = self.kind.hessian(self.affine(x), self)
        return None if h is None else self.matrix.T @ h @ self.matrix
