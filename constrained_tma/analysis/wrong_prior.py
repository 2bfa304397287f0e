"""A wrong speed prior: what a speed constraint off the true speed costs against what a right one buys.

For the ``wrong_prior`` scenario (the figure-8 Monte Carlo set-up with equality priors
``S_min = S_max = k S_true`` for k off 1 and upper bounds ``S_min = 0, S_max = k S_true``), one
row per (solver, mode, frequency) of a sweep table (:func:`prior_table`).

Definitions
    *Prior.* ``prior_min = speed_min / true_speed`` and ``prior_max = speed_max / true_speed``
    (medians over the mode's rows; the table's ``speed_min``/``speed_max`` are the absolute bounds
    in L/s, ``true_speed`` the truth's speed). ``kind``: ``unconstrained`` (no speed bound),
    ``equality`` (``prior_min == prior_max``, relative tolerance 1e-9), ``upper`` (``prior_min ==
    0``, ``prior_max`` finite), ``interval`` otherwise. ``factor``: ``prior_min`` of an equality,
    ``prior_max`` of an upper bound (NaN otherwise) -- the k of the scenario's labels.

    *Errors.* The signed errors of the table (``err_range`` at t = 0, L; ``err_speed``, L/s),
    taken on the contact's known side (:mod:`constrained_tma.study.harness`); failed rows are left
    out of everything. ``tasks``: the mode's rows at that (solver, frequency), ``runs``: the successful ones.

    *Ratio.* ``ratio_<p> = mean(|e_con|) / mean(|e_unc|)`` over the *pairs*: the runs (same
    realization: same frequency, amplitude, noise level and run) where the constrained mode and
    the unconstrained one of the same solver both succeeded (``pairs``). Below 1 the prior helps,
    above 1 it costs. Its 95% interval ``ratio_<p>_low``/``ratio_<p>_high`` is the paired
    percentile bootstrap of :func:`constrained_tma.analysis.uncertainty.ratio_ci` (resampling the
    pairs, i.e. the runs). NaN for the unconstrained mode itself (the reference, ratio 1 by
    definition). The speed ratio of the right equality prior (k = 1) is ~0: the speed is then
    exact to the solver's tolerance.

    *RMSE.* ``rmse_<p> = sqrt(mean(e^2))`` of the signed errors over the mode's successful rows
    (range L, speed L/s): bias and spread together.

:func:`prior_findings` reduces the table to what the report says in words: per (solver,
frequency) how far below and above 1 the equality prior's k may go and still lower the mean range
error (interval below 1), what the worst equality prior tried costs, and the loosest ``S_max``
that still lowers it.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ..scenario import UNCONSTRAINED
from .uncertainty import ratio_ci

__all__ = ["FINDINGS", "KINDS", "PAIR_KEYS", "PRIOR_PARAMETERS", "prior_kind", "prior_table", "prior_findings"]

PRIOR_PARAMETERS = ("range", "speed")
KINDS = ("unconstrained", "equality", "upper", "interval")
# A constrained and an unconstrained row of one realization (the harness's task key less solver and mode).
PAIR_KEYS = ["amplitude", "delay_std_s", "turn_deg", "run"]
EQUALITY_RTOL = 1e-9


def prior_kind(prior_min: float, prior_max: float) -> tuple[str, float]:
    """(kind, factor) of a speed bound ``[prior_min, prior_max]`` in multiples of the true speed
    (module docstring); NaN bounds: ``("unconstrained", nan)``."""
    if not (math.isfinite(prior_min) or math.isfinite(prior_max)):
        return "unconstrained", math.nan
    if math.isclose(prior_min, prior_max, rel_tol=EQUALITY_RTOL):
        return "equality", float(prior_min)
    if prior_min == 0.0 and math.isfinite(prior_max):
        return "upper", float(prior_max)
    return "interval", math.nan


def _prior(rows: pd.DataFrame) -> tuple[float, float]:
    """(prior_min, prior_max) of one mode's rows: its speed bounds over the true speed (medians)."""
    if "speed_min" not in rows.columns:
        return math.nan, math.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        lo = (rows["speed_min"] / rows["true_speed"]).to_numpy(dtype=float)
        hi = (rows["speed_max"] / rows["true_speed"]).to_numpy(dtype=float)
    lo, hi = lo[~np.isnan(lo)], hi[~np.isnan(hi)]
    return (float(np.median(lo)) if lo.size else math.nan), (float(np.median(hi)) if hi.size else math.nan)


