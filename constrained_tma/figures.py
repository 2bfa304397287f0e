"""The paper's figures 4-9 (DESIGN section 4) and the efficiency figure, drawn from the sweep table.

Every draw function has the signature
``draw(table, solver=None, ax=None, *, theory="auto", scenario=None)`` and returns the
:class:`matplotlib.figure.Figure` it drew on. It takes its simulated data from the long sweep
table (one row per scenario, solver, mode, frequency, amplitude, noise level and run: the
contract the harness writes), never re-runs a solver, and never calls ``plt.show()``: figures
are built with :class:`matplotlib.figure.Figure`, which needs no pyplot state and no display.

Rows whose ``success`` is False are left out of every mean and ratio; a frequency with no
successful row is a NaN point (a gap in the curve), not a line bridged over it. The paper's
figures show one noise level; a table holding several is refused (select one).

Theory beside simulation
    ``theory`` is the hook for analytic overlays, a dict ``name -> curve`` drawn as dashed
    lines labelled ``"theory: name"``. A curve is an ``(x, y)`` pair (a black line) or a
    :class:`TheoryCurve` (coloured as the amplitude or mode it belongs to, or drawn as a band
    around a simulated mean). The default ``"auto"`` computes the figure's overlays with
    :mod:`constrained_tma.theory` from ``scenario`` -- by default the built-in scenario named in
    the table, if the table's true state and noise levels match it (pass ``scenario=`` for a
    table swept from a modified copy) -- never from a solver: figures 4, 5 the first-order
    speed error, 8 the Cramer-Rao std of speed, 9a the first-order range-bias ratio and 9b the
    Cramer-Rao range-variance ratio (speed-fixed / unconstrained bound), the efficiency figure
    the second-order speed prediction. ``theory=None`` draws none.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FormatStrFormatter, NullFormatter

from . import theory as _theory
from .figure_data import (ANGLE_FLOOR_DEG, RATIO_FLOOR_RTOL, FigureDataError, constrained_modes, error_ratios,
                          mode_rows, modes_of, one_noise_level, one_solver, range_error_ratios, scenario_rows,
                          speed_sensitivity, speed_statistics)
from .metrics import PARAMETERS
from .scenario import UNCONSTRAINED, Scenario

__all__ = [
    "FIGURES", "OVERLAY_FIGURES", "FigureDataError", "TheoryCurve", "figure_theory", "draw_fig4", "draw_fig5", "draw_fig6a", "draw_fig6b", "draw_fig7a", "draw_fig7b",
    "draw_fig8", "draw_fig9a", "draw_fig9b", "draw_efficiency", "save_figures",
]

FLOOR_TEXT = ("masked where unconstrained |error| <= floor:\n"
              f"range {RATIO_FLOOR_RTOL:g} R_true, speed {RATIO_FLOOR_RTOL:g} S_true, "
              f"bearing/course {ANGLE_FLOOR_DEG:.2g} deg (1 µrad)")

PARAMETER_COLORS = {"range": "tab:blue", "bearing": "tab:orange", "speed": "tab:green", "course": "tab:red"}
MODE_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink")
AMPLITUDE_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
                    "tab:pink", "tab:gray", "tab:olive", "tab:cyan")
SOLVER_STYLES = (("-", "o"), ("--", "s"), (":", "^"), ("-.", "D"), ((0, (5, 1)), "v"), ((0, (1, 1)), "x"))
AMPLITUDE_STYLES = ("-", "--", ":", "-.")
FIGSIZE = (7.0, 4.5)
DPI = 150
F_LABEL = "normalized frequency $f_n$ (cycles per window $N T$)"
NOISE_LABEL = r"delay noise std $\sigma$ (s)"
THEORY_STYLE = dict(ls=(0, (5, 2)), lw=2.0, alpha=0.8, zorder=3)  # dashes unlike any solver line style; on top
# Two lines, the quantity then the ratio, so that the label fits the axes height.
RATIO_LABEL = "{} ratio\nconstrained / unconstrained (dimensionless)"


@dataclass(frozen=True)
class TheoryCurve:
    """An analytic overlay: ``y`` against ``x`` (f_n; the noise std in the efficiency figure).

    Drawn dashed in the colour of ``mode``, else of ``amplitude``, else of ``parameter``, else
    black. ``spread``: ``y`` is a standard deviation, drawn as the band mean +- y around the
    simulated mean of ``mode`` (figure 8).
    """

    x: np.ndarray = field(default_factory=lambda: np.empty(0))
    y: np.ndarray = field(default_factory=lambda: np.empty(0))
    amplitude: float | None = None
    mode: str | None = None
    parameter: str | None = None
    spread: bool = False


@dataclass(frozen=True)
class _Spec:
    key: str           # "fig6a"
    scenario: str      # built-in scenario the figure belongs to
    caption: str       # the paper's caption
    amplitude: str     # how the amplitude is named, with a {} for its value


_DISTORTION = "$d/L$ = {:g}"
_ROTATION = r"$\theta_0$ = {:g} rad"


# -- theory -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Facts:
    """What a figure's theory needs to know of the table (hashable, so built-in theory is cached)."""

    amplitudes: tuple[float, ...]
    modes: tuple[str, ...]
    levels: tuple[float, ...]


