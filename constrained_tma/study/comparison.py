"""Comparing solvers on the same tasks: the cost gap to the best solver, the shifted geometric
mean of solve times, the floors below which a constrained / unconstrained error ratio is masked.

The study layer's shared definitions: the figures mark the rows whose cost gap is above
:data:`COST_GAP_TOL` as local minima, the report counts them and averages the solve times with
:func:`shifted_geometric_mean`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..metrics import PARAMETERS
from .storage import KEY

__all__ = ["TIME_SHIFT_MS", "COST_GAP_TOL", "COST_FLOOR", "TASK_KEYS", "shifted_geometric_mean", "cost_gaps",
           "RECOMMENDED_STARTS", "STARTS_SAMPLE", "starts_comparison", "RATIO_FLOOR_RTOL", "ANGLE_FLOOR_DEG",
           "ratio_floor"]

# Shift of the geometric mean of solve times (Mittelmann's benchmarks use one): it keeps the
# sub-millisecond solves from dominating the mean through their logarithms.
TIME_SHIFT_MS = 10.0
# A solve whose cost exceeds the best of all solvers on the same task by more than this
# relative amount has most likely stopped in another local minimum. Not 1e-6: a solver within
# the front door's feasibility tolerance (1e-6 of a bound's scale) outside an active bound buys
# cost by |mu| * violation, measured up to 1.1e-6 relative on figure 8 (equality), while the
# local minima seen are 1e-4 to 25% above the best.
COST_GAP_TOL = 1e-5
# Denominator floor of the relative cost gap: a noise-free, unperturbed task has a zero minimum.
COST_FLOOR = 1e-12
# A task is the sweep table's key less the solver: every sweep axis (noise level included).
TASK_KEYS = tuple(k for k in KEY if k != "solver")


def shifted_geometric_mean(values, shift: float) -> float:
    """``exp(mean(log(t + shift))) - shift``; NaN for no values."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return float("nan")
    return float(np.exp(np.mean(np.log(values + shift))) - shift)


def cost_gaps(table: pd.DataFrame) -> pd.Series:
    """Relative cost gap of each successful row to the best successful solver on its task.

    ``(cost - c_min) / max(c_min, COST_FLOOR)`` with ``c_min`` the least cost over solvers for
    the same task: every key column but the solver (:data:`TASK_KEYS`: scenario, mode,
    frequency, amplitude, noise level, run), so costs of different noise levels, whose
    residuals are in units of their own noise, are never compared. NaN for failed rows, whose
    cost at an unconverged or infeasible point is no candidate for the minimum.
    """
    ok = table["success"].astype(bool)
    keys = [k for k in TASK_KEYS if k in table.columns]
    cost = table["cost"].where(ok)
    best = cost.groupby([table[k] for k in keys]).transform("min")
    return (cost - best) / np.maximum(best, COST_FLOOR)


# ``ctma reproduce``'s measure of starts (docs/solvers.md, "Starts"): the recommended K on the
# first runs of these scenarios (every frequency and noise level), a sample that keeps it near a
# tenth of the reproduction's time.
RECOMMENDED_STARTS = 3
STARTS_SAMPLE = {"fig8": 3, "crlb": 12}


def starts_comparison(one: pd.DataFrame, many: pd.DataFrame) -> pd.DataFrame:
    """Per (solver, mode) on the tasks of ``many`` (a sweep with ``[estimator] starts = K``): the
    share of successes at a worse minimum (a cost more than :data:`COST_GAP_TOL` above the best
    known: the least successful cost of the task in either table, over every solver) with one
    start (``one``: the same tasks in the one-start sweep) and with K, and the median solve time
    with K over that with one, on the same tasks."""
    keys = [k for k in TASK_KEYS if k in many.columns]
    both = pd.concat([one.assign(_k=1), many.assign(_k=2)], ignore_index=True)
    ok = both["success"].astype(bool)
    best = both["cost"].where(ok).groupby([both[k] for k in keys]).transform("min")
    both["_worse"] = ok & (both["cost"] > best + COST_GAP_TOL * np.maximum(best, COST_FLOOR))
    tasks = pd.MultiIndex.from_frame(many[keys])
    both = both[pd.MultiIndex.from_frame(both[keys]).isin(tasks)]
    out = []
    for (solver, mode), rows in both.groupby(["solver", "mode"], sort=False):
        single, multi = rows[rows["_k"] == 1], rows[rows["_k"] == 2]
        if single.empty or multi.empty:
            continue
        line = {"solver": solver, "mode": mode, "tasks": len(multi)}
        for label, part in (("1 start", single), (f"{int(multi['starts'].max())} starts", multi)):
            done = part[part["success"].astype(bool)]
            line[f"success (%), {label}"] = 100.0 * len(done) / len(part)
            line[f"worse minimum (%), {label}"] = 100.0 * float(done["_worse"].mean()) if len(done) else np.nan
        line["time ratio"] = float(multi["solve_time"].median() / single["solve_time"].median())
        out.append(line)
    return pd.DataFrame(out)


# -- masking floors -------------------------------------------------------------------------
# A ratio constrained/unconstrained is meaningless where the unconstrained error is at the
# level of the solver's convergence tolerance or of round-off (the bearing error of the
# broadside geometry is ~1e-14 deg). Floors are one part in a million of the truth's own scale:
# range 1e-6 R_true (L), speed 1e-6 S_true (L/s), and for angles one microradian, the angle a
# 1e-6 relative change of position subtends, so all four floors mean the same relative accuracy.
RATIO_FLOOR_RTOL = 1e-6
ANGLE_FLOOR_DEG = float(np.degrees(RATIO_FLOOR_RTOL))


def ratio_floor(parameter: str, true_range, true_speed):
    """Smallest unconstrained absolute error (in the parameter's unit) a ratio may divide by."""
    if parameter == "range":
        return RATIO_FLOOR_RTOL * np.asarray(true_range, dtype=float)
    if parameter == "speed":
        return RATIO_FLOOR_RTOL * np.asarray(true_speed, dtype=float)
    if parameter in ("bearing", "course"):
        return np.full(np.shape(true_range), ANGLE_FLOOR_DEG)
    raise ValueError(f"unknown parameter {parameter!r}; expected one of {PARAMETERS}")
