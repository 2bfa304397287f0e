"""The report section of the noise-and-mismodelling study: "### Noise and mismodelling together".

What is compared, the table of :func:`constrained_tma.analysis.noise_mismodel.noise_table` (one row
per solver, mode, f_n and noise level: bias, std and RMSE of speed and range with 95% intervals,
the Cramer-Rao std of the mode's bound and RMSE / bound) and the finding in words, computed from
the same numbers (:func:`~constrained_tma.analysis.noise_mismodel.bias_crossover`): per f_n, the
noise level below which the bias dominates the RMSE, for the reference solver's unconstrained
estimate (gauss-newton when it ran), and whether the other solvers agree.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..analysis.noise_mismodel import bias_crossover, noise_table
from ..scenario import UNCONSTRAINED, Scenario
from .markdown import cell, markdown_table

__all__ = ["PAPER_LEVEL_S", "REFERENCE_SOLVER", "crossover_text", "noise_rows", "noise_mismodel_findings",
           "noise_mismodel_section"]

REFERENCE_SOLVER = "gauss-newton"
PAPER_LEVEL_S = 5e-5    # the paper's Monte Carlo noise std (figures 8-9)
DIGITS = 3
AGREE_RTOL = 0.05       # solvers agree on a crossover within 5% of the noise level

NOTES = [
    "- per solver, mode, f_n and delay noise std sigma, over the successful runs, errors signed (range at t = 0 "
    "in L, speed in L/s): bias = mean(e), std = sqrt(mean((e - bias)²)) (so RMSE² = bias² + std²), "
    "RMSE = sqrt(mean(e²)); [95%]: percentile bootstrap over the runs (`analysis.uncertainty.mean_ci` of e and "
    "of e², the RMSE's ends the square roots).",
    "- with the random phase the std holds the noise's spread and the mismodelling error's spread over the "
    "phase (at the lowest levels nearly all of it); the bias is the phase average of the mismodelling error.",
    "- CRB std: the first-order Cramér-Rao std at the truth of the scenario's noise-free Problem weighted at "
    "sigma (`crlb_std`); the unconstrained mode against the unconstrained bound, the equality mode "
    "(S_min = S_max = S_true) against the speed-fixed bound (`crlb(..., speed_fixed=True)`, Stoica and Ng "
    "1998: speed std 0, its ratio n/a), as the efficiency section does. The bound knows nothing of the "
    "mismodelling: RMSE / CRB >> 1 is its share. Below 1 the first-order bound no longer describes the "
    "estimator (the equality estimate on the curved speed circle), not an estimator better than efficient.",
]


def _interval(value: float, low: float, high: float) -> str:
    return f"{cell(value, digits=DIGITS)} [{cell(low, digits=DIGITS)}, {cell(high, digits=DIGITS)}]"


def noise_rows(noise: pd.DataFrame) -> pd.DataFrame:
    """The report's table of a :func:`noise_table`: intervals as ``value [low, high]`` text."""
    out = pd.DataFrame({"solver": noise["solver"], "mode": noise["mode"], "f_n": noise["frequency"],
                        "sigma (s)": noise["delay_std_s"], "runs": noise["runs"]})
    for p, unit in (("speed", "L/s"), ("range", "L")):
        out[f"{p} bias ({unit}) [95%]"] = [_interval(*v) for v in
                                           zip(noise[f"bias_{p}"], noise[f"bias_{p}_low"], noise[f"bias_{p}_high"])]
        out[f"{p} std"] = noise[f"std_{p}"]
        out[f"{p} RMSE [95%]"] = [_interval(*v) for v in
                                  zip(noise[f"rmse_{p}"], noise[f"rmse_{p}_low"], noise[f"rmse_{p}_high"])]
        out[f"{p} CRB std"] = noise[f"crb_{p}"]
        out[f"{p} RMSE / CRB"] = noise[f"efficiency_{p}"]
    return out.reset_index(drop=True)


