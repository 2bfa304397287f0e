"""The SQP solvers' merit function: the step's model of each bound, the penalties, trial points.

The l1 merit ``phi(x) = PI(x) + sum_i mu_i viol_i(x)`` of the :mod:`.solver` docstring and what
the loop needs to judge a step with it: :func:`model_violation` (each bound's violation the
step's model predicts), :func:`step_multipliers` and :func:`raise_penalties` (the penalties
``mu_i`` the step's multipliers and predicted reduction set), :class:`Trial` (a trial point's
residuals, violations and merit), :func:`second_order_correction` (the Maratos correction of a
rejected trial point) and :class:`Tally` (the counts reported in ``extras``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..correction import newton_move
from .model import BoundSet, Linearization, is_singular
from .step_problem import Step


def model_violation(problem, x, g, lin: Linearization, bound_set: BoundSet | None = None,
                    exact_values=None) -> np.ndarray:
    """Each bound's violation (its unit) the step's model predicts at ``x + g``: linearized sides
    by ``q_i(x) + grad q_i . g``, the others by the exact ``q_i(x + g)`` (``exact_values``, if
    the caller has them)."""
    bounds = problem.bounds if bound_set is None else bound_set.bounds
    out = np.zeros(len(bounds))
    if not bounds:
        return out
    trial = x + g if exact_values is None else None
    values = lin.values.tolist()
    for i, (b, low_linear, high_linear) in enumerate(zip(bounds, lin.linear_lower.tolist(),
                                                         lin.linear_upper.tolist())):
        linear = values[i] + float(lin.gradients[i] @ g) if low_linear or high_linear else np.nan
        exact = np.nan if low_linear and high_linear else \
            (b.value(trial) if exact_values is None else exact_values[i])
        low = linear if low_linear else exact
        high = linear if high_linear else exact
        out[i] = max(0.0, b.lower - low, high - b.upper)
    return out


def second_order_correction(problem, x, g, lin: Linearization, trial_x, trial_violations) -> np.ndarray | None:
    """The trial point moved onto the model's values of the linearized bounds it violates,
    ``q_i -> clip(q_i(x) + grad q_i . g, lower_i, upper_i)``, by the least-norm Newton move of
    :func:`constrained_tma.solvers.correction.newton_move` (Fletcher's second-order correction, the
    one gauss-newton uses too). ``None`` when there is nothing to correct or it cannot be."""
    chosen = [i for i in np.flatnonzero(lin.linearized) if trial_violations[i] > 0.0]
    if not chosen:
        return None
    bounds = [problem.bounds[i] for i in chosen]
    if any(is_singular(b.q, trial_x) for b in bounds):
        return None
    target = np.array([np.clip(lin.values[i] + lin.gradients[i] @ g, problem.bounds[i].lower, problem.bounds[i].upper)
                       for i in chosen])
    a = np.array([b.q.gradient(trial_x) for b in bounds], dtype=float)
    gap = target - np.array([b.value(trial_x) for b in bounds])
    point = np.array(trial_x, dtype=float)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(gap))):
        return None
    return point if newton_move(point, a, gap, len(chosen)) else None


def step_multipliers(lin: Linearization, step, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The step's signed row multipliers and its cone multipliers, one per bound, in PI per
    unit of each constraint (the subproblem objective is ``PI / c^2``)."""
    rows, cones = np.zeros(m), np.zeros(m)
    if step.row_multipliers.size:
        rows[list(lin.sub.index)] = lin.norm**2 * (step.row_multipliers - lin.shift)
    for cone, value in zip(lin.sub.cones, step.cone_multipliers):
        cones[cone.index] = lin.norm**2 * max(float(value), 0.0)
    return rows, cones


def raise_penalties(mu: np.ndarray, drop: np.ndarray, predicted_cost: float, scales: np.ndarray) -> np.ndarray:
    """Penalties meeting ``predicted_cost + mu . drop >= (mu . drop) / 2`` (N&W eq. 18.36,
    rho = 1/2; ``drop`` is each bound's predicted reduction of its violation, in its unit): the
    bounds whose model violation drops get ``mu_i += t / scale_i``, the least common ``t`` (one
    rate per unit of scaled violation; for one bound ``mu = -2 predicted_cost / drop``)."""
    if predicted_cost >= 0.0:
        return mu
    dropping = drop > 0.0
    if not dropping.any():
        return mu
    deficit = -2.0 * predicted_cost - float(mu @ drop)
    if deficit <= 0.0:
        return mu
    rate = deficit / float((drop[dropping] / scales[dropping]).sum())
    return mu + np.where(dropping, rate / scales, 0.0)


@dataclass
class Tally:
    """What the loop counts besides iterations and evaluations (reported in ``extras``)."""

    qp_iterations: int | None = 0
    qp_solves: int = 0
    rejected_steps: int = 0
    restorations: int = 0
    fallback_steps: int = 0
    corrections: int = 0
    curvature_rows: int = 0
    last_qp_failure: str = ""

    def add_iterations(self, step: Step) -> None:
        """Running total of QP iterations; ``None`` once a solved step does not report them."""
        if step.iterations is None:
            if step.solved:
                self.qp_iterations = None
        elif self.qp_iterations is not None:
            self.qp_iterations += step.iterations

    def report(self) -> dict:
        """The counts by name (``last_qp_failure`` only if there was one); plain values, so a
        shallow copy of the fields (not ``dataclasses.asdict``'s deep one)."""
        out = dict(vars(self))
        if not self.last_qp_failure:
            del out["last_qp_failure"]
        return out


@dataclass(frozen=True, eq=False)
class Trial:
    """A trial point with its residuals, Jacobian, violations, merit ``PI + mu . viol`` and the
    bounds' values (reused at the next iterate if the point is accepted)."""

    x: np.ndarray
    f: np.ndarray
    jac: np.ndarray
    violations: np.ndarray
    merit: float
    values: list | None = None

    @classmethod
    def at(cls, problem, x, mu: np.ndarray, bound_set: BoundSet | None = None, values=None) -> "Trial":
        """The trial point ``x``; ``values`` are the bounds' values there if already computed."""
        f, jac = problem.residuals_and_jacobian(x)
        if bound_set is None:
            bound_set = BoundSet(problem.bounds, exact_norms=False)
        if values is None:
            values = bound_set.values(x)
        violations = bound_set.violations(values)
        merit = float(f @ f)
        if bound_set.m:
            merit += float(mu @ violations)
        return cls(x=x, f=f, jac=jac, violations=violations, merit=merit, values=values)

    def ratio(self, merit: float, predicted: float) -> float:
        """Actual over predicted reduction of the merit (``-inf`` if either is unusable)."""
        if not (math.isfinite(self.merit) and predicted > 0.0):
            return -np.inf
        return (merit - self.merit) / predicted