def _facts(rows: pd.DataFrame) -> _Facts:
    levels = sorted(pd.unique(rows["delay_std_s"].dropna())) if "delay_std_s" in rows.columns else []
    return _Facts(tuple(float(a) for a in pd.unique(rows["amplitude"])), tuple(modes_of(rows)),
                  tuple(float(v) for v in levels))


def _constant(frequencies, value) -> np.ndarray:
    return np.full(len(frequencies), float(value))


def _sensitivity_theory(spec: _Spec, scenario: Scenario, facts: _Facts) -> dict:
    prediction = _theory.speed_error_prediction(scenario, amplitudes=facts.amplitudes)
    return {f"first-order bias, {spec.amplitude.format(a)}": TheoryCurve(f, y, amplitude=a)
            for a, f, y in _amplitude_series(prediction)}


def _level(scenario: Scenario, facts: _Facts) -> float:
    """The noise level of a one-level figure: the table's, else the scenario's."""
    return facts.levels[0] if facts.levels else scenario.noise["delay_std_s"]


def _speed_theory(spec: _Spec, scenario: Scenario, facts: _Facts) -> dict:
    curves = _theory.crlb_curves(scenario, delay_std_s=_level(scenario, facts))
    f = curves.index.to_numpy()
    out = {}
    for mode, bound in _theory.mode_bounds(scenario).items():
        if mode not in facts.modes:
            continue
        if bound == "unconstrained":  # the value in the name: at the scale of the mismodelling it is thin
            std = curves[(bound, "speed")].to_numpy()
            out[f"{mode} mean ± CRLB std (first order, {np.median(std):.2g} L/s)"] = TheoryCurve(
                f, std, mode=mode, spread=True)
        elif bound == "speed-fixed":  # nothing to draw: say so in the legend
            out[f"{mode}: CRLB speed std 0 (speed fixed)"] = TheoryCurve(mode=mode)
    return out


def _fixed_speed_modes(scenario: Scenario, facts: _Facts) -> list[str]:
    return [m for m, bound in _theory.mode_bounds(scenario).items() if bound == "speed-fixed" and m in facts.modes]


def _range_bias_theory(spec: _Spec, scenario: Scenario, facts: _Facts) -> dict:
    modes = _fixed_speed_modes(scenario, facts)
    if not modes:
        return {}
    ratio = _theory.range_bias_ratio(scenario, amplitudes=facts.amplitudes)
    over_phase = " (rms over phase)" if scenario.perturbation["random_phase"] else ""
    suffix, _ = _amplitude_text(spec, list(facts.amplitudes))
    return {f"first-order |range bias| ratio, {mode}{over_phase}{suffix[a]}": TheoryCurve(f, y, amplitude=a, mode=mode)
            for mode in modes for a, f, y in _amplitude_series(ratio)}


