"""Stacks of same-shape problems for the Gauss-Newton loop (:mod:`.loop`), and its
results as Outcomes.

``gauss-newton`` solves every Problem with the one loop, alone (``ctma.solve``: a stack of one)
or with others of its shape (``ctma.solve_batch``: a stack of up to ``MAX_STACK``,
:func:`stack_key`). Each problem of a stack is solved on its own, by the same machine code, so a
problem's Result does not depend on what it is stacked with: ``solve_batch`` equals ``solve``
bit for bit.

A stack is held as arrays (:func:`pack`): times (B, N), delays (B, N, 2), the assumed sensors
(B, N, 3, 2), c (B,) and sigma (B, N, 2); per constraint its kind, and (B, m, ...) stacks of
``M`` (padded to 2 x 4 for ``linear``), ``c``, the angle's centre with its cosine and sine, the
bounds and scale. Any other functional (kind ``user``: a user-written one, a kind without a
compiled kernel, a subclass of ``BoundFunctional``) has no arrays: the loop calls back into its
Python methods, and the Result's ``extras["callbacks"]`` names those constraints.
"""

from __future__ import annotations

from contextlib import nullcontext

import numpy as np

from constrained_tma.model import residuals as residual_kernel
from constrained_tma.model.constraints import BoundFunctional
from constrained_tma.model.result import Status
from constrained_tma.numerics.tolerances import ON_BOUND_RTOL

from ..base import Outcome
from .kernels import BUILT_IN, KINDS, USER, user_functionals
from .loop import COUNTS, DETAIL, STATUS, solve_stack

__all__ = ["pack", "run", "stack_key"]

_STATUS = tuple(Status[name] for name in STATUS)


def _code(bound) -> int:
    """The functional's kind for the loop (an index into ``KINDS``): a built-in kind's, which has
    compiled kernels, else ``USER``, called back (a subclass of BoundFunctional may compute its
    own value and gradient, and a new kind has no kernel in the loop: their Python methods are
    called)."""
    q = bound.q
    built_in = type(q) is BoundFunctional and any(q.kind is kind for kind in BUILT_IN)
    return q.kind.code if built_in else USER


def callbacks(problem) -> list[str]:
    """The labels of the constraints the compiled loop evaluates by calling back into Python."""
    return [bound.label for bound in problem.bounds if _code(bound) == USER]


def stack_key(problem):
    """``(N, kinds)``: problems with equal keys can share a stack; ``None`` for a Problem with a
    user-written functional, which ``solve_batch`` solves on its own (through ``solve``, so that
    an exception of its callables fails its Result alone)."""
    kinds = tuple(KINDS[_code(bound)] for bound in problem.bounds)
    return None if "user" in kinds else (problem.samples, kinds)


def pack(problems, token: int = 0):
    """``(data, constraints)`` arrays of a stack (module docstring), as ``solve_stack`` reads them;
    ``token``: where the loop finds the user-written functionals (``user_functionals``)."""
    size, m = len(problems), len(problems[0].bounds)
    sigma = np.stack([p.delay_sigma for p in problems])
    sound_speed = np.array([p.sound_speed for p in problems], dtype=float)
    data = (np.stack([p.times for p in problems]), np.stack([p.delays for p in problems]),
            np.stack([p.sensors for p in problems]), sound_speed, sigma)
    kinds = np.array([_code(b) for b in problems[0].bounds], dtype=np.int64)
    matrix, offset = np.zeros((size, m, 2, 4)), np.zeros((size, m, 2))
    center, cos_c, sin_c, lower, upper, scale = (np.zeros((size, m)) for _ in range(6))
    for p, problem in enumerate(problems):
        for i, bound in enumerate(problem.bounds):
            lower[p, i], upper[p, i], scale[p, i] = bound.lower, bound.upper, bound.scale
            if kinds[i] == USER:
                continue
            q = bound.q
            rows = np.asarray(q.matrix, dtype=float)
            matrix[p, i, :rows.shape[0]] = rows
            offset[p, i, :rows.shape[0]] = np.asarray(q.offset, dtype=float)
            center[p, i], cos_c[p, i], sin_c[p, i] = q.center, q.cos_center, q.sin_center
    return data, (kinds, matrix, offset, center, cos_c, sin_c, lower, upper, scale, lower == upper, np.int64(token))


