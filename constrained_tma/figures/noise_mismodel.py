"""The noise-and-mismodelling figure (not in the paper): bias, spread and RMSE against the noise level.

From :func:`constrained_tma.analysis.noise_mismodel.noise_table`, log-log against the delay noise
std: ``|bias|`` (mean signed error), ``std`` and ``RMSE``, each with its 95% bootstrap band, and
the Cramer-Rao std of the mode's bound at the truth dashed (the first-order speed std also to
second order, dash-dotted). One column per f_n; one row per (mode, parameter) -- speed and range
of the unconstrained mode, then of each constrained one -- except a speed held exactly by its
constraint (RMSE below :data:`EXACT_RTOL` of the true speed at every level, the solve's feasibility
tolerance: the equality prior), which says nothing on a log axis. A band's lower end (the |bias|'s
is 0 where the mean's interval holds 0) is drawn from the axes' floor, a third of the least value
the axes' lines draw.

Statistics by colour, solvers by line style and marker
(:data:`~constrained_tma.figures.common.SOLVER_STYLES`), side by side on the same axes with their
markers offset a little along the noise axis (the offset only draws them). Built on a
:class:`matplotlib.figure.Figure` (no pyplot).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..analysis.noise_mismodel import NOISE_PARAMETERS, noise_table
from ..numerics.tolerances import FEASIBILITY_RTOL
from ..scenario import UNCONSTRAINED, Scenario
from .common import DPI, NOISE_LABEL, SOLVER_STYLES
from .data import FigureDataError

__all__ = ["EXACT_RTOL", "STATISTIC_COLORS", "draw_noise_mismodel"]

STATISTIC_COLORS = {"bias": "tab:red", "std": "tab:blue", "rmse": "k"}
_STATISTIC_TEXT = {"bias": "|bias| (mean signed error)", "std": "std", "rmse": "RMSE"}
EXACT_RTOL = FEASIBILITY_RTOL   # an RMSE below this many true values at every level: held exactly, not drawn
_OFFSET = 0.06        # log-sigma offset between neighbouring solvers' markers
_UNITS = {"range": "L", "speed": "L/s"}
_TRUE_SCALE = {"range": 80.0, "speed": 0.01}   # the fallback scale of EXACT_RTOL without true columns


def _summary(table: pd.DataFrame, scenario) -> pd.DataFrame:
    if table.empty:
        raise FigureDataError("the table has no rows")
    return table if "rmse_speed" in table.columns else noise_table(table, scenario)


def _panels(summary: pd.DataFrame, scale: dict) -> list[tuple[str, str]]:
    """(mode, parameter) of each row of axes: unconstrained first, an exactly held parameter left out."""
    modes = sorted(pd.unique(summary["mode"]), key=lambda m: m != UNCONSTRAINED)
    out = []
    for mode in modes:
        for p in ("speed", "range"):
            rmse = summary.loc[summary["mode"] == mode, f"rmse_{p}"].to_numpy(dtype=float)
            if np.isfinite(rmse).any() and np.nanmax(rmse) > EXACT_RTOL * scale[p]:
                out.append((mode, p))
    return out


def _values(part: pd.DataFrame, statistic: str, parameter: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(value, low, high) of a statistic; for the bias its absolute value and the interval of |mean|
    (0 where the mean's interval holds 0)."""
    y = part[f"{statistic}_{parameter}"].to_numpy(dtype=float)
    low = part[f"{statistic}_{parameter}_low"].to_numpy(dtype=float)
    high = part[f"{statistic}_{parameter}_high"].to_numpy(dtype=float)
    if statistic == "bias":
        low, high = (np.where(low * high > 0, np.minimum(np.abs(low), np.abs(high)), 0.0),
                     np.maximum(np.abs(low), np.abs(high)))
        y = np.abs(y)
    return y, low, high


def _draw_solver(ax, x, part: pd.DataFrame, parameter: str, style: dict) -> list:
    """One solver's three statistics as lines; returns their bands to fill (x, low, high, colour)."""
    bands = []
    for statistic, color in STATISTIC_COLORS.items():
        y, low, high = _values(part, statistic, parameter)
        ax.plot(x, y, color=color, **style)
        bands.append((x, low, high, color))
    return bands


def _fill(ax, bands: list, solvers: int) -> None:
    """The bands, from the axes' floor (module docstring) where they reach below it; fainter the more
    solvers overlap."""
    alpha = min(0.15, 0.3 / max(solvers, 1))
    values = np.concatenate([line.get_ydata() for line in ax.get_lines()]).astype(float)
    values = values[np.isfinite(values) & (values > 0)]
    if not values.size:
        return
    floor = float(values.min()) / 3.0
    for x, low, high, color in bands:
        ax.fill_between(x, np.maximum(low, floor), np.maximum(high, floor), color=color, alpha=alpha, lw=0)
    ax.set_ylim(bottom=floor)