def _range_variance_theory(spec: _Spec, scenario: Scenario, facts: _Facts) -> dict:
    ratio = _theory.crlb_ratio(scenario)
    return {f"CRLB range-variance ratio, {mode} (speed-fixed / unconstrained bound)":
            TheoryCurve(ratio.index.to_numpy(), ratio.to_numpy(), mode=mode)
            for mode in _fixed_speed_modes(scenario, facts)}


def _efficiency_theory(spec: _Spec, scenario: Scenario, facts: _Facts) -> dict:
    levels = [v for v in facts.levels if v > 0.0]
    if not levels or "unconstrained" not in _theory.mode_bounds(scenario).values():
        return {}
    stds = _theory.crlb_std_table(scenario, levels).loc["unconstrained"]
    return {"speed, 2nd order in the course std (unconstrained bound)": TheoryCurve(
        stds.index.to_numpy(), (stds[_theory.SPEED_SECOND_ORDER] / stds["speed"]).to_numpy(), parameter="speed")}


# figure key -> the overlays "auto" draws (figures 6, 7: none)
_SPECS: dict[str, _Spec] = {}  # figure key -> its spec, filled by _figure
THEORY = {"fig4": _sensitivity_theory, "fig5": _sensitivity_theory, "fig8": _speed_theory,
          "fig9a": _range_bias_theory, "fig9b": _range_variance_theory, "efficiency": _efficiency_theory}
_BUILTIN_THEORY: dict[tuple, dict] = {}


def _model_scenario(rows: pd.DataFrame, scenario: Scenario | None) -> Scenario | None:
    """The scenario the rows were swept from: ``scenario``, else the built-in of their scenario
    name if it :func:`~constrained_tma.theory.describes` them, else None."""
    if scenario is not None or "scenario" not in rows.columns:
        return scenario
    names = list(pd.unique(rows["scenario"]))
    model = _theory.builtin(names[0]) if len(names) == 1 else None
    if model is not None and not _theory.describes(model, rows):
        warnings.warn(f"the table's rows do not match built-in scenario {names[0]!r} (true state or noise "
                      "level); no theory drawn: pass scenario=", stacklevel=3)
        return None
    return model


def figure_theory(key: str, scenario: Scenario, table: pd.DataFrame) -> dict:
    """The overlays ``"auto"`` draws on figure ``key`` beside ``table``, computed from ``scenario``.

    ``table`` (the figure's rows) gives only which amplitudes, modes and noise level to draw
    theory for. Returns ``{name: TheoryCurve}``; empty for figures without theory.
    """
    builder = THEORY.get(key)
    facts = _facts(table)
    if builder is None:
        return {}
    cache_key = (key, scenario.name, facts)
    if _theory.builtin(scenario.name) is scenario and cache_key in _BUILTIN_THEORY:
        return _BUILTIN_THEORY[cache_key]
    try:
        overlay = builder(_SPECS[key], scenario, facts)
    except ValueError as exc:  # e.g. a rank-deficient Jacobian at the truth: draw the simulation alone
        warnings.warn(f"{key}: no theory drawn ({exc})", stacklevel=3)
        return {}
    if _theory.builtin(scenario.name) is scenario:
        _BUILTIN_THEORY[cache_key] = overlay
    return overlay


def _overlay(spec: _Spec, rows: pd.DataFrame, theory, model: Scenario | None) -> dict:
    """The overlays to draw: ``theory`` as given, or for "auto" those of :func:`figure_theory`."""
    if theory is None:
        return {}
    if isinstance(theory, str):
        if theory != "auto":
            raise ValueError(f"theory must be 'auto', None or a dict of curves, got {theory!r}")
        return {} if model is None else figure_theory(spec.key, model, rows)
    return dict(theory)


# -- drawing --------------------------------------------------------------------------------
def _axes(ax):
    if ax is None:
        fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
        ax = fig.add_subplot()
    return ax.figure, ax


def _curve_color(curve: TheoryCurve, amplitude_colors: dict, mode_colors: dict) -> str:
    if curve.mode is not None and curve.mode in mode_colors:
        return mode_colors[curve.mode]
    if curve.amplitude is not None and curve.amplitude in amplitude_colors:
        return amplitude_colors[curve.amplitude]
    return PARAMETER_COLORS.get(curve.parameter, "k")


