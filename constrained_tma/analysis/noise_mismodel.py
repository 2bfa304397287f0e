"""Noise and mismodelling together: bias, spread and RMSE against the delay noise, beside the Cramer-Rao bound.

For the ``noise_mismodel`` scenario (the paper's geometry with the distortion present and a
noise-level axis), one row per (solver, mode, frequency, delay_std_s) of a sweep table
(:func:`noise_table`), for range (L, at t = 0) and speed (L/s).

Definitions (over the successful rows of the group, errors signed and on the known side)
    ``bias_<p> = mean(e)``; ``std_<p> = sqrt(mean((e - bias)^2))`` (ddof 0, so that
    ``rmse^2 = bias^2 + std^2`` exactly); ``rmse_<p> = sqrt(mean(e^2))``. With the scenario's
    random phase the std holds two spreads: the noise's and the run-to-run variation of the
    mismodelling error over the phase (at the lowest noise level nearly all of it); the bias is
    the phase average of the mismodelling error plus any bias of the noise (nonlinearity).

    95% intervals: ``bias_<p>_low/high`` is :func:`~constrained_tma.analysis.uncertainty.mean_ci` of
    the errors; ``rmse_<p>_low/high`` the square roots of the ends of ``mean_ci`` of ``e^2`` (the
    percentile interval of the RMSE, up to the interpolation between two neighbouring resamples);
    ``std_<p>_low/high`` scipy's percentile bootstrap of the std with the same resamples and seed
    (:data:`~constrained_tma.analysis.uncertainty.RESAMPLES`, ``SEED``), for the figure's bands.

Cramer-Rao bound (``crb_<p>``, ``efficiency_<p> = rmse / crb``)
    The first-order std at the truth (:func:`~constrained_tma.analysis.bounds.crlb_std`) of the
    Problem the scenario's noise-free copy realizes at that (frequency, amplitude), weighted at
    the row's noise level (``[noise] weight_std_s`` = the level, so ``J^T J`` is the Fisher
    information of that level). Each mode against the bound it is held to at the truth
    (:func:`constrained_tma.analysis.theory.mode_bounds`, as the report's efficiency section):
    the unconstrained mode against ``(J^T J)^-1``, the equality ``S_min = S_max = S_true``
    against the speed-fixed bound (``crlb(..., speed_fixed=True)``, Stoica and Ng 1998; its speed
    std is 0 and the speed's efficiency NaN); a mode with no bound gets NaN. The bound knows
    nothing of the mismodelling: ``efficiency >> 1`` is the mismodelling's share of the error.
    ``crb_speed_2nd``: the speed RMSE the bound predicts to second order
    (:func:`~constrained_tma.analysis.theory.second_order_speed`), which the first-order speed std
    misses once the course spread is large (past about 5e-5 s here).

Where the bias dominates (:func:`bias_crossover`)
    The bias dominates the RMSE where ``|bias| > std`` (``bias^2 > rmse^2 / 2``). Per (solver,
    mode, frequency) the noise level where ``log(|bias| / std)`` first falls through 0 from the
    lowest level up, interpolated linearly in ``log(sigma)`` between the two grid levels around it.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd
from scipy import stats

from ..scenario import Scenario
from .bounds import crlb, polar_std
from .theory import builtin, describes, mode_bounds, noise_free, second_order_speed
from .uncertainty import LEVEL, RESAMPLES, SEED, mean_ci

__all__ = ["NOISE_PARAMETERS", "GROUP_KEYS", "bias_crossover", "bound_stds", "noise_table", "table_scenario"]

NOISE_PARAMETERS = ("range", "speed")
GROUP_KEYS = ["solver", "mode", "frequency", "delay_std_s"]


def table_scenario(table: pd.DataFrame, scenario: Scenario | None = None) -> Scenario:
    """``scenario``, else the built-in scenario the table's rows name, if it describes them
    (:func:`~constrained_tma.analysis.theory.describes`); ``ValueError`` otherwise."""
    if scenario is not None:
        return scenario
    names = list(pd.unique(table["scenario"])) if "scenario" in table.columns else []
    found = builtin(names[0]) if len(names) == 1 else None
    if found is None or not describes(found, table):
        raise ValueError(f"the Cramer-Rao bounds need the scenario the table was swept from (the table names "
                         f"{names or 'none'}, which is no built-in that matches it): pass scenario=")
    return found


def bound_stds(scenario: Scenario, frequency: float, amplitude: float, delay_std_s: float) -> dict[str, dict]:
    """Bound name -> Cramer-Rao stds (range, bearing, speed, course and ``speed_2nd``) at the truth of
    ``scenario``'s noise-free Problem at (frequency, amplitude), weighted at ``delay_std_s`` (> 0)."""
    data = noise_free(scenario).to_dict()
    data["noise"] = {"delay_std_s": 0.0, "weight_std_s": float(delay_std_s)}
    case = Scenario.from_dict(data, source=scenario.source).realize(frequency, amplitude, seed=0)
    out = {}
    for bound in ("unconstrained", "speed-fixed"):
        covariance = crlb(case.problem, case.truth, speed_fixed=bound == "speed-fixed")
        stds = polar_std(case.problem, case.truth, covariance)
        stds["speed_2nd"] = second_order_speed(covariance, case.truth)[1]
        if bound == "speed-fixed":  # |v| is held exactly: no speed error at any order
            stds["speed"] = stds["speed_2nd"] = 0.0
        out[bound] = stds
    return out


