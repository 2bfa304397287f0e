"""The Gauss-Newton loop of :mod:`solvers.gauss_newton`, the one implementation: numba-compiled,
over a stack of same-shape problems (one, for ``ctma.solve``; :mod:`.batch`).

The module docstring of :mod:`solvers.gauss_newton` has the maths and the names below are its
names: slack rows with the lambda schedule, curvature rows and the second-order correction
(:mod:`.rows`), step halving, stopping and status, the rank test and the final
feasibility step. The dense algebra is LAPACK's (:mod:`constrained_tma.numerics.lapack`): ``geqrf`` factors the
augmented system ``[system | rhs]`` (Q kept as reflectors, so R's last column is ``Q^T rhs``),
``trtrs`` back-substitutes with U.

One source, three ways to run it
    - compiled (``kernel="compiled"``, the default): :func:`solve_stack` calls the machine code
      numba caches;
    - ``kernel="python"``: the same loop's source run by the Python interpreter
      (``_solve_one.py_func``), its helpers compiled: for stepping through with a debugger;
    - with ``NUMBA_DISABLE_JIT=1`` in the environment (read by numba at import) every function
      here is plain Python and LAPACK is called through ``scipy.linalg.lapack``: the interpreted
      reference ``tests/test_compiled.py`` compares the compiled loop with, in a subprocess.

A user-written functional is served by the same loop: its value, gradient and Hessian are
Python callbacks (:mod:`.kernels`).

Status and detail codes (:data:`STATUS`, :data:`DETAIL`) are read back in :mod:`.batch`.
"""

from __future__ import annotations

import math

import numpy as np

from constrained_tma.numerics.jit import JIT, njit
from constrained_tma.numerics.lapack import geqrf, trtrs
from constrained_tma.numerics.rank import scaled_pivot, threshold
from constrained_tma.numerics.tolerances import FEASIBLE_STEP_RTOL

from .kernels import (column_products, copy_rows, cost_and_check, dot4, finite, finite_vector, numpy_residuals,
                      q_gradient, q_value, residuals)
from .rows import correct, curvature_rows, feasibility_step, violation

__all__ = ["DETAIL", "STATUS", "solve_stack"]

STATUS = ("SUCCESS", "MAX_ITERATIONS", "STALLED", "INFEASIBLE", "NUMERICAL_ERROR", "RANK_DEFICIENT")  # Status names
DETAIL = ("", "non-finite residuals or Jacobian", "non-finite constraint rows",
          "rank-deficient Jacobian (relative rank test on the scaled columns)", "non-finite step",
          "no decrease after {max_halvings} halvings", "lambda reached its cap")
_SUCCESS, _MAX_ITERATIONS, _STALLED, _INFEASIBLE, _NUMERICAL, _RANK_DEFICIENT = range(6)
_EPS = float(np.finfo(float).eps)
# A step this small relative to the state that still cannot decrease PI_c is at round-off (the
# square root of the machine epsilon: the floor of a zero-residual problem), not a stall.
_ROUND_OFF_STEP = math.sqrt(_EPS)
COUNTS = ("status", "detail", "iterations", "evaluations", "halvings", "corrections", "curvature_rows",
          "feasibility_step")


@njit(**JIT)
def _slack(q, lower, upper, paper):  # pragma: no cover - compiled
    """``(b, k = db/dq)``: the paper's slack, eq. (4.9) (``(hi - q)(q - lo)``, k of eq. A.8; one-
    sided: ``q - lo`` or ``hi - q``), or the single root ``q - t`` (t the violated bound, 0 inside)."""
    if paper:
        if math.isfinite(lower) and math.isfinite(upper):
            return (upper - q) * (q - lower), upper + lower - 2.0 * q
        if math.isfinite(lower):
            return q - lower, 1.0
        return upper - q, -1.0
    if q > upper:
        return q - upper, 1.0
    if q < lower or lower == upper:
        return q - lower, 1.0
    return 0.0, 1.0


@njit(**JIT)
def _values(p, cons, x, out):  # pragma: no cover - compiled
    for i in range(out.shape[0]):
        out[i] = q_value(cons, p, i, x)


@njit(**JIT)
def _penalty(p, cons, lam, values, paper):  # pragma: no cover - compiled
    """``sum_i lambda_i min(b_i, 0)^2`` (paper) or ``sum_i lambda_i b_i^2``, in constraint order."""
    lower, upper = cons[6], cons[7]
    total = 0.0
    for i in range(lam.shape[0]):
        if lam[i] != 0.0:
            b = _slack(values[i], lower[p, i], upper[p, i], paper)[0]
            t = min(b, 0.0) if paper else b
            total += lam[i] * (t * t)
    return total