def _draw_theory(ax, theory: dict, amplitude_colors=None, mode_colors=None) -> list:
    """Draw the line overlays of ``theory`` (bands are drawn by the figure that has the means);
    with ``mode_colors``, a curve of a mode the figure does not show is left out."""
    lines = []
    for name, curve in theory.items():
        if isinstance(curve, TheoryCurve):
            if curve.spread or (mode_colors is not None and curve.mode is not None and curve.mode not in mode_colors):
                continue
            color = _curve_color(curve, amplitude_colors or {}, mode_colors or {})
            lines += ax.plot(np.asarray(curve.x, dtype=float), np.asarray(curve.y, dtype=float), color=color,
                             label=f"theory: {name}", **THEORY_STYLE)
        else:
            f, y = curve
            lines += ax.plot(np.asarray(f, dtype=float), np.asarray(y, dtype=float), "k--", lw=1.2,
                             label=f"theory: {name}")
    return lines


def _finish(ax, title: str, ylabel: str, log_y: bool, legend_title: str | None = None, handles=None,
            xlabel: str = F_LABEL) -> None:
    ax.set_xscale("log")
    # Plain numbers (0.3, 1, 3) read better than 3x10^-1 for f_n, and need no mathtext layout;
    # the 2..9 ticks are labelled only when the grid spans less than two decades.
    ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
    lo, hi = ax.get_xlim()
    ax.xaxis.set_minor_formatter(FormatStrFormatter("%g") if hi / lo < 100.0 else NullFormatter())
    if log_y:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    if handles is None:
        ax.legend(fontsize=7, title=legend_title, title_fontsize=7)
    else:
        ax.legend(handles=handles, fontsize=7, title=legend_title, title_fontsize=7)


def _amplitude_series(series: pd.Series):
    """(amplitude, frequencies, values) per amplitude of an (amplitude, frequency)-indexed series."""
    for amplitude, part in series.groupby(level="amplitude", sort=False):
        yield amplitude, part.index.get_level_values("frequency").to_numpy(), part.to_numpy(dtype=float)


def _bounds_text(rows: pd.DataFrame) -> str:
    """S_min/S_true and S_max/S_true of a constrained mode, read from the table."""
    lo = float(np.nanmedian(rows["speed_min"] / rows["true_speed"]))
    hi = float(np.nanmedian(rows["speed_max"] / rows["true_speed"]))
    return f"$S_{{min}}/S_{{true}}$ = {lo:g}, $S_{{max}}/S_{{true}}$ = {hi:g}"


def _solver_rows(spec: _Spec, table: pd.DataFrame, solver: str | None, one_level: bool = True
                 ) -> tuple[str, pd.DataFrame]:
    rows = scenario_rows(table, spec.scenario)
    if one_level:
        one_noise_level(rows)
    name = one_solver(rows, solver)
    return name, rows[rows["solver"] == name]


def _amplitude_text(spec: _Spec, amplitudes) -> tuple[dict, str]:
    """Legend suffix per amplitude (only when there are several) and the title's amplitude (when one)."""
    several = len(amplitudes) > 1
    suffix = {a: f", {spec.amplitude.format(a)}" if several else "" for a in amplitudes}
    return suffix, "" if several else f", {spec.amplitude.format(amplitudes[0])}"


def _amplitude_style(j: int) -> str:
    return AMPLITUDE_STYLES[j % len(AMPLITUDE_STYLES)]


def _unit_ratio_line(ax) -> None:
    ax.axhline(1.0, color="k", lw=0.8, ls=":", label="ratio 1 (no improvement)")


