"""The data each figure shows, taken from the sweep table (no drawing here).

Rows are selected by scenario, solver, mode and noise level; failed rows are left out of every
mean and ratio; constrained and unconstrained rows are paired by (frequency, amplitude, run),
the same realization (:mod:`constrained_tma.harness`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .metrics import PARAMETERS
from .scenario import UNCONSTRAINED

__all__ = ["ANGLE_FLOOR_DEG", "FigureDataError", "PAIR_KEYS", "RATIO_FLOOR_RTOL", "constrained_modes",
           "error_ratios", "mode_rows", "modes_of", "one_noise_level", "one_solver", "range_error_ratios",
           "ratio_floor", "scenario_rows", "speed_sensitivity", "speed_statistics"]

# -- masking floors -------------------------------------------------------------------------
# A ratio constrained/unconstrained is meaningless where the unconstrained error is at the
# level of the solver's convergence tolerance or of round-off (the bearing error of the
# broadside geometry is ~1e-14 deg). Floors are one part in a million of the truth's own scale:
# range 1e-6 R_true (L), speed 1e-6 S_true (L/s), and for angles one microradian, the angle a
# 1e-6 relative change of position subtends, so all four floors mean the same relative accuracy.
RATIO_FLOOR_RTOL = 1e-6
ANGLE_FLOOR_DEG = float(np.degrees(RATIO_FLOOR_RTOL))

PAIR_KEYS = ["frequency", "amplitude", "run"]


class FigureDataError(ValueError):
    """The table lacks the rows a figure needs (its scenario, a mode, or a unique solver)."""


# -- table access ---------------------------------------------------------------------------
def scenario_rows(table: pd.DataFrame, scenario: str) -> pd.DataFrame:
    """Rows of ``scenario``; a table holding exactly one other scenario is drawn as is, so a
    user's own scenario can be shown in the layout of a paper figure."""
    if "scenario" not in table.columns:
        return table
    names = list(pd.unique(table["scenario"]))
    if scenario in names:
        return table[table["scenario"] == scenario]
    if len(names) == 1:
        return table
    raise FigureDataError(f"table has no rows of scenario {scenario!r} (it holds {names})")


def one_solver(rows: pd.DataFrame, solver: str | None) -> str:
    names = list(pd.unique(rows["solver"]))
    if solver is None:
        if len(names) != 1:
            raise FigureDataError(f"this figure shows one solver; pick one of {names}")
        return names[0]
    if solver not in names:
        raise FigureDataError(f"table has no rows of solver {solver!r} (it holds {names})")
    return solver


def mode_rows(rows: pd.DataFrame, mode: str) -> pd.DataFrame:
    out = rows[rows["mode"] == mode]
    if out.empty:
        raise FigureDataError(f"table has no rows of mode {mode!r} (it holds {list(pd.unique(rows['mode']))})")
    return out


def modes_of(rows: pd.DataFrame) -> list[str]:
    """Modes of the rows, unconstrained first, then the constraint settings in table order."""
    modes = list(pd.unique(rows["mode"]))
    return sorted(modes, key=lambda m: m != UNCONSTRAINED)


def constrained_modes(rows: pd.DataFrame) -> list[str]:
    modes = [m for m in modes_of(rows) if m != UNCONSTRAINED]
    if not modes:
        raise FigureDataError("table has no constrained mode")
    return modes


def _paired(rows: pd.DataFrame, mode: str) -> pd.DataFrame:
    """Unconstrained and ``mode`` rows of one solver joined on (frequency, amplitude, noise level,
    run), kept only where both solves succeeded: the ratio compares one realization under two modes."""
    unc = mode_rows(rows, UNCONSTRAINED)
    con = mode_rows(rows, mode)
    keys = PAIR_KEYS + (["delay_std_s"] if "delay_std_s" in rows.columns else [])
    pairs = unc.merge(con, on=keys, suffixes=("_unc", "_con"))
    return pairs[pairs["success_unc"].astype(bool) & pairs["success_con"].astype(bool)]


def one_noise_level(rows: pd.DataFrame) -> float | None:
    """The rows' noise level (s), None if the table does not say; refuses several (the paper's
    figures show one level, and their means would mix levels)."""
    if "delay_std_s" not in rows.columns:
        return None
    levels = sorted(pd.unique(rows["delay_std_s"].dropna()))
    if len(levels) > 1:
        raise FigureDataError(f"table holds {len(levels)} noise levels (delay_std_s = "
                              f"{', '.join(f'{v:g}' for v in levels)}); this figure shows one: select it")
    return float(levels[0]) if levels else None