@njit(**JIT)
def _feasible(p, cons, values, tol):  # pragma: no cover - compiled
    lower, upper, scale = cons[6], cons[7], cons[8]
    for i in range(values.shape[0]):
        if not violation(values[i], lower[p, i], upper[p, i]) <= tol * scale[p, i]:
            return False
    return True


@njit(**JIT)
def _slack_rows(p, cons, x, values, lam, lam0, data_cost, opts, index, grads, aug):  # pragma: no cover - compiled
    """The slack rows present at x into aug's first rows and their constraints into index (and
    their gradients into grads); returns their count. Starts lambda_i at the first violation."""
    lower, upper, scale = cons[6], cons[7], cons[8]
    lambda_init, paper = opts[5], opts[8]
    k = np.int64(0)     # not the literal 0: a callee would be compiled for both
    for i in range(values.shape[0]):
        b, kk = _slack(values[i], lower[p, i], upper[p, i], paper)
        if not (b < 0.0 if paper else b != 0.0):
            continue
        if not q_gradient(cons, p, i, x, grads[k]):
            continue    # singular point: left out at this iterate
        if lam[i] == 0.0:
            size = b if paper else max(abs(b), 1e-3 * scale[p, i])
            lam[i] = lam0[i] = lambda_init * max(data_cost, 1.0) / (size * size)
        root = math.sqrt(lam[i])
        index[k] = i
        for c in range(4):
            aug[k, c] = root * kk * grads[k, c]
        aug[k, 4] = root * b
        k += 1
    return k


@njit(**JIT)
def _assemble(aug, k, fj, rows_data, extra, extras):  # pragma: no cover - compiled
    """``[system | rhs]`` below the k slack rows: the data rows ``[J | f]``, then the curvature
    rows with zero right-hand side (rows ordered by weight); returns its row count."""
    rows = k + rows_data + extras
    copy_rows(aug, k, fj, 0, rows_data, 5)
    copy_rows(aug, k + rows_data, extra, 0, extras, 4)
    for r in range(k + rows_data, rows):
        aug[r, 4] = 0.0
    return rows


@njit(**JIT)
def _qr_rank_deficient(a, rows, cols, tau):  # pragma: no cover - compiled
    """QR of ``a[:rows, :cols]`` (Fortran order) in place, and the front door's relative rank
    test (``constrained_tma.numerics.rank``) on its first four columns."""
    geqrf(a, rows, cols, tau)
    return not scaled_pivot(a) > threshold(rows)


@njit(**JIT)
def _factor(aug, rows, tau, step, fj, rows_data, grads, k):  # pragma: no cover - compiled
    """QR of ``aug[:rows]`` in place and the Gauss-Newton step ``U step = -Q^T rhs`` into step;
    returns 0, or the detail code of a rank-deficient problem or a non-finite step. The rank
    test runs on the weighted system's R; only where it fires is the problem's own matrix,
    ``[gradients of the rows present; J]`` without the penalty's weights (which alone can make
    the weighted system's scaled R look singular), factored to confirm it."""
    if _qr_rank_deficient(aug, rows, 5, tau):
        own = np.empty((5, k + rows_data)).T      # Fortran order
        copy_rows(own, 0, grads, 0, k, 4)
        copy_rows(own, k, fj, 0, rows_data, 4)
        if _qr_rank_deficient(own, k + rows_data, 4, tau):
            return 3
    for j in range(4):
        step[j] = -aug[j, 4]
    if trtrs(aug, 4, step) != 0 or not finite_vector(step, 4):
        return 4
    return 0


@njit(**JIT)
def _halve(p, cons, data, x, step, lam, values, merit, rows, trial, opts, counters):  # pragma: no cover
    """Step halving from x along step (``counters``: evaluations, halvings, corrections, added
    to; ``rows``: the slack rows' constraints and gradients, the trial's [J | f] and q_i, which
    are written): returns ``(accepted, z, merit_trial)``."""
    index, k, grads, fj_t, trial_values = rows
    max_halvings, paper, soc = opts[4], opts[8], opts[10]
    rows_data = fj_t.shape[0]
    z, merit_trial = 1.0, math.inf
    for _ in range(max_halvings + 1):
        for c in range(4):
            trial[c] = x[c] + z * step[c]
        if soc and k > 0 and correct(p, cons, x, trial, index, k, grads, values):
            counters[2] += 1
        residuals(p, trial, data, fj_t)
        counters[0] += 1
        _values(p, cons, trial, trial_values)
        merit_trial = column_products(fj_t, rows_data, 4) + _penalty(p, cons, lam, trial_values, paper)
        if math.isfinite(merit_trial) and merit_trial < merit:
            return True, z, merit_trial
        z *= 0.5
        counters[1] += 1
    return False, z, merit_trial


