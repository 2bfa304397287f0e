"""The wrong-prior figure (not in the paper): what a speed prior off the true speed costs.

From :func:`constrained_tma.analysis.wrong_prior.prior_table`: the ratio of mean |error|
constrained / unconstrained (same runs), with its 95% paired bootstrap interval as error bars,
one row of axes per f_n and four columns:

- range, equality prior ``S_min = S_max = k S_true`` against k (linear);
- range, upper bound ``S_min = 0, S_max = k S_true`` against k (log);
- the same two for the speed.

Solvers side by side: each in its colour and line style and marker
(:data:`~constrained_tma.figures.common.SOLVER_STYLES`), the markers offset a little along x so
that overlapping solvers stay visible (the x of a point is its k, the offset only draws it). The
dotted line at 1 is no change against the unconstrained estimate. y is logarithmic; a ratio below
:data:`EXACT_FLOOR` (the speed under the right equality prior, exact to the solve's tolerance) is
drawn at the floor as a downward triangle. Built on a :class:`matplotlib.figure.Figure` (no pyplot).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FixedLocator, FormatStrFormatter, FuncFormatter, NullLocator

from ..analysis.wrong_prior import PRIOR_PARAMETERS, prior_table
from .common import DPI, SOLVER_STYLES
from .data import FigureDataError

__all__ = ["EXACT_FLOOR", "draw_wrong_prior"]

EXACT_FLOOR = 1e-3    # ratios below are drawn at the floor (an exact speed: ratio ~1e-13)
_OFFSET = {"equality": 0.004, "upper": 0.03}   # x offset between neighbouring solvers (k; log k)
_COLUMNS = [(p, kind) for p in PRIOR_PARAMETERS for kind in ("equality", "upper")]
_XLABEL = {"equality": r"equality prior $k = S_{min}/S_{true} = S_{max}/S_{true}$",
           "upper": r"upper bound $k = S_{max}/S_{true}$ ($S_{min} = 0$)"}


def _summary(table: pd.DataFrame) -> pd.DataFrame:
    """The prior table of ``table``: as given when it is one already, else computed."""
    if table.empty:
        raise FigureDataError("the table has no rows")
    return table if "ratio_range" in table.columns else prior_table(table)


def _x(factors: np.ndarray, kind: str, j: int, count: int) -> np.ndarray:
    """Where solver ``j`` of ``count`` draws its points: k shifted by its offset (log k for upper bounds)."""
    shift = (j - (count - 1) / 2.0) * _OFFSET[kind]
    return factors * np.exp(shift) if kind == "upper" else factors + shift


def _draw(ax, part: pd.DataFrame, parameter: str, kind: str, x: np.ndarray, style: dict) -> None:
    y = part[f"ratio_{parameter}"].to_numpy(dtype=float)
    low = part[f"ratio_{parameter}_low"].to_numpy(dtype=float)
    high = part[f"ratio_{parameter}_high"].to_numpy(dtype=float)
    exact = y < EXACT_FLOOR
    shown = np.where(exact, np.nan, y)
    err = np.vstack([np.clip(shown - low, 0, None), np.clip(high - shown, 0, None)])
    ax.errorbar(x, shown, yerr=err, capsize=2, elinewidth=0.8, **style)
    if exact.any():
        ax.plot(x[exact], np.full(exact.sum(), EXACT_FLOOR), marker="v", ls="none", ms=5, color=style["color"],
                clip_on=False, zorder=4)


def _minor_label(value: float, _position) -> str:
    """A minor tick's label on a short log axis: its value at mantissa 2 and 5, else none."""
    if not value > 0:
        return ""
    mantissa = value / 10 ** math.floor(math.log10(value))
    return f"{value:g}" if round(mantissa) in (2, 5) and abs(mantissa - round(mantissa)) < 1e-6 else ""


def _style_axes(ax, parameter: str, kind: str, frequency: float, factors, last_row: bool) -> None:
    ax.axhline(1.0, color="k", lw=0.9, ls=":")
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
    low, high = ax.get_ylim()
    few = low > 0 and math.log10(high / low) < 1.5    # less than 1.5 decades: label 2 and 5 as well
    ax.yaxis.set_minor_formatter(FuncFormatter(_minor_label if few else (lambda v, _: "")))
    if kind == "upper":
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(FixedLocator(sorted(factors)))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
    else:
        ax.set_xticks(sorted(factors))
        ax.axvline(1.0, color="0.6", lw=0.8, ls="--")
    ax.set_title(f"{parameter}, {'equality prior' if kind == 'equality' else 'upper bound'}, $f_n$ = {frequency:g}",
                 fontsize=8)
    ax.set_ylabel(f"{parameter}: mean |error| ratio\nconstrained / unconstrained", fontsize=7)
    if last_row:
        ax.set_xlabel(_XLABEL[kind], fontsize=7)
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax.tick_params(which="both", labelsize=7)


def draw_wrong_prior(table: pd.DataFrame, solvers=None) -> Figure:
    """The wrong-prior figure (module docstring) of a sweep table (or of its :func:`prior_table`).

    ``solvers``: the solvers to show (default every solver of the table with a constrained mode),
    side by side on the same axes. Returns the Figure."""
    summary = _summary(table)
    summary = summary[summary["kind"].isin(["equality", "upper"])]
    names = list(pd.unique(summary["solver"])) if solvers is None else [s for s in solvers
                                                                       if s in set(summary["solver"])]
    if not names:
        raise FigureDataError(f"the table has no equality prior or upper bound of solvers {list(solvers or [])}")
    summary = summary[summary["solver"].isin(names)]
    frequencies = sorted(pd.unique(summary["frequency"]))
    fig = Figure(figsize=(14.0, 1.0 + 2.6 * len(frequencies)), dpi=DPI, layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(frequencies), len(_COLUMNS), squeeze=False))
    styles = {name: SOLVER_STYLES[j % len(SOLVER_STYLES)] for j, name in enumerate(names)}
    colors = {name: f"C{j % 10}" for j, name in enumerate(names)}
    for i, frequency in enumerate(frequencies):
        for c, (parameter, kind) in enumerate(_COLUMNS):
            ax = axes[i, c]
            rows = summary[(summary["frequency"] == frequency) & (summary["kind"] == kind)]
            for j, name in enumerate(names):
                part = rows[rows["solver"] == name].sort_values("factor")
                if part.empty:
                    continue
                ls, marker = styles[name]
                style = dict(color=colors[name], ls=ls, marker=marker, ms=4, mfc="none", lw=1.0)
                x = _x(part["factor"].to_numpy(dtype=float), kind, j, len(names))
                _draw(ax, part, parameter, kind, x, style)
            _style_axes(ax, parameter, kind, frequency, pd.unique(rows["factor"]), i == len(frequencies) - 1)
    handles = [Line2D([], [], color=colors[n], ls=styles[n][0], marker=styles[n][1], ms=4, mfc="none", label=n)
               for n in names]
    handles += [Line2D([], [], color="k", lw=0.9, ls=":", label="ratio 1: no change"),
                Line2D([], [], color="k", marker="v", ls="none", ms=5,
                       label=f"ratio < {EXACT_FLOOR:g} (exact speed), drawn at {EXACT_FLOOR:g}")]
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 5), fontsize=7)
    pairs = summary["pairs"].dropna()
    runs = f"{int(pairs.min())}-{int(pairs.max())}" if pairs.min() != pairs.max() else f"{int(pairs.max())}"
    fig.suptitle("A wrong speed prior: mean |error| constrained / unconstrained on the same runs, "
                 f"95% paired bootstrap intervals ({runs} pairs per point)", fontsize=10)
    return fig
