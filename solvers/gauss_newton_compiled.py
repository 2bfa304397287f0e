"""The Gauss-Newton loop of :mod:`solvers.gauss_newton`, compiled (numba): what ``gauss-newton``
runs (``kernel="compiled"``, the default) for a Problem whose constraints are built-in functionals,
alone or over a stack of same-shape problems (:mod:`.gauss_newton_batch`).

The loop is ``gauss_newton._Iteration.run`` statement for statement (the module docstring of
:mod:`solvers.gauss_newton` has the maths, and the names below are its names): slack rows with
the lambda schedule, curvature rows, the second-order correction, step halving, stopping and
status. Only the small dense algebra is done differently, with the same methods
(:mod:`.compiled_algebra`): Householder QR of ``[system | rhs]`` without forming Q and back
substitution with U; the multipliers and the tangent basis by Gram-Schmidt (as the Python
loop's ``gauss_newton_rows.basis_and_multipliers``, with its rule for dependent gradients); the
reduced curvature's eigenvectors by Jacobi rotations instead of
``syevd``; the Gram system of the correction by Gaussian elimination (``gesv``'s method); sums
in a fixed order instead of BLAS's blocking.

So the compiled loop and the Python one (``kernel="python"``) agree to round-off, not bit for
bit: a decision the loop takes on the last bits (a trial's merit against the current one at the
floor of the cost, the predicted decrease against ``rtol * PI_c``) can go the other way, which
changes an iteration count by one and x within what the cost determines
(``tests/test_compiled.py`` measures both on the catalogue and on Monte Carlo batches).

Status and detail codes (:data:`STATUS`, :data:`DETAIL`) are read back in :mod:`.gauss_newton_batch`.
"""

from __future__ import annotations

import math

import numpy as np

from constrained_tma.jit import njit

from .compiled_algebra import (JIT, basis_and_multipliers, column_products, cost_and_check, dot4, eigh4, finite,
                               finite_vector, gradient, hessian, householder, numpy_residuals, residuals,
                               solve_in_place, value)

__all__ = ["DETAIL", "KINDS", "STATUS", "solve_stack"]

KINDS = ("norm", "angle", "linear")     # compiled_algebra.NORM, ANGLE, LINEAR
STATUS = ("SUCCESS", "MAX_ITERATIONS", "STALLED", "INFEASIBLE", "NUMERICAL_ERROR")   # Status names
DETAIL = ("", "non-finite residuals or Jacobian", "non-finite constraint rows", "rank-deficient Jacobian",
          "non-finite step", "no decrease after {max_halvings} halvings", "lambda reached its cap")
_SUCCESS, _MAX_ITERATIONS, _STALLED, _INFEASIBLE, _NUMERICAL = range(5)
_ROUND_OFF_STEP = math.sqrt(np.finfo(float).eps)    # gauss_newton.ROUND_OFF_STEP


@njit(**JIT)
def _slack(q, lower, upper, paper):  # pragma: no cover
    """``(b, k)``: ``gauss_newton.paper_slack`` or ``single_root_slack``."""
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
def _violation(q, lower, upper):  # pragma: no cover
    """``Bound.violation_of``: NaN where q is not finite."""
    if not math.isfinite(q):
        return math.nan
    return max(0.0, lower - q, q - upper)


@njit(**JIT)
def _values(p, cons, x, out):  # pragma: no cover
    kinds, matrix, offset, center, cos_c, sin_c = cons[:6]
    for i in range(kinds.shape[0]):
        out[i] = value(kinds[i], matrix[p, i], offset[p, i], center[p, i], cos_c[p, i], sin_c[p, i], x)


@njit(**JIT)
def _penalty(p, cons, lam, values, paper):  # pragma: no cover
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
def _feasible(p, cons, values, tol):  # pragma: no cover
    lower, upper, scale = cons[6], cons[7], cons[8]
    for i in range(values.shape[0]):
        if not _violation(values[i], lower[p, i], upper[p, i]) <= tol * scale[p, i]:
            return False
    return True


