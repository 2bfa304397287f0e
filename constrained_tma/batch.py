"""``solve_batch``: many problems through the front door, Gauss-Newton vectorized over a stack.

>>> results = solve_batch([case.modes["equality"] for case in cases])   # doctest: +SKIP

Validation is :func:`constrained_tma.solve`'s, for every problem before any is solved: the
solver name, the option names and values (``dispatch._resolve_options``, one set of options
for the whole batch, ``x0`` included), and the solver's ``check`` of the first Problem and
``check_problem`` of each other (the option checks once). Each Result
is built by the front door's own ``dispatch._result`` (cost and violation recomputed from the
Problem, the same status downgrades), so a Result of ``solve_batch`` is the Result of
``solve`` for that problem, except for ``solve_time``.

What is stacked
    ``gauss-newton`` only: the problems are grouped by shape (:func:`solvers.gauss_newton_batch.stack_key`:
    the number of samples and the kinds of the built-in functionals, constraint by constraint),
    each group is cut into stacks of at most :data:`MAX_STACK` problems, and each stack runs one
    vectorized iteration (:mod:`solvers.gauss_newton_batch`), which reproduces the scalar
    iteration bit for bit per problem. The output keeps the input order.

What is solved one at a time (``ctma.solve``)
    Every problem of another solver; a Problem with a user-written functional (it has no
    stacked form); and a problem for which the vectorized iteration returns ``None`` (none
    does today: the scalar loop's numerical failures are statuses, which the stacked loop
    reproduces; see :mod:`solvers.gauss_newton_batch`). Should the vectorized iteration itself
    raise, its stack is solved one at a time, with a ``RuntimeWarning``.

``solve_time``
    For a stacked problem: the wall time of its stack's iteration (residuals, QR, line search,
    everything but building the Results) divided by the number of problems in the stack, i.e.
    the batch's cost per problem, not that problem's own. A problem solved one at a time keeps
    the time ``solve`` measured for it.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from .dispatch import _resolve_options, _result, solve
from .problem import Problem
from .result import Result
from .solvers import get_solver

__all__ = ["solve_batch", "MAX_STACK"]

# Problems per stack: large enough that the per-iteration Python overhead is shared by many
# problems, small enough that a stack's arrays (B x 2N x 4 Jacobians) stay near the cache.
# Measured on fig8 problems (N = 100, unconstrained and equality alternating; CPU time):
# 10,000 problems at 500 / 1,000 / 2,500 / 5,000 per stack gave 3,520 / 3,640 / 3,310 / 3,220
# problems/s; 2,000 problems at 100 / 200 / 500 / 1,000 gave 2,800 / 3,200 / 3,600 / 3,900.
MAX_STACK = 1000


def solve_batch(problems, solver: str = "gauss-newton", **options) -> list[Result]:
    """Solve each Problem of ``problems`` with ``solver`` and the same ``options``.

    Same validation and Results as :func:`constrained_tma.solve` (module docstring); for
    ``gauss-newton`` same-shape problems are solved by one vectorized iteration, with per
    problem the x, status, iterations and evaluations of ``solve``. Returns the Results in the
    order of ``problems``.
    """
    problems = list(problems)
    for problem in problems:
        if not isinstance(problem, Problem):
            raise ValueError(f"solve_batch() needs constrained_tma.Problem objects, got {type(problem).__name__}")
    impl = get_solver(solver)
    x0, merged = _resolve_options(impl, options)
    for k, problem in enumerate(problems):
        (impl.check_problem if k else impl.check)(problem, merged)
    if solver != "gauss-newton":
        return [solve(problem, solver, **options) for problem in problems]

    from .solvers import gauss_newton_batch  # scipy and the loop, only once a batch is solved

    results: list[Result | None] = [None] * len(problems)
    groups: dict = {}
    for k, problem in enumerate(problems):
        key = gauss_newton_batch.stack_key(problem)
        if key is None:
            results[k] = solve(problem, solver, **options)
        else:
            groups.setdefault(key, []).append(k)
    for members in groups.values():
        for first in range(0, len(members), MAX_STACK):
            stack = members[first:first + MAX_STACK]
            _solve_stack(problems, stack, x0, merged, options, results)
    return results


def _solve_stack(problems, stack, x0, merged, options, results) -> None:
    """Solve ``problems[k] for k in stack`` by one vectorized iteration into ``results``."""
    from .solvers import gauss_newton_batch

    batch = [problems[k] for k in stack]
    starts = np.array([problem.x0 if x0 is None else x0 for problem in batch], dtype=float)
    tic = time.perf_counter()
    try:
        outcomes = gauss_newton_batch.run(batch, starts, merged)
    except Exception as exc:  # a fault of the vectorized loop must not lose the batch
        warnings.warn(f"solve_batch: the vectorized Gauss-Newton failed ({type(exc).__name__}: {exc}); "
                      f"solving its {len(batch)} problems one at a time", RuntimeWarning, stacklevel=3)
        outcomes = [None] * len(batch)
    elapsed = (time.perf_counter() - tic) / len(batch)
    for k, problem, outcome in zip(stack, batch, outcomes):
        if outcome is None:
            results[k] = solve(problem, "gauss-newton", **options)
        else:   # outcome.cost: f @ f of the stacked residuals at x, bit for bit problem.cost(x)
            results[k] = _result(problem, "gauss-newton", outcome.x, outcome.status, outcome.iterations,
                                 outcome.evaluations, elapsed, outcome.extras, cost=outcome.cost)
