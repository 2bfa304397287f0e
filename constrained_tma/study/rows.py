"""A task's row of the sweep table (:mod:`constrained_tma.study.harness`): its key, the solver's
outcome, and the geometry of the estimate against the truth.

Columns (DESIGN section 5 and ``docs/contract.md``): the task key, ``seed`` and ``phase_deg``
of the realization, the mode's constraints (:func:`describe_constraints`) and speed bounds,
the outcome (``success``, ``status``, ``message``, counts, ``solve_time``, ``cost``,
``max_violation``, ``lambda``, ``qp_iterations``, ``kernel``: the implementation that ran,
``Result.extras["kernel"]``; ``kkt_*``, ``starts``, ``minima``; ``std_*``: the estimate's
first-order standard deviations, :func:`uncertainty_columns`), the estimate and the truth as states and
polar parameters, the signed errors on the contact's known side (range and bearing at t = 0,
and at the last sample in ``*_end``) and the ``mirror`` flag.
"""

from __future__ import annotations

import math

import numpy as np

from ..metrics import PARAMETERS, is_mirror, known_side_state, polar_errors, polar_state
from ..model.certificate import MEASURES
from ..model.result import Result, Status

__all__ = ["describe_constraints", "geometry_columns", "noise_level", "outcome_columns", "row", "turn",
           "uncertainty_columns"]

_NAN4 = np.full(4, np.nan)
# Parameters that depend on the reference time; the table has them at t = 0 and at the end.
END_PARAMETERS = ("range", "bearing")


def _state(prefix: str, x) -> dict[str, float]:
    return {f"{prefix}_{s}": float(v) for s, v in zip(("rx", "ry", "vx", "vy"), x)}


def _finite(x) -> bool:
    return bool(np.all(np.isfinite(x)))


def geometry_columns(x, truth, problem) -> dict:
    """Estimate and truth as state and polar columns, signed errors (range and bearing at t = 0
    and at the last sample, ``*_end``) and the mirror flag."""
    have_x, have_truth = problem is not None and _finite(x), problem is not None and _finite(truth)
    nan = dict.fromkeys(PARAMETERS, math.nan)
    end = float(problem.times[-1]) if problem is not None else math.nan
    est = polar_state(x, problem) if have_x else nan
    true = polar_state(truth, problem) if have_truth else nan
    true_end = polar_state(truth, problem, at=end) if have_truth else nan
    err = err_end = nan
    if have_x and have_truth:   # metrics.errors(x, truth, problem, at=...) from the polar states above
        side_x = known_side_state(x, problem)
        err = polar_errors(est if side_x is x else polar_state(side_x, problem), true)
        err_end = polar_errors(polar_state(side_x, problem, at=end), true_end)
    return {**_state("x", x), **_state("true", truth),
            **{f"est_{p}": est[p] for p in PARAMETERS}, **{f"true_{p}": true[p] for p in PARAMETERS},
            **{f"err_{p}": err[p] for p in PARAMETERS},
            "mirror": bool(have_x and is_mirror(x, problem)),
            **{f"true_{p}_end": true_end[p] for p in END_PARAMETERS},
            **{f"err_{p}_end": err_end[p] for p in END_PARAMETERS}}


def _scalar(value) -> float:
    """A solver diagnostic as a float column; NaN if absent or not a number."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _certificate_columns(result: Result | None) -> dict:
    """``kkt_*``: the Result's certificate (NaN where there is none or it cannot be judged);
    ``starts`` and ``minima``: how many starts the solve took and the distinct minima among their
    successes (NaN for one start, :func:`constrained_tma.solve`'s ``starts``)."""
    kkt = result.kkt if result is not None else None
    starts = result.extras.get("starts", {}) if result is not None else {}
    return {**{f"kkt_{m}": math.nan if kkt is None else float(getattr(kkt, m)) for m in MEASURES},
            "starts": int(starts.get("count", 1)), "minima": float(starts.get("distinct", math.nan)),
            "minima_costs": " ".join(f"{c:.10g}" for c in starts.get("costs", ()))}


def uncertainty_columns(result: Result | None) -> dict:
    """``std_range`` (L), ``std_bearing`` (deg), ``std_speed`` (L/s), ``std_course`` (deg): the
    Result's first-order standard deviations at t = 0 (``Result.polar_std``, from the inverse
    Gauss-Newton information on the active constraints' tangent space), at its x whatever its
    status; NaN where nothing was solved or the information is singular."""
    std = result.polar_std if result is not None else None
    return {f"std_{p}": math.nan if std is None else std[p] for p in PARAMETERS}


def outcome_columns(result: Result | None, message: str) -> dict:
    if result is None:  # refused or raised: nothing was solved
        return {"success": False, "status": Status.SOLVER_ERROR.name, "message": message,
                "iterations": 0, "evaluations": 0, "solve_time": math.nan, "cost": math.nan,
                "max_violation": math.nan, "lambda": math.nan, "qp_iterations": math.nan, "kernel": "",
                **_certificate_columns(None), **uncertainty_columns(None)}
    return {**_certificate_columns(result), **uncertainty_columns(result), "success": result.success,
            "status": result.status.name,
            "message": result.message, "iterations": result.iterations, "evaluations": result.evaluations,
            "solve_time": result.solve_time, "cost": result.cost, "max_violation": result.max_violation,
            "lambda": _scalar(result.extras.get("lambda")),
            "qp_iterations": _scalar(result.extras.get("qp_iterations")),
            "kernel": str(result.extras.get("kernel", ""))}


def noise_level(scenario, point) -> float:
    """The delay noise std (s) of a grid point (a ``harness.Realization``): its own or the scenario's."""
    return scenario.noise["delay_std_s"] if point.delay_std_s is None else float(point.delay_std_s)


def turn(scenario, point) -> float:
    """The first observer leg's heading change (deg) of a grid point: its own or the scenario's."""
    return scenario.turns[0] if point.turn_deg is None else float(point.turn_deg)


def describe_constraints(problem) -> str:
    """A mode's constraints as the table's ``constraints`` column: ``"; "``-joined
    :meth:`Constraint.describe` (absolute bounds in their units), ``""`` for none."""
    return "; ".join(c.describe() for c in problem.constraints) if problem is not None else ""


def row(scenario, point, seed: int, mode: str, solver: str, case, result: Result | None, message: str = "") -> dict:
    """The row of task (``mode``, ``solver``) at grid point ``point`` of ``scenario``, realized as
    ``case`` (None: the realization failed) and solved as ``result`` (None: refused or raised,
    ``message`` says why)."""
    problem = case.modes[mode] if case is not None else None
    # speed_min/speed_max: the speed constraint's bounds (L/s; 0 / inf for a missing side), NaN without one
    bounds = problem.speed_bounds if problem is not None and problem.speed_bounds else (math.nan, math.nan)
    truth = case.truth if case is not None else _NAN4
    x = result.x if result is not None else _NAN4
    return {"scenario": scenario.name, "solver": solver, "mode": mode, "frequency": point.frequency,
            "amplitude": point.amplitude, "delay_std_s": noise_level(scenario, point),
            "turn_deg": turn(scenario, point), "run": point.run,
            "seed": seed,
            "phase_deg": case.phase_deg if case is not None else math.nan,
            "speed_min": bounds[0], "speed_max": bounds[1], "constraints": describe_constraints(problem),
            **outcome_columns(result, message), **geometry_columns(x, truth, problem)}