def _bound(ax, part: pd.DataFrame, parameter: str) -> None:
    x = part["delay_std_s"].to_numpy(dtype=float)
    crb = part[f"crb_{parameter}"].to_numpy(dtype=float)
    if np.isfinite(crb).any() and np.nanmax(crb) > 0:
        ax.plot(x, crb, color="0.35", ls="--", lw=1.6, zorder=3)
    if parameter == "speed":
        second = part["crb_speed_2nd"].to_numpy(dtype=float)
        if np.isfinite(second).any() and np.nanmax(second) > 0:
            ax.plot(x, second, color="0.35", ls="-.", lw=1.2, zorder=3)


def _scale(table: pd.DataFrame) -> dict:
    """The truth's range and speed (for :data:`EXACT_RTOL`): from the sweep table, else the paper's."""
    out = dict(_TRUE_SCALE)
    for p in NOISE_PARAMETERS:
        if f"true_{p}" in table.columns and table[f"true_{p}"].notna().any():
            out[p] = float(table[f"true_{p}"].abs().median())
    return out


def _names(summary: pd.DataFrame, solvers) -> list[str]:
    names = list(pd.unique(summary["solver"])) if solvers is None else [s for s in solvers
                                                                       if s in set(summary["solver"])]
    if not names:
        raise FigureDataError(f"the table has no rows of solvers {list(solvers or [])}")
    return names


def draw_noise_mismodel(table: pd.DataFrame, solvers=None, *, scenario: Scenario | None = None) -> Figure:
    """The noise-and-mismodelling figure (module docstring) of a sweep table (or of its :func:`noise_table`).

    ``solvers``: the solvers to show (default every solver of the table), side by side on the
    same axes; ``scenario``: the one the table was swept from, for the bounds (default the
    built-in the table names). Returns the Figure."""
    summary = _summary(table, scenario)
    names = _names(summary, solvers)
    summary = summary[summary["solver"].isin(names) & (summary["delay_std_s"] > 0)]
    frequencies = sorted(pd.unique(summary["frequency"]))
    panels = _panels(summary, _scale(table))
    if not panels:
        raise FigureDataError("the table has no error to draw (every RMSE is zero)")
    fig = Figure(figsize=(4.6 * len(frequencies) + 0.8, 1.2 + 2.7 * len(panels)), dpi=DPI, layout="constrained")
    axes = fig.subplots(len(panels), len(frequencies), squeeze=False)
    styles = {name: SOLVER_STYLES[j % len(SOLVER_STYLES)] for j, name in enumerate(names)}
    for c, frequency in enumerate(frequencies):
        for r, (mode, parameter) in enumerate(panels):
            ax = axes[r, c]
            rows = summary[(summary["frequency"] == frequency) & (summary["mode"] == mode)]
            bands = []
            for j, name in enumerate(names):
                part = rows[rows["solver"] == name].sort_values("delay_std_s")
                if part.empty:
                    continue
                ls, marker = styles[name]
                x = part["delay_std_s"].to_numpy(dtype=float) * np.exp((j - (len(names) - 1) / 2.0) * _OFFSET)
                bands += _draw_solver(ax, x, part, parameter, dict(ls=ls, marker=marker, ms=4, mfc="none", lw=1.0))
            _bound(ax, rows.drop_duplicates("delay_std_s").sort_values("delay_std_s"), parameter)
            _fill(ax, bands, len(names))
            bound = rows["bound"].dropna()
            ax.set(xscale="log", yscale="log")
            ax.set_title(f"{parameter}, {mode} ({bound.iloc[0] + ' bound' if len(bound) else 'no bound'}), "
                         f"$f_n$ = {frequency:g}", fontsize=8)
            ax.set_ylabel(f"{parameter} error ({_UNITS[parameter]})", fontsize=7)
            ax.grid(True, which="both", lw=0.3, alpha=0.5)
            ax.tick_params(which="both", labelsize=7)
            if r == len(panels) - 1:
                ax.set_xlabel(NOISE_LABEL, fontsize=7)
    handles = [Line2D([], [], color=color, lw=2, label=_STATISTIC_TEXT[s]) for s, color in STATISTIC_COLORS.items()]
    handles += [Line2D([], [], color="0.35", ls="--", lw=1.6, label="Cramér-Rao std at the truth (first order)"),
                Line2D([], [], color="0.35", ls="-.", lw=1.2, label="speed RMSE of the bound, 2nd order")]
    handles += [Line2D([], [], color="k", ls=styles[n][0], marker=styles[n][1], ms=4, mfc="none", label=n)
                for n in names]
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 5), fontsize=7)
    runs = summary["runs"]
    count = f"{int(runs.min())}-{int(runs.max())}" if runs.min() != runs.max() else f"{int(runs.max())}"
    modes = sorted(pd.unique(summary["mode"]), key=lambda m: m != UNCONSTRAINED)
    held = [f"{p} of {m}" for m in modes for p in ("speed", "range") if (m, p) not in panels]
    note = f"\nnot drawn, held exactly (RMSE < {EXACT_RTOL:g} of the truth): {', '.join(held)}" if held else ""
    fig.suptitle("Noise and mismodelling together: |bias|, std and RMSE against the delay noise "
                 f"(bands: 95% bootstrap; {count} runs per point){note}", fontsize=10)
    return fig
