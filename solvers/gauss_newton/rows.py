"""The rows and moves the Gauss-Newton loop (:mod:`.loop`) adds beyond the paper's:
curvature rows of the constraints, Fletcher's second-order correction of trial points, and the
final feasibility step (numba kernels; the dense algebra is LAPACK's, :mod:`constrained_tma.numerics.lapack`).

Curvature of the constraints (``curvature``, default on; not in the paper)
    The slack row linearizes q and drops its curvature. Near an active bound the term the
    Gauss-Newton model misses is ``(1/2) g^T (sum_i mu_i Hess q_i) g`` with ``mu_i`` the
    constraint's multiplier in ``L = PI + sum_i mu_i q_i`` (the pull of the data against the
    bound, which ``2 lambda_i b_i`` tends to). On figure 7a, where the rotation misfit pulls
    hard against the speed circle, that term is large, and without it step halving crawls
    along the circle (36 of 61 points ran out of iterations). The multipliers are estimated
    from the data gradient, ``mu = -lstsq(A, 2 J^T f)`` over the rows present (A = their
    gradients, by Householder QR taken one gradient at a time: a gradient whose part off the
    span of the earlier ones, ``|R_jj|``, is below ``DEPENDENT_RTOL`` of its norm gets mu = 0
    and adds no direction; Q of the rest is the basis of the tangent projector below), each
    set to zero where its sign contradicts the violated side (mu >= 0 above an upper bound,
    <= 0 below a lower one, free for an equality); the positive-semidefinite part of
    ``(1/2) sum_i mu_i Hess q_i`` in the tangent space (its eigen-decomposition, positive
    eigenvalues only) enters as extra least-squares rows ``sqrt(w) e^T`` with zero residual,
    so the step is still one Householder QR. For speed it is the single row
    ``sqrt(mu / 2S) [0, 0, t_x, t_y]``, t the unit tangent of the velocity.

Second-order correction (``second_order_correction``, default on; not in the paper)
    While slack rows are present, each trial point of the halving is moved back onto the rows'
    linearized values, ``q_i(trial) -> q_i(x) + grad q_i . (trial - x)``, by the least-norm
    Newton move of :mod:`constrained_tma.solvers.correction` (Fletcher's second-order correction,
    the one the SQP loops use too; :func:`newton_onto`).

Feasibility step (``feasibility_step``, default on; not in the paper)
    The penalty holds a bound only to ``feas_rtol`` (and lambda's growth is what it costs): on
    figure 7a with the speed equality the estimate sat 3.6e-8 of the scale off the circle, its
    cost 27773.77585 below the constrained optimum's 27773.78552. Projecting that point onto
    the bound is not enough where the data's curvature is large against lambda (the general
    bound catalogue's range and user-functional bounds: a projected point 0.1 off
    stationarity). So a successful solve ends with one Gauss-Newton step of the constrained
    problem itself on the bounds it still violates (:func:`constrained_step`: the least-squares
    step subject to the linearized bounds, ``A d = target - q(x)``, by the null-space method),
    then up to ``FEASIBILITY_MOVES`` Newton moves onto the bounds (:func:`newton_onto`; they
    remove the bounds' curvature error, of the order of the step squared) until every violation
    is within ``FEASIBLE_STEP_RTOL`` of its scale. The step is kept only if it reduces the
    largest violation (over every constraint, in units of its scale).
"""

from __future__ import annotations

import math

import numpy as np

from constrained_tma.numerics.jit import JIT, njit
from constrained_tma.numerics.lapack import geqrf, orgqr, syevd, trtrs
from constrained_tma.numerics.tolerances import FEASIBLE_STEP_RTOL

from ..correction import newton_move
from .kernels import column_products, copy_rows, dot4, finite_vector, q_gradient, q_hessian, q_value, residuals

__all__ = ["DEPENDENT_RTOL", "FEASIBILITY_MOVES", "basis_and_multipliers", "constrained_step", "correct",
           "curvature_rows", "feasibility_step", "max_violation", "newton_onto", "violation"]

# A constraint gradient whose part off the span of the earlier ones is below this fraction of its
# norm is dependent on them (two bounds on one functional, parallel gradients): it adds no
# direction to the tangent basis and gets no multiplier.
DEPENDENT_RTOL = 1e-10
FEASIBILITY_MOVES = 3   # Newton moves of the feasibility step (one is exact for norm bounds)
FEASIBILITY_HALVINGS = 10   # halvings of its move along the bounds


