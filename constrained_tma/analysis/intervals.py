"""Monte Carlo statistics of figures 8 and 9 per grid point, with 95% bootstrap intervals.

For every (solver, mode, amplitude, noise level, frequency) of a sweep table:

- figure 8: the mean speed estimate ``mean(S_hat)`` (L/s) over the successful runs, with its
  percentile-bootstrap interval (:func:`constrained_tma.analysis.uncertainty.mean_ci`) and the number of
  runs that entered;
- figure 9a: the ratio of mean range errors ``|mean(e_con)| / |mean(e_unc)|``, read also as the
  ratio of mean |range errors| ``mean(|e_con|) / mean(|e_unc|)`` (``abs_*``: figure ``fig9a_abs``),
  and figure 9b the ratio of range-error variances ``var(e_con) / var(e_unc)`` (sample variances, ddof 1), each
  over the runs where both the constrained and the unconstrained solve succeeded (the same
  realization under two modes: a paired bootstrap, :func:`constrained_tma.analysis.uncertainty.ratio_ci`),
  with the number of pairs.

These are the definitions of :func:`constrained_tma.figures.data.range_error_ratios` (the points
the figures draw); the intervals say how far 30 runs pin them down. The range error is taken at
t = 0 (``err_range``) or, with ``reference="end"``, at the last sample (``err_range_end``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..scenario import UNCONSTRAINED
from .uncertainty import mean_ci, ratio_ci

__all__ = ["GRID_KEYS", "PAIR_KEYS", "REFERENCES", "monte_carlo_intervals", "range_error_column",
           "range_ratio_intervals", "speed_intervals"]

GRID_KEYS = ["amplitude", "delay_std_s", "frequency"]
PAIR_KEYS = [*GRID_KEYS, "run"]
# Reference time of a range error -> its column: t = 0 (the contract) or the last sample.
REFERENCES = {"start": "err_range", "end": "err_range_end"}


def range_error_column(reference: str) -> str:
    """The table column of the range error at ``reference`` (``"start"``: t = 0, ``"end"``)."""
    try:
        return REFERENCES[reference]
    except KeyError:
        raise ValueError(f"reference must be one of {', '.join(REFERENCES)}, got {reference!r}") from None


def _abs_mean(values, axis=-1):
    return np.abs(np.mean(values, axis=axis))


def _mean_abs(values, axis=-1):
    return np.mean(np.abs(values), axis=axis)


def _variance(values, axis=-1):
    return np.var(values, axis=axis, ddof=1)


def _keys(rows: pd.DataFrame, keys) -> list[str]:
    return [k for k in keys if k in rows.columns]


def speed_intervals(rows: pd.DataFrame) -> pd.DataFrame:
    """Figure 8 per (solver, mode, amplitude, noise level, frequency): ``runs``, ``mean_speed``
    (L/s) and its interval ``speed_low``/``speed_high``, over the successful rows, and the
    ``true_speed`` (L/s)."""
    ok = rows[rows["success"].astype(bool)]
    keys = _keys(ok, ["solver", "mode", *GRID_KEYS])
    out = []
    for key, group in ok.groupby(keys, sort=True):
        values = group["est_speed"].to_numpy(dtype=float)
        low, high = mean_ci(values)
        out.append({**dict(zip(keys, key)), "runs": int(np.isfinite(values).sum()),
                    "true_speed": float(group["true_speed"].mean()),
                    "mean_speed": float(np.nanmean(values)), "speed_low": low, "speed_high": high})
    return pd.DataFrame(out, columns=[*keys, "runs", "true_speed", "mean_speed", "speed_low", "speed_high"])


def range_ratio_intervals(rows: pd.DataFrame, reference: str = "start") -> pd.DataFrame:
    """Figures 9a, 9b per (solver, constrained mode, amplitude, noise level, frequency):
    ``pairs``, ``mean_ratio`` (9a) with ``mean_low``/``mean_high``, ``abs_ratio`` (9a of mean
    |error|) with ``abs_low``/``abs_high``, ``variance_ratio`` (9b) with
    ``variance_low``/``variance_high``; range errors at ``reference`` (module docstring)."""
    column = range_error_column(reference)
    ok = rows[rows["success"].astype(bool)]
    keys = _keys(ok, PAIR_KEYS)
    columns = ["solver", "mode", *[k for k in GRID_KEYS if k in keys], "pairs", "mean_ratio", "mean_low",
               "mean_high", "abs_ratio", "abs_low", "abs_high", "variance_ratio", "variance_low", "variance_high"]
    out = []
    for solver, mine in ok.groupby("solver", sort=False):
        unc = mine[mine["mode"] == UNCONSTRAINED][[*keys, column]]
        for mode in [m for m in pd.unique(mine["mode"]) if m != UNCONSTRAINED]:
            con = mine[mine["mode"] == mode][[*keys, column]]
            pairs = unc.merge(con, on=keys, suffixes=("_unc", "_con"))
            grid = [k for k in keys if k != "run"]
            for key, group in pairs.groupby(grid, sort=True):
                e_unc = group[f"{column}_unc"].to_numpy(dtype=float)
                e_con = group[f"{column}_con"].to_numpy(dtype=float)
                keep = np.isfinite(e_unc) & np.isfinite(e_con)
                e_unc, e_con = e_unc[keep], e_con[keep]
                line = {"solver": solver, "mode": mode, **dict(zip(grid, np.atleast_1d(key))), "pairs": int(keep.sum())}
                with np.errstate(divide="ignore", invalid="ignore"):
                    line["mean_ratio"] = float(_abs_mean(e_con) / _abs_mean(e_unc)) if keep.any() else np.nan
                    line["abs_ratio"] = float(_mean_abs(e_con) / _mean_abs(e_unc)) if keep.any() else np.nan
                    line["variance_ratio"] = float(_variance(e_con) / _variance(e_unc)) if keep.sum() > 1 else np.nan
                line["mean_low"], line["mean_high"] = ratio_ci(e_con, e_unc, statistic=_abs_mean)
                line["abs_low"], line["abs_high"] = ratio_ci(e_con, e_unc, statistic=_mean_abs)
                line["variance_low"], line["variance_high"] = ratio_ci(e_con, e_unc, statistic=_variance)
                out.append(line)
    return pd.DataFrame(out, columns=columns)


def monte_carlo_intervals(rows: pd.DataFrame, reference: str = "start") -> pd.DataFrame:
    """:func:`speed_intervals` joined with :func:`range_ratio_intervals` (NaN ratios for the
    unconstrained mode): one row per (solver, mode, amplitude, noise level, frequency), solvers
    and modes in table order (unconstrained first)."""
    speed = speed_intervals(rows)
    ratios = range_ratio_intervals(rows, reference)
    keys = [k for k in ["solver", "mode", *GRID_KEYS] if k in speed.columns and k in ratios.columns]
    out = speed.merge(ratios, on=keys, how="outer")
    solver_rank = {name: i for i, name in enumerate(pd.unique(rows["solver"]))}
    modes = sorted(pd.unique(rows["mode"]), key=lambda m: m != UNCONSTRAINED)
    mode_rank = {name: i for i, name in enumerate(modes)}
    ranks = pd.DataFrame({"_solver": out["solver"].map(solver_rank), "_mode": out["mode"].map(mode_rank)})
    order = pd.concat([out, ranks], axis=1).sort_values(["_solver", "_mode", *keys[2:]], kind="stable").index
    return out.loc[order].reset_index(drop=True)
