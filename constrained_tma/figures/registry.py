"""The paper's figures 4-9 (DESIGN section 4), the efficiency figure, and the generic ratio
figure, drawn from the sweep table.

Every paper figure's draw function has the signature
``draw(table, solver=None, ax=None, *, theory="auto", scenario=None)``; the generic ratio
figure's is ``draw_ratio(table, mode=None, solver=None, ax=None, *, theory="auto",
scenario=None)``. Each returns the :class:`matplotlib.figure.Figure` it drew on. It takes its
simulated data from the long sweep table (one row per scenario, solver, mode, frequency,
amplitude, noise level and run: the contract the harness writes), never re-runs a solver, and
never calls ``plt.show()``: figures are built with :class:`matplotlib.figure.Figure`, which
needs no pyplot state and no display.

Rows whose ``success`` is False are left out of every mean and ratio; a frequency with no
successful row is a gap in the curve, not a line bridged over it, and is drawn as a hollow
marker at the value its failed rows give (on the top edge when they give none), counted in
the legend ("3 failed ratios (hollow)"). Rows in another local minimum (cost above the best
solver's on the same task by more than :data:`constrained_tma.study.comparison.COST_GAP_TOL`) are
crossed; a ratio whose constrained error is at its floor is drawn "exact" on the bottom edge
at the axis floor (:mod:`~constrained_tma.figures.marks`). Figures 8, 9 draw 95% bootstrap
bands (:mod:`constrained_tma.analysis.uncertainty`) and state the runs per point. Legends sit right of
the axes. The paper's figures show one noise level; a table holding several is refused
(select one).

Titles
    The paper's caption (and amplitude symbol) only when the table is the figure's built-in
    scenario with its perturbation model; another table gets its own: its scenario name, the
    figure's layout and the model and amplitude of ``scenario=`` (e.g. "myrot: ... (layout of
    figure 6a), rotation" with ``theta_0 = 0.005 rad``), or "model not recorded".

Side by side
    :func:`draw_panels` draws a figure once per solver, one axes each with a shared y axis
    (:mod:`~constrained_tma.figures.panels`); :func:`~constrained_tma.figures.save.save_figures` writes it as ``<key>.<fmt>``
    beside the per-solver ``<key>_<solver>.<fmt>``. Figures 4, 5 overlay the solvers on one
    axes already (``<key>.<fmt>``); ``draw_panels("fig4", ...)`` draws them apart on request.

Modes
    Figures 6a/6b/7a/7b show the paper's modes ``equality`` and ``inequality``; figures 8,
    9a, 9b every mode of the table. Any other mode (a user's ``[[constraint]]`` label: course,
    range, bearing bounds, the known side, any mix) is drawn by the generic ratio figure
    (:func:`draw_ratio`), the ratios of figures 6, 7 for that mode, titled by its constraints
    (the table's ``constraints`` column). :func:`~constrained_tma.figures.save.save_figures` draws it for every such mode.

Theory beside simulation
    ``theory`` is the hook for analytic overlays, a dict ``name -> curve`` drawn as dashed
    lines labelled ``"theory: name"``. A curve is an ``(x, y)`` pair (a black line) or a
    :class:`TheoryCurve` (coloured as the amplitude or mode it belongs to; a spread drawn as a
    band around the true value when wide enough to be seen; or a note, for an overlay that
    carries no information, e.g. the figure-9 ratios, identically 1 in the paper's geometry).
    The default ``"auto"`` computes the figure's overlays
    (:mod:`constrained_tma.figures.overlays`) from ``scenario`` -- by default the built-in
    scenario named in the table, if the table's true state and noise levels match it (pass
    ``scenario=`` for a table swept from a modified copy). ``theory=None`` draws none.

The drawing itself lives in one module per figure family: :mod:`~constrained_tma.figures.speed`
(4, 5), :mod:`~constrained_tma.figures.ratios` (6, 7 and the generic ratio figure),
:mod:`~constrained_tma.figures.monte_carlo` (8, 9) and :mod:`~constrained_tma.figures.efficiency`;
each draws into an axes and returns a :class:`~constrained_tma.figures.marks.Panel` (its text),
laid out by :func:`~constrained_tma.figures.marks.finish` or side by side. What they share is in
:mod:`~constrained_tma.figures.common` and :mod:`~constrained_tma.figures.marks`; the numbers they
draw come from :mod:`~constrained_tma.figures.data`.
"""

from __future__ import annotations

import dataclasses
import re

import pandas as pd
from matplotlib.figure import Figure