def _list(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def crossover_text(lines: pd.DataFrame) -> str:
    """The crossovers of some f_n in words, f_n with the same outcome together: "below about 1.3e-04 s
    at f_n = 5", "at every level up to 0.0002 s at f_n = 1", "at no level at f_n = 1 and 5 (...)"."""
    parts = []
    key = lines["where"] + lines["crossover_s"].map(lambda v: f"{v:.2g}")
    for _, rows in lines.groupby(key, sort=False):
        line = rows.iloc[0]
        where = f"at f_n = {_list([f'{f:g}' for f in rows['frequency']])}"
        if line["where"] == "above":
            parts.append(f"at every level up to {line['highest_s']:.3g} s {where}")
        elif line["where"] == "below":
            parts.append(f"at no level {where} (the std dominates from {line['lowest_s']:.3g} s on)")
        else:
            parts.append(f"below about {line['crossover_s']:.2g} s {where}")
    return _list(parts)


def _agree(cross: pd.DataFrame, reference: str) -> list[str]:
    """Solvers whose unconstrained crossovers (speed and range) differ from the reference solver's."""
    mine = cross[cross["solver"] == reference].set_index(["parameter", "frequency"])
    differ = []
    for solver, rows in cross[cross["solver"] != reference].groupby("solver", sort=False):
        other = rows.set_index(["parameter", "frequency"]).reindex(mine.index)
        same_where = (other["where"] == mine["where"]).all()
        a, b = other["crossover_s"].to_numpy(dtype=float), mine["crossover_s"].to_numpy(dtype=float)
        close = np.all((np.isnan(a) & np.isnan(b)) | (np.abs(a - b) <= AGREE_RTOL * np.abs(b)))
        if not (same_where and close):
            differ.append(solver)
    return differ


def _efficiency_text(noise: pd.DataFrame, reference: str) -> str:
    mine = noise[(noise["solver"] == reference) & (noise["mode"] == UNCONSTRAINED)]
    levels = mine["delay_std_s"].to_numpy(dtype=float)
    if not levels.size:
        return ""
    level = PAPER_LEVEL_S if np.any(np.isclose(levels, PAPER_LEVEL_S)) else float(np.median(levels))
    at = mine[np.isclose(mine["delay_std_s"], level)].sort_values("frequency")
    at = at[np.isfinite(at["efficiency_range"].to_numpy(dtype=float))]
    if at.empty:
        return ""
    return (f"; at {level:g} s the range RMSE is {_list([f'{v:.3g}' for v in at['efficiency_range']])} times its "
            f"Cramér-Rao std at f_n = {_list([f'{f:g}' for f in at['frequency']])} (the mismodelling's share)")


def noise_mismodel_findings(noise: pd.DataFrame) -> list[str]:
    """The finding in words (module docstring); empty without an unconstrained row."""
    unc = noise[noise["mode"] == UNCONSTRAINED]
    if unc.empty:
        return []
    cross = pd.concat([bias_crossover(unc, "speed"), bias_crossover(unc, "range")], ignore_index=True)
    solvers = list(pd.unique(cross["solver"]))
    reference = REFERENCE_SOLVER if REFERENCE_SOLVER in solvers else solvers[0]
    mine = cross[cross["solver"] == reference]
    speed, rng = (crossover_text(mine[mine["parameter"] == p]) for p in ("speed", "range"))
    text = (f"Unconstrained, with {reference}: the speed's bias dominates its RMSE (|bias| > std) {speed}; the "
            f"range's {rng}{_efficiency_text(noise, reference)}.")
    others = [s for s in solvers if s != reference]
    if others:
        differ = _agree(cross, reference)
        same = [s for s in others if s not in differ]
        text += (f" The same crossovers (within {AGREE_RTOL:.0%}) with {_list(same) if same else 'no other solver'}"
                 + (f"; different with {_list(differ)}." if differ else "."))
    return [text]


def noise_mismodel_section(table: pd.DataFrame, scenario: Scenario | None = None) -> list[str]:
    """"### Noise and mismodelling together": what is compared, the :func:`noise_table` and the finding.
    ``scenario``: the one the table was swept from (default the built-in the table names)."""
    if table.empty:
        return []
    noise = noise_table(table, scenario)
    if noise.empty:
        return []

    def values(column: str) -> str:
        return ", ".join(f"{v:g}" for v in sorted(pd.unique(table[column]))) if column in table.columns else "n/a"

    return ["### Noise and mismodelling together", "",
            f"Bias, spread and RMSE of the estimate against the delay noise std sigma = {values('delay_std_s')} s "
            f"with the array's distortion present (d/L = {values('amplitude')}, random phase) at f_n = "
            f"{values('frequency')}, against the Cramér-Rao bound, which holds the noise alone.", "", *NOTES, "",
            markdown_table(noise_rows(noise)), "", *noise_mismodel_findings(noise), ""]