@njit(**JIT)
def violation(q, lower, upper):  # pragma: no cover - compiled
    """``Bound.violation_of``: NaN where q is not finite."""
    if not math.isfinite(q):
        return math.nan
    return max(0.0, lower - q, q - upper)


@njit(**JIT)
def max_violation(p, cons, values):  # pragma: no cover - compiled
    """The largest violation over the constraint's scale (inf where a q is not finite)."""
    lower, upper, scale = cons[6], cons[7], cons[8]
    worst = 0.0
    for i in range(values.shape[0]):
        v = violation(values[i], lower[p, i], upper[p, i]) / scale[p, i]
        worst = max(worst, v) if math.isfinite(v) else math.inf
    return worst


@njit(**JIT)
def basis_and_multipliers(grads, count, rhs, basis, mu):  # pragma: no cover - compiled
    """An orthonormal basis of the span of grads[:count] (4-vectors) into basis[:rank] (returns
    rank) and the least-squares ``mu`` of ``sum_j mu_j grads[j] = rhs``, a gradient dependent on
    the ones before it (``DEPENDENT_RTOL``) getting mu_j = 0 (module docstring)."""
    kept_grads = np.empty((4, 4)).T     # the kept gradients as columns; Fortran order for LAPACK
    work, upper, tau = np.empty((4, 4)).T, np.empty((4, 4)).T, np.empty(4)
    kept = np.zeros(4, dtype=np.int64)
    rank = np.int64(min(count, 4))
    for j in range(rank):       # all at once: the usual case, every gradient independent
        kept[j] = j
        for c in range(4):
            kept_grads[c, j] = grads[j, c]
    copy_rows(work, 0, kept_grads, 0, 4, rank)
    geqrf(work, 4, rank, tau)
    independent = count <= 4
    for j in range(rank):
        independent = independent and abs(work[j, j]) > DEPENDENT_RTOL * math.sqrt(dot4(grads[j], grads[j]))
    if not independent:         # one at a time, dropping the dependent ones
        rank = 0
        for j in range(count):
            if rank == 4:
                break
            for c in range(4):
                kept_grads[c, rank] = grads[j, c]
            copy_rows(work, 0, kept_grads, 0, 4, rank + 1)
            geqrf(work, 4, rank + 1, tau)
            if abs(work[rank, rank]) > DEPENDENT_RTOL * math.sqrt(dot4(grads[j], grads[j])):
                kept[rank] = j
                rank += 1
        copy_rows(work, 0, kept_grads, 0, 4, rank)
        geqrf(work, 4, rank, tau)
    for j in range(count):
        mu[j] = 0.0
    if rank == 0:
        return 0
    copy_rows(upper, 0, work, 0, 4, 4)      # R, before orgqr overwrites it with Q
    orgqr(work, 4, rank, rank, tau)
    projected = np.empty(rank)
    for q in range(rank):
        for c in range(4):
            basis[q, c] = work[c, q]
        projected[q] = dot4(basis[q], rhs)
    trtrs(upper, rank, projected)       # R mu_kept = Q^T rhs
    for q in range(rank):
        mu[kept[q]] = projected[q]
    return rank


@njit(**JIT)
def _product4(a, b):  # pragma: no cover - compiled
    """``a @ b`` of two 4 x 4 matrices."""
    out = np.zeros((4, 4))
    for i in range(4):
        for j in range(4):
            for c in range(4):
                out[i, j] += a[i, c] * b[c, j]
    return out


