"""Compiled (numba) pieces of the Gauss-Newton loop of :mod:`.gauss_newton_compiled`: residuals and
Jacobian, the built-in functionals, and the small dense algebra, written as loops over
preallocated arrays (no NumPy array expressions, no ``np.linalg``: they cost seconds of
compilation each and allocate at every call).

Residuals and Jacobian
    ``Problem.residuals_and_jacobian``'s formulas sample by sample, into one (2N, 5) array
    ``[J | f]`` as the QR reads it (numba compiles without ``fastmath``: no fused multiply-adds,
    nothing reordered; divisions are multiplications by reciprocals, so the numbers agree with
    NumPy's to round-off).

Functionals (:class:`constrained_tma.bound_functional.BoundFunctional`)
    ``u = M x - c`` with M padded to 2 x 4 (a ``linear`` functional's second row is zero); norm
    ``sqrt(u . u)``, angle ``centre + atan2(...)`` in degrees on the branch at the centre,
    linear ``u_0``; gradients and Hessians NaN at a singular point (``u = 0``).

Dense algebra
    - Householder QR of a system stored by columns, without forming Q (LAPACK ``dgeqr2``'s
      reflectors; the norms scaled only where the plain sum of squares under- or overflows);
    - sums over the rows in two interleaved partial sums;
    - Gaussian elimination with partial pivoting (LAPACK ``gesv``'s method; an exactly zero
      pivot is a singular matrix);
    - an orthonormal basis of the constraint gradients by Gram-Schmidt with
      re-orthogonalization, which also gives the least-squares multipliers (``lstsq`` of a
      4 x k system over its independent columns; a dependent column gets a zero multiplier:
      ``gauss_newton_rows.basis_and_multipliers``, the Python loop's, does the same);
    - the symmetric 4 x 4 eigenproblem by cyclic Jacobi rotations (eigenvalues ascending).
"""

from __future__ import annotations

import math

import numpy as np

from constrained_tma.jit import JIT, njit
from constrained_tma.residual_kernel import fill_residuals, sample_ranges

from .gauss_newton_rows import DEPENDENT_RTOL

NORM, ANGLE, LINEAR = range(3)
_DEG = 180.0 / math.pi
_EPS = 2.220446049250313e-16


# -- residuals and Jacobian ----------------------------------------------------------------------
@njit(**JIT)
def residuals(p, x, data, fj):  # pragma: no cover
    """Residuals of problem p at x and their Jacobian into fj (2N, 5): row r is ``[J_r | f_r]``
    (``Problem.residuals_and_jacobian``'s formulas with reciprocals: three divisions per sample
    instead of fourteen, the numbers to round-off)."""
    times, delays, sensors, c, sigma, weight = data
    times_p, sensors_p = times[p], sensors[p]
    inv_c, inv_s, inv_w = 1.0 / c[p], 1.0 / sigma[p], 1.0 / weight[p]
    for k in range(times.shape[1]):
        t = times_p[k]
        dx0, dy0, dx1, dy1, dx2, dy2, d0, d1, d2 = sample_ranges(k, x, times_p, sensors_p)
        i0, i1, i2 = 1.0 / d0, 1.0 / d1, 1.0 / d2    # rho = offset / range: unit vectors toward the contact
        r = 2 * k
        a, b = (dx0 * i0 - dx1 * i1) * inv_w, (dy0 * i0 - dy1 * i1) * inv_w
        fj[r, 0], fj[r, 1], fj[r, 2], fj[r, 3] = a, b, a * t, b * t
        fj[r, 4] = (delays[p, k, 0] - (d1 - d0) * inv_c) * inv_s
        a, b = (dx1 * i1 - dx2 * i2) * inv_w, (dy1 * i1 - dy2 * i2) * inv_w
        fj[r + 1, 0], fj[r + 1, 1], fj[r + 1, 2], fj[r + 1, 3] = a, b, a * t, b * t
        fj[r + 1, 4] = (delays[p, k, 1] - (d2 - d1) * inv_c) * inv_s


@njit(**JIT)
def cost_and_check(fj, rows):  # pragma: no cover
    """``(f @ f, all of fj[:rows] finite)``: a finite ``f @ f`` and a finite sum of J imply
    finite entries (NaN and inf propagate), so only when one is not are the entries looked at."""
    cost = column_products(fj, rows, 4)
    total = 0.0
    for r in range(rows):
        total += (fj[r, 0] + fj[r, 1]) + (fj[r, 2] + fj[r, 3])
    if math.isfinite(cost) and math.isfinite(total):
        return cost, True
    return cost, finite(fj, rows, 5)


