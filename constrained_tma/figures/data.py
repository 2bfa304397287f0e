"""The data each figure shows, taken from the sweep table (no drawing here).

Rows are selected by scenario, solver, mode and noise level; failed rows are left out of every
mean and ratio; constrained and unconstrained rows are paired by (frequency, amplitude, run),
the same realization (:mod:`constrained_tma.study.harness`).

What the figures mark beside the curves (the ``*_points`` functions)
    *Failed points*: a point without a successful row (or pair) keeps the value its failed
    rows give (drawn hollow), or ``inf`` when they give none (no finite estimate). *Local
    minima*: rows whose cost exceeds the best successful solver's on the same task by more
    than :data:`constrained_tma.study.comparison.COST_GAP_TOL` (:func:`with_local_minima`). *Exact*:
    a ratio whose constrained error is at or below the same floor that masks the
    unconstrained one (:func:`~constrained_tma.study.comparison.ratio_floor`, one part in a million of the truth's scale): the
    constrained estimate is exact to the accuracy of the solve (the feasibility tolerance is
    the same 1e-6, :data:`constrained_tma.numerics.tolerances.FEASIBILITY_RTOL`), and its ratio (e.g.
    1e-17 for the speed under an equality bound) carries no information beyond "exact".
    *Monte Carlo uncertainty*: 95% percentile-bootstrap intervals
    (:mod:`constrained_tma.analysis.uncertainty`) of the figure-8 means and the figure-9 ratios, with
    the number of runs (pairs) each point used.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from scipy.stats import DegenerateDataWarning

from ..analysis import uncertainty
from ..metrics import PARAMETERS
from ..scenario import UNCONSTRAINED
from ..study.comparison import COST_GAP_TOL, cost_gaps, ratio_floor

__all__ = ["FigureDataError", "LOCAL_MINIMUM", "PAIR_KEYS",
           "constrained_modes", "error_ratios", "mode_rows", "modes_of", "one_noise_level", "one_solver",
           "range_error_ratios", "range_ratio_points", "ratio_points", "run_points",
           "scenario_rows", "sensitivity_points", "speed_sensitivity", "speed_statistics", "with_local_minima"]

PAIR_KEYS = ["frequency", "amplitude", "run"]
# Column the figures add to a table: the row's cost gap is above comparison.COST_GAP_TOL.
LOCAL_MINIMUM = "local_minimum"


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


def pick_one(names: list, value, what: str, shows: str):
    """``value``, checked to be one of ``names`` (the table's ``what``s); None: the only one."""
    if value is None:
        if len(names) != 1:
            raise FigureDataError(f"{shows}; pick one of {names}")
        return names[0]
    if value not in names:
        raise FigureDataError(f"table has no rows of {what} {value!r} (it holds {names})")
    return value


def one_solver(rows: pd.DataFrame, solver: str | None) -> str:
    return pick_one(list(pd.unique(rows["solver"])), solver, "solver", "this figure shows one solver")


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


def _paired(rows: pd.DataFrame, mode: str, successful: bool = True) -> pd.DataFrame:
    """Unconstrained and ``mode`` rows of one solver joined on (frequency, amplitude, noise level,
    run), kept only where both solves succeeded (``successful``; else every pair): the ratio
    compares one realization under two modes."""
    unc = mode_rows(rows, UNCONSTRAINED)
    con = mode_rows(rows, mode)
    keys = PAIR_KEYS + [k for k in ("delay_std_s", "turn_deg") if k in rows.columns]
    pairs = unc.merge(con, on=keys, suffixes=("_unc", "_con"))
    if not successful:
        return pairs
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
    is at or below :func:`~constrained_tma.study.comparison.ratio_floor`, or where no pair succeeded.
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
    in mean (bias) range error; ``mean_abs``: ``mean(|err_range| | mode) / mean(|err_range| |
    unconstrained)`` (figure 9a read as the typical error: under a random phase the mean error is
    near zero and its ratio undecided); ``variance``: ratio of sample variances (ddof 1, needs two
    pairs). Masked where the unconstrained |mean| (mean |error|) is at or below the range floor, or
    its variance at or below the floor squared.
    """
    pairs = _paired(rows, mode)
    keys = [pairs["amplitude"], pairs["frequency"]]
    unc = pairs["err_range_unc"].groupby(keys)
    con = pairs["err_range_con"].groupby(keys)
    floor = pd.Series(ratio_floor("range", pairs["true_range_unc"], 0.0), index=pairs.index).groupby(keys).mean()
    mean_unc, var_unc = unc.mean().abs(), unc.var(ddof=1)
    abs_unc = pairs["err_range_unc"].abs().groupby(keys).mean()
    out = pd.DataFrame({
        "mean": (con.mean().abs() / mean_unc).where(mean_unc > floor),
        "mean_abs": (pairs["err_range_con"].abs().groupby(keys).mean() / abs_unc).where(abs_unc > floor),
        "variance": (con.var(ddof=1) / var_unc).where(var_unc > floor**2),
    })
    return out.reindex(_grid(rows))



# -- what the figures mark: failed points, local minima, exact ratios, Monte Carlo intervals ----
def with_local_minima(rows: pd.DataFrame) -> pd.DataFrame:
    """``rows`` with a boolean column :data:`LOCAL_MINIMUM`: the row's relative cost gap to the
    best successful solver on its task (:func:`constrained_tma.study.comparison.cost_gaps`, over every
    solver of ``rows``) is above :data:`constrained_tma.study.comparison.COST_GAP_TOL`. Failed rows are
    False (they are marked as failed). A table without costs is returned as is."""
    if LOCAL_MINIMUM in rows.columns or "cost" not in rows.columns or rows.empty:
        return rows

    gaps = cost_gaps(rows)
    return rows.assign(**{LOCAL_MINIMUM: (gaps > COST_GAP_TOL).fillna(False).to_numpy(dtype=bool)})


def _local(rows: pd.DataFrame) -> pd.Series:
    return rows[LOCAL_MINIMUM].astype(bool) if LOCAL_MINIMUM in rows.columns else pd.Series(False, rows.index)


def _failed_value(values: pd.Series) -> float:
    """What a failed point shows: the mean of its finite values, ``inf`` when it has none."""
    finite = values[np.isfinite(values.to_numpy(dtype=float))]
    return float(finite.mean()) if len(finite) else float("inf")


def sensitivity_points(rows: pd.DataFrame) -> pd.DataFrame:
    """Figures 4, 5 for one solver: per (amplitude, frequency) ``value`` (:func:`speed_sensitivity`),
    ``failed`` (the failed rows' mean relative speed error where no row succeeded, ``inf``
    without a finite one; NaN elsewhere) and ``local_minimum`` (a successful row's cost gap)."""
    grid = _grid(rows)
    relative = (rows["est_speed"] - rows["true_speed"]) / rows["true_speed"]
    ok = rows["success"].astype(bool)
    keys = [rows["amplitude"], rows["frequency"]]
    failed = relative[~ok].groupby([k[~ok] for k in keys]).agg(_failed_value).reindex(grid)
    out = pd.DataFrame({"value": speed_sensitivity(rows),
                        "failed": failed.where(ok.groupby(keys).sum().reindex(grid).fillna(0) == 0),
                        "local_minimum": (_local(rows) & ok).groupby(keys).any().reindex(grid).fillna(False)})
    return out


def run_points(rows: pd.DataFrame, column: str) -> dict[str, pd.DataFrame]:
    """Individual runs a Monte Carlo figure marks (figure 8): ``"failed"`` (failed runs) and
    ``"local_minimum"`` (successful runs in another minimum), each with columns amplitude,
    frequency and ``value`` (the run's ``column``; ``inf`` where it is not finite)."""
    ok = rows["success"].astype(bool)
    out = {}
    for name, keep in (("failed", ~ok), ("local_minimum", ok & _local(rows))):
        part = rows.loc[keep, ["amplitude", "frequency", column]].rename(columns={column: "value"})
        part["value"] = part["value"].astype(float).where(np.isfinite(part["value"].astype(float)), np.inf)
        out[name] = part.reset_index(drop=True)
    return out


def _interval(ci, *args, **kwargs) -> tuple[float, float]:
    """``ci(*args, **kwargs)``; a few runs can make resamples degenerate (e.g. a zero variance):
    their NaN interval is not drawn, and scipy's warning about it says nothing more."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DegenerateDataWarning)
        with np.errstate(divide="ignore", invalid="ignore"):
            return ci(*args, **kwargs)


def speed_points(rows: pd.DataFrame) -> pd.DataFrame:
    """Figure 8 for one mode: :func:`speed_statistics` with the 95% bootstrap interval of the
    mean (``low``, ``high``; :func:`constrained_tma.analysis.uncertainty.mean_ci`) per point."""
    stats = speed_statistics(rows)
    ok = rows[rows["success"].astype(bool)]
    groups = {key: part["est_speed"].to_numpy(float) for key, part in ok.groupby(["amplitude", "frequency"])}
    bounds = [_interval(uncertainty.mean_ci, groups[key]) if key in groups else (np.nan, np.nan) for key in stats.index]
    stats["low"], stats["high"] = (np.array([b[i] for b in bounds], dtype=float) for i in (0, 1))
    return stats


def _pair_flags(pairs: pd.DataFrame) -> np.ndarray:
    """Per pair: a successful row of it (either mode) is in another local minimum."""
    flag = np.zeros(len(pairs), dtype=bool)
    for side in ("unc", "con"):
        if f"{LOCAL_MINIMUM}_{side}" in pairs.columns:
            flag |= (pairs[f"{LOCAL_MINIMUM}_{side}"].astype(bool).to_numpy()
                     & pairs[f"success_{side}"].astype(bool).to_numpy())
    return flag


def ratio_points(rows: pd.DataFrame, mode: str) -> dict:
    """Figures 6, 7 and the generic ratio figure for one solver and ``mode``.

    Returns ``{"ratio", "exact", "failed"}`` DataFrames (columns: the parameters) indexed by
    (amplitude, frequency), and ``"point"`` (columns ``pairs``: successful pairs,
    ``failed_runs``, ``local_minimum``). ``ratio`` is :func:`error_ratios` with NaN where the
    ratio is ``exact`` (constrained mean |error| at or below :func:`~constrained_tma.study.comparison.ratio_floor`); ``failed``
    is the ratio over every pair (failed ones included) where no pair succeeded (``inf``
    where it is not finite or not positive), NaN elsewhere.
    """
    grid = _grid(rows)
    every = _paired(rows, mode, successful=False)
    ok = (every["success_unc"].astype(bool) & every["success_con"].astype(bool)).to_numpy()
    columns = {"ok": ok.astype(int), "failed_runs": (~ok).astype(int), "local": _pair_flags(every)}
    for p in PARAMETERS:
        unc, con = every[f"err_{p}_unc"].abs().to_numpy(float), every[f"err_{p}_con"].abs().to_numpy(float)
        floor = ratio_floor(p, every["true_range_unc"], every["true_speed_unc"])
        columns |= {f"unc {p}": np.where(ok, unc, np.nan), f"con {p}": np.where(ok, con, np.nan),
                    f"floor {p}": np.where(ok, floor, np.nan), f"all unc {p}": unc, f"all con {p}": con}
    groups = pd.DataFrame(columns, index=every.index).groupby([every["amplitude"], every["frequency"]])
    means = groups.mean().reindex(grid)  # over the finite values: NaN where none
    counts = groups[["ok", "failed_runs"]].sum().reindex(grid).fillna(0).astype(int)
    present = means.index.isin(groups.size().index)
    ratio, exact, failed = {}, {}, {}
    for p in PARAMETERS:
        drawn = (means[f"con {p}"] / means[f"unc {p}"]).where(means[f"unc {p}"] > means[f"floor {p}"])
        exact[p] = (means[f"con {p}"] <= means[f"floor {p}"]) & drawn.notna()
        ratio[p] = drawn.where(~exact[p])
        with np.errstate(divide="ignore", invalid="ignore"):
            value = means[f"all con {p}"] / means[f"all unc {p}"]
        value = value.where(np.isfinite(value) & (value > 0), np.inf)
        failed[p] = value.where((counts["ok"] == 0) & present)
    local = groups["local"].any().reindex(grid).fillna(False).astype(bool)
    point = pd.DataFrame({"pairs": counts["ok"], "failed_runs": counts["failed_runs"], "local_minimum": local})
    frame = {name: pd.DataFrame(d, columns=list(PARAMETERS)) for name, d in
             (("ratio", ratio), ("exact", exact), ("failed", failed))}
    return frame | {"point": point}


def _abs_mean(values, axis=-1):
    return np.abs(np.mean(values, axis=axis))


def _variance(values, axis=-1):
    return np.var(values, axis=axis, ddof=1)


def _mean_abs(values, axis=-1):
    return np.mean(np.abs(values), axis=axis)


RANGE_STATISTICS = {"mean": _abs_mean, "mean_abs": _mean_abs, "variance": _variance}  # figure 9a, 9a_abs, 9b


def range_ratio_points(rows: pd.DataFrame, mode: str, statistic: str) -> pd.DataFrame:
    """Figure 9a (``statistic="mean"``; ``"mean_abs"``: of mean |error|) or 9b (``"variance"``) for one
    solver and ``mode``, per
    (amplitude, frequency): ``ratio`` (:func:`range_error_ratios`, NaN where ``exact``: the
    constrained |mean| at or below the range floor, its variance at or below the floor
    squared), ``low``/``high`` (95% paired bootstrap interval of the ratio,
    :func:`constrained_tma.analysis.uncertainty.ratio_ci`, where the ratio is drawn), ``pairs``
    (successful pairs used), ``failed_runs``, ``failed`` (the ratio over every pair where too
    few succeeded: one for the mean, two for the variance; ``inf`` if not finite) and
    ``local_minimum``."""
    stat = RANGE_STATISTICS[statistic]
    grid = _grid(rows)
    ratio = range_error_ratios(rows, mode)[statistic]
    every = _paired(rows, mode, successful=False)
    success = (every["success_unc"].astype(bool) & every["success_con"].astype(bool)).to_numpy()
    con_all, unc_all = every["err_range_con"].to_numpy(float), every["err_range_unc"].to_numpy(float)
    floors, flags = ratio_floor("range", every["true_range_unc"], 0.0), _pair_flags(every)
    where = every.groupby(["amplitude", "frequency"]).indices
    need = 1 if statistic == "mean" else 2
    out = []
    for key in grid:
        at = where.get(key, np.empty(0, dtype=int))
        ok = at[success[at]]
        con, unc = con_all[ok], unc_all[ok]
        floor = float(np.mean(floors[ok])) if ok.size else np.nan
        exact = bool(np.isfinite(ratio[key]) and stat(con) <= (floor if statistic == "mean" else floor**2))
        drawn = bool(np.isfinite(ratio[key])) and not exact
        low, high = _interval(uncertainty.ratio_ci, con, unc, statistic=stat) if drawn else (np.nan, np.nan)
        failed = np.nan
        if ok.size < need <= at.size:
            with np.errstate(divide="ignore", invalid="ignore"):
                value = stat(con_all[at]) / stat(unc_all[at])
            failed = float(value) if np.isfinite(value) and value > 0 else np.inf
        out.append(dict(ratio=np.nan if exact else ratio[key], exact=exact, low=low, high=high, pairs=int(ok.size),
                        failed_runs=int(at.size - ok.size), failed=failed, local_minimum=bool(flags[at].any())))
    return pd.DataFrame(out, index=grid)