@njit(**JIT)
def curvature_rows(p, cons, x, fj, rows_data, index, count, grads, values, out):  # pragma: no cover - compiled
    """Rows ``C`` (into out[:rows]) with ``C^T C`` the PSD part of ``(1/2) sum_i mu_i Hess q_i``
    in the tangent space of the rows present (``index[:count]``, gradients ``grads``; ``values``:
    every q_i at x); returns rows (0: that part is zero)."""
    upper, equal = cons[7], cons[9]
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
        if not q_hessian(cons, p, i, x, h):
            continue
        for a in range(4):
            for b in range(4):
                total[a, b] += 0.5 * mu_j * h[a, b]
                pulls = pulls or total[a, b] != 0.0
    if not pulls:
        return 0
    # Only the part in the tangent space of the rows present matters (their own rows fix the
    # step across them); for an angle the tangent part is zero, since its level sets are rays.
    tangent = np.zeros((4, 4))
    for a in range(4):
        tangent[a, a] = 1.0
    for q in range(rank):
        for a in range(4):
            for b in range(4):
                tangent[a, b] -= basis[q, a] * basis[q, b]
    reduced = _product4(tangent, _product4(total, tangent))
    sym = np.empty((4, 4)).T            # Fortran order: the eigenvectors come back in its columns
    for a in range(4):
        for b in range(4):
            sym[a, b] = 0.5 * (reduced[a, b] + reduced[b, a])
    weights = np.empty(4)
    if syevd(sym, 4, weights) != 0:
        return 0
    floor = 1e-12 * max(max(abs(weights[0]), abs(weights[3])), 1e-300)
    if weights[3] <= 0.0 or not weights[3] > floor:
        return 0
    rows = np.int64(0)
    while rows < 4 and weights[3 - rows] > floor:    # ascending order: the kept ones are the last
        rows += 1
    for r in range(rows):
        e = 4 - rows + r
        root = math.sqrt(weights[e])
        for j in range(4):
            out[r, j] = root * sym[j, e]
    return rows


@njit(**JIT)
def newton_onto(p, cons, point, index, count, targets):  # pragma: no cover - compiled
    """Move point (in place) onto ``targets`` of the constraints ``index[:count]`` by the Newton move
    of :func:`constrained_tma.solvers.correction.newton_move`; False (point unchanged) when a value
    or a gradient there is not finite or ``A A^T`` is singular."""
    gaps, at = np.empty(count), np.empty((count, 4))
    for j in range(count):
        i = index[j]
        now = q_value(cons, p, i, point)
        if not q_gradient(cons, p, i, point, at[j]) or not math.isfinite(now):
            return False
        gaps[j] = targets[j] - now
    return newton_move(point, at, gaps, count)


@njit(**JIT)
def correct(p, cons, x, trial, index, count, grads, values):  # pragma: no cover - compiled
    """The second-order correction of trial (in place, module docstring); False when it cannot be."""
    targets = np.empty(count)
    for j in range(count):
        target = values[index[j]]
        for c in range(4):
            target += grads[j, c] * (trial[c] - x[c])
        targets[j] = target
    return newton_onto(p, cons, trial, index, count, targets)


@njit(inline="always", **JIT)
def _combine(q, first, count, weights, out, reset):  # pragma: no cover - compiled
    """``out (+)= sum_j weights[j] q[:, first + j]`` over count columns of q (4 x 4)."""
    for c in range(4):
        total = 0.0 if reset else out[c]
        for j in range(count):
            total += weights[j] * q[c, first + j]
        out[c] = total


@njit(**JIT)
def constrained_step(p, cons, x, fj, rows_data, index, count, targets, step, along):  # pragma: no cover
    """The Gauss-Newton step onto the linearized targets, ``step + along``: ``min |J d + f|`` subject to
    ``A d = targets - q(x)`` (A: the gradients of ``index[:count]`` at x; ``fj``: [J | f] at x),
    by the null-space method: ``A^T = Q R``, ``d = Q_1 R^-T r + Q_2 y`` with y the least-squares
    solution of ``(J Q_2) y = -(f + J Q_1 R^-T r)``; step: the least-norm move ``Q_1 R^-T r``,
    along: ``Q_2 y``, the move along the bounds. False when A is not of full rank."""
    at, tau, r = np.empty((4, 4)).T, np.empty(4), np.empty(count)     # A^T in Fortran order
    grad, norms = np.empty(4), np.empty(count)
    for j in range(count):
        i = index[j]
        now = q_value(cons, p, i, x)
        if not q_gradient(cons, p, i, x, grad) or not math.isfinite(now):
            return False
        for c in range(4):
            at[c, j] = grad[c]
        norms[j] = math.sqrt(dot4(grad, grad))
        r[j] = targets[j] - now
    if geqrf(at, 4, count, tau) != 0:
        return False
    for j in range(count):
        if not abs(at[j, j]) > DEPENDENT_RTOL * norms[j]:
            return False
    if trtrs(at, count, r, True) != 0:     # z = R^-T r
        return False
    q = np.empty((4, 4)).T
    copy_rows(q, 0, at, 0, 4, count)
    orgqr(q, 4, 4, count, tau)
    _combine(q, 0, count, r, step, True)    # the least-norm move onto the linearized targets: Q_1 z
    free = 4 - count
    if free > 0:
        system = np.empty((free + 1, rows_data)).T      # [J Q_2 | -(f + J d)], Fortran order
        for row in range(rows_data):
            for j in range(free):
                system[row, j] = fj[row, 0] * q[0, count + j] + fj[row, 1] * q[1, count + j] \
                    + fj[row, 2] * q[2, count + j] + fj[row, 3] * q[3, count + j]
            system[row, free] = -(fj[row, 4] + dot4(fj[row], step))
        if geqrf(system, rows_data, free + 1, np.empty(free + 1)) != 0:
            return False
        y = np.empty(free)
        for j in range(free):
            y[j] = system[j, free]
        if trtrs(system, free, y) != 0:
            return False
        _combine(q, count, free, y, along, True)
    else:
        for c in range(4):
            along[c] = 0.0
    return finite_vector(step, 4) and finite_vector(along, 4)


