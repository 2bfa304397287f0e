"""The tracking problem as a CasADi nonlinear program solved by IPOPT (``ipopt``).

The NLP is the least-squares problem of eq. (4.2) under the bounds of eq. (4.8), every bound of
``problem.bounds`` written as smooth rows (:mod:`constrained_tma.solvers.bound_forms`)::

    minimize    PI(x) = sum_n f_n(x)^2    with f = (tau_measured - tau_model(x)) / sigma, eq. (4.3)
    subject to  lbg <= g(x) <= ubg        g: the rows of every bound, stacked in bound order

with the residuals of :meth:`constrained_tma.Problem.residuals` (same ordering, same assumed
sensors). Rows per bound (``s`` its feasibility scale, all rows dimensionless): a norm
(speed, range) ``|u|^2 / s^2`` with squared bounds, a lower bound ``<= 0`` passed as
``-inf`` (``|u|^2 >= 0`` always holds, and a barrier term there would hold an interior
solution off the data optimum); a linear one (offset) ``u / s``; an angle (course, bearing)
as the wedge of two linear inequalities in u for an arc up to 180 deg, ``e_lo x u = 0`` and
``e_lo . u >= 0`` for an equality, the relative angle ``atan2`` about the arc's centre for a
wider arc, no row for the full circle. An equality row has ``lbg == ubg``, which IPOPT treats
as an equality constraint. These are the forms of the functionals' kinds
(:mod:`constrained_tma.model.functionals`); a functional without one (a user-written one) has
no symbolic form: :meth:`Ipopt.check` refuses such a Problem.

Singular points
    The norm rows ``|u|^2`` and the wedge and ray rows are smooth everywhere, so the initial
    fix (v = 0) needs no special case for speed or course; but the gradient of ``|u|^2``
    vanishes at ``u = 0``: when the start violates a lower speed bound (including the
    equality), the linearized constraint is inconsistent, IPOPT regularizes its KKT matrix
    for many iterations, and where the problem has several local minima it may reach
    another one than gauss-newton and scipy-slsqp (whose first step is the unconstrained
    Gauss-Newton step). Phase one (below) leaves such a lower side out until the iterate
    has left ``u = 0``. The arc row (arcs wider than 180 deg) is singular at ``u = 0``: a
    start there is nudged by 0.1 L of the window-scaled state toward the arc's centre
    (:func:`~constrained_tma.solvers.bound_forms.nudge_off_singular`, e.g. course: a velocity
    of 0.1 L / T_w along the centre); no other start is changed.

Build once, solve many
    One symbolic NLP and IPOPT instance per number of samples, form of every bound and
    baked option set; the data and every number of a bound enter per solve
    (:mod:`constrained_tma.solvers.ipopt.nlp`, which documents the cache key and the
    parameter vector). :func:`build_count` and :func:`clear_cache` are re-exported here.

Scaling
    The decision variable is the window-scaled state ``z = [r_x(0), r_y(0), v_x T_w, v_y T_w]``
    (:mod:`constrained_tma.solvers.ipopt.nlp`); undone on return.

Tolerance (option ``tol``, IPOPT's ``tol``)
    Default 1e-10 rather than IPOPT's 1e-8. IPOPT scales the cost by its gradient at x0,
    which is large far from the optimum; an interior solution is then held off the data
    optimum by the final barrier term, by up to ~1e-6 relative on noise-free straight-array
    problems at 1e-8 (~1e-9 at 1e-10, for a few more iterations). Where the cost is scaled
    less (phase two, which starts at the optimum) 1e-10 is below the residuals' round-off;
    those instances stop at the floor (Phase one).

Hessian (option ``hessian``)
    ``"gauss-newton"`` (default): ``sigma_f 2 J^T J + sum_i lambda_i Hess g_i`` -- the
    Gauss-Newton Hessian of the cost plus the exact Hessian of the rows times their
    multipliers (constant ``2 M^T M / s^2`` for a norm, zero for the linear rows), except the
    arc rows (arcs wider than 180 deg), whose atan2 curvature is indefinite for either sign of
    the multiplier and is left out (with it IPOPT ran off to a stationary point at infinity
    from the fix on three of four catalogue cases); supplied as nlpsol's ``hess_lag``
    Function ``(x, p, lam_f, lam_g) -> triu(H)``. Without the residuals' curvature IPOPT
    (which has no trust region) can take ever longer steps along a flat direction of the
    cost toward a stationary point at infinity (range or speed ~1e13 or more, seen with a
    bearing arc 2 deg off the data): a solve that ends with the window-scaled state beyond
    :data:`RUN_OFF` (1e3) times the start's is repeated with the exact Hessian from x0
    (``extras["fallback"]`` says so; iterations and counts add up).
    ``"exact"``: CasADi's exact Hessian of the Lagrangian. Far from the optimum it is
    indefinite, and IPOPT's inertia-corrected steps cross the array axis to the (equally
    zero-residual) mirror solution, or, with the known side as a constraint, stop on the
    axis at a constrained stationary point (cost ~3e8 on figure 7a): at 13 of 61 figure-7a
    equality points with the known side, where the Gauss-Newton Hessian reaches the best
    solver's cost at all 61 (tests/test_ipopt.py; the mirrors are pinned in
    tests/test_scipy_solvers.py, ``KNOWN``).

Phase one (option ``phase_one``, default True)
    At a start where ``u = 0`` (the fix: v = 0) a lower side of a norm row (speed above
    ``S_min > 0``, including the equality) has a zero gradient and an inconsistent
    linearization, and a course wedge, half-plane or ray sits at its apex, a stationary
    point of the rows (the cost rises along every feasible velocity when the data's course
    is outside the arc: IPOPT stopped there, v ~ 1e-13, at 2800 times the optimal cost).
    With ``phase_one`` IPOPT first solves the problem without those rows (their sides set
    to ``-inf``/``inf``; same NLP, same start), then the full problem from that
    solution; ``iterations`` and the evaluation counts add both, ``extras`` says how many
    iterations were phase one. ``max_iterations`` bounds each phase; when phase one
    reaches it, its point is returned as MAX_ITERATIONS. On the 61 figure-7a equality points
    from the fix, without phase one, the exact Hessian missed the best solver's cost at 44
    (25 mirrors, 19 higher local minima up to 25 % above, f < 0.6), the Gauss-Newton Hessian
    at 4 (mirrors); with the known side at 22 and 5; with phase one and the Gauss-Newton
    Hessian at none, with or without the known side. Phase one runs at ``tol /``
    :data:`PHASE_ONE_TOL_FACTOR` (10) on its own instance (which also decreases the barrier
    parameter sooner: :mod:`~constrained_tma.solvers.ipopt.nlp`, "Phase one's barrier"),
    and when it converges (``Solve_Succeeded``) to a point whose rows, the left-out sides included, are within
    ``tol`` of their limits, that point is the result and phase two is skipped
    (``extras["phase_two"]`` says so): a local minimum of the relaxed problem that is feasible
    for the full one is a local minimum of the full one, the upper side of the equality being
    active there, and the extra digit of phase one keeps its barrier slack (~5e-11 of S^2 at
    ``tol``, 1.5e-9 relative in cost on fig6; ~5e-12 at ``tol / 10``) within the 1e-9 of the
    full solve. Otherwise phase two starts next to the optimum and runs on its own instance of
    the NLP, which stops at the round-off floor instead of spending IPOPT's 15 "acceptable"
    iterations there (as does the NLP without rows; :mod:`~constrained_tma.solvers.ipopt.nlp`,
    "Stopping at the round-off floor"). Fig6 equality: 31 -> 11 median iterations (phase two
    skipped at every point, the equality's upper side active; 22 with the floor stop alone,
    16 with phase one at tol / 10 but IPOPT's barrier_tol_factor); fig7 equality 23 -> 15
    (phase two still needed at the low frequencies, where phase one ends below S*). Without a degenerate row at the
    start there is one solve, as before. Should the full
    problem fail from phase one's point (seen before the floor stop at the lowest noise level
    of the ``crlb`` scenario, delay std 1e-7 s: 80 of 100 equality runs ran out of iterations
    there; run 0 now ends at the floor, 2.5e-9 relative lower in cost), it is solved once more
    in one phase from x0, and that result is kept if it succeeds (``extras["fallback"]`` says
    so; counts add up). Phase two gets at most :data:`PHASE_TWO_MAX_ITERATIONS` (50) of
    ``max_iterations``: where it converges it takes under 30 (181 equality solves of crlb, fig6,
    fig7 with and without the known side and fig8: all but one under 30, one 124), while at the
    low crlb noise levels a third of the runs still crawled to the 200-iteration limit before
    the one-phase retry converged in ~15. On 60 crlb equality runs (delay std 1e-7, 1e-6,
    1e-5 s) the budget of 50 left every cost and the mirror count (0) as they were and took
    0.56 of the time (largest run 241 -> 91 iterations).

Bound relaxation
    IPOPT relaxes every inequality by ``bound_relax_factor`` (1e-8) of its bound, so an
    active row ends ~1e-8 outside it: on the noise-free straight arrays, whose costs are
    steep in the bound, that is 1e-7 of the cost, and the known side ``offset_at(0) >= 0``
    ended at -1e-8 L (a "mirror" by the sign). The relaxation is switched off
    (``bound_relax_factor = 0``); variable bounds, which it is meant for, are none here.

Status
    ``nlpsol`` does not raise when IPOPT fails; ``stats()["return_status"]`` is mapped through
    :data:`IPOPT_STATUS` (fallback ``SOLVER_ERROR``). ``Solved_To_Acceptable_Level`` (IPOPT met
    its looser ``acceptable_tol`` for 15 consecutive iterations, but not ``tol``) counts as
    SUCCESS, as it does for CasADi (``stats()["success"]`` is true); the front door still
    refuses an infeasible point, and ``extras["detail"]`` says which level was reached.
    The status is the last phase's. ``Search_Direction_Becomes_Too_Small`` (STALLED) counts
    as SUCCESS when the last iterate's scaled dual infeasibility is within IPOPT's
    ``acceptable_tol`` (1e-6) and its primal infeasibility within 1e-8: seen after phase one,
    whose solution starts phase two next to the optimum, where IPOPT's dual infeasibility
    stalls at round-off (~4e-9) above ``tol`` and the step shrinks to 1e-14.

| quantity      | what it counts                                                                  |
|---------------|------------------------------------------------------------------------------------|
| iterations    | IPOPT iterations ``stats()["iter_count"]``; ``max_iterations`` is ``ipopt.max_iter`` |
| evaluations   | cost evaluations ``stats()["n_call_nlp_f"]``, line-search trials included          |

``extras`` holds ``return_status``; ``lam_g``, each constraint's multiplier by label in its
own unit: ``lam`` of the Lagrangian ``PI + lam q`` (CasADi's sign: positive when an upper
side is active, negative for a lower side; ``-lam`` is the optimal cost's sensitivity to the
active bound), the rows' multipliers projected on ``grad q``, NaN at a singular point of q;
``phase_one_iterations``; ``fallback`` when the exact Hessian took over; every ``n_call_*``
count, and CasADi's own timing ``t_wall_total`` / ``t_proc_total`` and per-function
``t_wall_nlp_*`` (seconds), summed over the solves; with ``record=True``, ``history``: x0 and
the iterate after each IPOPT iteration of every solve of the run, in order (:mod:`.record`).
"""

