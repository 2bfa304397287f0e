"""The paper's iterated least squares (section IV): Gauss-Newton with Householder QR.

Unconstrained (eqs. 4.5-4.7): at each iterate the weighted Jacobian J and residual f are
factored by Householder QR, ``J = Q U``; the search direction solves ``U g = -Q^T f`` by back
substitution (LAPACK ``trtrs``: no inverse, no normal equations); the step size z starts at 1
and is halved until the performance index decreases. Q is never formed: LAPACK ``geqrf``
factors the augmented matrix ``[J | f]``, whose R is ``[[U, Q^T f], [0, r]]`` (the reflectors
that triangularize J, applied to f as a fifth column), so U is ``R[:4, :4]``, the projected
right-hand side ``Q^T f`` is ``R[:4, 4]`` and its squared norm is the decrease the linear model
predicts for the full step (:mod:`solvers.gauss_newton_linalg`).

General bounds (eq. 4.8, eqs. 4.9-4.15 and A.6-A.8 written for any functional q)
    Every constraint ``lo <= q(x) <= hi`` of ``problem.bounds`` that is violated at an
    iterate adds one slack row with its own multiplier ``lambda_i``: the residual vector gets
    ``sqrt(lambda_i) b_i(x)`` and the Jacobian ``sqrt(lambda_i) k_i grad q_i`` (``k = db/dq``),
    and the performance index becomes ``PI_c = PI_u + sum_i lambda_i b_i^2`` (eq. 4.15 with
    each row present only while its constraint is violated). Two slack functions:

    - ``slack="paper"``: eq. (4.9), ``b = (hi - q)(q - lo)``, ``k = hi + lo - 2q`` (eq. A.8);
      a one-sided bound uses ``b = q - lo`` or ``b = hi - q``. An equality ``lo = hi = q*``
      gives ``b = -(q - q*)^2``: a double root, so the row and its gradient vanish together
      at the bound, and lambda must grow without limit (to ~1e35 on figure 7a) for the
      penalty to hold the iterate there.
    - ``slack="single-root"`` (default): ``b = q - t`` with t the violated bound (q* for an
      equality), ``k = 1``: a simple root, so the penalty's pull does not fade at the bound
      and lambda stops growing once the bound is realized to ``feas_rtol`` (a few decades
      above its start instead of forty).

Lambda schedule
    The first time constraint i is violated at an iterate where q_i is differentiable,
    ``lambda_i`` starts at ``lambda_init * max(PI_u, 1) / b_i^2`` (the penalty and the data
    weigh alike there; with ``single-root`` ``|b_i|`` is floored at 1e-3 of the constraint's
    scale so that a grazing first violation does not start it absurdly high). After every
    step that leaves constraint i violated by more than ``feas_rtol`` of its scale, lambda_i is
    multiplied by ``lambda_growth`` (10), up to ``lambda_cap`` times its start. Once the bound
    is realized lambda_i stops growing (values above the realizing one change nothing, as
    the paper notes).

Curvature rows and second-order correction (``curvature``, ``second_order_correction``, default on)
    Not in the paper; the maths is in :mod:`.gauss_newton_rows`. The curvature rows add the
    positive-semidefinite part of the constraints' Lagrangian curvature in the tangent space
    of the rows present as extra least-squares rows (for speed one row, ``sqrt(mu / 2S) [0,
    0, t]``), so that step halving does not crawl along the curved bound; the correction
    moves each trial point of the halving back onto the rows' linearized values.

The paper's iteration
    ``slack="paper", curvature=False, second_order_correction=False``. Successes of 61 (median
    iterations), paper -> default, ``python benchmarks/gauss_newton_study.py``: figure 6a
    59 (28) -> 61 (9); figure 7a 25 (42) -> 61 (10), the paper's 36 failures ending with lambda
    at its cap; a figure-8 Monte Carlo subset 17 (42) -> 36 (8) of 36; speed + known side and
    speed + course arc on the figure-7 grid 79 -> 122 of 122. Inequality grids (6b, 7b): no
    change, 61 of 61.

Singular points
    Where ``q_i`` has no gradient (speed and course at ``v = 0``, the initial fix; range and
    bearing with the contact on the sensor) its row is left out at that iterate: from the
    zero-velocity start the first step is the unconstrained Gauss-Newton step, which gives
    the velocity a direction, and the bound enters from the next iterate on. Slack rows are
    placed before the data rows in the QR (rows ordered by weight), so that a heavily
    weighted row does not spoil the triangular factor.

Stopping
    Success when every constraint is realized to ``feas_rtol`` of its scale and either the
    linear model predicts a decrease of PI_c below ``rtol * PI_c`` for the full step (a
    stationary point; the step is still taken if it decreases PI_c, and the solve stops after
    it), or a full step (z = 1) decreased PI_c by less than ``rtol`` relative, or the step is
    below ``xtol * (1 + |x|)``, or no halving decreases PI_c while the step is at round-off
    (``sqrt(eps) (1 + |x|)``: the floor of a zero-residual problem). A small decrease after
    halvings is not taken for convergence (it is a crawl, not a stationary point). Otherwise
    ``MAX_ITERATIONS`` after ``max_iterations`` (50, as in the paper), ``INFEASIBLE`` when a
    lambda has reached its cap with its bound still violated, ``STALLED`` when halving
    fails away from a stationary point, ``NUMERICAL_ERROR`` for non-finite residuals,
    Jacobian or constraint rows, an exactly zero diagonal entry of U, or a non-finite step
    (checked here, so that no numerical failure raises).

Two implementations (``kernel``)
    ``"compiled"`` (default): for a Problem whose constraints are built-in functionals, this
    loop compiled by numba (:mod:`.gauss_newton_compiled`, statement for statement this one;
    it agrees with it to round-off); ``"python"``: the ``_Iteration`` below, which also solves
    every Problem with a user-written functional.

``iterations`` counts accepted Gauss-Newton steps; ``evaluations`` counts residual
evaluations (each trial point of the halving, plus the start). ``extras``: ``lambda`` (the
largest multiplier weight), ``lambdas`` (per label), ``lambda_initial`` (per label),
``halvings``, ``active`` (labels of the constraints on a bound at the end), ``bound_active``
(any), ``curvature_rows`` (iterations that used them), ``corrections``.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from constrained_tma.failures import CompiledPathWarning
from constrained_tma.result import Status
from constrained_tma.tolerances import ON_BOUND_RTOL

from .base import Outcome, Solver
from .gauss_newton_linalg import back_substitution, householder_r
from .gauss_newton_rows import curvature_rows, second_order_correction

SLACKS = ("single-root", "paper")
KERNELS = ("compiled", "python")
# A Gauss-Newton step this small relative to the state that still cannot decrease PI_c is at
# round-off (the square root of the machine epsilon), not a stall.
ROUND_OFF_STEP = float(np.sqrt(np.finfo(float).eps))


def paper_slack(q: float, lower: float, upper: float) -> tuple[float, float]:
    """Slack ``b = (hi - q)(q - lo)`` of eq. (4.9) and ``k = db/dq`` of eq. (A.8); one-sided
    bounds: ``b = q - lo`` or ``b = hi - q``."""
    if np.isfinite(lower) and np.isfinite(upper):
        return (upper - q) * (q - lower), upper + lower - 2.0 * q
    if np.isfinite(lower):
        return q - lower, 1.0
    return upper - q, -1.0


def single_root_slack(q: float, lower: float, upper: float) -> tuple[float, float]:
    """``b = q - t`` with t the violated bound (0 inside the bounds), ``k = 1``."""
    if q > upper:
        return q - upper, 1.0
    if q < lower or lower == upper:
        return q - lower, 1.0
    return 0.0, 1.0


def _positive_number(name: str, value, minimum: float = 0.0, strict: bool = True) -> None:
    ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool) \
        and np.isfinite(value) and (value > minimum if strict else value >= minimum)
    if not ok:
        bound = f"> {minimum:g}" if strict else f">= {minimum:g}"
        raise ValueError(f"gauss-newton: {name} must be a finite number {bound}, got {value!r}")


class GaussNewton(Solver):
    name = "gauss-newton"
    defaults = {
        "max_iterations": 50,
        "rtol": 1e-9,
        "xtol": 1e-12,
        "feas_rtol": 1e-7,
        "max_halvings": 40,
        "lambda_init": 1.0,
        "lambda_growth": 10.0,
        "lambda_cap": 1e40,
        "slack": "single-root",
        "curvature": True,
        "second_order_correction": True,
        "kernel": "compiled",
    }

    def check(self, problem, options) -> None:
        for key in ("rtol", "xtol", "feas_rtol", "lambda_init"):
            _positive_number(key, options[key])
        _positive_number("lambda_growth", options["lambda_growth"], 1.0, strict=False)
        _positive_number("lambda_cap", options["lambda_cap"], 1.0, strict=False)
        halvings = options["max_halvings"]
        if isinstance(halvings, bool) or not isinstance(halvings, (int, np.integer)) or halvings < 0:
            raise ValueError(f"gauss-newton: max_halvings must be an integer >= 0, got {halvings!r}")
        if options["slack"] not in SLACKS:
            raise ValueError(f"gauss-newton: slack must be one of {', '.join(map(repr, SLACKS))}, "
                             f"got {options['slack']!r}")
        if options["kernel"] not in KERNELS:
            raise ValueError(f"gauss-newton: kernel must be one of {', '.join(map(repr, KERNELS))}, "
                             f"got {options['kernel']!r}")
        for key in ("curvature", "second_order_correction"):
            if not isinstance(options[key], bool):
                raise ValueError(f"gauss-newton: {key} must be true or false, got {options[key]!r}")
        self.check_problem(problem, options)

    def check_problem(self, problem, options) -> None:
        for bound in problem.bounds:
            if not all(callable(getattr(bound.q, m, None)) for m in ("value", "gradient")):
                raise ValueError(f"gauss-newton: constraint {bound.label!r} needs value and gradient callables")

    def kernel(self, options) -> str:
        return options["kernel"]

    def run(self, problem, x0, options) -> Outcome:
        if options["kernel"] == "compiled":
            try:
                from . import gauss_newton_batch    # numba's import, once the compiled loop is used

                if gauss_newton_batch.stack_key(problem) is not None:
                    return gauss_newton_batch.run([problem], x0[None, :], options)[0]
            except Exception as exc:  # noqa: BLE001 -- any fault of the compiled loop, named in the warning
                warnings.warn(f"gauss-newton: the compiled loop failed ({type(exc).__name__}: {exc}); "
                              f"solving with the Python loop", CompiledPathWarning, stacklevel=2)
        return _Iteration(problem, options).run(x0)


class _Iteration:
    """The Gauss-Newton loop of the module docstring, with its per-constraint state."""

    def __init__(self, problem, options):
        self.problem, self.options = problem, options
        self.bounds = problem.bounds
        self.slack = paper_slack if options["slack"] == "paper" else single_root_slack
        m = len(self.bounds)
        self.lam = np.zeros(m)
        self.lam0 = np.zeros(m)
        self.halvings = self.corrections = self.curvature_rows = 0

    # -- the augmented system ----------------------------------------------------------------
    def values(self, x) -> list[float]:
        """``q_i(x)`` of every constraint."""
        return [bound.value(x) for bound in self.bounds]

    def slack_rows(self, x, f, values):
        """Rows present at x (``values``: every q_i there): (indices, slacks b, Jacobian rows
        sqrt(lambda) k grad q, gradients).

        Starts lambda_i at the first violation (see "Lambda schedule")."""
        index, slacks, rows, grads = [], [], [], []
        data_cost = None
        for i, (bound, q) in enumerate(zip(self.bounds, values)):
            b, k = self.slack(q, bound.lower, bound.upper)
            violated = b < 0.0 if self.options["slack"] == "paper" else b != 0.0
            if not violated:
                continue
            grad = np.asarray(bound.q.gradient(x), dtype=float)
            if not np.isfinite(grad).all():
                continue  # singular point: left out at this iterate
            if self.lam[i] == 0.0:
                data_cost = float(f @ f) if data_cost is None else data_cost
                size = b if self.options["slack"] == "paper" else max(abs(b), 1e-3 * bound.scale)
                self.lam[i] = self.lam0[i] = self.options["lambda_init"] * max(data_cost, 1.0) / (size * size)
            index.append(i)
            slacks.append(b)
            rows.append(np.sqrt(self.lam[i]) * k * grad)
            grads.append(grad)
        return index, np.array(slacks), np.array(rows).reshape(-1, 4), np.array(grads).reshape(-1, 4)

    def penalty(self, values) -> float:
        """``sum_i lambda_i min(b_i, 0)^2`` (paper) or ``sum_i lambda_i b_i^2`` (single root) at
        the point where the q_i are ``values``."""
        total = 0.0
        if not self.lam.any():   # no constraint violated yet (or none at all)
            return total
        for i in np.flatnonzero(self.lam):
            bound = self.bounds[i]
            b, _ = self.slack(values[i], bound.lower, bound.upper)
            t = min(b, 0.0) if self.options["slack"] == "paper" else b
            total += self.lam[i] * (t * t)
        return total

    # -- the loop ---------------------------------------------------------------------------
    def feasible(self, values) -> bool:
        """Every constraint realized to ``feas_rtol`` of its scale (``values``: the q_i)."""
        tol = self.options["feas_rtol"]
        return all(b.violation_of(q) <= tol * b.scale for b, q in zip(self.bounds, values))

    def run(self, x0) -> Outcome:
        problem, options = self.problem, self.options
        x = x0.copy()
        f, jac = problem.residuals_and_jacobian(x)
        evaluations, iterations = 1, 0
        status, detail = Status.MAX_ITERATIONS, ""
        values = self.values(x)     # q_i at x, kept with x (each functional once per point)
        feasible = self.feasible(values)

        while iterations < options["max_iterations"]:
            data_cost = float(f @ f)
            # A finite f @ f and a finite sum of J imply finite entries (NaN and inf propagate);
            # only when one is not (or overflows) are the entries looked at.
            if not (math.isfinite(data_cost) and math.isfinite(jac.sum())) \
                    and not (np.isfinite(f).all() and np.isfinite(jac).all()):
                status, detail = Status.NUMERICAL_ERROR, "non-finite residuals or Jacobian"
                break
            index, slacks, rows, grads = self.slack_rows(x, f, values) if self.bounds else ([], None, None, None)
            extra = None
            if index and options["curvature"]:
                extra = curvature_rows(self.bounds, x, f, jac, index, grads, values)
                self.curvature_rows += int(extra is not None)
            # [system | rhs], rows ordered by weight: slack rows, data rows, curvature rows
            k, data = len(index), jac.shape[0]
            aug = np.empty((k + data + (0 if extra is None else extra.shape[0]), 5))
            aug[k:k + data, :4], aug[k:k + data, 4] = jac, f
            if index:
                aug[:k, :4], aug[:k, 4] = rows, np.sqrt(self.lam[index]) * slacks
                if extra is not None:
                    aug[k + data:, :4], aug[k + data:, 4] = extra, 0.0
                if not (np.isfinite(aug[:k]).all() and np.isfinite(aug[k + data:]).all()):  # f, J: checked above
                    status, detail = Status.NUMERICAL_ERROR, "non-finite constraint rows"
                    break
            merit = data_cost + self.penalty(values)

            factor = householder_r(aug)
            if not factor.diagonal()[:4].all():
                status, detail = Status.NUMERICAL_ERROR, "rank-deficient Jacobian"
                break
            projected = factor[:4, 4].copy()    # Q^T rhs
            step, info = back_substitution(factor[:4, :4], -projected)
            if info != 0 or not np.isfinite(step).all():
                status, detail = Status.NUMERICAL_ERROR, "non-finite step"
                break

            predicted = float(projected @ projected)  # decrease of the linear model over the full step
            stationary = feasible and predicted <= options["rtol"] * merit

            correct = options["second_order_correction"] and bool(index)
            z, accepted = 1.0, False
            for _ in range(options["max_halvings"] + 1):
                trial = x + z * step
                if correct:
                    corrected = second_order_correction(self.bounds, x, trial, index, grads, values)
                    if corrected is not None:
                        trial = corrected
                        self.corrections += 1
                f_trial, jac_trial = problem.residuals_and_jacobian(trial)
                evaluations += 1
                trial_values = self.values(trial)
                merit_trial = float(f_trial @ f_trial) + self.penalty(trial_values)
                if np.isfinite(merit_trial) and merit_trial < merit:
                    accepted = True
                    break
                z *= 0.5
                self.halvings += 1
            if not accepted:
                # No trial point decreases PI_c: converged if the model says so, or if the step
                # is at round-off (sqrt(eps) relative: a zero-residual problem at its floor).
                if stationary or (feasible and _norm(step) <= ROUND_OFF_STEP * (1.0 + _norm(x))):
                    status = Status.SUCCESS
                else:
                    status, detail = Status.STALLED, f"no decrease after {options['max_halvings']} halvings"
                break

            iterations += 1
            change = (merit - merit_trial) / merit if merit > 0 else 0.0
            step_norm = _norm(trial - x)
            x, f, jac = trial, f_trial, jac_trial
            values = trial_values
            feasible = self.feasible(values)
            if not feasible:
                if self.grow(values):
                    status, detail = Status.INFEASIBLE, "lambda reached its cap"
                    break
                continue
            if stationary or (change <= options["rtol"] and z == 1.0) or merit_trial == 0.0 \
                    or step_norm <= options["xtol"] * (1.0 + _norm(x)):
                status = Status.SUCCESS
                break

        return Outcome(x=x, status=status, iterations=iterations, evaluations=evaluations,
                       extras=self.extras(x, detail), cost=float(f @ f))   # f: the residuals at x

    def grow(self, values) -> bool:
        """Grow lambda_i of every constraint still violated beyond ``feas_rtol`` (``values``: the
        q_i at the iterate); True when one violated constraint's lambda is already at its cap."""
        capped = False
        for i, (bound, q) in enumerate(zip(self.bounds, values)):
            if self.lam[i] == 0.0 or bound.violation_of(q) <= self.options["feas_rtol"] * bound.scale:
                continue
            cap = self.lam0[i] * self.options["lambda_cap"]
            if self.lam[i] >= cap:
                capped = True
            self.lam[i] = min(self.lam[i] * self.options["lambda_growth"], cap)
        return capped

    def extras(self, x, detail: str) -> dict:
        labels = [b.label for b in self.bounds]
        active = [b.label for b in self.bounds if _on_bound(b, x)]
        extras = {"kernel": "python", "lambda": float(np.max(self.lam, initial=0.0)),
                  "lambdas": dict(zip(labels, self.lam.tolist())),
                  "lambda_initial": dict(zip(labels, self.lam0.tolist())), "halvings": self.halvings,
                  "active": active, "bound_active": bool(active), "curvature_rows": self.curvature_rows,
                  "corrections": self.corrections}
        if detail:
            extras["detail"] = detail
        return extras


def _norm(v) -> float:
    """``np.linalg.norm(v)`` of a vector (``sqrt(v . v)``, the same number) without its wrapper."""
    return math.sqrt(v @ v)


def _on_bound(bound, x) -> bool:
    """True when q sits on one of its bounds (to ON_BOUND_RTOL of its scale)."""
    q = bound.value(x)
    return min(abs(q - bound.lower), abs(q - bound.upper)) <= ON_BOUND_RTOL * bound.scale
