"""``solve_batch``: many problems through the front door, Gauss-Newton compiled over stacks.

>>> results = solve_batch([case.modes["equality"] for case in cases])   # doctest: +SKIP

Validation is :func:`constrained_tma.solve`'s, for every problem before any is solved: the
solver name, the option names and values (``dispatch.resolve_options``, one set of options
for the whole batch, ``x0`` included), and the solver's ``check`` of the first Problem and
``check_problem`` of each other (the option checks once). Each Result is built by the front
door's own ``dispatch.make_result`` (cost and violation recomputed from the Problem, the same
status downgrades), so a Result of ``solve_batch`` is the Result of ``solve`` for that problem,
bit for bit, except for ``solve_time``.

What is stacked
    ``gauss-newton`` with its default ``kernel="compiled"``: the problems are grouped by shape
    (:func:`constrained_tma.solvers.gauss_newton.batch.stack_key`: the number of samples and the kinds of the
    built-in functionals, constraint by constraint), each group is cut into stacks of at most
    :data:`MAX_STACK` problems, and each stack is handed to the loop in one call
    (:mod:`constrained_tma.solvers.gauss_newton.loop`), which solves its problems one after the other with the
    machine code ``solve`` runs for one: what a problem is stacked with does not change its
    Result. The output keeps the input order.

What is solved one at a time (``ctma.solve``)
    Every problem of another solver, or of ``kernel="python"``; a Problem with a user-written
    functional (so that an exception of its callables fails its own Result alone). Should the
    loop raise a numerical failure (``failures.NUMERICAL_FAILURES``) on a stack, its problems
    are solved one at a time through ``solve``, by the same loop, so that the front door turns
    the failure into the failed Result of the problem that raised it; a programming error
    raises.

``solve_time``
    For a stacked problem: the wall time of its stack's call (packing the arrays, the compiled
    loop, reading the outcomes; not building the Results) divided by the number of problems in
    the stack, i.e. the batch's cost per problem, not that problem's own. A problem solved one
    at a time keeps the time ``solve`` measured for it.
"""

from __future__ import annotations

import time

import numpy as np

from .dispatch import best_result, check_starts, make_result, resolve_options, solve
from .model.problem import Problem
from .model.result import Result
from .model.starts import start_points
from .numerics.failures import NUMERICAL_FAILURES, PROGRAMMING_ERRORS
from .solvers import get_solver

__all__ = ["solve_batch", "MAX_STACK"]

# Problems per stack (one call of the compiled loop): the call's overhead (packing the arrays,
# about 5 us per problem, and one dispatch) is per problem already at a few hundred, so the
# cap only bounds the packed arrays' memory (about 7 KB per problem at N = 100).
MAX_STACK = 1000


def solve_batch(problems, solver: str = "gauss-newton", starts: int = 1, **options) -> list[Result]:
    """Solve each Problem of ``problems`` with ``solver`` and the same ``options``.

    Same validation and Results as :func:`constrained_tma.solve` (module docstring); for
    ``gauss-newton`` same-shape problems are solved by one call of the compiled loop, with per
    problem the Result of ``solve`` (but ``solve_time``). ``starts=K``: each Problem's best of K
    starts, as ``solve(problem, solver, starts=K)`` gives it; for ``gauss-newton`` every start of
    every problem (and the starts' unconstrained anchors) in the same stacks. Returns the Results
    in the order of ``problems``.
    """
    problems = list(problems)
    for problem in problems:
        if not isinstance(problem, Problem):
            raise ValueError(f"solve_batch() needs constrained_tma.Problem objects, got {type(problem).__name__}")
    count = check_starts(starts)
    impl = get_solver(solver)
    x0, merged = resolve_options(impl, options)
    for k, problem in enumerate(problems):
        (impl.check_problem if k else impl.check)(problem, merged)
    if solver != "gauss-newton" or merged["kernel"] != "compiled":
        return [solve(problem, solver, starts=count, **options) for problem in problems]
    if count > 1:
        return _best_of_batch(problems, count, x0, merged, options)
    return _batched(problems, [problem.x0 if x0 is None else x0 for problem in problems], merged, options)


def _batched(problems, x0s, merged, options) -> list[Result]:
    """gauss-newton's Result of each ``problems[k]`` from ``x0s[k]``, same-shape problems stacked."""
    from .solvers.gauss_newton import batch as gauss_newton_batch  # numba's import, once a batch is solved

    results: list[Result | None] = [None] * len(problems)
    groups: dict = {}
    for k, problem in enumerate(problems):
        key = gauss_newton_batch.stack_key(problem)
        if key is None:
            results[k] = solve(problem, "gauss-newton", **{**options, "x0": x0s[k]})
        else:
            groups.setdefault(key, []).append(k)
    for members in groups.values():
        for first in range(0, len(members), MAX_STACK):
            _solve_stack(problems, members[first:first + MAX_STACK], x0s, merged, options, results)
    return results


def _best_of_batch(problems, count, x0, merged, options) -> list[Result]:
    """Each Problem's best of ``count`` starts (``solve``'s ``starts``), every start in the stacks."""
    fixes = [problem.x0 if x0 is None else x0 for problem in problems]
    bounded = [k for k, problem in enumerate(problems) if problem.constraints]
    free = _batched([problems[k].with_constraints() for k in bounded], [fixes[k] for k in bounded],
                    get_solver("gauss-newton").defaults, {})
    anchors = {k: ((r.x if r.success else None), r.solve_time) for k, r in zip(bounded, free)}
    flat, owner = [], []
    for k, problem in enumerate(problems):
        for point in start_points(problem, count, x0=fixes[k], anchor=anchors.get(k, (None, 0.0))[0]):
            flat.append(point)
            owner.append(k)
    solved = _batched([problems[k] for k in owner], flat, merged, options)
    by_problem: list[list[Result]] = [[] for _ in problems]
    for k, result in zip(owner, solved):
        by_problem[k].append(result)
    return [best_result(results, anchors.get(k, (None, 0.0))[1]) for k, results in enumerate(by_problem)]


def _solve_stack(problems, stack, x0s, merged, options, results) -> None:
    """Solve ``problems[k] for k in stack`` from ``x0s[k]`` by one call of the compiled loop into ``results``."""
    from .solvers.gauss_newton import batch as gauss_newton_batch

    batch = [problems[k] for k in stack]
    starts = np.array([x0s[k] for k in stack], dtype=float)
    tic = time.perf_counter()
    try:
        outcomes = gauss_newton_batch.run(batch, starts, merged)
    except PROGRAMMING_ERRORS:
        raise
    except NUMERICAL_FAILURES:      # the problem that raised fails alone (module docstring)
        for k, problem in zip(stack, batch):
            results[k] = solve(problem, "gauss-newton", **{**options, "x0": x0s[k]})
        return
    elapsed = (time.perf_counter() - tic) / len(batch)
    for k, problem, outcome in zip(stack, batch, outcomes):
        results[k] = make_result(problem, "gauss-newton", outcome.x, outcome.status, outcome.iterations,
                                 outcome.evaluations, elapsed, outcome.extras, cost=outcome.cost)