def _abs_mean(values, axis=-1):
    return np.mean(np.abs(values), axis=axis)


def _rmse(values) -> float:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(values**2))) if values.size else math.nan


def _ratio_columns(pairs: pd.DataFrame) -> dict:
    line = {"pairs": 0}
    for p in PRIOR_PARAMETERS:
        con, unc = pairs[f"err_{p}_con"].to_numpy(dtype=float), pairs[f"err_{p}_unc"].to_numpy(dtype=float)
        keep = np.isfinite(con) & np.isfinite(unc)
        con, unc = con[keep], unc[keep]
        line["pairs"] = max(line["pairs"], int(keep.sum()))
        with np.errstate(divide="ignore", invalid="ignore"):
            line[f"ratio_{p}"] = float(_abs_mean(con) / _abs_mean(unc)) if keep.any() else math.nan
        line[f"ratio_{p}_low"], line[f"ratio_{p}_high"] = ratio_ci(con, unc, statistic=_abs_mean)
    return line


def _columns() -> list[str]:
    ratios = [f"ratio_{p}{end}" for p in PRIOR_PARAMETERS for end in ("", "_low", "_high")]
    return ["solver", "mode", "kind", "factor", "prior_min", "prior_max", "frequency", "tasks", "runs", "pairs",
            *ratios, *[f"rmse_{p}" for p in PRIOR_PARAMETERS]]


def _groups(frame: pd.DataFrame, keys: list[str]) -> dict:
    return {key: rows for key, rows in frame.groupby(keys, sort=False)}


def prior_table(table: pd.DataFrame) -> pd.DataFrame:
    """Per (solver, mode, frequency) of a sweep table: the prior, mean-|error| ratios constrained /
    unconstrained of range and speed with paired 95% bootstrap intervals, and the RMSEs (module
    docstring). Rows in table order of solvers, modes (unconstrained first), then by frequency."""
    keys = [k for k in PAIR_KEYS if k in table.columns]
    errors = [f"err_{p}" for p in PRIOR_PARAMETERS]
    group = ["solver", "mode", "frequency"]
    wanted = [*group, "success", "speed_min", "speed_max", "true_speed", *keys, *errors]
    data = table[[c for c in wanted if c in table.columns]].astype({"solver": object, "mode": object})
    ok = data[data["success"].astype(bool)]
    unc = ok[ok["mode"] == UNCONSTRAINED][["solver", "frequency", *keys, *errors]]
    pairs = _groups(unc.merge(ok[ok["mode"] != UNCONSTRAINED][[*group, *keys, *errors]],
                              on=["solver", "frequency", *keys], suffixes=("_unc", "_con")), group)
    successes = _groups(ok, group)
    priors = {key: _prior(rows) for key, rows in _groups(data, ["solver", "mode"]).items()}
    modes = {m: i for i, m in enumerate(sorted(pd.unique(data["mode"]), key=lambda m: m != UNCONSTRAINED))}
    solvers = {s: i for i, s in enumerate(pd.unique(data["solver"]))}
    tasks = data.groupby(group, sort=False).size()
    out = []
    for solver, mode, frequency in sorted(tasks.index, key=lambda k: (solvers[k[0]], modes[k[1]], k[2])):
        lo, hi = priors[solver, mode]
        kind, factor = prior_kind(lo, hi) if mode != UNCONSTRAINED else ("unconstrained", math.nan)
        at = successes.get((solver, mode, frequency), data.iloc[:0])
        line = {"solver": solver, "mode": mode, "kind": kind, "factor": factor, "prior_min": lo, "prior_max": hi,
                "frequency": float(frequency), "tasks": int(tasks[solver, mode, frequency]), "runs": len(at),
                **{f"rmse_{p}": _rmse(at[f"err_{p}"]) for p in PRIOR_PARAMETERS}}
        if mode != UNCONSTRAINED:
            empty = pd.DataFrame(columns=[f"{e}_{s}" for e in errors for s in ("unc", "con")], dtype=float)
            line.update(_ratio_columns(pairs.get((solver, mode, frequency), empty)))
        out.append(line)
    frame = pd.DataFrame(out, columns=_columns())
    return frame.astype({"tasks": int, "runs": int, "pairs": float})