from ..scenario import Scenario
from .common import SPECS, Spec, TheoryCurve, new_axes
from .data import FigureDataError, constrained_modes, scenario_rows, with_local_minima
from .efficiency import efficiency_figure
from .maneuver import draw_maneuver, draw_maneuver_panels
from .marks import Panel, finish
from .monte_carlo import range_ratio_figure, speed_figure
from .overlays import figure_theory, model_scenario
from .panels import panel_figure
from .ratios import improvement_figure, ratio_figure
from .speed import sensitivity_figure
from .titles import DISTORTION as _DISTORTION, MODEL_AMPLITUDE, ROTATION as _ROTATION, described as _described

__all__ = [
    "FIGURES", "OVERLAY_FIGURES", "RATIO_FIGURE", "FigureDataError", "TheoryCurve", "figure_theory",
    "draw_fig4", "draw_fig5", "draw_fig6a", "draw_fig6b", "draw_fig7a", "draw_fig7b", "draw_fig8", "draw_fig9a",
    "draw_fig9a_abs", "draw_fig9b", "draw_efficiency", "draw_panels", "draw_ratio", "panel_stem", "paper_modes",
    "ratio_modes",
    "ratio_stem", "PANEL_MAKERS", "FORMATS", "file_stem", "ratio_prepare",
]

ALL_MODES = None  # a figure that draws every mode of the table


def _overlay(spec: Spec, rows: pd.DataFrame, theory, model: Scenario | None) -> dict:
    """The overlays to draw: ``theory`` as given, or for "auto" those of :func:`figure_theory`."""
    if theory is None:
        return {}
    if isinstance(theory, str):
        if theory != "auto":
            raise ValueError(f"theory must be 'auto', None or a dict of curves, got {theory!r}")
        return {} if model is None else figure_theory(spec.key, model, rows)
    return dict(theory)


# Figures that overlay every solver on one axes; the others are drawn once per solver.
OVERLAY_FIGURES = frozenset({"fig4", "fig5"})
_MODES_DRAWN: dict[str, object] = {}  # figure key -> the constrained mode it draws, or ALL_MODES
PANEL_MAKERS: dict = {}  # figure key -> (prepare(table, theory, scenario), panel(prepared, solver, ax))


def _figure(key: str, scenario: str, caption: str, amplitude: str, drawer, option, summary: str):
    """A named draw function ``draw_<key>(table, solver=None, ax=None, *, theory="auto", scenario=None)``."""
    spec = SPECS[key] = Spec(key, scenario, caption, amplitude)
    args = () if option is None else (option,)
    needs_scenario = drawer is efficiency_figure
    if drawer is not sensitivity_figure:
        _MODES_DRAWN[key] = option if drawer is improvement_figure else ALL_MODES

    def prepare(table: pd.DataFrame, theory, given: Scenario | None):
        """(rows, overlay, model, described spec): what every solver's axes of this figure shares."""
        rows = with_local_minima(scenario_rows(table, spec.scenario))
        model = model_scenario(rows, given) if isinstance(theory, str) or needs_scenario else given
        return rows, _overlay(spec, rows, theory, model), model, _described(spec, rows, given)

    def panel(prepared, solver: str | None, ax) -> Panel:
        rows, overlay, model, described = prepared
        extra = (model,) if needs_scenario else ()
        return drawer(described, *args, rows, solver, ax, overlay, *extra)

    def draw(table: pd.DataFrame, solver: str | None = None, ax=None, *, theory="auto",
             scenario: Scenario | None = None) -> Figure:
        prepared = prepare(table, theory, scenario)
        fig, ax = new_axes(ax)
        finish(ax, panel(prepared, solver, ax))
        return fig

    PANEL_MAKERS[key] = (prepare, panel)
    draw.__name__ = draw.__qualname__ = f"draw_{key}"
    draw.__doc__ = f"""{"Figure " + key[3:] if key.startswith("fig") else key.capitalize()}: {summary}

    Parameters
    ----------
    table : the sweep table; rows of scenario ``{scenario!r}`` are used (all rows if it holds
        a single other scenario). Local minima are judged against every solver of these rows.
    solver : {"the solver to show; None overlays every solver of the table." if key in OVERLAY_FIGURES
              else "the solver to show; None is allowed when the table holds only one."}
    ax : matplotlib axes to draw into; None makes a new Figure.
    theory : "auto" (default): the overlays of :func:`figure_theory` from ``scenario``; None:
        none; or a dict ``name -> (x, y) | TheoryCurve`` drawn dashed as "theory: name".
    scenario : the Scenario the table was swept from{" (its Cramer-Rao bounds normalize the RMSE)"
               if needs_scenario else ", for the theory and the title"}; default the built-in
        of the table's scenario name, when the table's true state and noise levels match it.

    Returns
    -------
    The Figure holding ``ax``.
    """
    return draw


