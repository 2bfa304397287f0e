"""The front door: validate, dispatch by name, time, and build the Result."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from .model.problem import STATE_SIZE, Problem
from .model.result import Result, Status
from .model.starts import MAX_STARTS, start_points, starts_reason
from .numerics.failures import NUMERICAL_FAILURES, PROGRAMMING_ERRORS, is_arithmetic
from .numerics.rank import rank_test
from .numerics.tolerances import DIVERGED_RANGE_FACTOR, FEASIBILITY_RTOL
from .solvers import available_solvers, get_solver

__all__ = ["DISTINCT_RTOL", "MAX_STARTS", "solve", "anchor_of", "available_solvers", "best_result", "check_starts",
           "distinct_minima", "FEASIBILITY_RTOL"]


def resolve_options(solver, options: dict) -> tuple[np.ndarray | None, dict]:
    options = dict(options)
    x0 = options.pop("x0", None)
    unknown = sorted(set(options) - set(solver.defaults))
    if unknown:
        valid = ", ".join(["x0", *sorted(solver.defaults)])
        raise ValueError(f"solver {solver.name!r} has no option {', '.join(map(repr, unknown))}; valid: {valid}")
    merged = {**solver.defaults, **options}
    max_it = merged.get("max_iterations")
    if "max_iterations" in merged and (not isinstance(max_it, (int, np.integer)) or isinstance(max_it, bool)
                                       or max_it < 1):
        raise ValueError(f"solver {solver.name!r}: max_iterations must be a positive integer, got {max_it!r}")
    if x0 is not None:
        given = x0
        try:
            x0 = np.array(x0, dtype=float)
        except (ValueError, TypeError, OverflowError):  # "abc", a table, [1, "a", 2, 3]: not numbers
            x0 = None
        if x0 is None or x0.shape != (STATE_SIZE,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be 4 finite numbers [r_x, r_y, v_x, v_y], got {given!r}")
    return x0, merged


def solve(problem: Problem, solver: str = "gauss-newton", starts: int = 1, **options) -> Result:
    """Solve ``problem`` with the solver registered as ``solver``.

    Options are the solver's own (see its ``defaults``) plus ``x0`` (default ``problem.x0``).
    An unknown solver or option, or a Problem the solver cannot honour, raises ``ValueError``
    before solving; a numerical failure (:data:`constrained_tma.numerics.failures.NUMERICAL_FAILURES`)
    returns a Result with ``success == False`` and the exception in its detail; a programming
    error raises. ``extras["kernel"]`` names the implementation that ran (``Solver.kernel``).

    ``starts=K`` (an integer from 1 to :data:`MAX_STARTS`) solves from the first K starts of
    :func:`constrained_tma.model.starts.start_points` and returns the best Result (the least cost
    of the successes, else of all), with ``extras["starts"]``: how many ran, succeeded, the
    distinct minima among the successes (costs more than :data:`DISTINCT_RTOL` apart) and their
    costs, which start won, and the iterations of all; ``solve_time`` is the time of all of them
    and of the starts' unconstrained anchor.
    """
    if not isinstance(problem, Problem):
        raise ValueError(f"solve() needs a constrained_tma.Problem, got {type(problem).__name__}")
    count = check_starts(starts)
    impl = get_solver(solver)
    x0, merged = resolve_options(impl, options)
    impl.check(problem, merged)
    start = problem.x0 if x0 is None else x0
    if count == 1:
        return _solve_from(problem, solver, impl, start, merged)
    return _best_of(problem, solver, impl, start, merged, count)


DISTINCT_RTOL = 1e-6    # two successes whose costs differ by more than this (relative) are distinct minima


def check_starts(starts) -> int:
    """``starts`` as a count, or ``ValueError`` naming the value."""
    reason = starts_reason(starts)
    if reason:
        raise ValueError(f"starts = {starts!r}: {reason}")
    return int(starts)


def _solve_from(problem, solver, impl, start, merged) -> Result:
    """One solve from ``start`` (the front door's rules, :func:`make_result`)."""
    tic = time.perf_counter()
    try:
        outcome = impl.run(problem, np.array(start, dtype=float), merged)
    except PROGRAMMING_ERRORS:
        raise
    except NUMERICAL_FAILURES as exc:  # a numerical failure must not take a sweep down (constrained_tma.numerics.failures)
        elapsed = time.perf_counter() - tic
        status = Status.NUMERICAL_ERROR if is_arithmetic(exc) else Status.SOLVER_ERROR
        return make_result(problem, solver, np.array(start, dtype=float), status, 0, 0, elapsed,
                           {"detail": f"{type(exc).__name__}: {exc}", "kernel": impl.kernel(merged)}, examine=False)
    elapsed = time.perf_counter() - tic
    extras = outcome.extras if "kernel" in outcome.extras else {**outcome.extras, "kernel": impl.kernel(merged)}
    return make_result(problem, solver, outcome.x, outcome.status, outcome.iterations, outcome.evaluations,
                       elapsed, extras, cost=outcome.cost)


def distinct_minima(costs) -> list[float]:
    """The distinct values of ``costs`` (sorted), two being one where within :data:`DISTINCT_RTOL`
    (relative) of the least of its group."""
    out: list[float] = []
    for cost in sorted(c for c in costs if math.isfinite(c)):
        if not out or cost - out[-1] > DISTINCT_RTOL * max(abs(out[-1]), 1e-300):
            out.append(cost)
    return out


def anchor_of(problem, start) -> tuple[np.ndarray | None, float]:
    """The starts' anchor (:mod:`constrained_tma.model.starts`): the unconstrained ``gauss-newton``
    estimate from ``start`` where the Problem has constraints and it succeeds, else None; and the
    time it took (s)."""
    if not problem.constraints:
        return None, 0.0
    impl = get_solver("gauss-newton")
    free = _solve_from(problem.with_constraints(), "gauss-newton", impl, start, impl.defaults)
    return (free.x if free.success else None), free.solve_time


def best_result(results, anchor_time: float = 0.0) -> Result:
    """The best of one Problem's multi-start Results (:func:`solve`'s ``starts``), with
    ``extras["starts"]``; its ``solve_time`` is the solves' (each as ``solve`` measures it: the
    solver, not the Result's construction) and the anchor's."""
    succeeded = [k for k, r in enumerate(results) if r.success]
    pool = succeeded or [k for k, r in enumerate(results) if math.isfinite(r.cost)] or [0]
    best = min(pool, key=lambda k: results[k].cost)
    minima = distinct_minima(results[k].cost for k in succeeded)
    extras = {**results[best].extras, "starts": {
        "count": len(results), "succeeded": len(succeeded), "distinct": len(minima), "costs": minima,
        "best": best, "iterations": sum(r.iterations for r in results)}}
    elapsed = anchor_time + sum(r.solve_time for r in results)
    return dataclasses.replace(results[best], extras=extras, solve_time=elapsed)


def _best_of(problem, solver, impl, start, merged, count) -> Result:
    """The best of ``count`` solves from :func:`~constrained_tma.model.starts.start_points`."""
    anchor, anchor_time = anchor_of(problem, start)
    points = start_points(problem, count, x0=start, anchor=anchor)
    return best_result([_solve_from(problem, solver, impl, point, merged) for point in points], anchor_time)


def make_result(problem, solver, x, status, iterations, evaluations, elapsed, extras, cost=None,
            examine=True) -> Result:
    """The Result, with cost and violation recomputed from the Problem, and one set of rules for
    every solver, in this order:

    1. rank: where x is finite and the data and the constraints active at x do not determine
       the state (:func:`constrained_tma.numerics.rank.rank_test`), the status is RANK_DEFICIENT, whatever
       the solver said but SOLVER_ERROR (a library's refusal keeps its own word); a solver's
       NUMERICAL_ERROR at such a point (a singular step) is its symptom, and is replaced too.
       First, since it explains the others: a runaway along an undetermined direction, a
       bound the step could not hold. Not applied with ``examine=False`` (a solver that raised:
       x is its start, not where it failed);
    2. a success must have finite x and cost (else NUMERICAL_ERROR) and meet
       ``problem.max_violation(x) <= FEASIBILITY_RTOL`` (violations over each constraint's
       scale; else INFEASIBLE);
    3. an estimate that ran away (:func:`diverged`) is DIVERGED whatever the solver reported
       (but NUMERICAL_ERROR, SOLVER_ERROR and RANK_DEFICIENT).

    ``extras["violations"]`` gives each constraint's own, in its unit; ``extras["detail"]`` of a
    RANK_DEFICIENT Result the smallest scaled ``|R_jj|`` and the threshold (then the solver's
    own detail). ``cost``: ``problem.cost(x)`` when the solver has computed it from the Problem
    already (``Outcome.cost``: gauss-newton, from the residuals at its last iterate, computed
    with ``Problem.residuals``' arithmetic: bit for bit the same number); only used where x is
    finite."""
    x = np.array(x, dtype=float)
    extras = dict(extras)
    finite = all(map(math.isfinite, x.tolist()))
    values = None
    if finite:
        values = problem.constraint_values(x) if problem.constraints else None
        violations = problem.violations(x, values) if problem.constraints else None
        cost = problem.cost(x) if cost is None else float(cost)
        violation = problem.max_violation(x, violations)
        if problem.constraints:
            extras["violations"] = dict(zip((c.label for c in problem.constraints), violations.tolist()))
    else:
        cost, violation = float("nan"), float("nan")
    rank = rank_test(problem, x, values=values) if finite and examine and status is not Status.SOLVER_ERROR else None
    if rank is not None and rank.deficient:
        detail = extras.get("detail")
        extras["detail"] = rank.describe() + (f"; {solver}: {detail}" if detail else "")
        status = Status.RANK_DEFICIENT
    if status.success and not (finite and np.isfinite(cost)):
        status = Status.NUMERICAL_ERROR
    if status.success and not violation <= FEASIBILITY_RTOL:
        status = Status.INFEASIBLE
    if status not in _FAILED_BEFORE_DIVERGED and diverged(problem, x):
        extras.setdefault("detail", f"range {_range(problem, x):.3g} L from the middle sensor")
        status = Status.DIVERGED
    x.setflags(write=False)
    return Result(x=x, status=status, iterations=int(iterations), evaluations=int(evaluations),
                  cost=cost, max_violation=violation, solve_time=elapsed, solver=solver, extras=extras,
                  problem=problem)


# Statuses the runaway rule leaves alone: they say more than DIVERGED would.
_FAILED_BEFORE_DIVERGED = (Status.NUMERICAL_ERROR, Status.SOLVER_ERROR, Status.RANK_DEFICIENT)


def _range(problem: Problem, x) -> float:
    east, north = problem.sensors[0, 1].tolist()
    return math.hypot(float(x[0]) - east, float(x[1]) - north)


def diverged(problem: Problem, x) -> bool:
    """True when the estimate's range at t = 0 from the middle sensor exceeds
    ``DIVERGED_RANGE_FACTOR`` times that of the Problem's initial fix (and 1 L)."""
    return _range(problem, x) > DIVERGED_RANGE_FACTOR * max(_range(problem, problem.x0), 1.0)
