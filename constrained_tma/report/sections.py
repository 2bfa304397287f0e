"""Two sections of report.md: the paper's claims with verdicts (:mod:`constrained_tma.claims.evaluate`)
and the Monte Carlo intervals of figures 8, 9 (:mod:`constrained_tma.analysis.intervals`).

Each returns markdown lines; :func:`constrained_tma.report.report.write_report` places them (the claims
after the definitions, the intervals in each Monte Carlo scenario's section).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..analysis.intervals import monte_carlo_intervals
from ..analysis.uncertainty import LEVEL, RESAMPLES
from ..claims import base as claims_base, evaluate as claims
from ..scenario import UNCONSTRAINED
from ..study.comparison import COST_GAP_TOL, starts_comparison
from .markdown import markdown_table

__all__ = ["CLAIM_SCENARIOS", "claims_section", "interval_text", "monte_carlo_section", "monte_carlo_table",
           "starts_section"]

CLAIM_SCENARIOS = ("fig4", "fig5", "fig6", "fig7", "fig8")
_CI = f"{100 * LEVEL:g}% CI"


def claims_section(tables: dict[str, pd.DataFrame], scenarios: dict | None = None) -> list[str]:
    """"## Paper claims": the claims table for the paper's estimator (gauss-newton if the tables
    hold it, else their first solver) and, with several solvers, the verdicts of each; empty
    when the tables hold none of the paper's scenarios."""

    if not any(name in tables for name in CLAIM_SCENARIOS):
        return []
    solvers = claims_base.solvers_of({k: v for k, v in tables.items() if k in CLAIM_SCENARIOS})
    solver = claims_base.default_solver({k: tables[k] for k in CLAIM_SCENARIOS if k in tables})
    rows = {s: claims.evaluate(tables, s, scenarios) for s in solvers}
    shown = claims.claims_frame(rows[solver])
    paper = claims_base.PAPER_ITERATION
    if paper in rows and paper != solver:
        shown.insert(len(shown.columns), f"verdict, {paper}", [c.verdict for c in rows[paper]])
    paper_estimator = (" (the default estimator: the paper's Householder Gauss-Newton with this toolkit's "
                       "single-root slack, curvature rows, second-order correction and feasibility step, "
                       "docs/solvers.md)" if solver == claims_base.DEFAULT_SOLVER else "")
    if paper in rows and paper != solver:
        paper_estimator += (f"; the last column is the paper's own iteration, `{paper}` (eq. 4.9's slack, none of "
                            "those), by the same rules")
    lines = ["## Paper claims", "",
             f"The checkable statements of sections III and V, each decided by a stated rule from the tables "
             f"of `{'`, `'.join(n for n in CLAIM_SCENARIOS if n in tables)}` (`constrained_tma.claims.evaluate`). "
             f"Measured with **{solver}**{paper_estimator}. "
             f"Verdicts: {', '.join(claims_base.VERDICTS)} (with the reason). Where the verdict depends on the reference "
             "time of range and bearing, rows `a` (t = 0, the errors of the other tables) and `b` (the last "
             "sample) show both; other choices (signed or |error| curves, the speed counted or not) are shown "
             "in the measured column with the verdict they would give.", "",
             markdown_table(shown), ""]
    if len(solvers) > 1:
        lines += ["Verdicts by solver (same rules, each solver's own rows):", "",
                  markdown_table(pd.DataFrame({"#": shown["#"], **{s: [c.verdict for c in rows[s]] for s in solvers}})),
                  ""]
    return lines


def interval_text(low: float, high: float) -> str:
    """``[low, high]`` with 4 significant digits; ``-`` for an undefined interval."""
    if not (np.isfinite(low) and np.isfinite(high)):
        return "-"
    return f"[{low:.4g}, {high:.4g}]"


def monte_carlo_table(table: pd.DataFrame, mc: pd.DataFrame | None = None) -> pd.DataFrame:
    """The report's interval table: one row per solver, mode, noise level (when several),
    amplitude (when several) and f_n (``mc``: :func:`monte_carlo_intervals` of ``table``, if
    already computed)."""
    mc = monte_carlo_intervals(table) if mc is None else mc
    shown = pd.DataFrame({"solver": mc["solver"], "mode": mc["mode"]})
    if mc["delay_std_s"].nunique() > 1:
        shown["delay std (s)"] = mc["delay_std_s"]
    if mc["amplitude"].nunique() > 1:
        shown["amplitude"] = mc["amplitude"]
    shown["f_n"] = mc["frequency"]
    shown["runs"] = mc["runs"].astype(int)
    # Relative to the true speed: 4 significant digits of S_hat itself would hide the spread.
    relative = {k: mc[k] / mc["true_speed"] - 1.0 for k in ("mean_speed", "speed_low", "speed_high")}
    shown["mean speed error / S_true (8)"] = relative["mean_speed"]
    shown[f"8 {_CI}"] = [interval_text(lo, hi) for lo, hi in zip(relative["speed_low"], relative["speed_high"])]
    constrained = mc["mode"] != UNCONSTRAINED
    shown["pairs"] = [str(int(p)) if c and np.isfinite(p) else "-" for p, c in zip(mc["pairs"], constrained)]
    shown["mean range error ratio (9a)"] = mc["mean_ratio"]
    shown[f"9a {_CI}"] = [interval_text(lo, hi) for lo, hi in zip(mc["mean_low"], mc["mean_high"])]
    shown["mean abs range error ratio (9a_abs)"] = mc["abs_ratio"]
    shown[f"9a_abs {_CI}"] = [interval_text(lo, hi) for lo, hi in zip(mc["abs_low"], mc["abs_high"])]
    shown["range error variance ratio (9b)"] = mc["variance_ratio"]
    shown[f"9b {_CI}"] = [interval_text(lo, hi) for lo, hi in zip(mc["variance_low"], mc["variance_high"])]
    return shown


