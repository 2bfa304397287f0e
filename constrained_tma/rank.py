"""The relative rank test: do the data and the active constraints determine the state at x?

The linearized problem at x is the stacked matrix ``S = [J(x); g_1; ...; g_k]``: the residual
Jacobian (2N x 4) and the gradient of each constraint *active* at x (an equality always, an
inequality when its value is on a bound within ``ON_BOUND_RTOL`` of its scale, as the solvers
decide it; a gradient that is NaN at a singular point is left out). Each of S's four columns
is scaled to unit 2-norm, so that the test does not depend on the units of position and
velocity, and S is factored by Householder QR (LAPACK ``dgeqrf``, through
``scipy.linalg.lapack``). With unit columns ``|R_00| = 1``, and the state is *rank-deficient*
at x when

    min_j |R_jj| <= RANK_RTOL_FACTOR * rows * eps

(``rows``: S's row count, ``eps``: the machine epsilon of float64). A zero column (a state
component that neither the data nor an active constraint moves) is deficient. The factor and
the margins it leaves on both sides are in :mod:`constrained_tma.tolerances`;
``benchmarks/rank_margin.py`` measures them.

The front door (:func:`constrained_tma.solve`) applies the test to every solver's finite
estimate, before its other rules, and reports a rank-deficient one as
``Status.RANK_DEFICIENT`` whatever the solver said but ``SOLVER_ERROR``
(:func:`constrained_tma.dispatch._result`). It costs about 10 us at N = 100 (15 us with a
bound), once per solve.

What the test says at x is about x
    A constraint at a singular point has no gradient and adds no row: a solver stopped at
    v = 0 (speed and course undefined) on data that do not see v reads deficient, although
    the same equalities determine the state at any v != 0. An estimate run away to beyond
    about 1e6 times its true range (far past DIVERGED's 1000 times) has a Jacobian at the
    level of rounding, which the test may read either way: such a Result is RANK_DEFICIENT or
    DIVERGED, a failure both.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dgeqrf

from .tolerances import ON_BOUND_RTOL, RANK_RTOL_FACTOR

__all__ = ["RankTest", "active_gradients", "rank_deficient", "rank_test", "rank_threshold", "smallest_pivot"]

EPS = float(np.finfo(float).eps)
_UPPER = np.triu(np.ones((4, 4)))


class RankTest(NamedTuple):
    """The outcome of the rank test at one state: the smallest scaled ``|R_jj|`` (``pivot``),
    the threshold it was held against and the rows of S it came from."""

    pivot: float
    threshold: float
    rows: int

    @property
    def deficient(self) -> bool:
        return not self.pivot > self.threshold

    def describe(self) -> str:
        relation = "<=" if self.deficient else ">"
        return f"smallest scaled |R_jj| {self.pivot:.3g} {relation} {self.threshold:.3g} ({self.rows} rows)"


def rank_threshold(rows: int) -> float:
    """``RANK_RTOL_FACTOR * rows * eps``: a scaled ``|R_jj|`` at or below it is rank-deficient."""
    return RANK_RTOL_FACTOR * rows * EPS


def _active_rows(problem, x, values=None) -> list:
    """The finite gradients of the constraints active at x; ``values``: their values at x, if known."""
    rows = []
    for k, bound in enumerate(problem.bounds):
        if not bound.is_equality:
            q = bound.value(x) if values is None else float(values[k])
            if not min(abs(q - bound.lower), abs(q - bound.upper)) <= ON_BOUND_RTOL * bound.scale:
                continue
        gradient = np.asarray(bound.q.gradient(x), dtype=float).reshape(4)
        if math.isfinite(float(gradient.sum())):
            rows.append(gradient)
    return rows


def active_gradients(problem, x) -> np.ndarray:
    """The gradients (k x 4) of ``problem``'s constraints active at x (module docstring): every
    equality, every inequality on a bound within ``ON_BOUND_RTOL`` of its scale; a gradient
    that is not finite (a singular point) is left out."""
    rows = _active_rows(problem, np.asarray(x, dtype=float))
    return np.array(rows, dtype=float).reshape(len(rows), 4)


def rank_test(problem, x, jacobian=None, values=None) -> RankTest | None:
    """The rank test of S at x (module docstring); ``None`` where it cannot be judged (x, J(x)
    or a column norm not finite). ``jacobian``: ``problem.jacobian(x)`` and ``values``:
    ``problem.constraint_values(x)``, if known.

    The columns are scaled after the factorization, not before: ``R(S D) = R(S) D`` for a
    diagonal D, and the norm of R's column j is that of S's (Q is orthogonal), so the scaled
    ``|R_jj|`` is ``|R_jj| / ||R e_j||`` of S's own QR (to rounding: Householder QR is
    backward stable column by column)."""
    x = np.asarray(x, dtype=float)
    if not math.isfinite(float(x.sum())):
        return None
    jac = problem.jacobian(x) if jacobian is None else np.asarray(jacobian, dtype=float)
    gradients = _active_rows(problem, x, values) if problem.bounds else ()
    data = jac.shape[0]
    rows = data + len(gradients)
    stacked = np.empty((rows, 4), order="F")        # LAPACK's layout: factored in place
    stacked[:data] = jac
    for k, gradient in enumerate(gradients, start=data):
        stacked[k] = gradient
    factor, _, _, info = dgeqrf(stacked, overwrite_a=1)
    r = factor[:4] * _UPPER                          # R (below its diagonal: the reflectors)
    norms = np.einsum("ij,ij->j", r, r).tolist()     # squares of S's column norms; NaN from a NaN in S
    if info != 0 or not all(map(math.isfinite, norms)):
        return None
    pivot = min(abs(d) / math.sqrt(n) if n > 0.0 else 0.0 for d, n in zip(r.diagonal().tolist(), norms))
    return RankTest(pivot=pivot, threshold=rank_threshold(rows), rows=rows)


def rank_deficient(problem, x) -> bool:
    """True when the data and the constraints active at x do not determine the state there
    (:func:`rank_test`); False where the test cannot be judged (non-finite x or J(x))."""
    test = rank_test(problem, x)
    return test is not None and test.deficient


def smallest_pivot(problem, x) -> float:
    """The smallest scaled ``|R_jj|`` at x (NaN where the test cannot be judged)."""
    test = rank_test(problem, x)
    return math.nan if test is None else test.pivot