@njit(**JIT)
def _grow(p, cons, lam, lam0, values, opts):  # pragma: no cover - compiled
    """Grow lambda of every constraint still violated beyond ``feas_rtol``; True when one of
    them is already at its cap."""
    lower, upper, scale = cons[6], cons[7], cons[8]
    feas_rtol, lambda_growth, lambda_cap = opts[3], opts[6], opts[7]
    capped = False
    for i in range(lam.shape[0]):
        if lam[i] == 0.0 or violation(values[i], lower[p, i], upper[p, i]) <= feas_rtol * scale[p, i]:
            continue
        cap = lam0[i] * lambda_cap
        if lam[i] >= cap:
            capped = True
        lam[i] = min(lam[i] * lambda_growth, cap)
    return capped


@njit(**JIT)
def _keep(path, k, x):  # pragma: no cover - compiled
    """With ``record`` (a path with rows), x into row k of the path."""
    if path.shape[0] > 0:
        for c in range(4):
            path[k, c] = x[c]


@njit(**JIT)
def _write(p, x, values, data, out_x, out_values, out_f):  # pragma: no cover - compiled
    """x, the q_i at x and ``Problem.residuals(x)`` into the stack's output rows."""
    for c in range(4):
        out_x[c] = x[c]
    for i in range(values.shape[0]):
        out_values[i] = values[i]
    numpy_residuals(p, x, data, out_f)


@njit(**JIT)
def _solve_one(p, start, data, cons, opts, out_x, counts, lam, lam0, out_values, out_f, path):  # pragma: no cover
    """The loop of problem p from start: x into out_x; :data:`COUNTS` into counts; lambda and its
    start into lam, lam0, the q_i at x into out_values, ``Problem.residuals(x)`` into out_f (rows
    of the stack's arrays); with ``record`` the start and each accepted iterate into path's rows
    (the last, ``iterations``, is the returned x: after the feasibility step)."""
    max_iterations, rtol, xtol, feas_rtol = opts[0], opts[1], opts[2], opts[3]
    paper, curvature, feasibility = opts[8], opts[9], opts[11]
    m, rows_data = cons[0].shape[0], 2 * data[0].shape[1]
    x, trial, step = start.copy(), np.empty(4), np.empty(4)
    fj, fj_t = np.empty((rows_data, 5)), np.empty((rows_data, 5))   # [J | f] at x and at the trial
    values, trial_values = np.empty(m), np.empty(m)
    index = np.empty(m, dtype=np.int64)
    grads, extra, tau = np.empty((m, 4)), np.empty((4, 4)), np.empty(5)
    aug = np.empty((5, m + rows_data + 4)).T    # [system | rhs] in Fortran order, for LAPACK
    counters = np.zeros(3, dtype=np.int64)      # evaluations, halvings, corrections
    residuals(p, x, data, fj)
    counters[0] = 1
    iterations, curved, status, detail = np.int64(0), np.int64(0), _MAX_ITERATIONS, np.int64(0)
    _values(p, cons, x, values)
    feasible = _feasible(p, cons, values, feas_rtol)
    _keep(path, 0, x)

    while iterations < max_iterations:
        data_cost, ok = cost_and_check(fj, rows_data)     # f @ f, and no NaN or inf in [J | f]
        if not ok:
            status, detail = _NUMERICAL, 1
            break
        k = _slack_rows(p, cons, x, values, lam, lam0, data_cost, opts, index, grads, aug)
        extras = np.int64(0)
        if k and curvature:
            extras = curvature_rows(p, cons, x, fj, rows_data, index, k, grads, values, extra)
            curved += extras > 0
        rows = _assemble(aug, k, fj, rows_data, extra, extras)
        if k and not (finite(aug, k, 5) and finite(extra, extras, 4)):
            status, detail = _NUMERICAL, 2
            break
        merit = data_cost + _penalty(p, cons, lam, values, paper)
        detail = _factor(aug, rows, tau, step, fj, rows_data, grads, k)
        if detail:
            status = _RANK_DEFICIENT if detail == 3 else _NUMERICAL
            break
        projected = aug[:4, 4]              # Q^T rhs: the decrease of the linear model over the full step
        stationary = feasible and dot4(projected, projected) <= rtol * merit
        accepted, z, merit_trial = _halve(p, cons, data, x, step, lam, values, merit,
                                          (index, k, grads, fj_t, trial_values), trial, opts, counters)
        if not accepted:    # converged if the model says so, or if the step is at round-off
            round_off = math.sqrt(dot4(step, step)) <= _ROUND_OFF_STEP * (1.0 + math.sqrt(dot4(x, x)))
            if stationary or (feasible and round_off):
                status = _SUCCESS
            else:
                status, detail = _STALLED, 5
            break

        iterations += 1
        change = (merit - merit_trial) / merit if merit > 0 else 0.0
        moved = 0.0
        for c in range(4):
            moved += (trial[c] - x[c]) * (trial[c] - x[c])
            x[c] = trial[c]
        _keep(path, iterations, x)
        fj, fj_t = fj_t, fj
        values, trial_values = trial_values, values
        feasible = _feasible(p, cons, values, feas_rtol)
        if not feasible:
            if _grow(p, cons, lam, lam0, values, opts):
                status, detail = _INFEASIBLE, 6
                break
            continue
        if stationary or (change <= rtol and z == 1.0) or merit_trial == 0.0 \
                or math.sqrt(moved) <= xtol * (1.0 + math.sqrt(dot4(x, x))):
            status = _SUCCESS
            break

    stepped = status == _SUCCESS and feasibility and m > 0 and \
        feasibility_step(p, cons, data, x, values, fj, rows_data, FEASIBLE_STEP_RTOL)
    _keep(path, iterations, x)
    _write(p, x, values, data, out_x, out_values, out_f)
    counts[0], counts[1], counts[2], counts[3] = status, detail, iterations, counters[0]
    counts[4], counts[5], counts[6], counts[7] = counters[1], counters[2], curved, stepped