def _sensitivity_figure(spec: _Spec, table, solver, ax, theory) -> Figure:
    """Figures 4, 5: speed error / S_true vs f_n, unconstrained, one colour per amplitude and
    one line style per solver (solvers overlaid)."""
    rows = mode_rows(scenario_rows(table, spec.scenario), UNCONSTRAINED)
    one_noise_level(rows)
    solvers = list(pd.unique(rows["solver"])) if solver is None else [one_solver(rows, solver)]
    fig, ax = _axes(ax)
    amplitudes = list(pd.unique(rows["amplitude"]))
    colors = {a: AMPLITUDE_COLORS[i % len(AMPLITUDE_COLORS)] for i, a in enumerate(amplitudes)}
    styles = {s: SOLVER_STYLES[i % len(SOLVER_STYLES)] for i, s in enumerate(solvers)}
    # Solvers that agree draw on top of each other: hollow markers growing with the solver's
    # index stay visible as concentric marks.
    sizes = {s: 3.0 + 2.0 * i for i, s in enumerate(solvers)}
    for name in solvers:
        ls, marker = styles[name]
        sensitivity = speed_sensitivity(rows[rows["solver"] == name])
        for amplitude, f, y in _amplitude_series(sensitivity):
            ax.plot(f, y, ls=ls, marker=marker, ms=sizes[name], mfc="none", color=colors[amplitude],
                    label=f"{name}, {spec.amplitude.format(amplitude)}")
    ax.axhline(0.0, color="0.5", lw=0.8, label="_zero")
    overlay = _draw_theory(ax, theory, amplitude_colors=colors)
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
    _finish(ax, f"Figure {spec.key[3:]}: {spec.caption}\nunconstrained; solver: {', '.join(solvers)}",
            r"speed error $(\hat S - S_{true})/S_{true}$ (dimensionless)", log_y=False, handles=handles)
    return fig


def _improvement_figure(spec: _Spec, mode: str, table, solver, ax, theory) -> Figure:
    """Figures 6, 7: ratio of constrained to unconstrained absolute error, four parameters."""
    name, rows = _solver_rows(spec, table, solver)
    ratios = error_ratios(rows, mode)
    fig, ax = _axes(ax)
    amplitudes = list(pd.unique(ratios.index.get_level_values("amplitude")))
    suffix, amplitude_text = _amplitude_text(spec, amplitudes)
    for j, amplitude in enumerate(amplitudes):
        part = ratios.xs(amplitude, level="amplitude")
        for p in PARAMETERS:
            y = part[p].to_numpy(dtype=float)
            masked = " (all masked)" if np.all(np.isnan(y)) else ""
            ax.plot(part.index.to_numpy(), y, marker="o", ms=3, ls=_amplitude_style(j), color=PARAMETER_COLORS[p],
                    label=f"{p}{suffix[amplitude]}{masked}")
    _unit_ratio_line(ax)
    _draw_theory(ax, theory)
    _finish(ax, f"Figure {spec.key[3:]}: {spec.caption}{amplitude_text}\n{mode}: "
            f"{_bounds_text(mode_rows(rows, mode))}; solver: {name}",
            RATIO_LABEL.format("|error|"), log_y=True, legend_title=FLOOR_TEXT)
    return fig


def _mode_colors(modes) -> dict[str, str]:
    return {m: MODE_COLORS[i % len(MODE_COLORS)] for i, m in enumerate(modes)}


def _draw_spread(ax, name: str, curve: TheoryCurve, f, mean, color: str) -> None:
    """Dashed lines at mean +- std of ``curve`` (interpolated in log f_n) around a simulated mean."""
    std = np.interp(np.log(f), np.log(np.asarray(curve.x, dtype=float)), np.asarray(curve.y, dtype=float))
    style = dict(color=color, ls=(0, (2, 2)), lw=1.3)
    ax.plot(f, mean + std, label=f"theory: {name}", **style)
    ax.plot(f, mean - std, label=f"_theory: {name} (lower)", **style)


