"""Side-by-side panels: one paper figure across solvers, one axes per solver, a shared y axis.

Comparing backends is what the figures are for: :func:`panel_figure` draws a figure's axes
(a :class:`~constrained_tma.figures.marks.Panel` drawer) once per solver into one Figure,
titles each axes with its solver and what was marked on it (counts of failed points, local
minima, exact ratios, runs per point), and gathers the legend below all of them. A solver
that cannot be drawn (it lacks the figure's mode, e.g. one that refuses constraints) is left
out and named in the figure's title. Exact ratios sit at one axis floor common to every axes
(:func:`~constrained_tma.figures.marks.axis_floor` of all their values).
"""

from __future__ import annotations

import textwrap

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from .common import DPI
from .data import FigureDataError
from .marks import axes_style, axis_floor, legend_entries, minor_ticks, place_floor

__all__ = ["PANEL_WIDTH", "panel_figure"]

PANEL_WIDTH = 3.6          # inches per solver's axes
PANEL_HEIGHT = 6.0         # inches: the axes, titles and the legend below
TITLE_WIDTH = 44           # characters per line of an axes title


def _reason(exc: Exception) -> str:
    return str(exc).split(";")[0].split(" (it holds")[0]


def _axes_title(solver: str, panel) -> str:
    lines = [solver]
    for text in panel.counts + [count for _, _, count in panel.marks]:
        lines += textwrap.wrap(text, TITLE_WIDTH)
    return "\n".join(lines)


def panel_figure(rows: pd.DataFrame, solvers, draw_one) -> Figure:
    """One axes per solver of ``solvers`` (default: every solver of ``rows``) drawn by
    ``draw_one(solver, ax) -> Panel``, side by side with a shared y axis.

    Raises :class:`FigureDataError` if no solver can be drawn.
    """
    solvers = list(pd.unique(rows["solver"])) if solvers is None else list(solvers)
    fig = Figure(figsize=(PANEL_WIDTH * max(len(solvers), 1) + 0.8, PANEL_HEIGHT), dpi=DPI, layout="constrained")
    grid = fig.add_gridspec(1, max(len(solvers), 1))
    drawn, skipped = [], []
    for i, solver in enumerate(solvers):
        ax = fig.add_subplot(grid[0, i])
        try:
            drawn.append((solver, ax, draw_one(solver, ax)))
        except FigureDataError as exc:
            fig.delaxes(ax)
            skipped.append(f"{solver} ({_reason(exc)})")
    if not drawn:
        raise FigureDataError("no solver can be drawn: " + "; ".join(skipped))
    grid = fig.add_gridspec(1, len(drawn))
    for j, (_, ax, _) in enumerate(drawn):
        ax.set_subplotspec(grid[0, j])
    first = drawn[0][1]
    limits = []
    for solver, ax, panel in drawn:
        axes_style(ax, panel)
        ax.set_title(_axes_title(solver, panel), fontsize=8)
        ax.xaxis.label.set_fontsize(8)
        limits.append(ax.get_ylim())
        if ax is not first:
            ax.set_ylabel("")
            ax.tick_params(labelleft=False)
    for _, ax, _ in drawn[1:]:
        ax.sharey(first)
    lo, hi = min(lim[0] for lim in limits), max(lim[1] for lim in limits)
    first.set_ylim(lo, hi)
    if any(panel.exact for _, _, panel in drawn):
        floor = axis_floor([v for _, _, panel in drawn for v in panel.values])
        for _, ax, panel in drawn:
            place_floor(ax, panel, floor)
    for _, ax, _ in drawn:
        minor_ticks(ax)
    _legend(fig, drawn)
    title = drawn[0][2].title
    if skipped:
        title += "\nnot drawn: " + "; ".join(skipped)
    fig.suptitle(title, fontsize=9)
    return fig


def _legend(fig: Figure, drawn) -> None:
    """One legend below the axes: every axes' entries, each label once."""
    handles, labels = [], []
    for _, ax, panel in drawn:
        for handle, label in zip(*legend_entries(ax, panel, single=False)):
            if label not in labels:
                handles.append(handle)
                labels.append(label)
    columns = int(np.clip(len(drawn), 2, 4))
    fig.legend(handles, labels, loc="outside lower center", ncols=columns, fontsize=7, alignment="left",
               title=drawn[0][2].legend_title, title_fontsize=7)