_SPEED = "sensitivity of speed estimate to array {}"
_IMPROVEMENT = "improvement via speed constraint in presence of {}"
draw_fig4 = _figure("fig4", "fig4", _SPEED.format("distortion"), _DISTORTION, sensitivity_figure, None,
                    "(S_hat - S_true)/S_true vs f_n, distortion, unconstrained; solvers overlaid.")
draw_fig5 = _figure("fig5", "fig5", _SPEED.format("rotation"), _ROTATION, sensitivity_figure, None,
                    "(S_hat - S_true)/S_true vs f_n, rotation, unconstrained; solvers overlaid.")
draw_fig6a = _figure("fig6a", "fig6", _IMPROVEMENT.format("distortion"), _DISTORTION, improvement_figure,
                     "equality", "constrained / unconstrained |error|, equality speed constraint, distortion.")
draw_fig6b = _figure("fig6b", "fig6", _IMPROVEMENT.format("distortion"), _DISTORTION, improvement_figure,
                     "inequality", "constrained / unconstrained |error|, inequality speed constraint, distortion.")
draw_fig7a = _figure("fig7a", "fig7", _IMPROVEMENT.format("rotation"), _ROTATION, improvement_figure,
                     "equality", "constrained / unconstrained |error|, equality speed constraint, rotation.")
draw_fig7b = _figure("fig7b", "fig7", _IMPROVEMENT.format("rotation"), _ROTATION, improvement_figure,
                     "inequality", "constrained / unconstrained |error|, inequality speed constraint, rotation.")
draw_fig8 = _figure("fig8", "fig8", "sensitivity of mean speed estimate to distortion (Monte Carlo)", _DISTORTION,
                    speed_figure, None, "Monte Carlo mean speed estimate vs f_n per mode: its 95% bootstrap "
                    "interval (band), the spread mean +- one std (light band), the Cramer-Rao std around the truth.")
draw_fig9a = _figure("fig9a", "fig8", "improvement in mean range error via speed constraint (Monte Carlo)",
                     _DISTORTION, range_ratio_figure, "mean",
                     "|mean range error| constrained / unconstrained vs f_n per constrained mode, "
                     "with its 95% paired bootstrap interval.")
draw_fig9a_abs = _figure("fig9a_abs", "fig8",
                         "improvement in mean |range error| via speed constraint (Monte Carlo)", _DISTORTION,
                         range_ratio_figure, "mean_abs",
                         "mean |range error| constrained / unconstrained vs f_n per constrained mode (figure 9a "
                         "read as the typical error, not the bias), with its 95% paired bootstrap interval.")
draw_fig9b = _figure("fig9b", "fig8", "improvement in range error variance via speed constraint (Monte Carlo)",
                     _DISTORTION, range_ratio_figure, "variance",
                     "range error variance constrained / unconstrained vs f_n per constrained mode, "
                     "with its 95% paired bootstrap interval.")
draw_efficiency = _figure("efficiency", "crlb", "Monte Carlo RMSE / Cramér-Rao std, straight array", "{:g}",
                          efficiency_figure, None,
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
    "fig9a_abs": ("fig8", draw_fig9a_abs),
    "fig9b": ("fig8", draw_fig9b),
    "efficiency": ("crlb", draw_efficiency),
    "maneuver": ("maneuver", draw_maneuver),
}
_MODES_DRAWN["maneuver"] = ALL_MODES  # draws every mode of its scenario: no generic ratio figure for them
FORMATS = ("png", "svg", "pdf")

# -- the generic ratio figure -------------------------------------------------------------------
RATIO_FIGURE = "ratio"
_RATIO_SPEC = Spec(RATIO_FIGURE, None, "ratio constrained / unconstrained |error|", "amplitude {:g}")


