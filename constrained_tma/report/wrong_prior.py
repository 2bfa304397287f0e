"""The report section of the wrong-prior study: "### A wrong speed prior".

What is compared, the table of :func:`constrained_tma.analysis.wrong_prior.prior_table` (one row per
solver, mode and f_n: the prior, the mean-|error| ratios constrained / unconstrained of range and
speed with their paired 95% bootstrap intervals, the RMSEs) and the findings in words, computed
from the same numbers (:func:`~constrained_tma.analysis.wrong_prior.prior_findings`) for the
reference solver (gauss-newton when it ran), then which solvers differ and which tasks failed.
"""

from __future__ import annotations

import math

import pandas as pd

from ..analysis.wrong_prior import prior_findings, prior_table
from ..scenario import UNCONSTRAINED
from .markdown import cell, markdown_table

__all__ = ["REFERENCE_SOLVER", "prior_rows", "wrong_prior_findings", "wrong_prior_section"]

REFERENCE_SOLVER = "gauss-newton"
DIGITS = 3

NOTES = [
    "- modes: equality priors S_min = S_max = k S_true (`S=k`) and upper bounds S_min = 0, S_max = k S_true "
    "(`S<=k`); k is the prior over the true speed (the table's speed bounds over `true_speed`).",
    "- ratio: mean |error| constrained / mean |error| unconstrained over the runs where both solves of the "
    "solver succeeded (the same realization), range at t = 0 and speed; below 1 the prior helps, above 1 it "
    "costs. [95%]: paired percentile bootstrap over the runs (`analysis.uncertainty.ratio_ci`). An interval "
    "of one point (1 [1, 1]): the bound is inactive on every run, the estimate is the unconstrained one.",
    "- RMSE: sqrt(mean(e²)) of the signed errors over the mode's successful runs (bias and spread together); "
    "runs: successful / all tasks.",
]


def _interval(value: float, low: float, high: float) -> str:
    return f"{cell(value, digits=DIGITS)} [{cell(low, digits=DIGITS)}, {cell(high, digits=DIGITS)}]"


def prior_rows(prior: pd.DataFrame) -> pd.DataFrame:
    """The report's table of a :func:`prior_table`: intervals as ``value [low, high]`` text."""
    out = pd.DataFrame({
        "solver": prior["solver"], "mode": prior["mode"], "k": prior["factor"], "f_n": prior["frequency"],
        "runs": [f"{r}/{t}" for r, t in zip(prior["runs"], prior["tasks"])]})
    for p in ("range", "speed"):
        out[f"{p} ratio [95%]"] = [
            "reference" if mode == UNCONSTRAINED else _interval(v, lo, hi)
            for mode, v, lo, hi in zip(prior["mode"], prior[f"ratio_{p}"], prior[f"ratio_{p}_low"],
                                       prior[f"ratio_{p}_high"])]
    out["range RMSE (L)"] = prior["rmse_range"]
    out["speed RMSE (L/s)"] = prior["rmse_speed"]
    return out.reset_index(drop=True)


def _k(value: float) -> str:
    return f"{value:g}"