@njit(**JIT)
def numpy_residuals(p, x, data, f):  # pragma: no cover
    """``Problem.residuals(x)`` of problem p into f (2N,), bit for bit (its own kernel, with
    divisions, not reciprocals), so that ``f @ f`` is ``problem.cost(x)``."""
    times, delays, sensors, c, sigma, _ = data
    fill_residuals(x, times[p], delays[p], sensors[p], c[p], sigma[p], f)


@njit(**JIT)
def column_products(fj, rows, c):  # pragma: no cover
    """``sum_r fj[r, c] fj[r, 4]`` (c = 4: ``f @ f``; c < 4: ``(J^T f)_c``), in two partial sums."""
    s0 = s1 = 0.0
    r = 0
    while r + 2 <= rows:
        s0 += fj[r, c] * fj[r, 4]
        s1 += fj[r + 1, c] * fj[r + 1, 4]
        r += 2
    if r < rows:
        s0 += fj[r, c] * fj[r, 4]
    return s0 + s1


# -- sums -------------------------------------------------------------------------------------------
@njit(**JIT)
def dot4(a, b):  # pragma: no cover
    """``a @ b`` of two 4-vectors, as two pairs: ``(a0 b0 + a1 b1) + (a2 b2 + a3 b3)``."""
    return (a[0] * b[0] + a[1] * b[1]) + (a[2] * b[2] + a[3] * b[3])


@njit(**JIT)
def finite(a, rows, cols):  # pragma: no cover
    """All of a[:rows, :cols] finite."""
    for i in range(rows):
        for j in range(cols):
            if not math.isfinite(a[i, j]):
                return False
    return True


@njit(**JIT)
def finite_vector(v, n):  # pragma: no cover
    """All of v[:n] finite."""
    for i in range(n):
        if not math.isfinite(v[i]):
            return False
    return True


# -- built-in functionals ---------------------------------------------------------------------------
@njit(**JIT)
def affine(matrix, offset, x):  # pragma: no cover
    """``u = M x - c`` (two components; the second is 0 for a linear functional). The sums start
    from +0, as BLAS's do: a zero u is +0, so that the angle of a zero velocity (atan2 of
    signed zeros) is the one ``BoundFunctional`` gives."""
    u0 = 0.0 + matrix[0, 0] * x[0] + matrix[0, 1] * x[1] + matrix[0, 2] * x[2] + matrix[0, 3] * x[3] - offset[0]
    u1 = 0.0 + matrix[1, 0] * x[0] + matrix[1, 1] * x[1] + matrix[1, 2] * x[2] + matrix[1, 3] * x[3] - offset[1]
    return u0, u1


@njit(**JIT)
def value(kind, matrix, offset, center, cos_c, sin_c, x):  # pragma: no cover
    u0, u1 = affine(matrix, offset, x)
    if kind == LINEAR:
        return u0
    if kind == NORM:
        return math.sqrt(u0 * u0 + u1 * u1)
    return center + _DEG * math.atan2(u0 * cos_c - u1 * sin_c, u0 * sin_c + u1 * cos_c)


@njit(**JIT)
def gradient(kind, matrix, offset, x, out):  # pragma: no cover
    """dq/dx into out (4,); False where it is not finite (a singular point)."""
    if kind == LINEAR:
        for j in range(4):
            out[j] = matrix[0, j]
        return True
    u0, u1 = affine(matrix, offset, x)
    r2 = u0 * u0 + u1 * u1
    if r2 == 0.0:
        for j in range(4):
            out[j] = math.nan
        return False
    if kind == NORM:
        r = math.sqrt(r2)
        du0, du1 = u0 / r, u1 / r
    else:       # d atan2(u_x, u_y) = (u_y, -u_x) / |u|^2, in degrees
        du0, du1 = _DEG * u1 / r2, -_DEG * u0 / r2
    ok = True
    for j in range(4):
        out[j] = du0 * matrix[0, j] + du1 * matrix[1, j]
        ok = ok and math.isfinite(out[j])
    return ok


@njit(**JIT)
def hessian(kind, matrix, offset, x, out):  # pragma: no cover
    """d2q/dx2 into out (4, 4); False where it is not finite (a singular point)."""
    if kind == LINEAR:
        for i in range(4):
            for j in range(4):
                out[i, j] = 0.0
        return True
    a, b = affine(matrix, offset, x)
    r2 = a * a + b * b
    if r2 == 0.0:
        return False
    if kind == NORM:
        r = math.sqrt(r2)
        h00, h01, h11 = (1.0 - a * a / r2) / r, -(a * b / r2) / r, (1.0 - b * b / r2) / r
    else:
        s = _DEG / (r2 * r2)
        h00, h01, h11 = -2.0 * a * b * s, (a * a - b * b) * s, 2.0 * a * b * s
    ok = True
    for i in range(4):
        m0, m1 = matrix[0, i], matrix[1, i]
        for j in range(4):
            n0, n1 = matrix[0, j], matrix[1, j]
            out[i, j] = m0 * (h00 * n0 + h01 * n1) + m1 * (h01 * n0 + h11 * n1)
            ok = ok and math.isfinite(out[i, j])
    return ok