def _speed_figure(spec: _Spec, table, solver, ax, theory) -> Figure:
    """Figure 8: mean speed estimate over runs vs f_n per mode, band mean +- one std (and the
    Cramer-Rao std around the same mean, dashed, from ``theory``)."""
    name, rows = _solver_rows(spec, table, solver)
    fig, ax = _axes(ax)
    modes = modes_of(rows)
    colors = _mode_colors(modes)
    amplitudes = list(pd.unique(rows["amplitude"]))
    suffix, amplitude_text = _amplitude_text(spec, amplitudes)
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
            ax.plot(f, mean, marker="o", ms=3, color=colors[mode], ls=_amplitude_style(j), label=label)
            ax.fill_between(f, mean - std, mean + std, color=colors[mode], alpha=0.2, lw=0,
                            label=f"{label}: mean ± 1 std")
            bands += [(f"{theory_name}{suffix[amplitude]}", curve, f, mean, colors[mode])
                      for theory_name, curve in spreads.items() if curve.mode == mode]
    for band in bands:
        _draw_spread(ax, *band)
    true_speed = float(np.nanmean(rows["true_speed"]))
    ax.axhline(true_speed, color="k", lw=1.0, ls=":", label=f"true speed {true_speed:g} L/s")
    _draw_theory(ax, theory, mode_colors=colors)
    runs = rows["run"].nunique()
    _finish(ax, f"Figure 8: {spec.caption}{amplitude_text}\n{runs} runs; solver: {name}",
            r"mean speed estimate $\hat S$ (L/s)", log_y=False)
    return fig


def _range_ratio_figure(spec: _Spec, statistic: str, table, solver, ax, theory) -> Figure:
    """Figures 9a (mean range error) and 9b (range error variance), constrained / unconstrained."""
    name, rows = _solver_rows(spec, table, solver)
    fig, ax = _axes(ax)
    modes = constrained_modes(rows)
    colors = _mode_colors([UNCONSTRAINED, *modes])
    suffix, amplitude_text = _amplitude_text(spec, list(pd.unique(rows["amplitude"])))
    for mode in modes:
        ratios = range_error_ratios(rows, mode)[statistic]
        for j, (amplitude, f, y) in enumerate(_amplitude_series(ratios)):
            ax.plot(f, y, marker="o", ms=3, color=colors[mode], ls=_amplitude_style(j),
                    label=f"{mode}: {_bounds_text(mode_rows(rows, mode))}{suffix[amplitude]}")
    _unit_ratio_line(ax)
    _draw_theory(ax, theory, mode_colors=colors)
    what = {"mean": "|mean range error|", "variance": "range error variance"}[statistic]
    floor = (f"masked where unconstrained |mean| <= {RATIO_FLOOR_RTOL:g} R_true" if statistic == "mean"
             else f"masked where unconstrained variance <= ({RATIO_FLOOR_RTOL:g} R_true)²")
    _finish(ax, f"Figure {spec.key[3:]}: {spec.caption}{amplitude_text}\n{rows['run'].nunique()} runs, "
            f"paired successful runs; solver: {name}", RATIO_LABEL.format(what), log_y=True, legend_title=floor)
    return fig


MODE_STYLES = (("-", "o"), ("--", "s"), (":", "^"), ("-.", "D"))


def _efficiency_figure(spec: _Spec, table, solver, ax, theory, model: Scenario | None) -> Figure:
    """Monte Carlo RMSE / Cramer-Rao std vs noise level, per parameter (colour) and mode (style)."""
    name, rows = _solver_rows(spec, table, solver, one_level=False)
    if model is None:
        raise FigureDataError("the efficiency figure needs the scenario the table was swept from (for its "
                              "Cramer-Rao bounds): pass scenario=")
    eff = _theory.efficiency(rows, model)
    if eff.empty:
        raise FigureDataError("the table has no successful rows at a noise level > 0 in a mode with a bound")
    fig, ax = _axes(ax)
    modes = [m for m in modes_of(rows) if m in set(eff["mode"])]
    styles = {m: MODE_STYLES[i % len(MODE_STYLES)] for i, m in enumerate(modes)}
    for mode in modes:
        ls, marker = styles[mode]
        part = eff[eff["mode"] == mode].sort_values("delay_std_s")
        for p in PARAMETERS:
            y = part[p].to_numpy(dtype=float)
            if np.all(np.isnan(y)):  # the speed under the speed-fixed bound: zero error, zero bound
                continue
            ax.plot(part["delay_std_s"].to_numpy(), y, ls=ls, marker=marker, ms=4, mfc="none",
                    color=PARAMETER_COLORS[p], label=f"{p}, {mode}")
    reference = ax.axhline(1.0, color="k", lw=0.8, ls=":", label="efficient: RMSE = CRLB std")
    overlay = _draw_theory(ax, theory)
    # Colour says the parameter, style the mode (and the bound it is held to), as in figures 4, 5.
    bounds = eff.groupby("mode")["bound"].first()
    handles = [Line2D([], [], color=PARAMETER_COLORS[p], label=p) for p in PARAMETERS]
    handles += [Line2D([], [], color="k", ls=styles[m][0], marker=styles[m][1], ms=4, mfc="none",
                       label=f"{m} ({bounds[m]} bound)") for m in modes]
    handles += [reference, *overlay]
    runs = int(eff["runs"].max())
    excluded = int(eff["mirrors"].sum())
    _finish(ax, f"Efficiency: {spec.caption}\nup to {runs} runs per point, {excluded} mirror solutions left out; "
            f"solver: {name}", "RMSE / Cramér-Rao std (dimensionless)", log_y=True, xlabel=NOISE_LABEL,
            handles=handles)
    return fig