def _grid(rows: pd.DataFrame) -> pd.MultiIndex:
    """Every (amplitude, frequency) point of the rows, failed or not, sorted by amplitude, then f_n."""
    return pd.MultiIndex.from_frame(rows[["amplitude", "frequency"]].drop_duplicates()
                                    .sort_values(["amplitude", "frequency"], kind="stable"))


def ratio_floor(parameter: str, true_range, true_speed):
    """Smallest unconstrained absolute error (in the parameter's unit) a ratio may divide by."""
    if parameter == "range":
        return RATIO_FLOOR_RTOL * np.asarray(true_range, dtype=float)
    if parameter == "speed":
        return RATIO_FLOOR_RTOL * np.asarray(true_speed, dtype=float)
    if parameter in ("bearing", "course"):
        return np.full(np.shape(true_range), ANGLE_FLOOR_DEG)
    raise ValueError(f"unknown parameter {parameter!r}; expected one of {PARAMETERS}")


# -- the data each figure shows -------------------------------------------------------------
def speed_sensitivity(rows: pd.DataFrame) -> pd.Series:
    """Mean over successful runs of (S_hat - S_true)/S_true, indexed by (amplitude, frequency),
    NaN where no run succeeded (figures 4, 5)."""
    ok = rows[rows["success"].astype(bool)]
    relative = (ok["est_speed"] - ok["true_speed"]) / ok["true_speed"]
    mean = relative.groupby([ok["amplitude"], ok["frequency"]]).mean()
    return mean.reindex(_grid(rows))


def error_ratios(rows: pd.DataFrame, mode: str) -> pd.DataFrame:
    """Ratio of constrained to unconstrained absolute error per parameter (figures 6, 7).

    For each (amplitude, frequency): mean over the paired successful runs of ``|err|`` under
    ``mode`` divided by the same mean unconstrained; NaN (masked) where the unconstrained mean
    is at or below :func:`ratio_floor`, or where no pair succeeded.
    """
    pairs = _paired(rows, mode)
    keys = [pairs["amplitude"], pairs["frequency"]]
    out = {}
    for p in PARAMETERS:
        unc = pairs[f"err_{p}_unc"].abs().groupby(keys).mean()
        con = pairs[f"err_{p}_con"].abs().groupby(keys).mean()
        floor = pd.Series(ratio_floor(p, pairs["true_range_unc"], pairs["true_speed_unc"]),
                          index=pairs.index).groupby(keys).mean()
        out[p] = (con / unc).where(unc > floor)
    return pd.DataFrame(out, columns=list(PARAMETERS)).reindex(_grid(rows))


def speed_statistics(rows: pd.DataFrame) -> pd.DataFrame:
    """Mean and sample std (ddof 1) of ``est_speed`` over successful runs, per (amplitude,
    frequency), with the number of runs that entered (figure 8)."""
    ok = rows[rows["success"].astype(bool)]
    stats = ok["est_speed"].groupby([ok["amplitude"], ok["frequency"]]).agg(["mean", "std", "count"])
    stats = stats.reindex(_grid(rows))
    stats["count"] = stats["count"].fillna(0).astype(int)
    return stats


def range_error_ratios(rows: pd.DataFrame, mode: str) -> pd.DataFrame:
    """Monte Carlo range-error ratios constrained / unconstrained over paired successful runs
    (figures 9a, 9b), per (amplitude, frequency).

    ``mean``: ``|mean(err_range | mode)| / |mean(err_range | unconstrained)|``, the improvement
    in mean (bias) range error; ``variance``: ratio of sample variances (ddof 1, needs two pairs).
    Masked where the unconstrained |mean| is at or below the range floor, or its variance at or
    below the floor squared.
    """
    pairs = _paired(rows, mode)
    keys = [pairs["amplitude"], pairs["frequency"]]
    unc = pairs["err_range_unc"].groupby(keys)
    con = pairs["err_range_con"].groupby(keys)
    floor = pd.Series(ratio_floor("range", pairs["true_range_unc"], 0.0), index=pairs.index).groupby(keys).mean()
    mean_unc, var_unc = unc.mean().abs(), unc.var(ddof=1)
    out = pd.DataFrame({
        "mean": (con.mean().abs() / mean_unc).where(mean_unc > floor),
        "variance": (con.var(ddof=1) / var_unc).where(var_unc > floor**2),
    })
    return out.reindex(_grid(rows))