@njit(**JIT)
def _product4(a, b):  # pragma: no cover
    """``a @ b`` of two 4 x 4 matrices."""
    out = np.zeros((4, 4))
    for i in range(4):
        for j in range(4):
            for c in range(4):
                out[i, j] += a[i, c] * b[c, j]
    return out


@njit(**JIT)
def _curvature_rows(p, cons, x, fj, rows_data, index, count, grads, values, out):  # pragma: no cover
    """``gauss_newton_rows.curvature_rows`` into out[:rows] (4-vectors); returns rows (0: none)."""
    kinds, matrix, offset, upper, equal = cons[0], cons[1], cons[2], cons[7], cons[9]
    rhs, mu, basis = np.empty(4), np.empty(count), np.empty((4, 4))
    for j in range(4):
        rhs[j] = 2.0 * column_products(fj, rows_data, j)   # 2 J^T f
    rank = basis_and_multipliers(grads, count, rhs, basis, mu)     # lstsq(A, 2 J^T f); mu is its negative
    total, h = np.zeros((4, 4)), np.empty((4, 4))
    pulls = False
    for j in range(count):
        i, mu_j = index[j], -mu[j]
        if not equal[p, i] and (mu_j > 0.0) != (values[i] > upper[p, i]):
            continue    # the data do not pull against the violated side
        if not hessian(kinds[i], matrix[p, i], offset[p, i], x, h):
            continue
        for a in range(4):
            for b in range(4):
                total[a, b] += 0.5 * mu_j * h[a, b]
                pulls = pulls or total[a, b] != 0.0
    if not pulls:
        return 0
    tangent = np.empty((4, 4))      # I - Q Q^T over the rows' gradients
    for a in range(4):
        for b in range(4):
            t = 1.0 if a == b else 0.0
            for q in range(rank):
                t -= basis[q, a] * basis[q, b]
            tangent[a, b] = t
    reduced = _product4(tangent, _product4(total, tangent))      # tangent @ total @ tangent
    sym = np.empty((4, 4))
    for a in range(4):
        for b in range(4):
            sym[a, b] = 0.5 * (reduced[a, b] + reduced[b, a])
    weights, vectors = np.empty(4), np.empty((4, 4))
    eigh4(sym, weights, vectors)
    floor = 1e-12 * max(max(abs(weights[0]), abs(weights[3])), 1e-300)
    if weights[3] <= 0.0 or not weights[3] > floor:
        return 0
    rows = 0
    while rows < 4 and weights[3 - rows] > floor:    # ascending order: the kept ones are the last
        rows += 1
    for r in range(rows):
        e = 4 - rows + r
        root = math.sqrt(weights[e])
        for j in range(4):
            out[r, j] = root * vectors[j, e]
    return rows


@njit(**JIT)
def _correct(p, cons, x, trial, index, count, grads, values):  # pragma: no cover
    """``gauss_newton_rows.second_order_correction`` of trial (in place); False when it cannot be."""
    kinds, matrix, offset, center, cos_c, sin_c = cons[:6]
    rhs, at, gram = np.empty(count), np.empty((count, 4)), np.empty((count, count))
    for j in range(count):
        i = index[j]
        target = values[i]
        for c in range(4):
            target += grads[j, c] * (trial[c] - x[c])
        now = value(kinds[i], matrix[p, i], offset[p, i], center[p, i], cos_c[p, i], sin_c[p, i], trial)
        if not gradient(kinds[i], matrix[p, i], offset[p, i], trial, at[j]) or not math.isfinite(now):
            return False
        rhs[j] = target - now
    for a in range(count):
        for b in range(count):
            gram[a, b] = at[a, 0] * at[b, 0] + at[a, 1] * at[b, 1] + at[a, 2] * at[b, 2] + at[a, 3] * at[b, 3]
    if not solve_in_place(gram, rhs, count) or not finite_vector(rhs, count):
        return False    # singular, or overflowed (gauss_newton_linalg.solve: None on NaN)
    for c in range(4):
        shift = 0.0
        for j in range(count):
            shift += at[j, c] * rhs[j]
        trial[c] += shift
    return True


