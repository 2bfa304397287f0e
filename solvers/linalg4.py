"""The SQP solvers' small dense linear algebra, without ``np.linalg``'s per-call wrapper.

Every iterate factors its (k, 4) scaled Jacobian (``np.linalg.qr``), inverts the 4 x 4
triangle (``np.linalg.inv``) and solves with it (``np.linalg.solve``). On these sizes the
wrapper of each (shape and type checks, conversions, an errstate that turns a LAPACK failure
into LinAlgError: some 10 us a call) costs as much as the LAPACK work. The loop's arrays are
float64 and C-contiguous, the triangle has a nonzero diagonal (tested before it is inverted)
and nothing here can fail, so :func:`qr4`, :func:`inv4` and :func:`solve4` call numpy's own
LAPACK gufuncs directly: the same routines on the same data, identical results (checked when
the module is imported, which otherwise falls back to ``np.linalg``).
"""

from __future__ import annotations

import numpy as np

_TRIL = ~np.triu(np.ones((4, 4), dtype=bool))  # below the diagonal of a 4 x 4


def _check_lapack():
    """numpy's LAPACK gufunc module if its functions give np.linalg's results here, else None."""
    try:
        from numpy.linalg import _umath_linalg as lapack

        a = np.vander(np.linspace(0.5, 2.0, 7), 4)
        q, r = np.linalg.qr(a)
        fast_q, fast_r = _qr_direct(lapack, a.copy())
        b = r[0].copy()
        if not (np.array_equal(q, fast_q) and np.array_equal(r, fast_r)
                and np.array_equal(np.linalg.inv(r), lapack.inv(r, signature="d->d"))
                and np.array_equal(np.linalg.solve(r, b), lapack.solve1(r, b, signature="dd->d"))):
            return None
        return lapack
    except Exception:  # a numpy without these private gufuncs: np.linalg's public functions
        return None


def _qr_direct(lapack, a):
    """``np.linalg.qr(a)`` (reduced) of a fresh float64 (k, 4) array ``a``, overwritten."""
    tau = lapack.qr_r_raw(a, signature="d->d")
    q = lapack.qr_reduced(a, tau, signature="dd->d")
    r = a[:4].copy()
    r[_TRIL] = 0.0  # np.triu
    return q, r


_LAPACK = _check_lapack()


def qr4(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.linalg.qr(a)`` of a float64 (k >= 4, 4) array the caller gives up (overwritten)."""
    if _LAPACK is None or not a.flags.c_contiguous:
        return np.linalg.qr(a)
    return _qr_direct(_LAPACK, a)


def inv4(a: np.ndarray) -> np.ndarray:
    """``np.linalg.inv(a)`` of a nonsingular float64 4 x 4 array."""
    return np.linalg.inv(a) if _LAPACK is None else _LAPACK.inv(a, signature="d->d")


def solve4(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.solve(a, b)`` of a nonsingular float64 4 x 4 array and a vector."""
    return np.linalg.solve(a, b) if _LAPACK is None else _LAPACK.solve1(a, b, signature="dd->d")