def _holding_one(mc: pd.DataFrame) -> list[str]:
    """One line per (solver, constrained mode): how many 9a and 9b intervals hold 1."""
    lines = []
    for (solver, mode), rows in mc[mc["mode"] != UNCONSTRAINED].groupby(["solver", "mode"], sort=False):
        counts = []
        for figure, stat in (("9a", "mean"), ("9a_abs", "abs"), ("9b", "variance")):
            low, high = rows[f"{stat}_low"], rows[f"{stat}_high"]
            defined = np.isfinite(low) & np.isfinite(high)
            counts.append(f"{figure} {int(((low <= 1) & (high >= 1) & defined).sum())} of {int(defined.sum())}")
        lines.append(f"- {solver}, {mode}: intervals holding 1 (no difference shown at {100 * LEVEL:g}%): "
                     f"{', '.join(counts)} grid points")
    return lines


def _draws_text(table: pd.DataFrame) -> str:
    """How the runs drew their phases, read from the rows' ``phase_deg``: shared by every f_n of a
    run (``[sweep] draws = "per-run"``) or drawn per grid point (``"per-point"``)."""
    phases = table["phase_deg"] if "phase_deg" in table.columns else pd.Series(dtype=float)
    if phases.isna().all() or phases.nunique() <= 1:
        return "one fixed phase for every run (no random phase)."
    if (table.groupby("run")["phase_deg"].nunique() <= 1).all():
        return ("each run's phase (and noise) draw serves every f_n of the run (`[sweep] draws = \"per-run\"`): "
                "one unlucky draw shifts a whole curve; `draws = \"per-point\"` draws each f_n's own.")
    return "each grid point of a run draws its own phase and noise (`[sweep] draws = \"per-point\"`)."


def monte_carlo_section(table: pd.DataFrame) -> list[str]:
    """"### Monte Carlo uncertainty" for a table with several runs per grid point: the figure-8
    means and figure-9 ratios with their intervals; empty for single-run tables."""

    needed = ("solver", "mode", "amplitude", "delay_std_s", "frequency", "run", "success", "est_speed",
              "true_speed", "err_range")
    if table["run"].nunique() < 2 or any(c not in table.columns for c in needed):
        return []
    mc = monte_carlo_intervals(table)
    shown = monte_carlo_table(table, mc)
    return [f"### Monte Carlo uncertainty ({_CI}, percentile bootstrap)", "",
            f"- mean speed (figure 8): mean of S_hat over the successful runs (`runs`), shown as "
            f"(mean S_hat - S_true) / S_true; its interval from {RESAMPLES} bootstrap resamples of those runs "
            "(`constrained_tma.analysis.uncertainty.mean_ci`).",
            "- ratios (figure 9): |mean(e_con)| / |mean(e_unc)| (9a), mean(|e_con|) / mean(|e_unc|) (9a_abs, "
            "figure `fig9a_abs`: under a random phase the mean error is near zero and 9a's ratio mostly "
            "undecided; the mean |error| is the typical error) and var(e_con) / var(e_unc) (9b) of the range "
            "error at t = 0 over the runs where both modes succeeded (`pairs`), resampled as pairs "
            "(`ratio_ci`). An interval holding 1 shows no difference at this number of runs.",
            f"- draws: {_draws_text(table)}",
            *_holding_one(mc), "",
            "<details><summary>Per grid point</summary>", "", markdown_table(shown, missing="-"), "",
            "</details>", ""]


def starts_section(table: pd.DataFrame, starts: pd.DataFrame | None) -> list[str]:
    """"### Local minima and starts": on the tasks of ``starts`` (a sweep with several starts,
    ``ctma reproduce``'s sample), the share of successes at a worse minimum with one start and
    with several (:func:`~constrained_tma.study.comparison.starts_comparison`); empty without."""
    if starts is None or starts.empty:
        return []
    compared = starts_comparison(table, starts)
    if compared.empty:
        return []
    runs = sorted(pd.unique(starts["run"]))
    return ["### Local minima and starts", "",
            f"The same tasks (runs {runs[0]}-{runs[-1]}, every frequency) solved from one start and from "
            f"{int(starts['starts'].max())} (`ctma.solve(..., starts=K)`, docs/solvers.md): the share of "
            f"successes at a worse minimum, a cost more than {COST_GAP_TOL:g} relative above the best known "
            "(the least cost of any solver with either), and the median solve time with the starts over that "
            "with one.", "", markdown_table(compared), ""]