@njit(**JIT)
def _solve_one(p, start, data, cons, opts, out_x, counts, lam, lam0, out_values, out_f):  # pragma: no cover
    """``_Iteration.run`` of problem p from start: x into out_x; status, detail, iterations,
    evaluations, halvings, corrections, curvature iterations into counts; lambda and its start
    into lam, lam0, the q_i at x into out_values, ``Problem.residuals(x)`` into out_f (rows of the
    stack's arrays)."""
    (max_iterations, rtol, xtol, feas_rtol, max_halvings, lambda_init, lambda_growth, lambda_cap,
     paper, curvature, soc) = opts
    kinds, matrix, offset, lower, upper, scale = cons[0], cons[1], cons[2], cons[6], cons[7], cons[8]
    m, rows_data = kinds.shape[0], 2 * data[0].shape[1]
    x, trial, step, projected = start.copy(), np.empty(4), np.empty(4), np.empty(4)
    fj, fj_t = np.empty((rows_data, 5)), np.empty((rows_data, 5))   # [J | f] at x and at the trial
    values, trial_values = np.empty(m), np.empty(m)
    index = np.empty(m, dtype=np.int64)
    grads, slack_rows, slack_rhs = np.empty((m, 4)), np.empty((m, 4)), np.empty(m)
    extra = np.empty((4, 4))
    aug = np.empty((m + rows_data + 4, 5))     # [system | rhs]
    residuals(p, x, data, fj)
    evaluations, iterations, halvings, corrections, curved = 1, 0, 0, 0, 0
    status, detail = _MAX_ITERATIONS, 0
    _values(p, cons, x, values)
    feasible = _feasible(p, cons, values, feas_rtol)

    while iterations < max_iterations:
        data_cost, ok = cost_and_check(fj, rows_data)     # f @ f, and no NaN or inf in [J | f]
        if not ok:
            status, detail = _NUMERICAL, 1
            break
        k = np.int64(0)     # slack rows present at x (an int64, not the literal 0: one compilation)
        for i in range(m):
            b, kk = _slack(values[i], lower[p, i], upper[p, i], paper)
            if not (b < 0.0 if paper else b != 0.0):
                continue
            if not gradient(kinds[i], matrix[p, i], offset[p, i], x, grads[k]):
                continue    # singular point: left out at this iterate
            if lam[i] == 0.0:
                size = b if paper else max(abs(b), 1e-3 * scale[p, i])
                lam[i] = lam0[i] = lambda_init * max(data_cost, 1.0) / (size * size)
            root = math.sqrt(lam[i])
            index[k] = i
            for c in range(4):
                slack_rows[k, c] = root * kk * grads[k, c]
            slack_rhs[k] = root * b
            k += 1
        extras = np.int64(0)
        if k and curvature:
            extras = _curvature_rows(p, cons, x, fj, rows_data, index, k, grads, values, extra)
            curved += extras > 0
        rows = k + rows_data + extras       # rows ordered by weight: slack, data, curvature
        for r in range(k):
            for c in range(4):
                aug[r, c] = slack_rows[r, c]
            aug[r, 4] = slack_rhs[r]
        for r in range(rows_data):
            for c in range(5):
                aug[k + r, c] = fj[r, c]
        for r in range(extras):
            for c in range(4):
                aug[k + rows_data + r, c] = extra[r, c]
            aug[k + rows_data + r, 4] = 0.0
        if k and not (finite(slack_rows, k, 4) and finite_vector(slack_rhs, k)
                      and finite(extra, extras, 4)):
            status, detail = _NUMERICAL, 2
            break
        merit = data_cost + _penalty(p, cons, lam, values, paper)

        householder(aug, rows)
        if aug[0, 0] == 0.0 or aug[1, 1] == 0.0 or aug[2, 2] == 0.0 or aug[3, 3] == 0.0:
            status, detail = _NUMERICAL, 3
            break
        for j in range(4):
            projected[j] = aug[j, 4]        # Q^T rhs
        for j in range(3, -1, -1):          # back substitution: U step = -Q^T rhs
            total = -projected[j]
            for c in range(j + 1, 4):
                total -= aug[j, c] * step[c]
            step[j] = total / aug[j, j]
        if not finite_vector(step, 4):
            status, detail = _NUMERICAL, 4
            break

        predicted = dot4(projected, projected)   # decrease of the linear model over the full step
        stationary = feasible and predicted <= rtol * merit
        correct = soc and k > 0
        z, accepted, merit_trial = 1.0, False, math.inf
        for _ in range(max_halvings + 1):
            for c in range(4):
                trial[c] = x[c] + z * step[c]
            if correct and _correct(p, cons, x, trial, index, k, grads, values):
                corrections += 1
            residuals(p, trial, data, fj_t)
            evaluations += 1
            _values(p, cons, trial, trial_values)
            merit_trial = column_products(fj_t, rows_data, 4) + _penalty(p, cons, lam, trial_values, paper)
            if math.isfinite(merit_trial) and merit_trial < merit:
                accepted = True
                break
            z *= 0.5
            halvings += 1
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
        step_norm = math.sqrt(moved)
        fj, fj_t = fj_t, fj
        values, trial_values = trial_values, values
        feasible = _feasible(p, cons, values, feas_rtol)
        if not feasible:
            capped = False
            for i in range(m):      # grow lambda of every constraint still violated
                if lam[i] == 0.0 or _violation(values[i], lower[p, i], upper[p, i]) <= feas_rtol * scale[p, i]:
                    continue
                cap = lam0[i] * lambda_cap
                if lam[i] >= cap:
                    capped = True
                lam[i] = min(lam[i] * lambda_growth, cap)
            if capped:
                status, detail = _INFEASIBLE, 6
                break
            continue
        if stationary or (change <= rtol and z == 1.0) or merit_trial == 0.0 \
                or step_norm <= xtol * (1.0 + math.sqrt(dot4(x, x))):
            status = _SUCCESS
            break

    for c in range(4):
        out_x[c] = x[c]
    for i in range(m):
        out_values[i] = values[i]
    numpy_residuals(p, x, data, out_f)
    counts[0], counts[1], counts[2], counts[3] = status, detail, iterations, evaluations
    counts[4], counts[5], counts[6] = halvings, corrections, curved


