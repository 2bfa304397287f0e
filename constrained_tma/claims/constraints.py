"""Claims of figures 6-9 (the speed constraint, single runs and Monte Carlo); see
:mod:`constrained_tma.claims.evaluate` for the shared rules and the ratios.

The paper's modes are ``equality`` (S_min = S_max = S_true: figures 6a, 7a) and ``inequality``
(S_min = 0, S_max = 3 S_true: 6b, 7b), by label as in the built-in scenarios. Claims that use
range or bearing are evaluated at both reference times (rows ``a``: t = 0, ``b``: t = T).

Monte Carlo against single runs (figures 8, 9 against 4, 6): the Monte Carlo runs draw a random
phase, the single runs have phase 0, so the curves are not equal point by point; "consistent"
is judged on what the figures show: where the speed error peaks and falls off (figure 8), and
whether the constraint helps, hurts or changes nothing at each f_n (figure 9). A Monte Carlo
ratio helps when its 95% bootstrap interval lies below 1, hurts when above, changes nothing
when the interval holds 1; a single-run ratio helps below 1 - 1%, hurts above 1 + 1%.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..analysis.intervals import range_error_column, range_ratio_intervals
from ..analysis.uncertainty import mean_ci
from ..scenario import UNCONSTRAINED
from .base import (REFERENCE_LABELS, SHARE_HOLDS, SIGNIFICANT_RATIO, UNCHANGED_RTOL, NotEvaluated, error_ratios,
                   from_shares, from_tests, percent, scenario_rows, speed_curve)
from .sensitivity import HIGH_FREQUENCY, SMOOTH_FRACTION, refined_peak

__all__ = ["PEAK_FACTOR", "agreement", "specs"]

EQUALITY, INEQUALITY = "equality", "inequality"
FIGURES = {("fig6", EQUALITY): "6a", ("fig6", INEQUALITY): "6b", ("fig7", EQUALITY): "7a",
           ("fig7", INEQUALITY): "7b"}
PEAK_FACTOR = 1.5   # Monte Carlo and single-run peak frequencies within this factor of each other
VIOLATION_RTOL = 1e-6
MIN_DECIDED = 3     # a figure-9 comparison with fewer decided points is left out of the verdict


def _share(mask: pd.Series) -> float:
    return float(mask.mean()) if len(mask) else float("nan")


# -- figures 6b, 7b: the inequality bound ----------------------------------------------------------
def _violated(rows: pd.DataFrame, index: pd.Index) -> pd.Series:
    """Per (amplitude, frequency): some successful unconstrained run has its speed outside the
    inequality mode's bounds (``speed_min``/``speed_max``, L/s)."""
    con = rows[rows["mode"] == INEQUALITY]
    lo, hi = float(con["speed_min"].iloc[0]), float(con["speed_max"].iloc[0])
    if np.isnan(lo) or np.isnan(hi):
        raise NotEvaluated("the `inequality` mode has no speed bounds")
    unc = rows[(rows["mode"] == UNCONSTRAINED) & rows["success"].astype(bool)]
    out = (unc["est_speed"] > hi * (1 + VIOLATION_RTOL)) | (unc["est_speed"] < lo * (1 - VIOLATION_RTOL))
    return out.groupby([unc["amplitude"], unc["frequency"]]).any().reindex(index, fill_value=False)


def _inequality(tables, solver):
    parts, shares = [], []
    for scenario in ("fig6", "fig7"):
        rows = scenario_rows(tables, scenario, solver)
        ratios = error_ratios(rows, INEQUALITY)
        shown = ratios.notna().any(axis=1)
        violated = _violated(rows, ratios.index) & shown
        quiet = ~violated & shown
        unchanged = (((ratios - 1.0).abs() <= UNCHANGED_RTOL) | ratios.isna()).all(axis=1)
        improved = ratios["speed"] < 1.0 - UNCHANGED_RTOL
        within = _share(unchanged[quiet])
        if quiet.any():
            shares.append(within)
        text = f"{FIGURES[scenario, INEQUALITY]}: unchanged at {percent(within)} of {int(quiet.sum())} f_n " \
               f"within the bound"
        if violated.any():
            shares.append(_share(improved[violated]))
            text += f", speed improved at {percent(shares[-1])} of {int(violated.sum())} where violated"
        else:
            text += ", never violated"
        parts.append(text)
    return "; ".join(parts), from_shares(shares)