from __future__ import annotations

import math

import numpy as np

from constrained_tma.model.result import Status

from .. import bound_forms as forms
from ..base import History, Outcome, Solver, check_record
from . import record
from .nlp import (_instance, _rows, build_count, clear_cache, column_scale, compile_requested, parameters,  # noqa: F401
                  row_limits, structure)

HESSIANS = ("exact", "gauss-newton")
# A Gauss-Newton solve whose window-scaled state ends beyond this many times the start's ran off
# to a stationary point at infinity (module docstring, Hessian) and is repeated with "exact".
RUN_OFF = 1e3
# Phase two's iteration budget (module docstring, Phase one): past it, one phase from x0.
PHASE_TWO_MAX_ITERATIONS = 50
# "Search_Direction_Becomes_Too_Small" counts as converged at a last iterate within these
# (IPOPT's acceptable_tol, and its primal infeasibility on the dimensionless rows).
ACCEPTABLE_DUAL, ACCEPTABLE_PRIMAL = 1e-6, 1e-8
# Phase one runs at tol / PHASE_ONE_TOL_FACTOR (module docstring, Phase one).
PHASE_ONE_TOL_FACTOR = 10.0

# IPOPT's ApplicationReturnStatus as CasADi reports it -> Status; anything else is SOLVER_ERROR.
IPOPT_STATUS: dict[str, Status] = {
    "Solve_Succeeded": Status.SUCCESS,
    "Solved_To_Acceptable_Level": Status.SUCCESS,
    "Maximum_Iterations_Exceeded": Status.MAX_ITERATIONS,
    "Infeasible_Problem_Detected": Status.INFEASIBLE,
    # Restoration could not find a less infeasible point, or the step vanished: no progress.
    "Restoration_Failed": Status.STALLED,
    "Search_Direction_Becomes_Too_Small": Status.STALLED,
    "Feasible_Point_Found": Status.STALLED,
    "Error_In_Step_Computation": Status.NUMERICAL_ERROR,
    "Invalid_Number_Detected": Status.NUMERICAL_ERROR,
    "Diverging_Iterates": Status.NUMERICAL_ERROR,
}

