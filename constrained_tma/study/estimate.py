"""Estimating from a recording: one batch estimate per window and solver, as a table.

Per window (:mod:`constrained_tma.study.windows`) the recording's Problem of those samples
(:meth:`constrained_tma.recording.Recording.problem`) gets the constraints
(:mod:`constrained_tma.study.limits_text`, range and bearing at the state's time) and is solved
by :func:`constrained_tma.solve` (``starts`` as there). The row gives the state at the time it
refers to (``at_s``), its uncertainty and its consistency:

sigma
    Where the recording gives the delays' stds, they weigh the residuals and the covariance is
    the Result's (:mod:`constrained_tma.model.covariance`); the cost is tested against its
    chi-square distribution (:func:`~constrained_tma.analysis.consistency.chi_square_test`,
    ``dof = 2N - 4 + m``, upper tail at 95%): ``consistent`` false says the residuals are too
    large for the noise and the presumed array. Where it gives none, the residuals are first
    weighed by a provisional std from the delays themselves (:func:`provisional_sigma`: each
    delay against the line through its neighbours in time, which cancels a smooth delay track,
    robustly by the median absolute deviation), so that every solver sees a cost of order ``2N``; after the solve sigma is
    estimated from the residuals, ``sigma_hat^2 = sigma_0^2 PI / dof`` (the minimizer does not
    change with a common scale), the covariance is scaled by ``PI / dof``, and the chi-square
    test, which that estimate satisfies by construction, is not made (``consistent`` empty).
    ``sigma_source`` says which.
side
    The contact's side from the recording; where unknown, both sides are solved and the lower
    cost kept (``side_source = "best of both"``); ``mirror_ambiguous`` where both succeeded on
    opposite sides of the array with costs within ``DISTINCT_RTOL`` (a collinear presumed array
    cannot tell them apart), and then the side tried first is kept: the previous window's
    estimate's, whose carried start goes to its own side only. ``side`` is the side of the array
    the estimate lies on.
starts
    Each window is solved from its Problem's initial fix (the wavefront-curvature fix of its
    first sample, :mod:`constrained_tma.model.initializer`) and, after the first, also from the
    same solver's last successful estimate moved on to the window's first sample (constant
    velocity); the lower cost of the successes is kept (``start`` says which). A single noisy
    sample is a poor fix (range from wavefront curvature): on the shipped example at 600 s
    windows, the fix alone leaves the last window at a local minimum 19,000 times the cost of the
    one the carried start finds (docs/recordings.md). ``carry=False`` (``ctma estimate --cold``)
    solves from the fix alone, the paper's start.
errors
    With a truth in the recording, ``true_*`` and ``err_*`` (estimate minus truth, angles
    wrapped), as estimated: a mirror estimate is not reflected back.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ..analysis.consistency import chi_square_test, degrees_of_freedom
from ..dispatch import DISTINCT_RTOL, resolve_options, solve
from ..metrics import PARAMETERS, array_side, polar_errors, polar_state
from ..model.covariance import polar_std, transport
from ..model.geometry import array_frame
from ..recording import Recording
from ..solvers import get_solver
from .rows import outcome_columns
from .windows import Window, reference_index

__all__ = ["SIGMA_FLOOR_S", "estimate_notes", "estimate_rows", "estimate_window", "preflight", "provisional_sigma"]

NO_FIX = ("no sample of the window has a wavefront-curvature fix (tau_23 - tau_12 <= 0 at every sample) and no "
          "previous window's estimate to start from: check the delays' sign convention, tau_12 = (R_2 - R_1) / c "
          "and tau_23 = (R_3 - R_2) / c (docs/recordings.md)")
SIGMA_FLOOR_S = 1e-9    # provisional sigma of noise-free delays (s): a scale, not a claim about the noise
MAD_TO_STD = 1.482602218505602    # 1 / Phi^-1(3/4): a normal sample's std from its median absolute deviation
_UNITS = {"range": ("m", True), "bearing": ("deg", False), "speed": ("mps", True), "course": ("deg", False)}


def provisional_sigma(delays, times=None) -> float:
    """A robust std of the delays' noise (s) from the delays themselves: each delay against the
    straight line through its neighbours in time, ``e_k = tau_k - ((1 - a) tau_{k-1} + a tau_{k+1})``
    with ``a = (t_k - t_{k-1}) / (t_{k+1} - t_{k-1})``, which cancels a smooth delay track and
    has variance ``s^2 (1 + a^2 + (1 - a)^2)`` for white noise of std s (``1.5 s^2`` at even
    spacing, where ``e_k`` is minus half the second difference); the MAD-based std of both
    delays' normalized ``e_k``, at least :data:`SIGMA_FLOOR_S`. ``times``: the sample times
    (default evenly spaced)."""
    tau = np.asarray(delays, dtype=float)
    if tau.shape[0] < 3:
        return SIGMA_FLOOR_S
    t = np.arange(tau.shape[0], dtype=float) if times is None else np.asarray(times, dtype=float)
    h = np.diff(t)
    a = h[:-1] / (h[:-1] + h[1:])
    line = (1.0 - a)[:, None] * tau[:-2] + a[:, None] * tau[2:]
    e = (tau[1:-1] - line) / np.sqrt(1.0 + a**2 + (1.0 - a)**2)[:, None]
    mad = float(np.median(np.abs(e - np.median(e))))
    return max(MAD_TO_STD * mad, SIGMA_FLOOR_S)


def _problem(recording: Recording, window: Window, sigma, side: int, limits, at: float, x0=None):
    problem = recording.problem(window.index, sigma=sigma, side=side, x0=x0)
    constraints = [c for c in (spec.constraint(at) for spec in limits) if c is not None]
    problem = problem.with_constraints(*constraints)
    return problem.with_known_side() if any(spec.name == "known side" for spec in limits) else problem


def _best(results):
    """The index of the best of ``results`` (None for a refusal): the least cost of the successes,
    else of all (the first of equals); None when none was solved."""
    solved = [k for k, r in enumerate(results) if r is not None]
    ok = [k for k in solved if results[k].success] or solved
    return min(ok, key=lambda k: results[k].cost if math.isfinite(results[k].cost) else math.inf) if ok else None


def _from_each_start(recording, window, sigma, side, limits, at, solver, starts, options, x0):
    """``(problem, result, message, start)`` on one side: the best solve from the Problem's own
    fix and from ``x0`` (the previous window's estimate carried forward, if any). A window
    without a usable fix (no sample with one) starts from ``x0`` alone; a refusal (no start, or
    the solver refuses the Problem, e.g. scipy-lsq with constraints) is kept as the message."""
    try:
        problem = _problem(recording, window, sigma, side, limits, at)
    except ValueError:
        if x0 is None:
            return None, None, NO_FIX, "initial fix"
        problem = _problem(recording, window, sigma, side, limits, at, x0=x0)
    tried, message = [], ""
    for start, extra in (("initial fix", {}), ("previous window", {"x0": x0})):
        if start == "previous window" and x0 is None:
            continue
        try:
            tried.append((solve(problem, solver, starts=starts, **options, **extra), start))
        except ValueError as exc:
            message = str(exc)
    if not tried:
        return problem, None, message, "initial fix"
    result, start = tried[_best([t[0] for t in tried])]
    return problem, result, "", start


def _solved(recording, window, solver, limits, at, sigma, starts, options, carried):
    """``(problem, result, message, start, side_source, ambiguous)``: the best over the sides to
    try and the starts (module docstring). With the side unknown the carried start goes to the
    side it lies on, which is tried first (ties keep it), and the sides are ambiguous when both
    succeed on opposite sides of the array with costs within ``DISTINCT_RTOL``."""
    x0 = _carried_x0(recording, window, carried)
    sides = [recording.side] if recording.side else [1, -1]
    if len(sides) == 2 and x0 is not None and _side_of(recording, window, x0) < 0:
        sides = [-1, 1]
    tried = [_from_each_start(recording, window, sigma, side, limits, at, solver, starts, options,
                              x0 if len(sides) == 1 or _side_of(recording, window, x0) == side else None)
             for side in sides]
    best = _best([t[1] for t in tried])
    ok = [(t[0], t[1]) for t in tried if t[1] is not None and t[1].success]
    ambiguous = (len(ok) == 2 and array_side(ok[0][1].x, ok[0][0]) != array_side(ok[1][1].x, ok[1][0])
                 and abs(ok[0][1].cost - ok[1][1].cost) <= DISTINCT_RTOL * max(abs(ok[0][1].cost), 1e-300))
    pick = tried[0 if best is None or ambiguous else best]     # a tie keeps the first side tried
    return (*pick, "recording" if recording.side else "best of both", ambiguous)


def _side_of(recording, window, x0) -> int:
    """The side of the presumed array at the window's start that the state ``x0`` lies on (+1 or -1)."""
    if x0 is None:
        return 0
    middle, _, normal, _ = array_frame(recording.sensors[window.first] - recording.origin(window.index))
    return 1 if float((x0[:2] - middle) @ normal) >= 0.0 else -1


def _carried_x0(recording, window, carried):
    """The previous window's estimate (``(t, east, north, v_east, v_north)``, s, m, m/s) moved on to
    this window's first sample, in its Problem's frame; None without one."""
    if carried is None:
        return None
    t, east, north, v_east, v_north = carried
    dt = float(recording.times[window.first]) - t
    moved = np.array([east + v_east * dt, north + v_north * dt]) / recording.spacing_m
    position = moved - recording.origin(window.index)
    return np.array([*position, v_east / recording.spacing_m, v_north / recording.spacing_m])


def _consistency(problem, result, estimated: bool, sigma0: float) -> tuple[dict, float]:
    """The sigma and chi-square columns, and the factor the covariance is scaled by."""
    dof = degrees_of_freedom(problem, result)
    if estimated:
        scale = result.cost / dof if math.isfinite(result.cost) else math.nan
        return {"sigma_s": sigma0 * math.sqrt(scale) if scale >= 0.0 else math.nan,
                "sigma_source": "estimated from residuals", "dof": dof, "chi2_p_value": math.nan,
                "consistent": None}, scale
    test = chi_square_test(result.cost, dof)
    return {"sigma_s": float(np.median(problem.delay_sigma)), "sigma_source": "recording", "dof": dof,
            "chi2_p_value": float(test.p_value),
            "consistent": None if not math.isfinite(result.cost) else not bool(test.rejected)}, 1.0


def _in_units(named: dict, spacing: float) -> dict:
    """Polar values (range L, bearing deg, speed L/s, course deg) in metres, deg, m/s, deg, as
    columns ``name.format(parameter, unit)`` for each ``name: values`` of ``named``, parameter by
    parameter."""
    out = {}
    for p in PARAMETERS:
        unit, length = _UNITS[p]
        for name, values in named.items():
            out[name.format(p, unit)] = values[p] * spacing if length else values[p]
    return out


def _state_columns(problem, x, covariance, at: float, origin, spacing: float) -> dict:
    """Estimate at time ``at`` of the window: polar values and stds in L and metres, position and
    velocity in the recording frame (m, m/s), the position covariance (m^2)."""
    polar, std = polar_state(x, problem, at), polar_std(problem, x, covariance, at)
    out = _in_units({"{}_{}": polar, "{}_std_{}": std}, spacing)
    out["range_L"], out["range_std_L"] = polar["range"], std["range"]
    out["speed_Lps"], out["speed_std_Lps"] = polar["speed"], std["speed"]
    position = (np.asarray(origin) + x[:2] + at * x[2:]) * spacing
    to_at = transport(at)
    cov = to_at @ covariance @ to_at.T * spacing**2
    out.update(east_m=position[0], north_m=position[1], ve_mps=x[2] * spacing, vn_mps=x[3] * spacing,
               cov_ee_m2=cov[0, 0], cov_en_m2=cov[0, 1], cov_nn_m2=cov[1, 1])
    return out


def _truth_columns(recording, window, problem, x, at: float) -> dict:
    truth = recording.truth_state(window.index)
    if truth is None:
        return {}
    spacing, origin = recording.spacing_m, recording.origin(window.index)
    true, est = polar_state(truth, problem, at), polar_state(x, problem, at)
    err = polar_errors(est, true)
    out = _in_units({"true_{}_{}": true, "err_{}_{}": err}, spacing)
    position = (origin + truth[:2] + at * truth[2:]) * spacing
    out.update(true_east_m=position[0], true_north_m=position[1])
    return out


def estimate_window(recording: Recording, window: Window, solver: str, limits=(), at: str = "end",
                    starts: int = 1, options: dict | None = None, carried=None) -> dict:
    """The table row of one window and solver (module docstring); ``carried``: the previous
    window's estimate (``(at_s, east_m, north_m, ve_mps, vn_mps)`` of its row), a second start."""
    k = reference_index(window, recording.times, at)
    at_s = float(recording.times[k] - recording.times[window.first])
    estimated = recording.sigma is None
    sigma0 = provisional_sigma(recording.delays[window.index], recording.times[window.index]) if estimated else None
    problem, result, message, start, side_source, ambiguous = _solved(
        recording, window, solver, limits, at_s, sigma0, starts, options or {}, carried)
    row = {"solver": solver, "window": window.number, "start_s": float(recording.times[window.first]),
           "end_s": float(recording.times[window.last]), "at_s": float(recording.times[k]),
           "samples": window.samples, "side": "" if problem is None else _side_text(problem, result),
           "side_source": side_source, "mirror_ambiguous": ambiguous, "start": start,
           "constraints": "" if problem is None else "; ".join(c.describe() for c in problem.constraints)}
    outcome = {key: value for key, value in outcome_columns(result, message).items() if not key.startswith("std_")}
    row.update(outcome)
    spacing = recording.spacing_m
    row["observer_east_m"], row["observer_north_m"] = (recording.observer[k] * spacing).tolist()
    if result is None:
        return row
    columns, scale = _consistency(problem, result, estimated, sigma0 if estimated else 0.0)
    row.update(columns)
    covariance = np.asarray(result.covariance) * scale
    if np.all(np.isfinite(result.x)):
        row.update(_state_columns(problem, result.x, covariance, at_s, recording.origin(window.index), spacing))
        row.update(_truth_columns(recording, window, problem, result.x, at_s))
    return row


def _side_text(problem, result) -> str:
    """The side of the array the estimate lies on (the Problem's where there is none)."""
    finite = result is not None and bool(np.all(np.isfinite(result.x)))
    return "starboard" if (array_side(result.x, problem) if finite else problem.side) > 0 else "port"


def preflight(recording: Recording, window: Window, solvers, limits=(), at: str = "end", options=None) -> None:
    """Refuse before solving what every window would refuse: a solver that cannot honour the
    constraints (``scipy-lsq`` with any) or an option value it rejects, on the first window's
    Problem (``ValueError`` naming the solver)."""
    k = reference_index(window, recording.times, at)
    at_s = float(recording.times[k] - recording.times[window.first])
    sigma = None if recording.sigma is not None else 1.0
    try:
        problem = _problem(recording, window, sigma, recording.side or 1, limits, at_s)
    except ValueError:      # no fix in the first window (its row will say so): any start serves the checks
        problem = _problem(recording, window, sigma, recording.side or 1, limits, at_s, x0=np.array([0.0, 1.0, 0, 0]))
    for solver in solvers:
        impl = get_solver(solver)
        try:
            impl.check(problem, resolve_options(impl, (options or {}).get(solver, {}))[1])
        except ValueError as exc:
            raise ValueError(f"--solver {solver}: {exc}") from None


def estimate_notes(recording: Recording, table: pd.DataFrame) -> list[str]:
    """What a reader of the table should know: how many windows were solved and how many the
    chi-square test rejects, and a recorded sigma far from the delays' own scatter."""
    notes = []
    failed = int((~table["success"].astype(bool)).sum())
    if failed:
        notes.append(f"{failed} of {len(table)} estimates failed (status and message in the table)")
    tested = table["consistent"].dropna() if "consistent" in table else pd.Series(dtype=object)
    rejected = int((tested == False).sum())     # noqa: E712 (a column of True, False and None)
    if rejected:
        notes.append(f"the chi-square test rejects {rejected} of {len(tested)} estimates: the residuals are too "
                     "large for the recorded sigma and the presumed array")
    if recording.sigma is not None:
        scatter = provisional_sigma(recording.delays, recording.times)
        ratio = float(np.median(recording.sigma)) / scatter
        if scatter > SIGMA_FLOOR_S and not 0.1 <= ratio <= 10.0:
            notes.append(f"the recorded sigma (median {np.median(recording.sigma):.3g} s) is {ratio:.3g} times the "
                         f"delays' own scatter ({scatter:.3g} s): check delays.unit and the sigma column")
    return notes


def _carry(row: dict):
    """What the next window starts from: a successful row's state (``estimate_window``'s ``carried``)."""
    if not row.get("success") or not math.isfinite(row.get("east_m", math.nan)):
        return None
    return row["at_s"], row["east_m"], row["north_m"], row["ve_mps"], row["vn_mps"]


def estimate_rows(recording: Recording, windows, solvers, limits=(), at: str = "end", starts: int = 1,
                  options: dict | None = None, rows: list | None = None, progress=None, carry: bool = True
                  ) -> pd.DataFrame:
    """Every (window, solver) row as a table, windows in time order. ``carry``: each window also
    starts from the same solver's estimate of the window before (module docstring; False: every
    window from its own initial fix alone, the paper's start). ``rows``: a list the rows are
    appended to as they are made (kept by the caller when the run is interrupted); ``progress``:
    called once per row."""
    rows = [] if rows is None else rows
    options = options or {}
    carried = dict.fromkeys(solvers)
    for window in windows:
        for solver in solvers:
            row = estimate_window(recording, window, solver, limits, at, starts, options.get(solver, {}),
                                  carried[solver] if carry else None)
            rows.append(row)
            carried[solver] = _carry(row) or carried[solver]
            if progress is not None:
                progress()
    return pd.DataFrame(rows)