# -- figures 6a, 7a: the equality bound --------------------------------------------------------------
def _equality(tables, solver, reference):
    parts, shares = [], []
    for scenario in ("fig6", "fig7"):
        ratios = error_ratios(scenario_rows(tables, scenario, solver), EQUALITY, reference)
        rng, course = ratios["range"].dropna(), ratios["course"].dropna()
        shares.append(_share(rng < 1.0))
        worst = f", worst x{rng.max():.3g}" if (rng >= 1.0).any() else ""
        parts.append(f"{FIGURES[scenario, EQUALITY]}: range < 1 at {percent(shares[-1])} of {len(rng)} f_n{worst}; "
                     f"course < 1 at {percent(_share(course < 1.0))}")
    return "; ".join(parts), from_shares(shares)


# -- figures 6, 7: one parameter at a time -------------------------------------------------------------
ONE_PARAMETER_THRESHOLDS = (0.3, 0.5, 0.7)    # claim 8's verdict at each, the rule's at SIGNIFICANT_RATIO


def _one_parameter_shares(ratios_by_figure: dict, threshold: float) -> tuple[list[float], list[float], list[str]]:
    """Per figure: the share of its f_n with at most one ratio below ``threshold``, counted as 0 when
    no ratio of the figure is below it anywhere (a figure where nothing improves does not show
    "only one parameter improved"); the share of f_n with some improvement; the figures' texts."""
    shares, improved_at, texts = [], [], []
    for figure, ratios in ratios_by_figure.items():
        improved = ratios < threshold
        some = improved.any(axis=1)
        share = _share(improved.sum(axis=1) <= 1) if some.any() else 0.0
        shares.append(share)
        improved_at.append(_share(some))
        each = ", ".join(f"{p} {percent(_share(improved[p][ratios[p].notna()]))}" for p in ratios.columns)
        texts.append(f"{figure}: {percent(share)} of {len(ratios)} f_n, improved at {percent(improved_at[-1])} "
                     f"({each})" + ("" if some.any() else ", nothing improved: counted 0"))
    return shares, improved_at, texts


def _one_parameter(tables, solver, reference):
    ratios_by_figure = {}
    for (scenario, mode), figure in FIGURES.items():
        ratios = error_ratios(scenario_rows(tables, scenario, solver), mode, reference)
        ratios_by_figure[figure] = ratios[ratios.notna().any(axis=1)]
    shares, _, texts = _one_parameter_shares(ratios_by_figure, SIGNIFICANT_RATIO)
    others = ", ".join(f"{t:g}: {from_shares(_one_parameter_shares(ratios_by_figure, t)[0])}"
                       for t in ONE_PARAMETER_THRESHOLDS if t != SIGNIFICANT_RATIO)
    return (f"at most one ratio < {SIGNIFICANT_RATIO:g}: {'; '.join(texts)} (verdict at the threshold {others})"), \
        from_shares(shares)


# -- figure 8 against figure 4 -----------------------------------------------------------------------
def _figure8(tables, solver):
    rows8 = scenario_rows(tables, "fig8", solver)
    parts, passed = [], []
    for amplitude in sorted(pd.unique(rows8["amplitude"])):
        mc = speed_curve(rows8, amplitude)
        single = speed_curve(scenario_rows(tables, "fig4", solver), amplitude)
        (f_mc, v_mc), (f_one, v_one) = refined_peak(mc), refined_peak(single)
        high = mc[mc.index >= HIGH_FREQUENCY].abs()
        if high.empty:
            raise NotEvaluated(f"`fig8` has no f_n >= {HIGH_FREQUENCY:g}")
        falloff = float(high.max() / mc.abs().max())
        passed += [max(f_mc / f_one, f_one / f_mc) <= PEAK_FACTOR, falloff <= SMOOTH_FRACTION]
        at = mc.abs().idxmax()
        ok = rows8[(rows8["mode"] == UNCONSTRAINED) & rows8["success"].astype(bool) & (rows8["frequency"] == at)
                   & np.isclose(rows8["amplitude"], amplitude, rtol=1e-9, atol=0.0)]
        low, high_ci = mean_ci((ok["est_speed"] - ok["true_speed"]) / ok["true_speed"])
        parts.append(f"d/L = {amplitude:g}: Monte Carlo peak {v_mc:.2f} S_true [95% CI {low:.2f}, {high_ci:.2f}; "
                     f"{len(ok)} runs] at f_n = {f_mc:.2f}, single run {v_one:.2f} at {f_one:.2f}; "
                     f"Monte Carlo at f_n >= {HIGH_FREQUENCY:g}: {falloff:.2f} of its peak")
    return "; ".join(parts), from_tests(passed)