def multipliers(problem, x, lam_g) -> dict[str, float]:
    """Each constraint's multiplier in its own unit: ``sum_rows lam_r (grad g_r . grad q) / |grad q|^2``.

    On the boundary every active row's gradient is parallel to ``grad q``, so this is the
    multiplier of q itself (``grad PI + lam grad q = 0``); NaN where ``grad q`` is not
    defined (a singular point of q).
    """
    rows = forms.NumericRows(problem)
    jac = rows.jacobian(np.asarray(x, dtype=float))
    out, at = {}, 0
    for bound, *_, n in rows.items:
        grad_q = np.asarray(bound.q.gradient(x), dtype=float)
        norm2 = float(grad_q @ grad_q)
        if n == 0:
            out[bound.label] = 0.0
        elif not (math.isfinite(norm2) and norm2 > 0.0):
            out[bound.label] = math.nan
        else:
            out[bound.label] = float(lam_g[at: at + n] @ (jac[at: at + n] @ grad_q)) / norm2
        at += n
    return out


def _iteration_limit(solver: str, value) -> None:
    """``max_iterations`` (IPOPT's ``max_iter``) must be an integer >= 1 (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{solver}: max_iterations must be an integer >= 1, got {value!r}")


class Ipopt(Solver):
    """IPOPT through CasADi ``nlpsol``; see the module docstring."""

    name = "ipopt"
    defaults = {
        "max_iterations": 200,  # ipopt.max_iter (IPOPT's own default is 3000); converges in ~20-30 here
        "tol": 1e-10,           # ipopt.tol (IPOPT: 1e-8); see "Tolerance" in the module docstring
        "hessian": "gauss-newton",  # or "exact"; see "Hessian" in the module docstring
        "phase_one": True,      # first solve without the singular lower norm sides (module docstring)
        "record": False,        # extras["history"]: x0 and each iterate of every phase (module docstring)
    }

    def check(self, problem, options) -> None:
        _iteration_limit(self.name, options["max_iterations"])
        if options["hessian"] not in HESSIANS:
            raise ValueError(f"ipopt: hessian must be one of {', '.join(map(repr, HESSIANS))}, "
                             f"got {options['hessian']!r}")
        tol = options["tol"]
        if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not (np.isfinite(tol) and tol > 0):
            raise ValueError(f"ipopt: tol must be a positive number, got {tol!r}")
        if not isinstance(options["phase_one"], bool):
            raise ValueError(f"ipopt: phase_one must be True or False, got {options['phase_one']!r}")
        check_record("ipopt", options["record"])
        for bound in problem.bounds:
            if forms.form_of(bound) is None:
                raise ValueError(
                    f"ipopt: constraint {bound.label!r} has a user-written functional ({bound.q.name!r}) "
                    "without a symbolic form; ipopt needs the built-in functionals (speed, course, "
                    "range_at, bearing_at, offset_at). Use a solver that takes value/gradient callables, "
                    "e.g. 'scipy-slsqp' or 'gauss-newton'.")

    def kernel(self, options) -> str:
        """The kernel asked for (``run`` records the one that ran: ``casadi-sx`` if compiling failed)."""
        return "casadi-c" if compile_requested() else "casadi-sx"

    def run(self, problem, x0, options) -> Outcome:
        history = History(x0) if options["record"] else None   # every solve's iterates, in order
        outcome = _phases(problem, x0, options, history)
        if options["hessian"] == "gauss-newton" and _ran_off(problem, x0, outcome.x):
            # A stationary point at infinity of the Gauss-Newton model (module docstring,
            # Hessian): the exact Hessian's curvature keeps IPOPT in range; counts add up.
            outcome = _after(outcome, _phases(problem, x0, {**options, "hessian": "exact"}, history),
                             f"gauss-newton Hessian ran off ({outcome.extras['return_status']}, "
                             f"{outcome.iterations} iterations); exact Hessian from x0")
        if not outcome.status.success and outcome.extras.get("phases") == 2:
            # The full problem failed from phase one's point (seen at the lowest noise level of
            # the crlb scenario: 80 of 100 equality runs ran out of iterations there, while one
            # phase from x0 converges in ~14): one phase from x0, kept if it succeeds.
            retry = _phases(problem, x0, {**options, "phase_one": False}, history)
            outcome = (_after(outcome, retry, f"after phase one: {outcome.extras['return_status']}; one phase from x0")
                       if retry.status.success else _after(retry, outcome, None))
        if history is not None:
            outcome.extras["history"] = history.arrays(outcome.x)
        return outcome


def _after(first: Outcome, second: Outcome, fallback: str | None) -> Outcome:
    """``second`` with the counts of ``first`` (a discarded attempt) added; ``fallback`` says why."""
    for key, value in first.extras.items():
        if key.startswith(("n_call_", "t_wall_", "t_proc_")):
            second.extras[key] = second.extras.get(key, 0) + value
    if fallback:
        second.extras["fallback"] = fallback
    second.iterations += first.iterations
    second.evaluations = int(second.extras.get("n_call_nlp_f", 0))
    return second


def _ran_off(problem, x0, x) -> bool:
    """True when the window-scaled state is not finite or beyond RUN_OFF times the start's."""
    scale = column_scale(problem)
    z, z0 = x * scale, np.asarray(x0) * scale
    return not np.all(np.isfinite(z)) or float(np.linalg.norm(z)) > RUN_OFF * max(1.0, float(np.linalg.norm(z0)))


