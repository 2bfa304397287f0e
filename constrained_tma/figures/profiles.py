"""Benchmark figures over a test set of problems: the performance profile (Dolan & More 2002,
Math. Program. 91), the data profile (More & Wild 2009, SIAM J. Optim. 20) and the convergence
curves of the solvers (median and 25-75 % band over the problems), drawn from
:mod:`constrained_tma.study.profiles` (which holds the definitions).

Every figure is a :class:`matplotlib.figure.Figure` (no pyplot). One line per solver and axes
(``ax.get_lines()``), solver ``i`` in colour ``C{i}`` and the line style of ``SOLVER_STYLES[i]``
(cycling); the bands are fills, not lines. A solver that solved nothing is a flat line at 0;
an axes without data says "no data" and draws no line.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

from ..study.profiles import VALUE_FLOOR, profile_at, ratio_axis_max
from .common import DPI, FIGSIZE, SOLVER_STYLES, plain, wrapped
from .marks import LEGEND

__all__ = ["performance_profile_figure", "data_profile_figure", "convergence_figure", "GAP_LABEL",
           "VIOLATION_LABEL", "MARGIN"]

GAP_LABEL = f"relative cost gap (cost - ref) / max(ref, 1e-12)\n(log; drawn as max(gap, {VALUE_FLOOR:g}))"
VIOLATION_LABEL = f"constraint violation (dimensionless)\n(log; drawn as max(violation, {VALUE_FLOOR:g}))"
SHARE_LABEL = "share of problems with ratio <= tau"
BAND_ALPHA = 0.15
MARGIN = 1.15  # the x axes of the profiles reach this factor beyond the first and last steps, so that they show


def _style(i: int) -> dict:
    return dict(color=f"C{i}", ls=SOLVER_STYLES[i % len(SOLVER_STYLES)][0], lw=1.6)


def _no_data(ax) -> None:
    ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center", fontsize=12, color="0.4")


def _one_axes(title: str) -> tuple[Figure, object]:
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    ax = fig.subplots()
    ax.set_title(wrapped(plain(title)), fontsize=9)
    return fig, ax


def _shares(ax, ylabel: str) -> None:
    ax.set_ylim(0.0, 1.0)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="major", alpha=0.4)


def _step_line(ax, i: int, profile, left: float, right: float, label: str):
    """The step function ``profile`` from ``left`` (its value there) to ``right`` (its last value)."""
    x, share = (np.asarray(a, dtype=float) for a in profile)
    start = float(profile_at(profile, [left])[0])
    end = float(share[-1]) if share.size else 0.0
    xs = np.concatenate(([left], x, [right]))
    ys = np.concatenate(([start], share, [end]))
    return ax.step(xs, ys, where="post", label=label, **_style(i))[0]


def performance_profile_figure(profiles: dict, metric_label: str, title: str) -> Figure:
    """Performance profiles ``{solver: (tau, rho)}`` (:func:`~constrained_tma.study.profiles.performance_profile`):
    rho against tau on a log2 axis from 1 to ``MARGIN`` times the largest finite ratio (at least
    2: :func:`~constrained_tma.study.profiles.ratio_axis_max`), one step line per solver; the
    legend gives rho(1), the share of problems on which the solver was (one of) the best, and
    rho at the right end, the share it solved. ``metric_label``: what t is."""
    fig, ax = _one_axes(title)
    ax.set_xscale("log", base=2)
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    right = MARGIN * ratio_axis_max(profiles)
    ax.set_xlim(1.0, right)
    for i, (solver, profile) in enumerate(profiles.items()):
        share = np.asarray(profile[1], dtype=float)
        best = float(profile_at(profile, [1.0])[0])
        solved = float(share[-1]) if share.size else 0.0
        _step_line(ax, i, profile, 1.0, right, f"{plain(solver)}: best {100 * best:.0f} %, solved {100 * solved:.0f} %")
    ax.set_xlabel(f"performance ratio tau = t / best t (log2); t: {plain(metric_label)}")
    _shares(ax, SHARE_LABEL)
    if profiles:
        ax.legend(title="rho(1) = share best,\nrho(max) = share solved", **LEGEND)
    else:
        _no_data(ax)
    return fig


def data_profile_figure(profiles: dict, budget_label: str, title: str) -> Figure:
    """Data profiles ``{solver: (b, d)}`` (:func:`~constrained_tma.study.profiles.data_profile`):
    the share of problems solved within a budget against the budget, log axis over the budgets
    recorded (``MARGIN`` beyond either end), one step line per solver (0 left of its first
    solve); the legend gives the share solved at the largest budget."""
    fig, ax = _one_axes(title)
    ax.set_xscale("log")
    budgets = [np.asarray(b, dtype=float) for b, _ in profiles.values() if np.size(b)]
    lo, hi = (float(min(b[0] for b in budgets)), float(max(b[-1] for b in budgets))) if budgets else (1e-3, 1.0)
    lo, hi = (lo / MARGIN, hi * MARGIN) if hi > lo else (lo / 2.0, hi * 2.0)
    ax.set_xlim(lo, hi)
    for i, (solver, profile) in enumerate(profiles.items()):
        share = np.asarray(profile[1], dtype=float)
        solved = float(share[-1]) if share.size else 0.0
        _step_line(ax, i, (np.asarray(profile[0], dtype=float), share), lo, hi,
                   f"{plain(solver)}: solved {100 * solved:.0f} %")
    ax.set_xlabel(f"budget: {plain(budget_label)} (log)")
    _shares(ax, "share of problems solved within the budget")
    if profiles:
        ax.legend(**LEGEND)
    else:
        _no_data(ax)
    return fig


def _solvers(*summaries) -> list[str]:
    names: list[str] = []
    for summary in summaries:
        if summary is not None and len(summary):
            names += [str(s) for s in pd.unique(summary["solver"]) if str(s) not in names]
    return names


def _convergence_axes(ax, summary, x: str, quantity: str, solvers: list[str]) -> int:
    """Median line and 25-75 % band of ``quantity`` per solver against ``x``; returns the lines drawn."""
    drawn = 0
    if summary is not None and len(summary):
        for solver, rows in summary.groupby(summary["solver"].astype(str), sort=False):
            i = solvers.index(solver)
            xs = rows[x].to_numpy(dtype=float)
            med, q25, q75 = (np.maximum(rows[f"{quantity}_{s}"].to_numpy(dtype=float), VALUE_FLOOR)
                             for s in ("median", "q25", "q75"))
            ax.step(xs, med, where="post", label=plain(solver), **_style(i))
            band = np.isfinite(q25) & np.isfinite(q75)
            ax.fill_between(xs, q25, q75, where=band, step="post", color=f"C{i}", alpha=BAND_ALPHA, lw=0)
            drawn += 1
    ax.set_yscale("log")
    if x == "time":
        ax.set_xscale("log")
    ax.set_xlabel("iteration k" if x == "iteration" else "time (s, log)")
    ax.set_ylabel(GAP_LABEL if quantity == "gap" else VIOLATION_LABEL, fontsize=8)
    ax.grid(True, which="major", alpha=0.4)
    if not drawn:
        _no_data(ax)
    return drawn


def convergence_figure(summary_by_iteration: pd.DataFrame, summary_by_time: pd.DataFrame | None,
                       title: str) -> Figure:
    """Convergence of the solvers over a test set, from
    :func:`~constrained_tma.study.profiles.convergence_summary`: the cost gap (left) and the
    violation (right), both on log axes floored at ``VALUE_FLOOR``, against the iteration (top
    row) and, when ``summary_by_time`` is given, the time (bottom row; else one row). Per
    solver the median (step line) and the 25-75 % band over the problems, shaded lightly."""
    rows = 1 if summary_by_time is None else 2
    fig = Figure(figsize=(FIGSIZE[0] * 1.25, FIGSIZE[1] * (0.8 if rows == 1 else 1.5)), dpi=DPI,
                 layout="constrained")
    axes = np.atleast_2d(fig.subplots(rows, 2, squeeze=False))
    solvers = _solvers(summary_by_iteration, summary_by_time)
    summaries = [("iteration", summary_by_iteration), ("time", summary_by_time)][:rows]
    for r, (x, summary) in enumerate(summaries):
        for c, quantity in enumerate(("gap", "violation")):
            _convergence_axes(axes[r, c], summary, x, quantity, solvers)
    entries: dict[str, object] = {}
    for ax in axes.ravel():
        for handle, label in zip(*ax.get_legend_handles_labels()):
            entries.setdefault(label, handle)
    if entries:
        axes[0, 1].legend(list(entries.values()), list(entries),
                          title="median (line) and 25-75 %\nband over the problems", **LEGEND)
    fig.suptitle(wrapped(plain(title)), fontsize=9)
    return fig