def _helps(rows: pd.DataFrame, parameter: str) -> np.ndarray:
    """Whether the prior lowers the mean |error| of ``parameter`` at 95%: its interval lies below 1."""
    return (rows[f"ratio_{parameter}_high"] < 1.0).to_numpy(dtype=bool)


def _reach(factors: np.ndarray, helps: np.ndarray) -> float:
    """The last of ``factors`` (in the order given) up to which every one helps; NaN if the first does not."""
    good = factors[np.cumprod(helps).astype(bool)]
    return float(good[-1]) if good.size else math.nan


def _worst(rows: pd.DataFrame, parameter: str) -> tuple[float, float]:
    """(largest ratio, its factor) of ``rows``; NaN without a finite ratio."""
    ratios = rows[f"ratio_{parameter}"].to_numpy(dtype=float)
    if not np.isfinite(ratios).any():
        return math.nan, math.nan
    at = int(np.nanargmax(ratios))
    return float(ratios[at]), float(rows["factor"].iloc[at])


def _equality_findings(eq: pd.DataFrame, parameter: str) -> dict:
    below = eq[eq["factor"] <= 1.0 + EQUALITY_RTOL].sort_values("factor", ascending=False)
    above = eq[eq["factor"] >= 1.0 - EQUALITY_RTOL].sort_values("factor")
    worst, worst_factor = _worst(eq, parameter)
    return {"equality_low": _reach(below["factor"].to_numpy(), _helps(below, parameter)),
            "equality_high": _reach(above["factor"].to_numpy(), _helps(above, parameter)),
            "equality_worst": worst, "equality_worst_factor": worst_factor}


def _upper_findings(up: pd.DataFrame, parameter: str) -> dict:
    up = up.sort_values("factor")
    ratios = up[f"ratio_{parameter}"].to_numpy(dtype=float)
    best = int(np.nanargmin(ratios)) if np.isfinite(ratios).any() else None
    return {"upper_reach": _reach(up["factor"].to_numpy(), _helps(up, parameter)),
            "upper_best": float(ratios[best]) if best is not None else math.nan,
            "upper_best_factor": float(up["factor"].iloc[best]) if best is not None else math.nan}


FINDINGS = ["solver", "frequency", "equality_low", "equality_high", "equality_worst", "equality_worst_factor",
            "upper_reach", "upper_best", "upper_best_factor"]


def prior_findings(prior: pd.DataFrame, parameter: str = "range") -> pd.DataFrame:
    """Per (solver, frequency) of a :func:`prior_table` with constrained rows, for ``parameter``:

    - ``equality_low`` / ``equality_high``: the equality prior lowers the mean |error| (interval
      below 1) for every k tried from 1 down to ``equality_low`` and from 1 up to
      ``equality_high`` (NaN: not even k = 1 does); ``equality_worst``: the largest ratio of an
      equality prior (what the worst prior tried costs), at k = ``equality_worst_factor``;
    - ``upper_reach``: the loosest ``S_max / S_true`` such that it and every tighter upper bound
      tried lower the mean |error| (NaN: not even the tightest); ``upper_best``: the least ratio
      of an upper bound, at ``upper_best_factor``.
    """
    out = []
    for (solver, frequency), rows in prior.groupby(["solver", "frequency"], sort=False):
        if not (rows["kind"] != UNCONSTRAINED).any():
            continue
        out.append({"solver": solver, "frequency": float(frequency),
                    **_equality_findings(rows[rows["kind"] == "equality"], parameter),
                    **_upper_findings(rows[rows["kind"] == "upper"], parameter)})
    return pd.DataFrame(out, columns=FINDINGS)