def _phases(problem, x0, options, history=None) -> Outcome:
    """Phase one (if any, on the NLP's instance at tol / 10) and the full problem (module
    docstring): in one phase on the NLP's instance, or as phase two, unless skipped, on the
    instance that stops at the round-off floor."""
    shape = structure(problem)
    scale = column_scale(problem)
    z0 = forms.nudge_off_singular(problem, x0 * scale, scale)
    p = parameters(problem)
    lbg, ubg = row_limits(problem)
    # Without rows the NLP stops at its round-off floor (module docstring, Stopping at the floor).
    solver, lock, kernel = _instance(problem.samples, shape, options, floor=not lbg.size)
    relaxed = _phase_one_limits(problem, shape, x0, lbg, ubg) if options["phase_one"] else None
    calls: dict[str, int] = {}
    iterations = phase_one = 0
    with lock:  # one nlpsol memory: keep a solve and its stats together across threads
        if relaxed is not None:
            # At tol / 10 (its own instance), so that a solution which meets the left-out sides
            # is the full problem's to 1e-9 relative in cost (module docstring, Phase one).
            tight, tight_lock, _ = _instance(problem.samples, shape,
                                          {**options, "tol": options["tol"] / PHASE_ONE_TOL_FACTOR}, phase_one=True)
            with tight_lock:   # a phase-one instance is never another solve's outer lock: no cycle
                first = record.solve(tight, history, scale, x0=z0, p=p, lbg=relaxed[0], ubg=relaxed[1])
                stats = tight.stats()
            iterations, calls = int(stats.get("iter_count", 0)), _calls(stats)
            z1 = np.array(first["x"], dtype=float).ravel()
            if np.all(np.isfinite(z1)):
                z0 = z1
        skip = relaxed is not None and _meets_rows(first, stats, lbg, ubg, options["tol"])
        if relaxed is not None and (skip or stats.get("return_status") == "Maximum_Iterations_Exceeded"):
            solution, calls = first, {}      # phase one's point solves the full problem, or the budget ran out
            phase_one, iterations = iterations, 0
        elif relaxed is not None:   # phase two: from next to the optimum, stops at the floor
            phase_one = iterations
            budget = {**options, "max_iterations": min(options["max_iterations"], PHASE_TWO_MAX_ITERATIONS)}
            second, second_lock, _ = _instance(problem.samples, shape, budget, floor=True)
            with second_lock:
                solution = record.solve(second, history, scale, x0=z0, p=p, lbg=lbg, ubg=ubg)
                stats = second.stats()
        else:
            rows = {"lbg": lbg, "ubg": ubg} if lbg.size else {}
            solution = record.solve(solver, history, scale, x0=z0, p=p, **rows)
            stats = solver.stats()
    x = np.array(solution["x"], dtype=float).ravel() / scale
    return_status = stats.get("return_status", "unknown")
    status = IPOPT_STATUS.get(return_status, Status.SOLVER_ERROR)
    extras = {"return_status": return_status, "kernel": kernel, "phase_one_iterations": phase_one,
              "phases": 2 if relaxed is not None and solution is not first else 1}
    if relaxed is not None and skip:
        extras["phase_two"] = "skipped: phase one's solution meets the rows it left out"
    if return_status != "Solve_Succeeded":
        extras["detail"] = f"IPOPT: {return_status}"
    if return_status == "Search_Direction_Becomes_Too_Small" and _acceptable(stats):
        status = Status.SUCCESS   # the step vanished at a point IPOPT would accept (module docstring)
        extras["detail"] += " at an acceptable point"
    if problem.bounds and np.all(np.isfinite(x)):
        with np.errstate(invalid="ignore", divide="ignore"):
            extras["lam_g"] = multipliers(problem, x, np.array(solution["lam_g"], dtype=float).ravel())
            # In the certificate's convention (L = PI / 2 + sum nu q): half of PI's multiplier.
            extras["multipliers"] = {label: 0.5 * value for label, value in extras["lam_g"].items()}
    extras.update({k: v + calls.get(k, 0) for k, v in _calls(stats).items()})
    return Outcome(x=x, status=status, iterations=iterations + int(stats.get("iter_count", 0)),
                   evaluations=int(extras.get("n_call_nlp_f", 0)), extras=extras)


