"""The consistency figure (not in the paper): can the residuals reveal the mismodelling?

Four panels against f_n (log x), from :func:`constrained_tma.analysis.consistency.consistency_table`:

(a) the rejection rate of the one-sided chi-square test of the final cost PI (level 95%, dof
    ``2N - 4``, one more per active equality), with its 95% Clopper-Pearson interval, and the
    nominal false-alarm rate ``1 - level``;
(b) the median PI / dof with its interquartile band, the line 1 (pure noise) and the test's
    acceptance bound ``chi2.ppf(level, dof) / dof``;
(c) the median ``|S_hat - S_true| / S_true`` (zero under the equality speed bound, which fixes
    the speed), with the 50% line;
(d) the share of runs whose NEES (the error against the Cramer-Rao bound at the truth: the
    reference a user cannot compute) is above its 95% bound, with its interval and the nominal
    rate.

Modes by colour (:data:`~constrained_tma.figures.common.MODE_COLORS`), solvers by line style
and marker (:data:`~constrained_tma.figures.common.SOLVER_STYLES`), side by side on the same
axes; one legend for the figure. Built on a :class:`matplotlib.figure.Figure` (no pyplot).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FormatStrFormatter

from ..analysis.consistency import LEVEL, consistency_table
from ..scenario import Scenario
from .common import DPI, F_LABEL, MODE_COLORS, SOLVER_STYLES
from .data import FigureDataError

__all__ = ["CONSISTENCY_FIGSIZE", "draw_consistency"]

CONSISTENCY_FIGSIZE = (12.0, 7.5)   # two by two panels, the legend below them
_SERIES = ["mode", "amplitude", "delay_std_s", "turn_deg"]   # one colour each


def _summary(table: pd.DataFrame, scenario, level: float) -> pd.DataFrame:
    """The consistency table of ``table``: as given when it is one already, else computed."""
    if "rejection_rate" in table.columns:
        return table
    if table.empty:
        raise FigureDataError("the table has no rows")
    return consistency_table(table, scenario, level)


def _series_labels(summary: pd.DataFrame) -> dict[tuple, str]:
    """Series key -> legend text: the mode, with the amplitude / noise level / turn where they vary."""
    varying = [c for c in _SERIES[1:] if summary[c].nunique() > 1]
    names = {"amplitude": "a = {:g}", "delay_std_s": "sigma = {:g} s", "turn_deg": "turn {:g} deg"}
    labels = {}
    for key in summary[_SERIES].drop_duplicates().itertuples(index=False):
        parts = dict(zip(_SERIES, key))
        labels[tuple(key)] = ", ".join([str(parts["mode"]), *(names[c].format(parts[c]) for c in varying)])
    return labels


def _rate(ax, f, part: pd.DataFrame, column: str, interval: str, style: dict) -> None:
    """A rate with its interval (columns ``<interval>_low``, ``<interval>_high``) as error bars."""
    y = part[column].to_numpy(dtype=float)
    low, high = part[f"{interval}_low"].to_numpy(dtype=float), part[f"{interval}_high"].to_numpy(dtype=float)
    ax.errorbar(f, y, yerr=np.vstack([np.clip(y - low, 0, None), np.clip(high - y, 0, None)]), capsize=2,
                elinewidth=0.8, **style)


def _draw_series(axes, part: pd.DataFrame, style: dict) -> None:
    """The four panels' curves of one (solver, series)."""
    part = part.sort_values("frequency")
    f = part["frequency"].to_numpy(dtype=float)
    _rate(axes[0], f, part, "rejection_rate", "rejection", style)
    axes[1].plot(f, part["cost_dof_median"].to_numpy(dtype=float), **style)
    axes[1].fill_between(f, part["cost_dof_q25"].to_numpy(dtype=float), part["cost_dof_q75"].to_numpy(dtype=float),
                         color=style["color"], alpha=0.12, lw=0)
    axes[2].plot(f, part["speed_error"].to_numpy(dtype=float), **style)
    _rate(axes[3], f, part, "nees_above", "nees_above", style)