def _list(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _equality_text(line) -> str:
    low, high = line["equality_low"], line["equality_high"]
    where = f"at f_n = {line['frequency']:g}"
    if math.isnan(low) and math.isnan(high):
        return f"not even at k = 1 {where}"
    if low == high:
        return f"only at k = {_k(low)} {where}"
    return f"for k from {_k(low)} to {_k(high)} {where}"


def _upper_text(found: pd.DataFrame) -> str:
    """Where the upper bounds still help, grouped by reach."""
    parts = []
    for reach, rows in found.groupby("upper_reach", sort=False, dropna=False):
        fs = _list([f"{f:g}" for f in rows["frequency"]])
        parts.append(f"at no S_max tried at f_n = {fs}" if math.isnan(reach) else f"up to {_k(reach)} S_true at "
                     f"f_n = {fs}")
    best = found.loc[found["upper_best"].idxmin()] if found["upper_best"].notna().any() else None
    tail = "" if best is None else (f", most at S_max = {_k(best['upper_best_factor'])} S_true (ratio "
                                    f"{best['upper_best']:.3g} at f_n = {best['frequency']:g})")
    return _list(parts) + tail


def _sentence(solver: str, found: pd.DataFrame) -> str:
    equality = _list([_equality_text(line) for _, line in found.iterrows()])
    worst = found.loc[found["equality_worst"].idxmax()] if found["equality_worst"].notna().any() else None
    cost = "" if worst is None else (f"; the worst equality prior tried, k = {_k(worst['equality_worst_factor'])}, "
                                     f"multiplies the mean range error by {worst['equality_worst']:.3g} "
                                     f"(f_n = {worst['frequency']:g})")
    return (f"With {solver}, an equality prior lowers the mean range error (95% interval below 1) {equality}{cost}; "
            f"an upper bound lowers it {_upper_text(found)}.")


def _differences(found: pd.DataFrame, reference: str) -> list[str]:
    """Solvers whose findings differ from the reference solver's."""
    columns = ["equality_low", "equality_high", "upper_reach"]
    mine = found[found["solver"] == reference].set_index("frequency")[columns]
    differ = []
    for solver, rows in found[found["solver"] != reference].groupby("solver", sort=False):
        other = rows.set_index("frequency")[columns].reindex(mine.index)
        if not ((other == mine) | (other.isna() & mine.isna())).all().all():
            differ.append(solver)
    return differ


def _failures(prior: pd.DataFrame) -> list[str]:
    failed = prior[prior["runs"] < prior["tasks"]]
    totals = failed.groupby(["solver", "mode"], sort=False)[["runs", "tasks"]].sum()
    return [f"{solver} {mode} {int(t - r)} of {int(t)}" for (solver, mode), (r, t) in totals.iterrows()]


def wrong_prior_findings(prior: pd.DataFrame) -> list[str]:
    """The findings in words (module docstring): a sentence for the reference solver, then which
    solvers differ and the failed tasks; empty without a constrained mode."""
    found = prior_findings(prior, "range")
    if found.empty:
        return []
    solvers = list(pd.unique(found["solver"]))
    reference = REFERENCE_SOLVER if REFERENCE_SOLVER in solvers else solvers[0]
    lines = [_sentence(reference, found[found["solver"] == reference])]
    others = [s for s in solvers if s != reference]
    if others:
        differ = _differences(found, reference)
        same = [s for s in others if s not in differ]
        lines.append(f"The same limits with {_list(same) if same else 'no other solver'}"
                     + (f"; different with {_list(differ)} (see the table)." if differ else "."))
    failures = _failures(prior)
    if failures:
        lines.append(f"Failed tasks (left out of every statistic): {'; '.join(failures)}.")
    return [" ".join(lines)]


def wrong_prior_section(table: pd.DataFrame) -> list[str]:
    """"### A wrong speed prior": what is compared, the :func:`prior_table` and the findings."""
    if table.empty:
        return []
    prior = prior_table(table)
    if prior.empty:
        return []
    def values(column: str) -> str:
        return ", ".join(f"{v:g}" for v in sorted(pd.unique(table[column]))) if column in table.columns else "n/a"

    return ["### A wrong speed prior", "",
            "What a speed prior off the true speed costs against what the right one buys: the figure-8 Monte "
            f"Carlo set-up (amplitude d/L = {values('amplitude')}, delay noise {values('delay_std_s')} s, "
            f"{table['run'].nunique() if 'run' in table.columns else 'n/a'} runs) at f_n = {values('frequency')}, "
            "each prior against the unconstrained estimate of the same runs.", "", *NOTES, "",
            markdown_table(prior_rows(prior)), "", *wrong_prior_findings(prior), ""]