# -- QR, elimination, basis, eigenvalues ------------------------------------------------------------
@njit(**JIT)
def householder(a, rows):  # pragma: no cover
    """Householder QR in place of ``a[:rows] = [J | f]`` (rows x 5, by rows), its first four
    columns triangularized: U in ``a[:4, :4]``'s upper triangle and ``Q^T f`` in ``a[:4, 4]``,
    the reflectors below the diagonal (LAPACK dgeqr2's ``H = I - tau v v^T`` with ``beta =
    -sign(alpha) |x|``; Q is not formed). Each reflection takes two passes over the rows: the
    norm and the products with the other columns together (two rows at a time), then the update."""
    for j in range(min(rows - 1, 4)):
        n2, w = _reflection_sums(a, rows, j)
        if not 1e-290 < n2 < 1e290:     # zero, or under/overflow: scaled, as dnrm2 does
            scale = 0.0
            for i in range(j + 1, rows):
                scale = max(scale, abs(a[i, j]))
            if scale == 0.0 or not math.isfinite(scale):
                continue    # nothing below the diagonal: H = I (tau = 0)
            n2 = 0.0
            for c in range(5):
                w[c] = 0.0
            for i in range(j + 1, rows):
                t = a[i, j] / scale
                n2 += t * t
                for c in range(5):
                    w[c] += t * a[i, c]
            xnorm = scale * math.sqrt(n2)
            for c in range(5):
                w[c] *= scale
        else:
            xnorm = math.sqrt(n2)
        alpha = a[j, j]
        beta = -math.copysign(math.hypot(alpha, xnorm), alpha)
        tau = (beta - alpha) / beta
        inv = 1.0 / (alpha - beta)
        a[j, j] = beta
        for c in range(5):      # w_c = tau (a_jc + v . a_c) for the columns right of j
            w[c] = tau * (a[j, c] + inv * w[c]) if c > j else 0.0
            a[j, c] -= w[c]
        w0, w1, w2, w3, w4 = w[0], w[1], w[2], w[3], w[4]
        for i in range(j + 1, rows):
            v = a[i, j] * inv
            a[i, 0] -= w0 * v
            a[i, 1] -= w1 * v
            a[i, 2] -= w2 * v
            a[i, 3] -= w3 * v
            a[i, 4] -= w4 * v
            a[i, j] = v


@njit(**JIT)
def _reflection_sums(a, rows, j):  # pragma: no cover
    """``sum_i x_i^2`` and ``sum_i x_i a_ic`` (c = 0..4) over the rows below j, x the column j:
    two rows at a time into two sets of running sums, written out (a loop over lanes and columns
    measured 1.7 us per QR of 201 x 5 against 1.3 us)."""
    n2 = w0 = w1 = w2 = w3 = w4 = 0.0
    m2 = u0 = u1 = u2 = u3 = u4 = 0.0
    i = j + 1
    while i + 2 <= rows:
        x, y = a[i, j], a[i + 1, j]
        n2 += x * x
        w0 += x * a[i, 0]
        w1 += x * a[i, 1]
        w2 += x * a[i, 2]
        w3 += x * a[i, 3]
        w4 += x * a[i, 4]
        m2 += y * y
        u0 += y * a[i + 1, 0]
        u1 += y * a[i + 1, 1]
        u2 += y * a[i + 1, 2]
        u3 += y * a[i + 1, 3]
        u4 += y * a[i + 1, 4]
        i += 2
    if i < rows:
        x = a[i, j]
        n2 += x * x
        w0 += x * a[i, 0]
        w1 += x * a[i, 1]
        w2 += x * a[i, 2]
        w3 += x * a[i, 3]
        w4 += x * a[i, 4]
    w = np.empty(5)
    w[0], w[1], w[2], w[3], w[4] = w0 + u0, w1 + u1, w2 + u2, w3 + u3, w4 + u4
    return n2 + m2, w


