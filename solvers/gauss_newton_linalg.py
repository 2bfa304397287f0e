"""The Gauss-Newton loop's small dense linear algebra, without ``np.linalg``'s per-call wrapper.

Each iteration factors ``[system | rhs]`` (m x 5, m = 2N + a few rows) by Householder QR,
back-substitutes with the 4 x 4 triangle and, with constraint rows present, takes the
eigen-decomposition of the reduced curvature and solves the correction's Gram system (module
docstring of :mod:`solvers.gauss_newton`; the multipliers and the tangent basis are
Gram-Schmidt's, :func:`solvers.gauss_newton_rows.basis_and_multipliers`).
On these sizes ``np.linalg``'s wrapper of each call (type checks, a copy, an errstate that turns
a LAPACK failure into LinAlgError, ``triu``: 10-25 us) costs as much as the LAPACK work, so the
functions here call numpy's own LAPACK gufuncs directly: the same routines on the same data,
the same numbers (checked when the module is imported, which otherwise falls back to
``np.linalg``). Their inputs are finite (the loop checks them), where LAPACK does not fail.

The Python loop (``kernel="python"``, :mod:`solvers.gauss_newton`) calls these; the compiled
loop has its own (:mod:`solvers.compiled_algebra`).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import get_lapack_funcs

_TRTRS, = get_lapack_funcs(("trtrs",), (np.zeros((4, 4)), np.zeros(4)))


def _check_lapack():
    """numpy's LAPACK gufunc module if its functions give np.linalg's results here, else None."""
    try:
        from numpy.linalg import _umath_linalg as lapack

        a = np.vander(np.linspace(0.5, 2.0, 9), 5)
        fast = a.copy()
        lapack.qr_r_raw(fast, signature="d->d")
        b = a[:4, 4].copy()
        s = a[:4, :4] + a[:4, :4].T
        ok = (np.array_equal(np.triu(fast[:5]), np.linalg.qr(a, mode="r"))
              and np.array_equal(lapack.solve1(s, b, signature="dd->d"), np.linalg.solve(s, b))
              and all(np.array_equal(u, v) for u, v in zip(lapack.eigh_lo(s, signature="d->dd"), np.linalg.eigh(s))))
        return lapack if ok else None
    except Exception:  # a numpy without these private gufuncs: np.linalg's public functions
        return None


_LAPACK = _check_lapack()


def householder_r(aug: np.ndarray) -> np.ndarray:
    """Householder QR (LAPACK ``geqrf``, no Q formed) of a finite float64 (..., m, 5) array
    ``aug`` with m >= 5, which is overwritten and returned: R in its upper triangle, the
    reflectors below it (a stack is factored matrix by matrix)."""
    if _LAPACK is None:
        aug[..., :5, :] = np.linalg.qr(aug, mode="r")
        return aug
    _LAPACK.qr_r_raw(aug, signature="d->d")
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
    if _LAPACK is None:
        try:
            return np.linalg.solve(a, b)
        except np.linalg.LinAlgError:
            return None
    with np.errstate(invalid="ignore", over="ignore", divide="ignore", under="ignore"):
        out = _LAPACK.solve1(a, b, signature="dd->d")
    return None if np.isnan(out).any() else out   # a singular a: gesv's info > 0, NaN out


def eigh(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.linalg.eigh(a)`` (ascending eigenvalues, eigenvectors in columns) of a finite
    symmetric float64 matrix."""
    return tuple(np.linalg.eigh(a)) if _LAPACK is None else _LAPACK.eigh_lo(a, signature="d->dd")
