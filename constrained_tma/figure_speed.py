"""Figures 4, 5: the speed error of the unconstrained estimate vs f_n, solvers overlaid."""

from __future__ import annotations

import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .figure_common import (AMPLITUDE_COLORS, SOLVER_STYLES, THEORY_STYLE, Spec, amplitude_series, draw_theory,
                            finish, new_axes)
from .figure_data import mode_rows, one_noise_level, one_solver, scenario_rows, speed_sensitivity
from .scenario import UNCONSTRAINED

__all__ = ["sensitivity_figure"]


def sensitivity_figure(spec: Spec, table, solver, ax, theory) -> Figure:
    """Figures 4, 5: speed error / S_true vs f_n, unconstrained, one colour per amplitude and
    one line style per solver (solvers overlaid)."""
    rows = mode_rows(scenario_rows(table, spec.scenario), UNCONSTRAINED)
    one_noise_level(rows)
    solvers = list(pd.unique(rows["solver"])) if solver is None else [one_solver(rows, solver)]
    fig, ax = new_axes(ax)
    amplitudes = list(pd.unique(rows["amplitude"]))
    colors = {a: AMPLITUDE_COLORS[i % len(AMPLITUDE_COLORS)] for i, a in enumerate(amplitudes)}
    styles = {s: SOLVER_STYLES[i % len(SOLVER_STYLES)] for i, s in enumerate(solvers)}
    # Solvers that agree draw on top of each other: hollow markers growing with the solver's
    # index stay visible as concentric marks.
    sizes = {s: 3.0 + 2.0 * i for i, s in enumerate(solvers)}
    for name in solvers:
        ls, marker = styles[name]
        sensitivity = speed_sensitivity(rows[rows["solver"] == name])
        for amplitude, f, y in amplitude_series(sensitivity):
            ax.plot(f, y, ls=ls, marker=marker, ms=sizes[name], mfc="none", color=colors[amplitude],
                    label=f"{name}, {spec.amplitude.format(amplitude)}")
    ax.axhline(0.0, color="0.5", lw=0.8, label="_zero")
    overlay = draw_theory(ax, theory, amplitude_colors=colors)
    # The legend separates colour (amplitude) from style (solver) instead of listing every pair,
    # and shows the theory once: its colour is that of the amplitude.
    handles = [Line2D([], [], color=colors[a], label=spec.amplitude.format(a)) for a in amplitudes]
    handles += [Line2D([], [], color="k", ls=styles[s][0], marker=styles[s][1], ms=sizes[s], mfc="none", label=s)
                for s in solvers]
    coloured = [line for line in overlay if line.get_color() in colors.values()]
    if coloured:
        handles.append(Line2D([], [], color="0.4", label="theory: first-order bias (colour: amplitude)",
                              **THEORY_STYLE))
    handles += [line for line in overlay if line not in coloured]
    finish(ax, f"Figure {spec.key[3:]}: {spec.caption}\nunconstrained; solver: {', '.join(solvers)}",
           r"speed error $(\hat S - S_{true})/S_{true}$ (dimensionless)", log_y=False, handles=handles)
    return fig