# -- figure 9 against figure 6 -----------------------------------------------------------------------
NEVER_BINDS_ATOL = 1e-12   # a ratio and an interval this close to exactly 1: the bound never bound


def never_binds(single: pd.Series, low: pd.Series, high: pd.Series) -> np.ndarray:
    """Points where the bound is inactive in the single run and in every Monte Carlo run: the
    ratio exactly 1 and the interval exactly [1, 1] (the constrained estimate is the
    unconstrained one). Such a point compares nothing and is left out of claim 10."""
    return ((single - 1.0).abs() <= NEVER_BINDS_ATOL).to_numpy() & ((low - 1.0).abs() <= NEVER_BINDS_ATOL).to_numpy() \
        & ((high - 1.0).abs() <= NEVER_BINDS_ATOL).to_numpy()


def agreement(single: pd.Series, low: pd.Series, high: pd.Series) -> tuple[float, int, int]:
    """(share of agreeing points, points compared, inconclusive points) of single-run ratios
    against Monte Carlo intervals on the same index (module docstring): a Monte Carlo interval
    holding 1 agrees with an unchanged single run and is inconclusive otherwise; a point where
    the bound never binds (:func:`never_binds`) is not compared."""
    single_class = np.where(single < 1 - UNCHANGED_RTOL, -1, np.where(single > 1 + UNCHANGED_RTOL, 1, 0))
    mc_class = np.where(high < 1.0, -1, np.where(low > 1.0, 1, 0))
    valid = single.notna().to_numpy() & low.notna().to_numpy() & high.notna().to_numpy()
    valid &= ~never_binds(single, low, high)
    inconclusive = valid & (mc_class == 0) & (single_class != 0)
    counted = valid & ~inconclusive
    n = int(counted.sum())
    share = float((single_class[counted] == mc_class[counted]).mean()) if n else float("nan")
    return share, n, int(inconclusive.sum())


def _figure9(tables, solver, reference):
    rows8, rows6 = scenario_rows(tables, "fig8", solver), scenario_rows(tables, "fig6", solver)
    column = range_error_column(reference)
    if column not in rows8.columns or rows8.loc[rows8["success"].astype(bool), column].isna().all():
        raise NotEvaluated(f"`fig8` has no {column} (written before that column; re-run into a new output)")
    intervals = range_ratio_intervals(rows8, reference)
    parts, shares = [], []
    for mode in (EQUALITY, INEQUALITY):
        single = error_ratios(rows6, mode, reference)["range"]
        mc = intervals[intervals["mode"] == mode]
        if mc.empty:
            raise NotEvaluated(f"no mode `{mode}` in `fig8`")
        matched = []
        for a, f in single.index:
            hit = mc[np.isclose(mc["frequency"], f, rtol=1e-9) & np.isclose(mc["amplitude"], a, rtol=1e-9)]
            if len(hit):
                matched.append(((a, f), hit.iloc[0]))
        if len(matched) < 3:
            raise NotEvaluated(f"`fig6` and `fig8` share {len(matched)} grid points (fewer than 3)")
        index = pd.MultiIndex.from_tuples([key for key, _ in matched])
        one = single.loc[index]
        picked_mc = pd.DataFrame([row for _, row in matched], index=index)
        texts = []
        for figure, stat in (("9a", "mean"), ("9a_abs", "abs"), ("9b", "variance")):
            low, high = picked_mc[f"{stat}_low"], picked_mc[f"{stat}_high"]
            idle = int(never_binds(one, low, high).sum())
            share, n, unsure = agreement(one, low, high)
            if idle:
                texts.append(f"{figure}: {idle} f_n where the bound never binds left out")
            if n >= MIN_DECIDED:
                shares.append(share)
                texts.append(f"{figure} agrees at {percent(share)} of {n} f_n ({unsure} inconclusive)")
            elif unsure + n == 0:  # e.g. a variance ratio of a resample with one distinct pair: 0 / 0
                texts.append(f"{figure} has no defined interval (too few runs), left out of the verdict")
            else:  # the intervals of this many runs do not decide: left out of the verdict
                texts.append(f"{figure} undecided ({unsure} of {unsure + n} intervals hold 1, "
                             "left out of the verdict)")
        pairs = int(picked_mc["pairs"].min())
        parts.append(f"{mode}: {', '.join(texts)}; >= {pairs} paired runs per f_n")
    if not shares:
        raise NotEvaluated("no grid point where the Monte Carlo interval decides")
    return "; ".join(parts), from_shares(shares)


