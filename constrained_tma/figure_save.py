"""Saving the figures: every file of :func:`constrained_tma.figures.save_figures`, in parallel.

Jobs
    :func:`_save_jobs` lists every file to write, ``(stem, what)`` in the order
    ``save_figures`` returns them; ``what`` names the figure, its scenario and the solver (or
    the solvers of a panel). A job is drawn from the figure's shared part -- its scenario's
    rows, the local minima, the theory overlays and the title
    (:data:`~constrained_tma.figures._PANEL_MAKERS`' ``prepare``) -- made once per process and
    figure (:class:`_SaveState`), not once per file as drawing each file with its own
    ``draw_<key>`` call did: the same numbers, so the same pixels.

Processes
    The files are independent, so with ``workers > 1`` they are drawn by a
    :class:`~concurrent.futures.ProcessPoolExecutor` (forked where the platform can, so the
    table is not pickled; each worker draws with Agg, as :class:`~matplotlib.figure.Figure`
    does without pyplot), panels first (they draw an axes per solver) so the pool's last job
    is a small one. Warnings raised while drawing (and the "skipped" warning of a figure
    whose mode is missing) are recorded per job and re-issued by the caller's process in the
    order of the files.
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from .figure_common import new_axes
from .figure_data import FigureDataError
from .figure_marks import finish
from .figure_panels import panel_figure
from .figure_ratios import ratio_figure
from .figures import (_PANEL_MAKERS, FIGURES, OVERLAY_FIGURES, RATIO_FIGURE, _file_stem, _ratio_prepare, draw_panels,
                      panel_stem, ratio_modes, ratio_stem)

__all__ = ["save_all"]


def save_all(table: pd.DataFrame, out_dir: Path, solvers, fmt: str, theory: str | None, scenarios: dict,
             panels: bool, workers: int) -> list[Path]:
    """:func:`constrained_tma.figures.save_figures` once its arguments are checked (``theory``
    is "auto" or None here); returns the written paths in file order."""
    out_dir.mkdir(parents=True, exist_ok=True)
    state = _SaveState(table, out_dir, fmt, theory, scenarios)
    jobs = _save_jobs(state, solvers, panels)
    if workers > 1 and len(jobs) > 1:
        import concurrent.futures
        import multiprocessing

        methods = multiprocessing.get_all_start_methods()
        context = multiprocessing.get_context("fork" if "fork" in methods else None)
        # Heaviest first (panels draw one axes per solver), so the last job to finish is a small one.
        order = sorted(range(len(jobs)), key=lambda i: jobs[i][1][0] not in ("panel", "ratio-panel"))
        outcomes: list = [None] * len(jobs)
        with concurrent.futures.ProcessPoolExecutor(min(workers, len(jobs)), mp_context=context,
                                                    initializer=_start_worker, initargs=(state,)) as pool:
            futures = {pool.submit(_render_in_worker, jobs[i]): i for i in order}
            for future in concurrent.futures.as_completed(futures):
                outcomes[futures[future]] = future.result()
    else:
        outcomes = [_render(state, job) for job in jobs]
    written = []
    for path, caught in outcomes:
        for message, category in caught:
            warnings.warn(message, category, stacklevel=3)  # save_figures' caller
        if path is not None:
            written.append(path)
    return written


@dataclasses.dataclass
class _SaveState:
    """What every file of one :func:`save_figures` call shares; ``cache`` holds the prepared parts."""

    table: pd.DataFrame
    out_dir: Path
    fmt: str
    theory: str | None
    scenarios: dict
    cache: dict = dataclasses.field(default_factory=dict)

    def rows(self, scenario: str) -> pd.DataFrame:
        return self.cached(("rows", scenario), lambda: self.table[self.table["scenario"] == scenario])

    def cached(self, key, make):
        """``make()`` once per key and process; a FigureDataError it raises is raised again each time."""
        if key not in self.cache:
            try:
                self.cache[key] = (True, make())
            except FigureDataError as exc:
                self.cache[key] = (False, exc)
        ok, value = self.cache[key]
        if not ok:
            raise value
        return value


def _save_jobs(state: _SaveState, solvers, panels: bool) -> list[tuple[str, tuple]]:
    """Every file to write, in the order :func:`save_figures` returns them: ``(stem, what)``."""
    table = state.table
    present = list(pd.unique(table["scenario"]))

    def solvers_of(rows):
        return list(pd.unique(rows["solver"])) if solvers is None else [s for s in solvers
                                                                        if s in set(rows["solver"])]
    jobs = []
    for key, (scenario, _) in FIGURES.items():
        if scenario not in present:
            continue
        names = solvers_of(state.rows(scenario))
        if key in OVERLAY_FIGURES:
            if not state.rows(scenario)["solver"].isin(names).any():
                continue
            jobs.append((_file_stem(key, None), ("overlay", key, scenario, tuple(names))))
            continue
        jobs += [(_file_stem(key, solver), ("figure", key, scenario, solver)) for solver in names]
        if panels and names:
            jobs.append((panel_stem(key), ("panel", key, scenario, tuple(names))))
    for scenario in present:
        names = solvers_of(state.rows(scenario))
        for mode in ratio_modes(table, scenario):
            jobs += [(ratio_stem(scenario, mode, solver), ("ratio", scenario, mode, solver)) for solver in names]
            if panels and names:
                jobs.append((panel_stem(RATIO_FIGURE, scenario, mode), ("ratio-panel", scenario, mode, tuple(names))))
    return jobs


def _draw_job(state: _SaveState, what: tuple) -> Figure:
    """The Figure of one job of :func:`_save_jobs`, from the parts prepared once per figure."""
    kind = what[0]
    if kind in ("ratio", "ratio-panel"):
        _, scenario, mode, solver = what
        rows, overlay, spec = state.cached(("ratio", scenario),
                                           lambda: _ratio_prepare(state.rows(scenario), "auto", None))
        if kind == "ratio-panel":
            return panel_figure(rows, solver, lambda name, ax: ratio_figure(spec, mode, rows, name, ax, overlay))
        fig, ax = new_axes(None)
        finish(ax, ratio_figure(spec, mode, rows, solver, ax, overlay))
        return fig
    _, key, scenario, solver = what
    rows, given = state.rows(scenario), state.scenarios.get(scenario)
    if kind == "overlay":
        data = state.cached(("overlay", key), lambda: rows[rows["solver"].isin(solver)])
        return FIGURES[key][1](data, None, theory=state.theory, scenario=given)
    if key not in _PANEL_MAKERS:  # the maneuver figure: its own layout
        if kind == "panel":
            return draw_panels(key, rows, list(solver), theory=state.theory, scenario=given)
        return FIGURES[key][1](rows, solver, theory=state.theory, scenario=given)
    prepare, panel = _PANEL_MAKERS[key]
    prepared = state.cached(("prepared", key), lambda: prepare(rows, state.theory, given))
    if kind == "panel":
        return panel_figure(prepared[0], list(solver), lambda name, ax: panel(prepared, name, ax))
    fig, ax = new_axes(None)
    finish(ax, panel(prepared, solver, ax))
    return fig


def _render(state: _SaveState, job: tuple[str, tuple]) -> tuple[Path | None, list]:
    """Draw and save one job: (its path or None when skipped, the warnings raised meanwhile)."""
    stem, what = job
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            fig = _draw_job(state, what)
        except FigureDataError as exc:
            warnings.warn(f"{stem}: skipped ({exc})", stacklevel=2)
            path = None
        else:
            path = state.out_dir / f"{stem}.{state.fmt}"
            fig.savefig(path, format=state.fmt)
    return path, [(str(w.message), w.category) for w in caught]


_WORKER_STATE: _SaveState | None = None


def _start_worker(state: _SaveState) -> None:
    global _WORKER_STATE
    import matplotlib

    matplotlib.use("Agg")  # no display in a worker; Figure() draws with Agg anyway
    _WORKER_STATE = state


def _render_in_worker(job):
    return _render(_WORKER_STATE, job)
