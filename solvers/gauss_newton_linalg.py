"""The Gauss-Newton loop's small dense linear algebra, through public LAPACK calls.

Each iteration factors ``[system | rhs]`` (m x 5, m = 2N + a few rows) by Householder QR,
back-substitutes with the 4 x 4 triangle and, with constraint rows present, takes the
eigen-decomposition of the reduced curvature and solves the correction's Gram system (module
docstring of :mod:`solvers.gauss_newton`; the multipliers and the tangent basis are
Gram-Schmidt's, :func:`solvers.gauss_newton_rows.basis_and_multipliers`). QR, solve and eigh
are ``np.linalg``'s; until issue 18 they called numpy's private LAPACK gufuncs
(the gufunc module inside ``numpy.linalg``), which ``np.linalg`` calls too: the same numbers, without
the private name. The triangular solve is LAPACK ``trtrs`` through SciPy's public
``get_lapack_funcs``.

The Python loop (``kernel="python"``, :mod:`solvers.gauss_newton`) calls these; the compiled
loop has its own (:mod:`solvers.compiled_algebra`).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import get_lapack_funcs

_TRTRS, = get_lapack_funcs(("trtrs",), (np.zeros((4, 4)), np.zeros(4)))


def householder_r(aug: np.ndarray) -> np.ndarray:
    """Householder QR (LAPACK ``geqrf`` through ``np.linalg.qr(mode="r")``, no Q formed) of a
    finite float64 (m, 5) array ``aug`` with m >= 5: R in the upper triangle of its first
    five rows, which are overwritten, and returned."""
    aug[:5, :] = np.linalg.qr(aug, mode="r")
    return aug


def back_substitution(upper: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, int]:
    """``(g, info)`` with ``U g = rhs``, U the upper triangle of ``upper`` (4 x 4, C order; what
    lies below the diagonal is not read): LAPACK ``trtrs`` on the Fortran view ``U^T``, as
    ``scipy.linalg.solve_triangular(upper, rhs, check_finite=False)`` calls it, without its
    wrapper. ``info > 0``: an exactly zero diagonal entry."""
    step, info = _TRTRS(upper.T, rhs, 1, 1)
    return step, info


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """``np.linalg.solve(a, b)`` of a finite square float64 matrix and vector (LAPACK ``gesv``);
    ``None`` where ``a`` is singular (where ``np.linalg.solve`` raises ``LinAlgError``)."""
    try:
        return np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        return None


def eigh(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.linalg.eigh(a)`` (ascending eigenvalues, eigenvectors in columns) of a finite
    symmetric float64 matrix."""
    return tuple(np.linalg.eigh(a))