@njit(**JIT)
def feasibility_step(p, cons, data, x, values, fj, rows_data, rtol):  # pragma: no cover - compiled
    """The feasibility step (module docstring) of x, its q_i ``values`` and its [J | f] ``fj``, in
    place (fj is left as it was); True when it was taken."""
    lower, upper, scale = cons[6], cons[7], cons[8]
    m = values.shape[0]
    index, targets = np.empty(m, dtype=np.int64), np.empty(m)
    count = np.int64(0)
    for i in range(m):
        if violation(values[i], lower[p, i], upper[p, i]) > rtol * scale[p, i]:
            index[count] = i
            targets[count] = upper[p, i] if values[i] > upper[p, i] else lower[p, i]
            count += 1
    if count == 0 or count > 4:
        return False
    step, along = np.empty(4), np.empty(4)
    if not constrained_step(p, cons, x, fj, rows_data, index, count, targets, step, along):
        return False
    # The move along the bounds is halved until the cost is no higher than with none (where the
    # linear model overshoots along a flat valley); the least-norm move alone is the last resort.
    best, best_values = np.empty(4), np.empty(m)
    trial, trial_values = np.empty(4), np.empty(m)
    limit = max_violation(p, cons, values)
    least, least_cost = _candidate(p, cons, data, x, step, along, 0.0, index, count, targets, best, best_values,
                                   limit)
    z = 1.0
    for _ in range(FEASIBILITY_HALVINGS):
        ok, cost = _candidate(p, cons, data, x, step, along, z, index, count, targets, trial, trial_values, limit)
        if ok and (not least or cost <= least_cost):
            _keep(trial, trial_values, best, best_values)
            least = True
            break
        z *= 0.5
    if least:
        _keep(best, best_values, x, values)
    return least


@njit(inline="always", **JIT)
def _keep(point, point_values, x, values):  # pragma: no cover - compiled
    for c in range(4):
        x[c] = point[c]
    for i in range(values.shape[0]):
        values[i] = point_values[i]


@njit(**JIT)
def _candidate(p, cons, data, x, step, along, z, index, count, targets, trial, trial_values, limit):  # pragma: no cover
    """``trial = x + step + z along`` moved onto the targets by Newton moves (up to
    ``FEASIBILITY_MOVES``, until within ``FEASIBLE_STEP_RTOL``), its q_i into trial_values:
    ``(violation below limit, cost at trial)``."""
    m = trial_values.shape[0]
    for c in range(4):
        trial[c] = x[c] + step[c] + z * along[c]
    for _ in range(FEASIBILITY_MOVES + 1):
        for i in range(m):
            trial_values[i] = q_value(cons, p, i, trial)
        if max_violation(p, cons, trial_values) <= FEASIBLE_STEP_RTOL:
            break
        if not newton_onto(p, cons, trial, index, count, targets):
            break
    if not max_violation(p, cons, trial_values) < limit:
        return False, math.inf
    work = np.empty((2 * data[0].shape[1], 5))
    residuals(p, trial, data, work)
    return True, column_products(work, work.shape[0], 4)
