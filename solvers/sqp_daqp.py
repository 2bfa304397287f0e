"""``sqp-box``'s step by DAQP called directly, on the data qpsolvers would hand it.

``qpsolvers.solve_problem(Problem(P, q, G, h, A, b, lb, ub), solver="daqp")`` checks the
problem, unpacks it as dense arrays, stacks them for ``daqp.solve`` and wraps the answer in a
Solution: about 40 us a step against the few the 4-variable QP takes. :func:`daqp_data` builds
the same arrays as qpsolvers' DAQP interface (the box as DAQP's simple bounds first, then the
inequality rows, then the equality rows with sense 5, ``-1e30`` for an absent lower side) and
:func:`solve_daqp` reads DAQP's answer as that interface does (``exitflag > 0``; duals: the
box's, then the inequalities', then the equalities'), so the step, its multipliers and the
``qp_iterations`` reported (``None``: qpsolvers passes DAQP's count on to no one) are those of
the qpsolvers path (``tests/test_sqp.py`` compares them on the loop's own subproblems).
Measured (``python benchmarks/overhead_study.py``, median per solve against the previous
version in the same run): sqp-box 0.92-0.95 of its time with the speed equality (fig6, fig7,
fig8, crlb), 0.90 on the general-bounds catalogue, unchanged (0.98-1.05) where the
Gauss-Newton step meets the bounds and no QP is solved.
"""

from __future__ import annotations

from ctypes import c_int

import numpy as np

from constrained_tma.failures import NUMERICAL_FAILURES, PROGRAMMING_ERRORS

from .step_problem import LinearRows, Step, StepProblem, failed, finite_step


def daqp_data(sub: StepProblem, rows: LinearRows) -> tuple:
    """``(H, f, A, bupper, blower, sense)`` of ``daqp.solve`` for the box QP of ``sub``
    (:meth:`.qp_steps.BoxQpStep.qp_problem`'s data, as qpsolvers' DAQP interface stacks it)."""
    hessian, gradient = sub.quadratic_form()
    inequalities, equalities = len(rows.ineq), len(rows.eq)
    total = 4 + inequalities + equalities
    upper = np.empty(total)
    lower = np.full(total, -1e30)
    upper[:4] = sub.radius
    lower[:4] = -sub.radius
    if inequalities:
        upper[4:4 + inequalities] = rows.ineq_rhs
    if equalities:
        upper[4 + inequalities:] = rows.eq_rhs
    if inequalities and equalities:
        matrix = np.empty((inequalities + equalities, 4))
        matrix[:inequalities] = rows.ineq_matrix
        matrix[inequalities:] = rows.eq_matrix
    elif inequalities:
        matrix = rows.ineq_matrix
    elif equalities:
        matrix = rows.eq_matrix
    else:
        matrix = np.zeros((0, 4))
    sense = np.zeros(total, dtype=c_int)
    sense[4 + inequalities:] = 5
    return hessian, gradient, matrix, upper, lower, sense


def solve_daqp(rows: LinearRows, data: tuple, options: dict) -> Step:
    """The step of :func:`daqp_data`'s QP with DAQP's settings ``options`` (qpsolvers' own
    ``initvals`` and ``verbose`` read as it reads them); a failed Step where DAQP finds none."""
    import daqp

    options = dict(options)
    start = options.pop("initvals", None)
    options.pop("verbose", None)
    try:
        w, _, exitflag, info = daqp.solve(*data, primal_start=start, **options)
    except PROGRAMMING_ERRORS:
        raise
    except NUMERICAL_FAILURES as exc:  # DAQP refusing the numbers is a failed step; a TypeError raises
        return failed(f"daqp: {type(exc).__name__}: {exc}")
    w = finite_step(w) if exitflag > 0 else None
    if w is None:
        return failed("daqp found no solution")
    lam, inequalities = info["lam"], len(rows.ineq)
    return Step(w=w, solved=True, row_multipliers=rows.multipliers(lam[4 + inequalities:], lam[4:4 + inequalities]))
