"""Gauss-Newton of :mod:`solvers.gauss_newton` over a stack of same-shape problems.

One vectorized loop runs the iteration of ``gauss_newton._Iteration`` (its module docstring has
the maths: eqs. 4.5-4.15 and A.6-A.8, the lambda schedule, curvature rows, second-order
correction, stopping) for B problems with the same number of samples N and the same constraint
structure (built-in functionals of the same kinds in the same order: :func:`stack_key`). Per
problem it gives the x, status, iterations, evaluations and extras of ``ctma.solve(problem,
"gauss-newton")`` bit for bit, not only to 1e-9: the scalar loop takes decisions on round-off
(``merit_trial < merit`` and ``predicted <= rtol * PI_c`` at the floor of a zero-residual
problem), so a last-bit difference there would change an iteration count.

What is vectorized (:mod:`solvers.stacked`)
    - residuals and Jacobian (eqs. 4.3, A.2-A.5) from stacked delays, assumed sensors, times,
      sigma and c, with ``Problem.residuals_and_jacobian``'s operations in its order;
    - the built-in functionals ``u = M x - c`` (norm, angle, linear) with stacked M, c and
      centre: values, gradients, Hessians, slacks (eq. 4.9 / A.8 or single root), penalty;
    - the lambda start and growth, feasibility, termination and status, as masks;
    - Householder QR of the augmented ``[system | rhs]`` without forming Q
      (``gauss_newton_linalg.householder_r``: numpy's ``geqrf`` gufunc on a (B, m, 5) stack, matrix by
      matrix, the scalar call's routine on the scalar call's matrix), U and ``Q^T rhs`` read off
      R as the scalar loop reads them; the small products by ``numpy.matmul`` on stacks (the
      scalar ``@``'s BLAS call per matrix), the multipliers (the gufunc behind
      ``numpy.linalg.lstsq``), the curvature rows' tangent basis and ``eigh``, and the
      second-order correction's Gram ``solve``.

Masks
    ``idx`` holds the problems still iterating, with their x, f, J and feasibility; a problem
    leaves it where the scalar loop ``break`` s, with that status and detail. Within an
    iteration the step halving keeps its own set: a problem is evaluated, and halved, only while
    its trial has not decreased its merit (so ``evaluations`` and ``halvings`` count as in the
    scalar loop). The rows present at an iteration (which constraints have a slack row, how many
    curvature rows) differ between problems: problems are grouped by that pattern, and each group
    gets one stacked QR with exactly the scalar system, rows in the scalar order (slack, data,
    curvature). Zero rows appended to a system leave its least-squares step unchanged (on 4,000
    systems of 201 rows with 1 and 3 zero rows the step was bitwise the same), but that rests on
    how the BLAS kernels block a column; grouping is exact by construction and costs one QR call
    per pattern, so the batch does not pad.

Done one problem at a time, inside the vectorized iteration
    The triangular solve: LAPACK ``trtrs`` (``gauss_newton_linalg.back_substitution``, about 1.5 us),
    whose OpenBLAS kernel (fused multiply-adds, inverted diagonal) no NumPy expression
    reproduces bit for bit. And ``math.atan2`` of the angle functionals, which differs from
    NumPy's ``arctan2`` in the last bit now and then, element by element.

Failures
    The scalar loop's numerical failures stop a problem with the same status and detail:
    non-finite residuals or Jacobian, non-finite constraint (slack or curvature) rows, an exactly
    zero diagonal entry of U (rank-deficient), a non-finite step (the scalar loop checks these
    itself instead of letting ``solve_triangular`` raise, so no problem has to be solved again
    one at a time). A Problem with a user-written functional is not stacked at all
    (:func:`stack_key` is ``None``): its value and gradient are Python callables of one state.
"""

from __future__ import annotations

import numpy as np

from constrained_tma.constraints import BoundFunctional
from constrained_tma.result import Status
from constrained_tma.tolerances import ON_BOUND_RTOL

from .base import Outcome
from .gauss_newton import ROUND_OFF_STEP
from .gauss_newton_linalg import back_substitution, householder_r
from .stacked_kernels import gather_system
from .stacked import StackedBound, StackedData, curvature_rows, dots, second_order_correction, squares