@njit(**JIT)
def solve_in_place(a, b, n):  # pragma: no cover
    """``a[:n, :n] s = b[:n]`` by Gaussian elimination with partial pivoting, s into b (a is
    overwritten); False for an exactly zero pivot (singular, where LAPACK gesv fails)."""
    for j in range(n):
        pivot = j
        for i in range(j + 1, n):
            if abs(a[i, j]) > abs(a[pivot, j]):
                pivot = i
        if a[pivot, j] == 0.0:
            return False
        if pivot != j:
            for k in range(n):
                a[j, k], a[pivot, k] = a[pivot, k], a[j, k]
            b[j], b[pivot] = b[pivot], b[j]
        for i in range(j + 1, n):
            m = a[i, j] / a[j, j]
            for k in range(j, n):
                a[i, k] -= m * a[j, k]
            b[i] -= m * b[j]
    for j in range(n - 1, -1, -1):
        total = b[j]
        for k in range(j + 1, n):
            total -= a[j, k] * b[k]
        b[j] = total / a[j, j]
    return True


@njit(**JIT)
def basis_and_multipliers(grads, count, rhs, basis, mu):  # pragma: no cover
    """Gram-Schmidt (twice) on the gradients grads[:count] (4-vectors): an orthonormal basis of
    their span in basis[:rank] (returns rank), and the least-squares ``mu`` of
    ``sum_j mu_j grads[j] = rhs`` (``lstsq(A, rhs)`` with A = grads^T), a gradient dependent on
    the ones before it getting mu_j = 0."""
    r = np.zeros((4, 4))     # R of A = Q R over the independent columns
    kept = np.zeros(4, dtype=np.int64)
    coef = np.empty(4)
    rank = np.int64(0)
    for j in range(count):
        v0, v1, v2, v3 = grads[j, 0], grads[j, 1], grads[j, 2], grads[j, 3]
        size = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2 + v3 * v3)
        coef[0] = coef[1] = coef[2] = coef[3] = 0.0
        for _ in range(2):
            for q in range(rank):
                c = basis[q, 0] * v0 + basis[q, 1] * v1 + basis[q, 2] * v2 + basis[q, 3] * v3
                coef[q] += c
                v0, v1, v2, v3 = v0 - c * basis[q, 0], v1 - c * basis[q, 1], v2 - c * basis[q, 2], v3 - c * basis[q, 3]
        rest = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2 + v3 * v3)
        if rank == 4 or not rest > DEPENDENT_RTOL * size:
            continue        # in the span of the earlier gradients (gauss_newton_rows.DEPENDENT_RTOL)
        basis[rank, 0], basis[rank, 1], basis[rank, 2], basis[rank, 3] = v0 / rest, v1 / rest, v2 / rest, v3 / rest
        for q in range(rank):
            r[q, rank] = coef[q]
        r[rank, rank] = rest
        kept[rank] = j
        rank += 1
    for j in range(count):
        mu[j] = 0.0
    for q in range(rank - 1, -1, -1):   # R mu_kept = Q^T rhs
        total = basis[q, 0] * rhs[0] + basis[q, 1] * rhs[1] + basis[q, 2] * rhs[2] + basis[q, 3] * rhs[3]
        for s in range(q + 1, rank):
            total -= r[q, s] * mu[kept[s]]
        mu[kept[q]] = total / r[q, q]
    return rank


@njit(**JIT)
def eigh4(a, w, v):  # pragma: no cover
    """Eigenvalues (ascending) into w and eigenvectors (columns of v) of the symmetric 4 x 4 a
    (overwritten), by cyclic Jacobi rotations to off-diagonal round-off."""
    for i in range(4):
        for j in range(4):
            v[i, j] = 1.0 if i == j else 0.0
    for _ in range(50):
        off = 0.0
        diag = 0.0
        for i in range(4):
            diag += a[i, i] * a[i, i]
            for j in range(i + 1, 4):
                off += a[i, j] * a[i, j]
        if off <= (_EPS * _EPS) * diag * 1e-4 or off == 0.0:
            break
        for p in range(3):
            for q in range(p + 1, 4):
                if a[p, q] == 0.0:
                    continue
                theta = (a[q, q] - a[p, p]) / (2.0 * a[p, q])
                t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(4):      # a <- J^T a J, v <- v J
                    akp, akq = a[k, p], a[k, q]
                    a[k, p], a[k, q] = c * akp - s * akq, s * akp + c * akq
                for k in range(4):
                    apk, aqk = a[p, k], a[q, k]
                    a[p, k], a[q, k] = c * apk - s * aqk, s * apk + c * aqk
                for k in range(4):
                    vkp, vkq = v[k, p], v[k, q]
                    v[k, p], v[k, q] = c * vkp - s * vkq, s * vkp + c * vkq
    for i in range(4):
        w[i] = a[i, i]
    for i in range(1, 4):       # insertion sort, ascending, the vectors with their values
        j = i
        while j > 0 and w[j - 1] > w[j]:
            w[j - 1], w[j] = w[j], w[j - 1]
            for k in range(4):
                v[k, j - 1], v[k, j] = v[k, j], v[k, j - 1]
            j -= 1