def specs(tables, solver) -> list[tuple]:
    """(number, claim with its rule, paper, evaluation) of this module's claims."""
    held = f"{100 * SHARE_HOLDS:g}%"
    out = [("6", "The inequality bound (S_max = 3 S_true) changes nothing where it is not violated and improves "
            f"the speed where it is (figures 6b, 7b). Rule: all ratios within {100 * UNCHANGED_RTOL:g}% of 1 at "
            f">= {held} of the f_n within the bound, speed ratio below 1 at >= {held} of those where the "
            "unconstrained speed violates it",
            "sec. V: improvement 'only over the frequency interval where ... the constraint is violated'",
            lambda: _inequality(tables, solver))]
    for number, reference in (("a", "start"), ("b", "end")):
        when = REFERENCE_LABELS[reference]
        out.append((f"7{number}", f"The equality bound improves the estimate 'over nearly the whole spectrum' "
                    f"(figures 6a, 7a), range at {when}. Rule: range ratio below 1 at >= {held} of the f_n "
                    "above the floor, in each figure",
                    "sec. V: 'improvement is realized over nearly the whole frequency spectrum'",
                    lambda reference=reference: _equality(tables, solver, reference)))
    for number, reference in (("a", "start"), ("b", "end")):
        when = REFERENCE_LABELS[reference]
        out.append((f"8{number}", "Only one parameter is significantly improved at any f_n (figures 6a-7b), "
                    f"range and bearing at {when}. Rule: in each figure some ratio is below {SIGNIFICANT_RATIO:g} "
                    f"somewhere (something is improved), and at >= {held} of its f_n at most one of the four is; a "
                    "figure where nothing improves counts as not holding. The verdicts at thresholds "
                    f"{', '.join(f'{t:g}' for t in ONE_PARAMETER_THRESHOLDS)} are shown beside",
                    "sec. V: 'significantly improved for only one contact parameter at any particular frequency'",
                    lambda reference=reference: _one_parameter(tables, solver, reference)))
    out.append(("9", "The Monte Carlo mean speed (figure 8) is consistent with the single run (figure 4). Rule: "
                f"peak f_n within a factor {PEAK_FACTOR:g} of figure 4's, and the error at f_n >= "
                f"{HIGH_FREQUENCY:g} at most {SMOOTH_FRACTION:g} of its peak; partly: one of the two",
                "sec. V: figure 8 'is consistent with figures 4 and 5'", lambda: _figure8(tables, solver)))
    for number, reference in (("a", "start"), ("b", "end")):
        when = REFERENCE_LABELS[reference]
        out.append((f"10{number}", "The Monte Carlo range-error ratios (figures 9a, 9b) are consistent with the "
                    f"single run (figure 6), range at {when}. Rule: helps / hurts / unchanged agree (95% "
                    f"bootstrap interval against 1; inconclusive points, and points where the bound never binds in "
                    f"any run, left out) at >= {held} of the common f_n, for each mode and figure (9a, 9a read as "
                    f"mean |error|, 9b) with >= {MIN_DECIDED} decided points",
                    "sec. V: 'again these results are consistent with the single run experiment'",
                    lambda reference=reference: _figure9(tables, solver, reference)))
    return out