def _std(values, axis=-1):
    return np.std(values, axis=axis)


def _std_ci(values) -> tuple[float, float]:
    """Percentile-bootstrap interval of the std (ddof 0) of the finite ``values`` (module docstring)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size < 2:
        return math.nan, math.nan
    if np.all(values == values[0]):
        return 0.0, 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        result = stats.bootstrap((values,), _std, n_resamples=RESAMPLES, vectorized=True, confidence_level=LEVEL,
                                 method="percentile", rng=np.random.default_rng(SEED))
    low, high = result.confidence_interval
    return float(low), float(high)


def _statistics(errors, parameter: str) -> dict:
    e = np.asarray(errors, dtype=float)
    e = e[np.isfinite(e)]
    p = parameter
    if not e.size:
        return dict.fromkeys([f"{s}_{p}{end}" for s in ("bias", "std", "rmse") for end in ("", "_low", "_high")],
                             math.nan)
    mse_low, mse_high = mean_ci(e**2)
    bias_low, bias_high = mean_ci(e)
    std_low, std_high = _std_ci(e)
    return {f"bias_{p}": float(np.mean(e)), f"bias_{p}_low": bias_low, f"bias_{p}_high": bias_high,
            f"std_{p}": float(np.std(e)), f"std_{p}_low": std_low, f"std_{p}_high": std_high,
            f"rmse_{p}": float(np.sqrt(np.mean(e**2))), f"rmse_{p}_low": math.sqrt(mse_low),
            f"rmse_{p}_high": math.sqrt(mse_high)}


def _columns() -> list[str]:
    per = [f"{s}_{p}{end}" for p in NOISE_PARAMETERS for s in ("bias", "std", "rmse") for end in ("", "_low", "_high")]
    crb = [c for p in NOISE_PARAMETERS for c in (f"crb_{p}", f"efficiency_{p}")]
    return ["solver", "mode", "bound", "frequency", "delay_std_s", "runs", "mirrors", *per, *crb, "crb_speed_2nd"]


def _bound_columns(stds: dict | None, line: dict) -> dict:
    out = {}
    for p in NOISE_PARAMETERS:
        crb = float(stds[p]) if stds is not None else math.nan
        out[f"crb_{p}"] = crb
        out[f"efficiency_{p}"] = line[f"rmse_{p}"] / crb if crb > 0.0 else math.nan
    out["crb_speed_2nd"] = float(stds["speed_2nd"]) if stds is not None else math.nan
    return out


def noise_table(table: pd.DataFrame, scenario: Scenario | None = None) -> pd.DataFrame:
    """Per (solver, mode, frequency, delay_std_s): bias, std and RMSE of range and speed with 95%
    intervals, the Cramer-Rao std of the mode's bound at that noise level and RMSE / bound (module
    docstring). ``scenario``: the one the table was swept from (default: the built-in the table
    names). Rows in table order of solvers and modes, then by frequency and noise level."""
    scenario = table_scenario(table, scenario)
    bounds_of = mode_bounds(scenario)
    ok = table[table["success"].astype(bool)]
    cache: dict[tuple, dict] = {}
    out = []
    order = {k: {v: i for i, v in enumerate(pd.unique(table[k]))} for k in ("solver", "mode")}
    for key, rows in ok.groupby(GROUP_KEYS, sort=False):
        solver, mode, frequency, level = key
        line = {"solver": solver, "mode": mode, "bound": bounds_of.get(mode), "frequency": float(frequency),
                "delay_std_s": float(level), "runs": len(rows),
                "mirrors": int(rows["mirror"].astype(bool).sum()) if "mirror" in rows.columns else 0}
        for p in NOISE_PARAMETERS:
            line.update(_statistics(rows[f"err_{p}"], p))
        amplitude = float(rows["amplitude"].iloc[0]) if "amplitude" in rows.columns else scenario.amplitudes[0]
        stds = None
        if line["bound"] is not None and level > 0.0:
            at = (float(frequency), amplitude, float(level))
            if at not in cache:
                cache[at] = bound_stds(scenario, *at)
            stds = cache[at][line["bound"]]
        out.append({**line, **_bound_columns(stds, line)})
    frame = pd.DataFrame(out, columns=_columns())
    ranks = frame["solver"].map(order["solver"]).rename("_s"), frame["mode"].map(order["mode"]).rename("_m")
    index = pd.concat([frame, *ranks], axis=1).sort_values(["_s", "_m", "frequency", "delay_std_s"]).index
    return frame.loc[index].reset_index(drop=True)


def _crossing(levels: np.ndarray, log_ratio: np.ndarray) -> tuple[float, str]:
    """(sigma where log(|bias|/std) first falls through 0, where): ``between`` two levels, ``below``
    the lowest (the std dominates already there: NaN), ``above`` the highest (NaN)."""
    if not log_ratio.size or not log_ratio[0] > 0.0:
        return math.nan, "below"
    for i in range(len(levels) - 1):
        a, b = log_ratio[i], log_ratio[i + 1]
        if a > 0.0 and not b > 0.0:
            if not np.isfinite(b):  # std or bias undefined at the upper level: no interpolation
                return float(levels[i + 1]), "between"
            t = a / (a - b)
            lo, hi = math.log(levels[i]), math.log(levels[i + 1])
            return float(math.exp(lo + t * (hi - lo))), "between"
    return math.nan, "above"


def bias_crossover(noise: pd.DataFrame, parameter: str = "speed") -> pd.DataFrame:
    """Per (solver, mode, frequency) of a :func:`noise_table`: ``crossover_s``, the noise level below
    which ``|bias| > std`` for ``parameter`` (module docstring), ``where`` it lies (``between`` two grid
    levels, else ``below`` the lowest or ``above`` the highest, with NaN), and the grid's
    ``lowest_s``/``highest_s``."""
    out = []
    for (solver, mode, frequency), rows in noise.groupby(["solver", "mode", "frequency"], sort=False):
        rows = rows[rows["delay_std_s"] > 0.0].sort_values("delay_std_s")
        levels = rows["delay_std_s"].to_numpy(dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            log_ratio = np.log(np.abs(rows[f"bias_{parameter}"].to_numpy(dtype=float))
                               / rows[f"std_{parameter}"].to_numpy(dtype=float))
        crossover, where = _crossing(levels, log_ratio)
        out.append({"solver": solver, "mode": mode, "frequency": float(frequency), "parameter": parameter,
                    "crossover_s": crossover, "where": where,
                    "lowest_s": float(levels[0]) if levels.size else math.nan,
                    "highest_s": float(levels[-1]) if levels.size else math.nan})
    return pd.DataFrame(out, columns=["solver", "mode", "frequency", "parameter", "crossover_s", "where", "lowest_s",
                                      "highest_s"])