def run(problems, x0, options) -> list[Outcome]:
    """The Outcome of each problem (same :func:`stack_key`) from its start (x0: (B, 4))."""
    callbacks = any(_code(bound) == USER for bound in problems[0].bounds)
    with user_functionals(problems) if callbacks else nullcontext(0) as token:
        data, constraints = pack(problems, token)
        x, counts, lam, lam0, values, f, path = solve_stack(np.asarray(x0, dtype=float), data, constraints, options,
                                                      interpreted=options["kernel"] == "python")
    lower, upper, scale = constraints[6:9]
    with np.errstate(invalid="ignore"):     # q on a bound to ON_BOUND_RTOL of its scale
        on_bound = np.minimum(np.abs(values - lower), np.abs(values - upper)) <= ON_BOUND_RTOL * scale
    costs = np.matmul(f[:, None, :], f[:, :, None])[:, 0, 0]     # f @ f, the scalar @'s BLAS dot
    return [_outcome(problem, x[p], counts[p], lam[p], lam0[p], on_bound[p], costs[p], options, path[p])
            for p, problem in enumerate(problems)]


def _outcome(problem, x, counts, lam, lam0, on_bound, cost, options, path) -> Outcome:
    """The Outcome and extras of one problem from the loop's arrays."""
    count = dict(zip(COUNTS, counts.tolist()))
    labels = [b.label for b in problem.bounds]
    active = [label for label, on in zip(labels, on_bound.tolist()) if on]
    lam, lam0 = lam.tolist(), lam0.tolist()
    extras = {"kernel": options["kernel"], "lambda": max([0.0, *lam]), "lambdas": dict(zip(labels, lam)),
              "lambda_initial": dict(zip(labels, lam0)), "halvings": count["halvings"], "active": active,
              "bound_active": bool(active), "curvature_rows": count["curvature_rows"],
              "corrections": count["corrections"], "feasibility_step": bool(count["feasibility_step"]),
              "callbacks": callbacks(problem)}
    if count["detail"]:
        extras["detail"] = DETAIL[count["detail"]].format(max_halvings=options["max_halvings"])
    if options.get("record"):   # the compiled loop reads no clock: NaN times (docs/solvers.md, record)
        rows = path[:count["iterations"] + 1].copy()
        extras["history"] = {"x": rows, "time": np.full(rows.shape[0], np.nan)}
    return Outcome(x=x.copy(), status=_STATUS[count["status"]], iterations=count["iterations"],
                   evaluations=count["evaluations"], extras=extras, cost=float(cost))   # cost: problem.cost(x)


def warm_up(options) -> None:
    """Compile the loop and the residual kernel of ``Problem`` in this process, or load them from
    numba's cache: a pool's parent calls this before it starts its workers, so that on a
    machine's first run they find the machine code cached instead of each compiling it."""
    samples, m = 3, 1
    sensors = np.zeros((1, samples, 3, 2))
    sensors[..., 0] = [-1.0, 0.0, 1.0]
    data = (np.arange(samples, dtype=float)[None, :], np.zeros((1, samples, 2)), sensors,
            np.ones(1), np.ones((1, samples, 2)))
    matrix = np.zeros((1, m, 2, 4))
    matrix[0, 0, 0, 2] = matrix[0, 0, 1, 3] = 1.0      # speed
    lower = upper = np.ones((1, m))
    cons = (np.zeros(m, dtype=np.int64), matrix, np.zeros((1, m, 2)), np.zeros((1, m)), np.ones((1, m)),
            np.zeros((1, m)), lower, upper, np.ones((1, m)), lower == upper, np.int64(0))
    solve_stack(np.array([[5.0, 5.0, 0.0, 0.0]]), data, cons, options)
    residual_kernel.warm_up()