def _finish(axes, summary: pd.DataFrame, level: float) -> list:
    """Titles, labels, reference lines; returns the reference lines' legend handles."""
    nominal = 1.0 - level
    titles = ["(a) chi-square test of the final cost PI: rejection rate",
              "(b) median PI / dof (band: quartiles)",
              r"(c) median $|S_{est} - S_{true}|\,/\,S_{true}$",
              "(d) NEES above its bound (truth known: the reference)"]
    ylabels = [f"share of runs rejected (one-sided, {level:.0%})", "PI / dof (dimensionless)",
               "relative speed error (dimensionless)", "share of runs, NEES > bound"]
    for ax, title, ylabel in zip(axes, titles, ylabels):
        ax.set_xscale("log")
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(True, which="both", lw=0.3, alpha=0.5)
        ax.tick_params(which="both", labelsize=7)
    for ax in axes[2:]:
        ax.set_xlabel(F_LABEL, fontsize=8)
    for ax in (axes[0], axes[3]):
        ax.set_ylim(-0.03, 1.03)
    refs = [axes[0].axhline(nominal, color="k", lw=0.9, ls=":", label=f"nominal false-alarm rate {nominal:.0%}")]
    axes[3].axhline(nominal, color="k", lw=0.9, ls=":")
    refs.append(axes[1].axhline(1.0, color="0.4", lw=0.9, ls="-.", label="PI / dof = 1 (noise only)"))
    bound = float(summary["bound_dof"].max())
    refs.append(axes[1].axhline(bound, color="tab:red", lw=0.9, ls=":",
                                label=f"acceptance bound chi2({level:.0%}, dof) / dof = {bound:.3g}"))
    axes[1].set_yscale("log")
    for axis in (axes[1].yaxis.set_major_formatter, axes[1].yaxis.set_minor_formatter):
        axis(FormatStrFormatter("%g"))
    refs.append(axes[2].axhline(0.5, color="0.4", lw=0.9, ls="--", label="speed error 50%"))
    return refs


def draw_consistency(table: pd.DataFrame, solvers=None, *, scenario: Scenario | str | None = None,
                     level: float = LEVEL) -> Figure:
    """The consistency figure (module docstring) of a sweep table (or of its :func:`consistency_table`).

    ``solvers``: the solvers to show (default every solver of the table), side by side on the
    same axes; ``scenario``: the one the table was swept from (default the built-in named in the
    table); ``level``: the tests' level. Returns the Figure.
    """
    summary = _summary(table, scenario, level)
    names = list(pd.unique(summary["solver"])) if solvers is None else [s for s in solvers
                                                                       if s in set(summary["solver"])]
    if not names:
        raise FigureDataError(f"table has no rows of solvers {list(solvers or [])}")
    summary = summary[summary["solver"].isin(names)]
    fig = Figure(figsize=CONSISTENCY_FIGSIZE, dpi=DPI, layout="constrained")
    axes = list(fig.subplots(2, 2, sharex=True).ravel())
    labels = _series_labels(summary)
    colors = {key: MODE_COLORS[i % len(MODE_COLORS)] for i, key in enumerate(labels)}
    styles = {name: SOLVER_STYLES[j % len(SOLVER_STYLES)] for j, name in enumerate(names)}
    for (name, *key), part in summary.groupby(["solver", *_SERIES], sort=False):
        ls, marker = styles[name]
        _draw_series(axes, part, dict(color=colors[tuple(key)], ls=ls, marker=marker, ms=4, mfc="none", lw=1.2))
    refs = _finish(axes, summary, level)
    handles = [Line2D([], [], color=colors[key], lw=2, label=text) for key, text in labels.items()]
    handles += [Line2D([], [], color="k", ls=styles[n][0], marker=styles[n][1], ms=4, mfc="none", label=n)
                for n in names]
    fig.legend(handles=handles + refs, loc="outside lower center", ncols=4, fontsize=7)
    runs = int(summary["runs"].max())
    dofs = ", ".join(f"{d:g}" for d in sorted(pd.unique(summary["dof"])))
    fig.suptitle("Can the residuals reveal the mismodelling? Chi-square test of the final cost "
                 f"(dof {dofs}, weights = noise std) and NEES, up to {runs} runs per point", fontsize=10)
    return fig

