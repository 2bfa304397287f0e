"""Ratio figures: the paper's 6a/6b/7a/7b, and the generic ratio figure for any other mode.

Both draw, per parameter (range, bearing, speed, course), the ratio of the mean constrained
to the mean unconstrained absolute error over the paired successful runs vs f_n
(:func:`~constrained_tma.figure_data.error_ratios`), masked where the unconstrained error is
at or below its floor. The paper's figures name their speed bound as the paper does; the
generic figure names a mode by its constraints (the table's ``constraints`` column).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from .figure_common import (FLOOR_TEXT, PARAMETER_COLORS, RATIO_LABEL, Spec, amplitude_style, amplitude_text,
                            constraints_text, draw_theory, finish, mode_text, new_axes, plain, solver_rows,
                            unit_ratio_line, wrapped)
from .figure_data import FigureDataError, constrained_modes, error_ratios, mode_rows
from .metrics import PARAMETERS

__all__ = ["improvement_figure", "ratio_figure", "ratio_mode"]


def _ratio_lines(ax, spec: Spec, ratios: pd.DataFrame) -> str:
    """One line per parameter (and amplitude); returns the title's amplitude text."""
    amplitudes = list(pd.unique(ratios.index.get_level_values("amplitude")))
    suffix, in_title = amplitude_text(spec, amplitudes)
    for j, amplitude in enumerate(amplitudes):
        part = ratios.xs(amplitude, level="amplitude")
        for p in PARAMETERS:
            y = part[p].to_numpy(dtype=float)
            masked = " (all masked)" if np.all(np.isnan(y)) else ""
            ax.plot(part.index.to_numpy(), y, marker="o", ms=3, ls=amplitude_style(j), color=PARAMETER_COLORS[p],
                    label=f"{p}{suffix[amplitude]}{masked}")
    unit_ratio_line(ax)
    return in_title


def improvement_figure(spec: Spec, mode: str, table, solver, ax, theory) -> Figure:
    """Figures 6, 7: ratio of constrained to unconstrained absolute error, four parameters."""
    name, rows = solver_rows(spec, table, solver)
    try:
        ratios = error_ratios(rows, mode)
    except FigureDataError as exc:
        raise FigureDataError(f"{exc}; draw another mode with the generic ratio figure "
                              "(draw_ratio, ctma figure ratio --mode LABEL)") from None
    fig, ax = new_axes(ax)
    in_title = _ratio_lines(ax, spec, ratios)
    draw_theory(ax, theory)
    finish(ax, f"Figure {spec.key[3:]}: {spec.caption}{in_title}\n{mode}: "
           f"{mode_text(mode_rows(rows, mode))}; solver: {name}",
           RATIO_LABEL.format("|error|"), log_y=True, legend_title=FLOOR_TEXT)
    return fig


def ratio_mode(rows: pd.DataFrame, mode: str | None) -> str:
    """``mode``, checked to be among the rows' constrained modes; None: the only one there is."""
    modes = constrained_modes(rows)
    if mode is None:
        if len(modes) != 1:
            raise FigureDataError(f"the ratio figure shows one mode; pick one of {modes}")
        return modes[0]
    if mode not in modes:
        raise FigureDataError(f"table has no rows of constrained mode {mode!r} (it holds {modes})")
    return mode


def ratio_figure(spec: Spec, mode: str | None, table, solver, ax, theory) -> Figure:
    """The generic ratio figure: any constrained ``mode`` against unconstrained, the same
    ratios as figures 6, 7, titled by the mode's constraints."""
    name, rows = solver_rows(spec, table, solver)
    mode = ratio_mode(rows, mode)
    ratios = error_ratios(rows, mode)
    fig, ax = new_axes(ax)
    in_title = _ratio_lines(ax, spec, ratios)
    draw_theory(ax, theory)
    scenario = ", ".join(map(str, pd.unique(rows["scenario"]))) if "scenario" in rows.columns else "table"
    described = constraints_text(mode_rows(rows, mode)) or "no constraint recorded"
    finish(ax, f"{spec.caption}: mode {mode!r}{in_title}; scenario {scenario}; solver: {name}\n"
           + wrapped(plain(described)),
           RATIO_LABEL.format("|error|"), log_y=True, legend_title=FLOOR_TEXT)
    return fig