_DIAGONAL = np.arange(4)
# The scalar loop's NUMERICAL_ERROR details, by the failure codes of _BatchIteration.steps.
FAILURES = ("rank-deficient Jacobian", "non-finite step", "non-finite constraint rows")


def stack_key(problem):
    """``(N, kinds)``: problems with equal keys are stacked together; ``None`` for a Problem
    with a functional that is not a built-in one (it is solved one at a time), or with more than
    60 constraints (the rows present are a bit mask per problem)."""
    if len(problem.bounds) > 60:
        return None
    kinds = []
    for bound in problem.bounds:
        if not isinstance(bound.q, BoundFunctional) or bound.q.kind not in ("norm", "angle", "linear"):
            return None
        kinds.append(bound.q.kind)
    return problem.samples, tuple(kinds)


def run(problems, x0, options) -> list[Outcome | None]:
    """The Outcome of each problem (same key, :func:`stack_key`) from the starts ``x0`` (B, 4)."""
    return _BatchIteration(problems, options).run(np.array(x0, dtype=float))


def _keep(mask, *arrays):
    """The rows of each array where ``mask`` holds (the arrays themselves when it holds everywhere)."""
    if np.all(mask):
        return arrays
    return tuple(a[mask] for a in arrays)


def _all_finite(f, jac, data_cost) -> np.ndarray:
    """Per problem: residuals and Jacobian all finite. A finite ``f @ f`` and a finite sum of the
    Jacobian imply it (NaN and inf propagate); only the others are checked entry by entry."""
    finite = np.isfinite(data_cost) & np.isfinite(jac.sum(axis=(1, 2)))
    for j in np.flatnonzero(~finite):
        finite[j] = np.all(np.isfinite(f[j])) and np.all(np.isfinite(jac[j]))
    return finite


