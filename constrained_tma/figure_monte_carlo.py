"""Figures 8, 9a, 9b: Monte Carlo mean speed estimate per mode, and the range-error ratios
(mean, variance) constrained / unconstrained over paired runs."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from .figure_common import (RATIO_FLOOR_RTOL, RATIO_LABEL, Spec, TheoryCurve, amplitude_series, amplitude_style,
                            amplitude_text, draw_theory, finish, mode_colors, mode_text, new_axes, solver_rows,
                            unit_ratio_line)
from .figure_data import constrained_modes, mode_rows, modes_of, range_error_ratios, speed_statistics
from .scenario import UNCONSTRAINED

__all__ = ["range_ratio_figure", "speed_figure"]


def _draw_spread(ax, name: str, curve: TheoryCurve, f, mean, color: str) -> None:
    """Dashed lines at mean +- std of ``curve`` (interpolated in log f_n) around a simulated mean."""
    std = np.interp(np.log(f), np.log(np.asarray(curve.x, dtype=float)), np.asarray(curve.y, dtype=float))
    style = dict(color=color, ls=(0, (2, 2)), lw=1.3)
    ax.plot(f, mean + std, label=f"theory: {name}", **style)
    ax.plot(f, mean - std, label=f"_theory: {name} (lower)", **style)


def speed_figure(spec: Spec, table, solver, ax, theory) -> Figure:
    """Figure 8: mean speed estimate over runs vs f_n per mode, band mean +- one std (and the
    Cramer-Rao std around the same mean, dashed, from ``theory``)."""
    name, rows = solver_rows(spec, table, solver)
    fig, ax = new_axes(ax)
    modes = modes_of(rows)
    colors = mode_colors(modes)
    amplitudes = list(pd.unique(rows["amplitude"]))
    suffix, in_title = amplitude_text(spec, amplitudes)
    spreads = {n: c for n, c in theory.items() if isinstance(c, TheoryCurve) and c.spread}
    bands = []  # drawn after the simulated curves, which come first in the legend
    for mode in modes:
        stats = speed_statistics(rows[rows["mode"] == mode])
        for j, amplitude in enumerate(amplitudes):
            if amplitude not in stats.index.get_level_values("amplitude"):
                continue
            part = stats.xs(amplitude, level="amplitude")
            f, mean, std = part.index.to_numpy(), part["mean"].to_numpy(float), part["std"].to_numpy(float)
            label = f"{mode}{suffix[amplitude]}"
            ax.plot(f, mean, marker="o", ms=3, color=colors[mode], ls=amplitude_style(j), label=label)
            ax.fill_between(f, mean - std, mean + std, color=colors[mode], alpha=0.2, lw=0,
                            label=f"{label}: mean ± 1 std")
            bands += [(f"{theory_name}{suffix[amplitude]}", curve, f, mean, colors[mode])
                      for theory_name, curve in spreads.items() if curve.mode == mode]
    for band in bands:
        _draw_spread(ax, *band)
    true_speed = float(np.nanmean(rows["true_speed"]))
    ax.axhline(true_speed, color="k", lw=1.0, ls=":", label=f"true speed {true_speed:g} L/s")
    draw_theory(ax, theory, mode_colors=colors)
    runs = rows["run"].nunique()
    finish(ax, f"Figure 8: {spec.caption}{in_title}\n{runs} runs; solver: {name}",
           r"mean speed estimate $\hat S$ (L/s)", log_y=False)
    return fig


def range_ratio_figure(spec: Spec, statistic: str, table, solver, ax, theory) -> Figure:
    """Figures 9a (mean range error) and 9b (range error variance), constrained / unconstrained."""
    name, rows = solver_rows(spec, table, solver)
    fig, ax = new_axes(ax)
    modes = constrained_modes(rows)
    colors = mode_colors([UNCONSTRAINED, *modes])
    suffix, in_title = amplitude_text(spec, list(pd.unique(rows["amplitude"])))
    for mode in modes:
        ratios = range_error_ratios(rows, mode)[statistic]
        for j, (amplitude, f, y) in enumerate(amplitude_series(ratios)):
            ax.plot(f, y, marker="o", ms=3, color=colors[mode], ls=amplitude_style(j),
                    label=f"{mode}: {mode_text(mode_rows(rows, mode))}{suffix[amplitude]}")
    unit_ratio_line(ax)
    draw_theory(ax, theory, mode_colors=colors)
    what = {"mean": "|mean range error|", "variance": "range error variance"}[statistic]
    floor = (f"masked where unconstrained |mean| <= {RATIO_FLOOR_RTOL:g} R_true" if statistic == "mean"
             else f"masked where unconstrained variance <= ({RATIO_FLOOR_RTOL:g} R_true)²")
    finish(ax, f"Figure {spec.key[3:]}: {spec.caption}{in_title}\n{rows['run'].nunique()} runs, "
           f"paired successful runs; solver: {name}", RATIO_LABEL.format(what), log_y=True, legend_title=floor)
    return fig