# Figures that overlay every solver on one axes; the others are drawn once per solver.
OVERLAY_FIGURES = frozenset({"fig4", "fig5"})


def _figure(key: str, scenario: str, caption: str, amplitude: str, drawer, option, summary: str):
    """A named draw function ``draw_<key>(table, solver=None, ax=None, *, theory="auto", scenario=None)``."""
    spec = _SPECS[key] = _Spec(key, scenario, caption, amplitude)
    args = () if option is None else (option,)
    needs_scenario = drawer is _efficiency_figure

    def draw(table: pd.DataFrame, solver: str | None = None, ax=None, *, theory="auto",
             scenario: Scenario | None = None) -> Figure:
        rows = scenario_rows(table, spec.scenario)
        model = _model_scenario(rows, scenario) if isinstance(theory, str) or needs_scenario else scenario
        overlay = _overlay(spec, rows, theory, model)
        extra = (model,) if needs_scenario else ()
        return drawer(spec, *args, table, solver, ax, overlay, *extra)

    draw.__name__ = draw.__qualname__ = f"draw_{key}"
    draw.__doc__ = f"""{"Figure " + key[3:] if key.startswith("fig") else key.capitalize()}: {summary}

    Parameters
    ----------
    table : the sweep table; rows of scenario ``{scenario!r}`` are used (all rows if it holds
        a single other scenario).
    solver : {"the solver to show; None overlays every solver of the table." if key in OVERLAY_FIGURES
              else "the solver to show; None is allowed when the table holds only one."}
    ax : matplotlib axes to draw into; None makes a new Figure.
    theory : "auto" (default): the overlays of :func:`figure_theory` from ``scenario``; None:
        none; or a dict ``name -> (x, y) | TheoryCurve`` drawn dashed as "theory: name".
    scenario : the Scenario the table was swept from{" (its Cramer-Rao bounds normalize the RMSE)"
               if needs_scenario else ", for the theory"}; default the built-in
        of the table's scenario name, when the table's true state and noise levels match it.

    Returns
    -------
    The Figure holding ``ax``.
    """
    return draw


_SPEED = "sensitivity of speed estimate to array {}"
_IMPROVEMENT = "improvement via speed constraint in presence of {}"
draw_fig4 = _figure("fig4", "fig4", _SPEED.format("distortion"), _DISTORTION, _sensitivity_figure, None,
                    "(S_hat - S_true)/S_true vs f_n, distortion, unconstrained; solvers overlaid.")
draw_fig5 = _figure("fig5", "fig5", _SPEED.format("rotation"), _ROTATION, _sensitivity_figure, None,
                    "(S_hat - S_true)/S_true vs f_n, rotation, unconstrained; solvers overlaid.")
draw_fig6a = _figure("fig6a", "fig6", _IMPROVEMENT.format("distortion"), _DISTORTION, _improvement_figure,
                     "equality", "constrained / unconstrained |error|, equality speed constraint, distortion.")
draw_fig6b = _figure("fig6b", "fig6", _IMPROVEMENT.format("distortion"), _DISTORTION, _improvement_figure,
                     "inequality", "constrained / unconstrained |error|, inequality speed constraint, distortion.")
