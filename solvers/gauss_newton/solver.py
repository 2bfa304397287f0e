"""The paper's iterated least squares (section IV): Gauss-Newton with Householder QR.

Unconstrained (eqs. 4.5-4.7): at each iterate the weighted Jacobian J and residual f are
factored by Householder QR, ``J = Q U``; the search direction solves ``U g = -Q^T f`` by back
substitution (LAPACK ``trtrs``: no inverse, no normal equations); the step size z starts at 1
and is halved until the performance index decreases. Q is never formed: LAPACK's QR
factors the augmented matrix ``[J | f]``, whose R is ``[[U, Q^T f], [0, r]]`` (the reflectors
that triangularize J, applied to f as a fifth column), so U is ``R[:4, :4]``, the projected
right-hand side ``Q^T f`` is ``R[:4, 4]`` and its squared norm is the decrease the linear model
predicts for the full step (:mod:`constrained_tma.solvers.gauss_newton.loop`).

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
    Not in the paper; the maths is in :mod:`.rows`. The curvature rows add the
    positive-semidefinite part of the constraints' Lagrangian curvature in the tangent space
    of the rows present as extra least-squares rows (for speed one row, ``sqrt(mu / 2S) [0,
    0, t]``), so that step halving does not crawl along the curved bound; the correction
    moves each trial point of the halving back onto the rows' linearized values.

The paper's iteration
    ``slack="paper", curvature=False, second_order_correction=False, feasibility_step=False``. Successes of 61 (median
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
    Jacobian or constraint rows or a non-finite step (checked in the loop, so that no
    numerical failure raises), ``RANK_DEFICIENT`` (below).

Feasibility step (``feasibility_step``, default on; not in the paper)
    A successful solve ends with a Newton move onto the bounds it still violates (exact in one
    move for a norm bound), so that a SUCCESS meets its constraints to ``FEASIBLE_STEP_RTOL``
    (1e-12) of their scale instead of ``feas_rtol``; the maths is in :mod:`.rows`.

Rank
    At each iterate the relative rank test (``tolerances.RANK_RTOL_FACTOR``) runs on the
    factor's diagonal, the columns scaled to unit norm; where it fires on the weighted system
    the problem's own matrix (the data Jacobian and the gradients of the rows present, without
    the penalty's weights) is factored to confirm it, and a confirmed one ends the solve with
    ``RANK_DEFICIENT``: the data and the constraints do not determine the state (every sample
    at one time, for example).

One loop (``kernel``)
    The iteration exists once, in :mod:`.loop`, numba-compiled with LAPACK for the
    dense algebra (:mod:`constrained_tma.numerics.lapack`); it serves every Problem, a user-written functional by calling
    back into its Python callables. ``"compiled"`` (default) runs its machine code;
    ``"python"`` runs the same source by the Python interpreter (its helpers compiled), for
    stepping through with a debugger: the same numbers, much slower.

``iterations`` counts accepted Gauss-Newton steps; ``evaluations`` counts residual
evaluations (each trial point of the halving, plus the start). ``extras``: ``lambda`` (the
largest multiplier weight), ``lambdas`` (per label), ``lambda_initial`` (per label),
``halvings``, ``active`` (labels of the constraints on a bound at the end), ``bound_active``
(any), ``curvature_rows`` (iterations that used them), ``corrections``, ``feasibility_step``
(whether it moved x), ``kernel``; with ``record=True`` ``history`` (the start and each accepted
iterate, the last the returned x; no clock in compiled code, so its times are NaN: docs/solvers.md).
"""

from __future__ import annotations

import numpy as np

from ..base import Outcome, Solver
from . import batch as gauss_newton_batch

SLACKS = ("single-root", "paper")
KERNELS = ("compiled", "python")
_BOOLEANS = ("curvature", "second_order_correction", "feasibility_step", "record")


def _positive_number(name: str, value, minimum: float = 0.0, strict: bool = True) -> None:
    ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool) \
        and np.isfinite(value) and (value > minimum if strict else value >= minimum)
    if not ok:
        bound = f"> {minimum:g}" if strict else f">= {minimum:g}"
        raise ValueError(f"gauss-newton: {name} must be a finite number {bound}, got {value!r}")


def _one_of(name: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(f"gauss-newton: {name} must be one of {', '.join(map(repr, choices))}, got {value!r}")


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
        "feasibility_step": True,
        "kernel": "compiled",
        "record": False,
    }

    def check(self, problem, options) -> None:
        for key in ("rtol", "xtol", "feas_rtol", "lambda_init"):
            _positive_number(key, options[key])
        _positive_number("lambda_growth", options["lambda_growth"], 1.0, strict=False)
        _positive_number("lambda_cap", options["lambda_cap"], 1.0, strict=False)
        halvings = options["max_halvings"]
        if isinstance(halvings, bool) or not isinstance(halvings, (int, np.integer)) or halvings < 0:
            raise ValueError(f"gauss-newton: max_halvings must be an integer >= 0, got {halvings!r}")
        _one_of("slack", options["slack"], SLACKS)
        _one_of("kernel", options["kernel"], KERNELS)
        for key in _BOOLEANS:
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
        return gauss_newton_batch.run([problem], x0[None, :], options)[0]


# The paper's iteration (module docstring, "The paper's iteration"): eq. 4.9's slack, no curvature
# rows, no second-order correction, no feasibility step.
PAPER_OPTIONS = {"slack": "paper", "curvature": False, "second_order_correction": False, "feasibility_step": False}


class GaussNewtonPaper(GaussNewton):
    """``gauss-newton-paper``: the same loop with the paper's options as its defaults
    (:data:`PAPER_OPTIONS`), registered under its own name so that tables, figures and the claims
    show the paper's iteration beside the default; every option can still be set."""

    name = "gauss-newton-paper"
    defaults = {**GaussNewton.defaults, **PAPER_OPTIONS}


def warm_up() -> None:
    """Compile the loop (or load it from numba's cache) with the default options: see
    :func:`.batch.warm_up`."""
    gauss_newton_batch.warm_up(GaussNewton.defaults)