@njit(**JIT)
def _solve_all(x0, data, cons, opts, out_x, counts, lam, lam0, values, f):  # pragma: no cover
    for p in range(x0.shape[0]):
        _solve_one(p, x0[p], data, cons, opts, out_x[p], counts[p], lam[p], lam0[p], values[p], f[p])


def solve_stack(x0, data, cons, options):
    """Solve every problem of a stack from its start (x0: (B, 4)) with the gauss-newton
    ``options``. ``data``: times (B, N), delays (B, N, 2), the assumed sensors
    (B, N, 3, 2), c, sigma, c sigma (B,); ``cons``: kinds (m,) (indices into
    :data:`KINDS`), M (B, m, 2, 4), c (B, m, 2), centre, its cosine and sine, lower, upper,
    scale (B, m) and equality flags (B, m). Returns x (B, 4), counts (B, 7: status,
    detail, iterations, evaluations, halvings, corrections, curvature iterations), lambda and
    its start (B, m), the q_i at x (B, m) and ``Problem.residuals`` at x (B, 2N), bit for bit."""
    size, m = x0.shape[0], cons[0].shape[0]
    opts = (int(options["max_iterations"]), float(options["rtol"]), float(options["xtol"]),
            float(options["feas_rtol"]), int(options["max_halvings"]), float(options["lambda_init"]),
            float(options["lambda_growth"]), float(options["lambda_cap"]), options["slack"] == "paper",
            bool(options["curvature"]), bool(options["second_order_correction"]))
    out_x, counts = np.empty((size, 4)), np.zeros((size, 7), dtype=np.int64)
    lam, lam0, values = np.zeros((size, m)), np.zeros((size, m)), np.zeros((size, m))
    f = np.empty((size, 2 * data[0].shape[1]))
    _solve_all(np.ascontiguousarray(x0, dtype=float), data, cons, opts, out_x, counts, lam, lam0, values, f)
    return out_x, counts, lam, lam0, values, f
