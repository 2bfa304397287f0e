"""The second-order correction (Fletcher's), one for every solver that takes it.

A step along linearized bounds leaves their curved surfaces: across the tangent of the speed
circle the speed rises by ``|dv_t|^2 / 2S``. The correction moves a trial point ``x_t`` back
onto target values of some bounds by the least-norm Newton move
``x_t + A^T (A A^T)^-1 (target - q(x_t))``, A the gradients at ``x_t`` (:func:`newton_move`).
``gauss-newton`` targets the slack rows' linearized values ``q_i(x) + grad q_i(x) . (x_t - x)``
(:mod:`.gauss_newton.rows`), the SQP loops the step model's values clipped to the bounds
(:mod:`.sqp.merit`). For a norm functional whose ``M M^T`` is a multiple of the identity (speed,
range at a time) one move is exact: for speed it rescales the velocity, keeping the course.

The Gram system ``A A^T`` is solved by LU (LAPACK ``gesv``, :mod:`constrained_tma.numerics.lapack`);
an exactly singular one (two bounds with parallel gradients) or a move that overflows is no
correction. numba compiles it for the Gauss-Newton loop; the SQP loops call the same machine code.
"""

from __future__ import annotations

import math

import numpy as np

from constrained_tma.numerics.jit import JIT, njit
from constrained_tma.numerics.lapack import gesv

__all__ = ["newton_move"]


@njit(**JIT)
def newton_move(point, gradients, gaps, count):  # pragma: no cover - compiled
    """Move point (4,) in place by ``A^T (A A^T)^-1 gaps`` with ``A = gradients[:count]`` (rows of 4)
    and ``gaps = target - q(point)`` (module docstring); False (point unchanged) when ``A A^T`` is
    singular or the move is not finite."""
    rhs, gram = np.empty(count), np.empty((count, count)).T       # Fortran order for LAPACK
    for j in range(count):
        rhs[j] = gaps[j]
    for a in range(count):
        g = gradients[a]
        for b in range(count):
            h = gradients[b]
            gram[a, b] = g[0] * h[0] + g[1] * h[1] + g[2] * h[2] + g[3] * h[3]
    if gesv(gram, count, rhs) != 0:
        return False
    for j in range(count):
        if not math.isfinite(rhs[j]):
            return False    # overflowed
    for c in range(4):
        shift = 0.0
        for j in range(count):
            shift += gradients[j, c] * rhs[j]
        point[c] += shift
    return True