draw_fig7a = _figure("fig7a", "fig7", _IMPROVEMENT.format("rotation"), _ROTATION, _improvement_figure,
                     "equality", "constrained / unconstrained |error|, equality speed constraint, rotation.")
draw_fig7b = _figure("fig7b", "fig7", _IMPROVEMENT.format("rotation"), _ROTATION, _improvement_figure,
                     "inequality", "constrained / unconstrained |error|, inequality speed constraint, rotation.")
draw_fig8 = _figure("fig8", "fig8", "sensitivity of mean speed estimate to distortion (Monte Carlo)", _DISTORTION,
                    _speed_figure, None, "Monte Carlo mean speed estimate (band: mean +- one std) vs f_n per mode.")
draw_fig9a = _figure("fig9a", "fig8", "improvement in mean range error via speed constraint (Monte Carlo)",
                     _DISTORTION, _range_ratio_figure, "mean",
                     "|mean range error| constrained / unconstrained vs f_n per constrained mode.")
draw_fig9b = _figure("fig9b", "fig8", "improvement in range error variance via speed constraint (Monte Carlo)",
                     _DISTORTION, _range_ratio_figure, "variance",
                     "range error variance constrained / unconstrained vs f_n per constrained mode.")
draw_efficiency = _figure("efficiency", "crlb", "Monte Carlo RMSE / Cramér-Rao std, straight array", "{:g}",
                          _efficiency_figure, None,
                          "RMSE / CRLB std vs delay noise std per parameter and mode (not in the paper).")


# figure key -> (scenario it belongs to, draw function)
FIGURES = {
    "fig4": ("fig4", draw_fig4),
    "fig5": ("fig5", draw_fig5),
    "fig6a": ("fig6", draw_fig6a),
    "fig6b": ("fig6", draw_fig6b),
    "fig7a": ("fig7", draw_fig7a),
    "fig7b": ("fig7", draw_fig7b),
    "fig8": ("fig8", draw_fig8),
    "fig9a": ("fig8", draw_fig9a),
    "fig9b": ("fig8", draw_fig9b),
    "efficiency": ("crlb", draw_efficiency),
}
FORMATS = ("png", "svg", "pdf")


def _file_stem(key: str, solver: str | None) -> str:
    return key if solver is None else f"{key}_{re.sub(r'[^A-Za-z0-9._-]', '_', solver)}"


def save_figures(table: pd.DataFrame, out_dir, solvers=None, fmt: str = "png", *, theory: bool = True,
                 scenarios: dict[str, Scenario] | None = None) -> list[Path]:
    """Draw and save every figure whose scenario is in ``table``.

    Overlay figures (4, 5) go to ``<key>.<fmt>`` with every solver (or those in ``solvers``);
    the others to ``<key>_<solver>.<fmt>``, one per solver. ``theory``: draw each figure's
    "auto" overlays, computed from ``scenarios[name]`` (scenario name -> the Scenario its rows
    were swept from), by default from the built-in scenario of that name. A figure whose
    scenario is present but which lacks a mode it needs is skipped with a warning. Returns the
    written paths.
    """
    if fmt not in FORMATS:
        raise ValueError(f"fmt must be one of {FORMATS}, got {fmt!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    present = set(pd.unique(table["scenario"]))
    scenarios = scenarios or {}
    written = []
    for key, (scenario, draw) in FIGURES.items():
        if scenario not in present:
            continue
        rows = table[table["scenario"] == scenario]
        names = list(pd.unique(rows["solver"])) if solvers is None else [s for s in solvers
                                                                         if s in set(rows["solver"])]
        jobs = [(None, rows[rows["solver"].isin(names)])] if key in OVERLAY_FIGURES else [(s, rows) for s in names]
        for solver, data in jobs:
            if data.empty:
                continue
            try:
                fig = draw(data, solver, theory="auto" if theory else None, scenario=scenarios.get(scenario))
            except FigureDataError as exc:
                warnings.warn(f"{_file_stem(key, solver)}: skipped ({exc})", stacklevel=2)
                continue
            path = out_dir / f"{_file_stem(key, solver)}.{fmt}"
            fig.savefig(path, format=fmt)
            written.append(path)
    return written
