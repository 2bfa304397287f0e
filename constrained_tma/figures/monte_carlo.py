"""Figures 8, 9a, 9b: Monte Carlo mean speed estimate per mode, and the range-error ratios
(mean, variance) constrained / unconstrained over paired runs.

Monte Carlo uncertainty: the 95% percentile-bootstrap interval of each mean (figure 8) and of
each ratio (figure 9, resampling the paired runs together) is drawn as a band
(:mod:`constrained_tma.analysis.uncertainty`, through :mod:`~constrained_tma.figures.data`), labelled
"95% CI"; the runs each point used are stated in the legend. Failed runs are drawn hollow
(figure 8: each failed run at its own estimate; figure 9: a point with too few successful
pairs at the ratio over all its pairs), successful runs in another local minimum crossed.

The Cramer-Rao std of speed (figure 8) is drawn as a band around the true speed when it is
wide enough to be seen (:data:`VISIBLE_FRACTION` of the axis span); otherwise the legend gives
its half-width and says why it is not drawn.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..scenario import UNCONSTRAINED
from .common import (RATIO_FLOOR_RTOL, RATIO_LABEL, Spec, TheoryCurve, amplitude_style, amplitude_text, draw_theory,
                     mode_colors, mode_text, solver_rows, theory_notes, unit_ratio_line)
from .data import constrained_modes, mode_rows, modes_of, range_ratio_points, run_points, speed_points
from .marks import Panel, count_marks, draw_exact, draw_failed, draw_local_minima

__all__ = ["VISIBLE_FRACTION", "range_ratio_figure", "speed_figure"]

# A band narrower than this fraction of the y axis span is below a line width at the figure's size.
VISIBLE_FRACTION = 0.01
CI_ALPHA, SPREAD_ALPHA = 0.35, 0.12


def _runs_text(counts, what: str = "runs") -> str:
    counts = np.asarray(counts, dtype=int)
    if counts.size == 0:
        return f"no {what}"
    lo, hi = int(counts.min()), int(counts.max())
    return f"{lo} {what} per point" if lo == hi else f"{lo}-{hi} {what} per point (fewer where runs failed)"


def _crlb_band(ax, theory: dict, true_speed: float, panel: Panel) -> None:
    """The Cramer-Rao std of speed as a band S_true +- std, if it can be seen at this scale."""
    for name, curve in theory.items():
        if not (isinstance(curve, TheoryCurve) and curve.spread):
            continue
        f, std = np.asarray(curve.x, dtype=float), np.asarray(curve.y, dtype=float)
        half = float(np.nanmax(std)) if std.size else 0.0
        lo, hi = ax.get_ylim()
        fraction = 2.0 * half / (hi - lo) if hi > lo else 0.0
        label = f"theory: {name}: true speed ± {half:.2g} L/s"
        if fraction >= VISIBLE_FRACTION:
            ax.fill_between(f, true_speed - std, true_speed + std, color="0.3", alpha=0.3, lw=0, gid="crlb",
                            label=label, zorder=1)
        else:
            panel.notes.append(f"{label}: not drawn, {100 * fraction:.2g}% of the axis span "
                               f"(visible from {100 * VISIBLE_FRACTION:g}%)")


def speed_figure(spec: Spec, table, solver, ax, theory) -> Panel:
    """Figure 8: mean speed estimate over the successful runs vs f_n per mode, its 95% bootstrap
    interval (band), the spread mean +- one std (lighter band), failed runs hollow, and the
    Cramer-Rao std around the true speed from ``theory``."""
    name, rows = solver_rows(spec, table, solver)
    modes = modes_of(rows)
    colors = mode_colors(modes)
    amplitudes = list(pd.unique(rows["amplitude"]))
    suffix, in_title = amplitude_text(spec, amplitudes)
    panel = Panel("", r"mean speed estimate $\hat S$ (L/s)", log_y=False, solver=name)
    failed = local = 0
    counts = []
    for mode in modes:
        part_rows = rows[rows["mode"] == mode]
        stats = speed_points(part_rows)
        runs = run_points(part_rows, "est_speed")
        for j, amplitude in enumerate(amplitudes):
            if amplitude not in stats.index.get_level_values("amplitude"):
                continue
            part = stats.xs(amplitude, level="amplitude")
            f, mean, std = part.index.to_numpy(), part["mean"].to_numpy(float), part["std"].to_numpy(float)
            label = f"{mode}{suffix[amplitude]}"
            ax.plot(f, mean, marker="o", ms=3, color=colors[mode], ls=amplitude_style(j), label=label)
            ax.fill_between(f, part["low"].to_numpy(float), part["high"].to_numpy(float), color=colors[mode],
                            alpha=CI_ALPHA, lw=0, gid="ci", label=f"{label}: 95% CI of the mean (bootstrap)")
            ax.fill_between(f, mean - std, mean + std, color=colors[mode], alpha=SPREAD_ALPHA, lw=0, gid="spread",
                            label=f"{label}: mean ± 1 std")
            counts += list(part["count"])
            bad, flagged = (runs[k][runs[k]["amplitude"] == amplitude] for k in ("failed", "local_minimum"))
            failed += draw_failed(ax, bad["frequency"], bad["value"], colors[mode], label)
            local += draw_local_minima(ax, flagged["frequency"], flagged["value"], label)
    true_speed = float(np.nanmean(rows["true_speed"]))
    ax.axhline(true_speed, color="k", lw=1.0, ls=":", label=f"true speed {true_speed:g} L/s")
    draw_theory(ax, theory, mode_colors=colors)
    _crlb_band(ax, theory, true_speed, panel)
    count_marks(panel, failed, local, what="runs")
    panel.title = f"{spec.heading}{in_title}"
    panel.counts.append(_runs_text(counts))
    panel.notes += theory_notes(theory)
    return panel


def range_ratio_figure(spec: Spec, statistic: str, table, solver, ax, theory) -> Panel:
    """Figures 9a (mean range error; ``mean_abs``: mean |range error|) and 9b (range error
    variance), constrained / unconstrained, with the 95% paired bootstrap interval of each ratio."""
    name, rows = solver_rows(spec, table, solver)
    modes = constrained_modes(rows)
    colors = mode_colors([UNCONSTRAINED, *modes])
    suffix, in_title = amplitude_text(spec, list(pd.unique(rows["amplitude"])))
    what = {"mean": "|mean range error|", "mean_abs": "mean |range error|",
            "variance": "range error variance"}[statistic]
    floor = {"mean": f"masked where unconstrained |mean| <= {RATIO_FLOOR_RTOL:g} R_true",
             "mean_abs": f"masked where unconstrained mean |error| <= {RATIO_FLOOR_RTOL:g} R_true",
             "variance": f"masked where unconstrained variance <= ({RATIO_FLOOR_RTOL:g} R_true)²"}[statistic]
    panel = Panel("", RATIO_LABEL.format(what), log_y=True, solver=name, legend_title=floor)
    failed = local = exact = undefined = 0
    counts = []
    for level, mode in enumerate(modes):
        points = range_ratio_points(rows, mode, statistic)
        text = mode_text(mode_rows(rows, mode))
        for j, (amplitude, part) in enumerate(points.groupby(level="amplitude", sort=False)):
            part = part.droplevel("amplitude")
            f, y = part.index.to_numpy(dtype=float), part["ratio"].to_numpy(dtype=float)
            label = f"{mode}: {text}{suffix[amplitude]}"
            ax.plot(f, y, marker="o", ms=3, color=colors[mode], ls=amplitude_style(j), label=label)
            low, high = part["low"].to_numpy(float), part["high"].to_numpy(float)
            ax.fill_between(f, low, high, where=np.isfinite(low) & np.isfinite(high), color=colors[mode],
                            alpha=CI_ALPHA * 0.7, lw=0, gid="ci",
                            label=f"{mode}{suffix[amplitude]}: 95% CI (bootstrap)")
            bad = part["failed"].to_numpy(float)
            failed += draw_failed(ax, f, bad, colors[mode], label)
            is_exact = part["exact"].to_numpy(bool)
            exact += draw_exact(panel, f[is_exact], colors[mode], label, level)
            flagged = part["local_minimum"].to_numpy(bool)
            local += draw_local_minima(ax, f[flagged], np.where(np.isnan(y), bad, y)[flagged], label)
            panel.values += [y, bad[np.isfinite(bad)]]
            counts += list(part["pairs"])
            undefined += int((np.isfinite(y) & ~(np.isfinite(low) & np.isfinite(high))).sum())
    unit_ratio_line(ax)
    draw_theory(ax, theory, mode_colors=colors)
    count_marks(panel, failed, local, exact, what="points")
    panel.title = f"{spec.heading}{in_title}"
    panel.counts.append(_runs_text(counts, "paired successful runs"))
    if undefined:  # e.g. 9b with few runs: a resample repeating one run has zero variance (0/0)
        panel.counts.append(f"95% CI undefined at {undefined} ratios (degenerate resamples: too few runs)")
    panel.notes += theory_notes(theory)
    return panel
