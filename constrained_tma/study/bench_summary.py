"""The benchmark's scores: each row against the reference, and the metrics per solver and preset.

The best known cost of a problem is the reference's (:func:`~constrained_tma.study.benchmark.reference`)
or, where a benchmark row found a lower one (a success, and as feasible as the reference: its
violation at most the reference's or :data:`BEST_VIOLATION`), that row's: the rows that beat the
reference are counted (``beat_reference``), never hidden. The feasibility condition matters: a
``low_accuracy`` success may sit up to the front door's feasibility tolerance outside an active
bound, and under a steep equality (a wrong speed prior) that buys up to 25% of the cost (measured
on ``tma``); such a row is no better minimum and does not move the best known cost. A row *reached the
reference* when it succeeded with a cost gap ``(cost - best) / max(|best|, COST_FLOOR)`` of at
most :data:`REACHED_RTOL` (the report's local-minimum tolerance); a success beyond it stopped
at a worse point (``worse_minimum``). A profile counts a problem solved when the reference was
reached.

Metrics per (preset, solver), over the problems applicable to the solver (repeats: the median
time of a task, the other columns of its first repeat): ``problems``, ``success`` (share of
SUCCESS), ``reached`` (share that reached the reference), ``worse_minimum`` (share of successes
that did not), shifted geometric means of CPU and wall time (ms, shift
:data:`~constrained_tma.study.comparison.TIME_SHIFT_MS`) and of iterations (shift
:data:`ITERATION_SHIFT`), the median and largest stationarity of the successes (``kkt_stationarity``,
:mod:`constrained_tma.model.certificate`), their largest violation, and the median of
``|error| / Cramer-Rao std`` for range and speed (the CRB at the truth, with the Problem's
weighting std: on noise-free problems a measure of the model error's size against the noise
the weights assume).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .comparison import COST_FLOOR, COST_GAP_TOL, TIME_SHIFT_MS, shifted_geometric_mean

__all__ = ["BEST_VIOLATION", "ITERATION_SHIFT", "REACHED_RTOL", "hard_problems", "scored", "summary", "tasks"]

REACHED_RTOL = COST_GAP_TOL
BEST_VIOLATION = 1e-9      # a row this feasible (or as feasible as the reference) may set the best known cost
ITERATION_SHIFT = 1.0
_TASK = ["set", "problem", "solver", "preset"]


def tasks(table: pd.DataFrame) -> pd.DataFrame:
    """One row per task: its first repeat, with the median ``wall_s`` and ``cpu_s`` over the repeats."""
    if table.empty:
        return table.copy()
    first = table.sort_values("repeat", kind="stable").drop_duplicates(_TASK).set_index(_TASK)
    times = table.groupby(_TASK)[["wall_s", "cpu_s"]].median()
    first[["wall_s", "cpu_s"]] = times.loc[first.index]
    return first.reset_index()


def scored(table: pd.DataFrame, reference: pd.DataFrame) -> pd.DataFrame:
    """The tasks (:func:`tasks`) with the reference's columns, ``best_cost``, ``gap``, ``reached``,
    ``worse_minimum`` and ``beat_reference`` (module docstring)."""
    rows = tasks(table)
    extra = [c for c in reference.columns if c not in rows.columns or c in ("set", "problem")]
    rows = rows.merge(reference[extra], on=["set", "problem"], how="left")
    ok = rows["success"] & rows["applicable"]
    exact = ok & (rows["max_violation"] <= np.maximum(rows["ref_max_violation"].fillna(0.0), BEST_VIOLATION))
    found = rows["cost"].where(exact).groupby(rows["problem"]).transform("min")
    rows["best_cost"] = np.fmin(rows["ref_cost"], found)
    scale = np.maximum(rows["best_cost"].abs(), COST_FLOOR)
    rows["gap"] = (rows["cost"] - rows["best_cost"]) / scale
    rows["reached"] = ok & (rows["gap"] <= REACHED_RTOL)
    rows["worse_minimum"] = ok & ~rows["reached"]
    rows["beat_reference"] = exact & ((rows["ref_cost"] - rows["cost"]) / scale > REACHED_RTOL)
    rows["beat_reference"] |= exact & rows["ref_cost"].isna()
    return rows


def _median_ratio(block: pd.DataFrame, parameter: str) -> float:
    ratio = (block[f"err_{parameter}"].abs() / block[f"crb_{parameter}"]).replace([np.inf, -np.inf], np.nan)
    return float(ratio.median()) if ratio.notna().any() else float("nan")


def summary(rows: pd.DataFrame) -> pd.DataFrame:
    """The metrics per (preset, solver) of scored rows (:func:`scored`; module docstring)."""
    out = []
    for (preset, solver), block in rows.groupby(["preset", "solver"], sort=False):
        block = block[block["applicable"]]
        ok = block[block["success"]]
        out.append({
            "preset": preset, "solver": solver, "problems": len(block),
            "success": block["success"].mean() if len(block) else np.nan,
            "reached": block["reached"].mean() if len(block) else np.nan,
            "worse_minimum": ok["worse_minimum"].mean() if len(ok) else np.nan,
            "beat_reference": int(block["beat_reference"].sum()),
            "sgm_cpu_ms": shifted_geometric_mean(1e3 * block["cpu_s"], TIME_SHIFT_MS),
            "sgm_wall_ms": shifted_geometric_mean(1e3 * block["wall_s"], TIME_SHIFT_MS),
            "sgm_iterations": shifted_geometric_mean(block["iterations"], ITERATION_SHIFT),
            "stationarity_median": float(ok["kkt_stationarity"].median()) if len(ok) else np.nan,
            "stationarity_max": float(ok["kkt_stationarity"].max()) if len(ok) else np.nan,
            "violation_max": float(ok["max_violation"].max()) if len(ok) else np.nan,
            "range_err_over_crb": _median_ratio(ok, "range"),
            "speed_err_over_crb": _median_ratio(ok, "speed"),
        })
    return pd.DataFrame(out)


def hard_problems(rows: pd.DataFrame) -> list[str]:
    """The problems where some applicable solver failed or stopped at a worse minimum, in table order."""
    bad = rows["applicable"] & ~rows["reached"]
    return list(dict.fromkeys(rows.loc[bad, "problem"]))