def _meets_rows(first, stats: dict, lbg: np.ndarray, ubg: np.ndarray, tol: float) -> bool:
    """True when phase one converged (``Solve_Succeeded``) to a point whose rows, the left-out
    sides included, are within ``tol`` of ``lbg .. ubg`` (module docstring, Phase one)."""
    if stats.get("return_status") != "Solve_Succeeded":
        return False
    g = np.array(first["g"], dtype=float).ravel()
    return bool(np.all(g >= lbg - tol) and np.all(g <= ubg + tol))


def _acceptable(stats: dict) -> bool:
    """The last iterate within IPOPT's acceptable_tol (1e-6) in its scaled dual infeasibility
    and within ACCEPTABLE_PRIMAL in its primal infeasibility."""
    last = stats.get("iterations") or {}
    inf_du, inf_pr = (last.get("inf_du") or [np.inf])[-1], (last.get("inf_pr") or [np.inf])[-1]
    return bool(inf_du <= ACCEPTABLE_DUAL and inf_pr <= ACCEPTABLE_PRIMAL)


def _calls(stats: dict) -> dict:
    """Evaluation counts and CasADi timings of one solve (summed over the phases)."""
    return {k: v for k, v in stats.items() if k.startswith(("n_call_", "t_wall_", "t_proc_"))}


def _phase_one_limits(problem, shape, x0, lbg, ubg) -> tuple[np.ndarray, np.ndarray] | None:
    """``(lbg, ubg)`` without the rows that are degenerate at x0 (module docstring, Phase
    one): the lower side of a norm row, and every row of a wedge, half-plane or ray (the
    apex), whose ``u`` vanishes there; ``None`` when there is none (one solve)."""
    lower, upper, at, changed = lbg.copy(), ubg.copy(), 0, False
    for bound, form in zip(problem.bounds, shape):
        n = form.rows
        if bound.q.singular(x0):
            if form.degenerate == "lower" and np.isfinite(lbg[at]):
                lower[at], changed = -np.inf, True
            elif form.degenerate == "all":
                lower[at: at + n], upper[at: at + n], changed = -np.inf, np.inf, True
        at += n
    return (lower, upper) if changed else None