class _BatchIteration:
    """The loop of ``gauss_newton._Iteration``, vectorized; state per problem in arrays."""

    def __init__(self, problems, options):
        self.problems, self.options = problems, options
        self.data = StackedData(problems)
        self.bounds = [StackedBound([p.bounds[i] for p in problems]) for i in range(len(problems[0].bounds))]
        self.paper = options["slack"] == "paper"
        size, m = len(problems), len(self.bounds)
        self.lam, self.lam0 = np.zeros((size, m)), np.zeros((size, m))
        self.halvings = np.zeros(size, dtype=int)
        self.corrections = np.zeros(size, dtype=int)
        self.curvature_rows = np.zeros(size, dtype=int)
        self.iterations = np.zeros(size, dtype=int)
        self.evaluations = np.ones(size, dtype=int)
        self.status = [Status.MAX_ITERATIONS] * size
        self.detail = [""] * size
        self.x = np.zeros((size, 4))
        self.cost = np.full(size, np.nan)   # f @ f at the final x (the scalar loop's Outcome.cost)

    # -- per-problem state over the batch ---------------------------------------------------
    def slack(self, i, idx, q):
        """``(b, k)`` of constraint i at values q of problems idx (paper eq. 4.9 / A.8, or single root)."""
        return self.bounds[i].slack(idx, q, self.paper)

    def penalty(self, idx, x) -> np.ndarray:
        """``sum_i lambda_i min(b_i, 0)^2`` (paper) or ``sum_i lambda_i b_i^2``, in constraint order."""
        total = np.zeros(len(idx))
        for i, bound in enumerate(self.bounds):
            lam = self.lam[idx, i]
            on = lam != 0.0
            if not np.any(on):
                continue
            b, _ = self.slack(i, idx[on], bound.value(idx[on], x[on]))
            total[on] = total[on] + lam[on] * squares(np.minimum(b, 0.0) if self.paper else b)
        return total

    def violations(self, idx, x) -> list[np.ndarray]:
        """Per constraint: is it violated beyond ``feas_rtol`` of its scale (NaN counts as violated)."""
        tol = self.options["feas_rtol"]
        out = []
        for bound in self.bounds:
            v = bound.violation(idx, x)
            out.append(~(v <= tol * bound.scale[idx]))
        return out

    def grow(self, idx, x) -> np.ndarray:
        """``_Iteration.grow`` over the batch: True where a violated constraint's lambda is capped."""
        capped = np.zeros(len(idx), dtype=bool)
        opts = self.options
        for i, violated in enumerate(self.violations(idx, x)):
            lam = self.lam[idx, i]
            grow = (lam != 0.0) & violated
            cap = self.lam0[idx, i] * opts["lambda_cap"]
            capped |= grow & (lam >= cap)
            self.lam[idx[grow], i] = np.minimum(lam[grow] * opts["lambda_growth"], cap[grow])
        return capped

    def feasible(self, idx, x) -> np.ndarray:
        out = np.ones(len(idx), dtype=bool)
        for violated in self.violations(idx, x):
            out &= ~violated
        return out

    # -- the augmented system ----------------------------------------------------------------
    def slack_rows(self, idx, x, f):
        """Per constraint: values q, present mask, slack rhs ``sqrt(lambda) b``, Jacobian rows
        ``sqrt(lambda) k grad q`` and gradients; starts lambda at a first violation."""
        out, data_cost = [], None
        for i, bound in enumerate(self.bounds):
            q = bound.value(idx, x)
            b, k = self.slack(i, idx, q)
            violated = b < 0.0 if self.paper else b != 0.0
            grad = bound.gradient(idx, x)
            present = violated & np.all(np.isfinite(grad), axis=1)
            start = present & (self.lam[idx, i] == 0.0)
            if np.any(start):
                data_cost = dots(f) if data_cost is None else data_cost
                size = b[start] if self.paper else np.maximum(np.abs(b[start]), 1e-3 * bound.scale[idx[start]])
                lam = self.options["lambda_init"] * np.maximum(data_cost[start], 1.0) / squares(size)
                self.lam[idx[start], i] = self.lam0[idx[start], i] = lam
            root = np.sqrt(self.lam[idx, i])
            out.append((q, present, root * b, (root * k)[:, None] * grad, grad))
        return out

    # -- the loop ---------------------------------------------------------------------------
    def stop(self, idx, x, cost, status, detail="") -> None:
        """Problems idx stop at x, where ``f @ f`` is ``cost``, with this status (the scalar
        loop's ``break``)."""
        self.x[idx], self.cost[idx] = x, cost
        for k in idx.tolist():
            self.status[k], self.detail[k] = status, detail

    def run(self, x0) -> list[Outcome | None]:
        """``_Iteration.run`` for every problem from its start."""
        opts = self.options
        size = len(self.problems)
        idx = np.arange(size)
        x = x0.copy()
        f, jac = self.data.residuals_and_jacobian(idx, x)
        feasible = self.feasible(idx, x)

        while idx.size:
            # Each stage keeps the problems that go on (`keep`) and stops the others.
            data_cost = dots(f)
            finite = _all_finite(f, jac, data_cost)
            self.stop(idx[~finite], x[~finite], data_cost[~finite], Status.NUMERICAL_ERROR,
                      "non-finite residuals or Jacobian")
            idx, x, f, jac, feasible, data_cost = _keep(finite, idx, x, f, jac, feasible, data_cost)
            if not idx.size:
                break
            rows = self.slack_rows(idx, x, f)
            merit = data_cost + self.penalty(idx, x)
            pattern = np.zeros(idx.size, dtype=int)
            for i, (_, present, *_rest) in enumerate(rows):
                pattern |= present.astype(int) << i
            step, projected, failed = self.steps(idx, x, f, jac, rows, pattern)
            for code, detail in enumerate(FAILURES, start=1):
                self.stop(idx[failed == code], x[failed == code], data_cost[failed == code], Status.NUMERICAL_ERROR,
                          detail)
            predicted = dots(projected)
            stationary = feasible & (predicted <= opts["rtol"] * merit)
            keep = failed == 0
            idx, x, step, merit, pattern, feasible, stationary, data_cost = _keep(
                keep, idx, x, step, merit, pattern, feasible, stationary, data_cost)
            rows = [_keep(keep, *row) for row in rows]
            if not idx.size:
                break

            trial, f_new, jac_new, merit_new, z, accepted = self.line_search(idx, x, step, merit, rows, pattern)
            lost = ~accepted
            round_off = np.sqrt(dots(step)) <= ROUND_OFF_STEP * (1.0 + np.sqrt(dots(x)))
            settled = lost & (stationary | (feasible & round_off))
            self.stop(idx[settled], x[settled], data_cost[settled], Status.SUCCESS)
            stalled = lost & ~settled
            self.stop(idx[stalled], x[stalled], data_cost[stalled], Status.STALLED,
                      f"no decrease after {opts['max_halvings']} halvings")
            idx, x, merit, trial, f, jac, merit_new, z, stationary = _keep(
                accepted, idx, x, merit, trial, f_new, jac_new, merit_new, z, stationary)

            self.iterations[idx] += 1
            with np.errstate(divide="ignore", invalid="ignore"):
                change = np.where(merit > 0, (merit - merit_new) / np.where(merit > 0, merit, 1.0), 0.0)
            step_norm = np.sqrt(dots(trial - x))
            x = trial
            cost = dots(f)
            feasible = self.feasible(idx, x)
            capped = np.zeros(idx.size, dtype=bool)
            if not np.all(feasible):
                out = np.flatnonzero(~feasible)
                capped[out] = self.grow(idx[out], x[out])
            self.stop(idx[capped], x[capped], cost[capped], Status.INFEASIBLE, "lambda reached its cap")
            done = feasible & (stationary | ((change <= opts["rtol"]) & (z == 1.0))
                               | (step_norm <= opts["xtol"] * (1.0 + np.sqrt(dots(x)))) | (merit_new == 0.0))
            self.stop(idx[done], x[done], cost[done], Status.SUCCESS)
            limit = (self.iterations[idx] >= opts["max_iterations"]) & ~done & ~capped
            self.stop(idx[limit], x[limit], cost[limit], Status.MAX_ITERATIONS)
            keep = ~capped & ~done & ~limit
            idx, x, f, jac, feasible = _keep(keep, idx, x, f, jac, feasible)
        on_bound = self.on_bound()
        return [self.outcome(k, on_bound[k]) for k in range(size)]

    def steps(self, idx, x, f, jac, rows, pattern):
        """Gauss-Newton steps of every problem: per pattern of rows present (and count of
        curvature rows) one stacked Householder QR of ``[system | rhs]`` (``householder_r``: U
        and ``Q^T rhs`` read off R, no Q formed). Returns step, projected ``Q^T rhs`` and a code
        (0 ok, 1 rank-deficient, 2 non-finite step, 3 non-finite constraint rows)."""
        n = idx.size
        step, projected = np.zeros((n, 4)), np.zeros((n, 4))
        failed = np.zeros(n, dtype=int)
        data = jac.shape[1]
        for code in np.unique(pattern):
            sel = np.flatnonzero(pattern == code)
            present = [i for i in range(len(rows)) if code >> i & 1]
            counts = np.zeros(sel.size, dtype=int)
            if present and self.options["curvature"]:
                grads = np.stack([rows[i][4][sel] for i in present], axis=1)
                values = [rows[i][0][sel] for i in present]
                extra, counts = curvature_rows(self.bounds, idx[sel], x[sel], f[sel], jac[sel], present, grads, values)
                self.curvature_rows[idx[sel[counts > 0]]] += 1
            for c in np.unique(counts):
                where = sel[counts == c]
                # rows ordered as the scalar solver's: slack rows, data rows, curvature rows
                k = len(present)
                aug = np.empty((where.size, k + data + c, 5))
                if where.size == n:
                    aug[:, k:k + data, :4], aug[:, k:k + data, 4] = jac, f
                else:   # gather straight into the system
                    gather_system(aug, k, where, f, jac)
                if k:
                    for j, i in enumerate(present):
                        aug[:, j, :4], aug[:, j, 4] = rows[i][3][where], rows[i][2][where]
                    if c:
                        aug[:, k + data:, :4], aug[:, k + data:, 4] = extra[counts == c, :c], 0.0
                    good = np.isfinite(aug[:, :k]).all(axis=(1, 2)) & np.isfinite(aug[:, k + data:]).all(axis=(1, 2))
                    failed[where[~good]] = 3
                    if not np.all(good):
                        where, aug = where[good], aug[good]
                    if not where.size:
                        continue
                factor = householder_r(aug)
                proj = factor[:, :4, 4].copy()        # Q^T rhs
                projected[where] = proj
                rank = np.all(factor[:, _DIAGONAL, _DIAGONAL] != 0.0, axis=1)
                failed[where[~rank]] = 1
                solve = np.flatnonzero(rank)
                out = [back_substitution(u, p) for u, p in zip(factor[solve, :4, :4], -proj[solve])]
                if not out:
                    continue
                info = np.array([o[1] for o in out])
                s = np.array([o[0] for o in out])
                bad = (info != 0) | ~np.all(np.isfinite(s), axis=1)
                failed[where[solve[bad]]] = 2
                step[where[solve[~bad]]] = s[~bad]
        return step, projected, failed

    def line_search(self, idx, x, step, merit, rows, pattern):
        """Step halving over the batch: a problem is evaluated while it has not decreased its merit."""
        opts = self.options
        n = idx.size
        z = np.ones(n)
        accepted = np.zeros(n, dtype=bool)
        out = None      # (trial, f, jac, merit) of the accepted trials (the first round's arrays)
        pending = np.arange(n)
        correct = opts["second_order_correction"]
        stacked = {}    # per pattern: the constraints present, their gradients (n, k, 4) and values (n, k) at x
        for _ in range(opts["max_halvings"] + 1):
            trial = x[pending] + z[pending][:, None] * step[pending]
            if correct:
                for code in np.unique(pattern[pending]):
                    if code == 0:
                        continue
                    sel = np.flatnonzero(pattern[pending] == code)
                    at = pending[sel]
                    if code not in stacked:
                        present = [i for i in range(len(rows)) if code >> i & 1]
                        stacked[code] = (present, np.stack([rows[i][4] for i in present], axis=1),
                                         np.stack([rows[i][0] for i in present], axis=1))
                    present, grads, values = stacked[code]
                    trial[sel], corrected = second_order_correction(self.bounds, idx[at], x[at], trial[sel], present,
                                                                     grads[at], values[at])
                    self.corrections[idx[at[corrected]]] += 1
            f_t, jac_t = self.data.residuals_and_jacobian(idx[pending], trial)
            self.evaluations[idx[pending]] += 1
            merit_t = dots(f_t) + self.penalty(idx[pending], trial)
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(merit_t) & (merit_t < merit[pending])
            if out is None:     # the first round tried every problem, in order: its arrays hold the
                out = (trial, f_t, jac_t, merit_t)      # accepted ones in place; later rounds fill the rest
                accepted[ok] = True
            else:
                won = pending[ok]
                accepted[won] = True
                for target, value in zip(out, (trial, f_t, jac_t, merit_t)):
                    target[won] = value[ok]
            pending = pending[~ok]
            z[pending] *= 0.5
            self.halvings[idx[pending]] += 1
            if not pending.size:
                break
        return (*out, z, accepted)

    def on_bound(self) -> np.ndarray:
        """``gauss_newton._on_bound`` of every constraint at every final x: (B, m) booleans.
        ``min(a, b)`` is written ``where(b < a, b, a)``, Python's ``min`` also where one is NaN."""
        everyone = np.arange(len(self.problems))
        out = np.zeros((len(self.problems), len(self.bounds)), dtype=bool)
        with np.errstate(invalid="ignore"):
            for i, bound in enumerate(self.bounds):
                q = bound.value(everyone, self.x)
                a, b = np.abs(q - bound.lower), np.abs(q - bound.upper)
                out[:, i] = np.where(b < a, b, a) <= ON_BOUND_RTOL * bound.scale
        return out

    def outcome(self, k, on_bound) -> Outcome:
        """``_Iteration.extras`` of problem k (``on_bound``: its row of :meth:`on_bound`)."""
        bounds = self.problems[k].bounds
        labels = [b.label for b in bounds]
        x = self.x[k].copy()
        active = [label for label, on in zip(labels, on_bound) if on]
        lam, lam0 = self.lam[k].tolist(), self.lam0[k].tolist()
        extras = {"lambda": max([0.0, *lam]), "lambdas": dict(zip(labels, lam)),   # np.max(lam, initial=0.0)
                  "lambda_initial": dict(zip(labels, lam0)), "halvings": int(self.halvings[k]),
                  "active": active, "bound_active": bool(active), "curvature_rows": int(self.curvature_rows[k]),
                  "corrections": int(self.corrections[k])}
        if self.detail[k]:
            extras["detail"] = self.detail[k]
        return Outcome(x=x, status=self.status[k], iterations=int(self.iterations[k]),
                       evaluations=int(self.evaluations[k]), extras=extras, cost=float(self.cost[k]))