def draw_ratio(table: pd.DataFrame, mode: str | None = None, solver: str | None = None, ax=None, *,
               theory="auto", scenario: Scenario | None = None) -> Figure:
    """Generic ratio figure: constrained / unconstrained mean |error| of range, bearing, speed and
    course vs f_n for any constrained ``mode`` (the ratios of figures 6, 7), titled by the mode's
    constraints (the table's ``constraints`` column).

    Parameters
    ----------
    table : the sweep table: one scenario's rows (the rows of ``scenario.name`` when given).
    mode : a constrained mode (a ``[[constraint]]`` label); None: the table's only one.
    solver : the solver to show; None is allowed when the table holds only one.
    ax : matplotlib axes to draw into; None makes a new Figure.
    theory : "auto" (default) or None: no overlay (there is no theory of a general mode);
        or a dict ``name -> (x, y) | TheoryCurve`` drawn dashed as "theory: name".
    scenario : the Scenario the table was swept from: selects its rows.

    Returns
    -------
    The Figure holding ``ax``.
    """
    rows, overlay, spec = ratio_prepare(table, theory, scenario)
    fig, ax = new_axes(ax)
    finish(ax, ratio_figure(spec, mode, rows, solver, ax, overlay))
    return fig


def ratio_prepare(table: pd.DataFrame, theory, scenario: Scenario | None):
    """(rows, overlay, spec) of the generic ratio figure: one scenario's rows, local minima marked."""
    if "scenario" in table.columns:
        names = list(pd.unique(table["scenario"]))
        if scenario is not None:
            table = scenario_rows(table, scenario.name)
        elif len(names) > 1:
            raise FigureDataError(f"the ratio figure shows one scenario; the table holds {names}: select one")
    spec = _RATIO_SPEC
    if scenario is not None:
        spec = dataclasses.replace(spec, amplitude=MODEL_AMPLITUDE.get(scenario.perturbation["model"],
                                                                       ("", spec.amplitude))[1])
    return with_local_minima(table), _overlay(_RATIO_SPEC, table, theory, None), spec


def draw_panels(key: str, table: pd.DataFrame, solvers=None, *, mode: str | None = None, theory="auto",
                scenario: Scenario | None = None) -> Figure:
    """Figure ``key`` (a key of :data:`FIGURES`, or ``"ratio"`` with ``mode``) side by side for
    ``solvers`` (default every solver of the table that has the rows the figure needs): one
    axes per solver, a shared y axis and one legend below. A solver the figure cannot draw
    (e.g. one that refuses the figure's constraint) is left out and named in the title.

    Raises :class:`FigureDataError` if no solver can be drawn.
    """
    if key == RATIO_FIGURE:
        rows, overlay, spec = ratio_prepare(table, theory, scenario)
        return panel_figure(rows, solvers, lambda solver, ax: ratio_figure(spec, mode, rows, solver, ax, overlay))
    if key == "maneuver":  # its own layout; the speed error, one axes per solver (both rows: draw_maneuver_panels)
        return draw_maneuver_panels(table, solvers, parameters=("speed",), theory=theory, scenario=scenario)
    prepare, panel = PANEL_MAKERS[key]
    prepared = prepare(table, theory, scenario)
    return panel_figure(prepared[0], solvers, lambda solver, ax: panel(prepared, solver, ax))


def paper_modes(scenario: str) -> frozenset | None:
    """The constrained modes the paper's figures of built-in ``scenario`` draw (None: every
    mode, as figures 8, 9 and the efficiency figure do; empty for another scenario)."""
    drawn = [_MODES_DRAWN[key] for key, (name, _) in FIGURES.items() if name == scenario and key in _MODES_DRAWN]
    if any(mode is ALL_MODES for mode in drawn):
        return None
    return frozenset(drawn)


def ratio_modes(table: pd.DataFrame, scenario: str) -> list[str]:
    """The constrained modes of ``scenario``'s rows that no paper figure draws: those the
    generic ratio figure is for."""
    covered = paper_modes(scenario)
    if covered is None:
        return []
    rows = table[table["scenario"] == scenario]
    try:
        modes = constrained_modes(rows)
    except FigureDataError:
        return []
    return [m for m in modes if m not in covered]


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", text)


def file_stem(key: str, solver: str | None) -> str:
    return key if solver is None else f"{key}_{_safe(solver)}"


def ratio_stem(scenario: str, mode: str, solver: str) -> str:
    """File stem of a generic ratio figure: ``ratio_<scenario>_<mode>_<solver>``."""
    return f"{RATIO_FIGURE}_{_safe(scenario)}_{_safe(mode)}_{_safe(solver)}"


def panel_stem(key: str, scenario: str | None = None, mode: str | None = None) -> str:
    """File stem of a side-by-side panel figure: ``<key>`` (e.g. ``fig6a``), or for the generic
    ratio figure ``ratio_<scenario>_<mode>``."""
    return f"{RATIO_FIGURE}_{_safe(scenario)}_{_safe(mode)}" if key == RATIO_FIGURE else key