@njit(**JIT)
def _solve_all(x0, data, cons, opts, out_x, counts, lam, lam0, values, f, path):  # pragma: no cover
    for p in range(x0.shape[0]):
        _solve_one(p, x0[p], data, cons, opts, out_x[p], counts[p], lam[p], lam0[p], values[p], f[p], path[p])


def solve_stack(x0, data, cons, options, interpreted: bool = False):
    """Solve every problem of a stack from its start (x0: (B, 4)) with the gauss-newton
    ``options``; ``interpreted``: the loop run by Python (``kernel="python"``). ``data``: times
    (B, N), delays (B, N, 2), the assumed sensors (B, N, 3, 2), c (B,), sigma (B, N, 2); ``cons``:
    kinds (m,) (indices into ``kernels.KINDS``), M (B, m, 2, 4), c (B, m, 2),
    centre, its cosine and sine, lower, upper, scale (B, m), equality flags (B, m) and the token
    of the user-written functionals (0: none). Returns x (B, 4), counts (B, :data:`COUNTS`),
    lambda and its start (B, m), the q_i at x (B, m), ``Problem.residuals`` at x (B, 2N),
    bit for bit, and the path (B, max_iterations + 1, 4) with ``options["record"]``, else
    (B, 0, 4): rows 0 .. iterations of a problem are its start and iterates (the last the returned x)."""
    size, m = x0.shape[0], cons[0].shape[0]
    opts = (int(options["max_iterations"]), float(options["rtol"]), float(options["xtol"]),
            float(options["feas_rtol"]), int(options["max_halvings"]), float(options["lambda_init"]),
            float(options["lambda_growth"]), float(options["lambda_cap"]), options["slack"] == "paper",
            bool(options["curvature"]), bool(options["second_order_correction"]),
            bool(options["feasibility_step"]))
    out_x, counts = np.empty((size, 4)), np.zeros((size, len(COUNTS)), dtype=np.int64)
    lam, lam0, values = np.zeros((size, m)), np.zeros((size, m)), np.zeros((size, m))
    f = np.empty((size, 2 * data[0].shape[1]))
    path = np.full((size, int(options["max_iterations"]) + 1 if options.get("record") else 0, 4), np.nan)
    x0 = np.ascontiguousarray(x0, dtype=float)
    if not interpreted:
        _solve_all(x0, data, cons, opts, out_x, counts, lam, lam0, values, f, path)
        return out_x, counts, lam, lam0, values, f, path
    loop = getattr(_solve_one, "py_func", _solve_one)     # a plain function under NUMBA_DISABLE_JIT=1
    for p in range(size):
        loop(p, x0[p], data, cons, opts, out_x[p], counts[p], lam[p], lam0[p], values[p], f[p], path[p])
    return out_x, counts, lam, lam0, values, f, path
