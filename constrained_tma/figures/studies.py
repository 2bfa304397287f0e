"""The figures of the studies beyond the paper's figures 4-9 (issue 23), by scenario.

``ctma reproduce`` sweeps ``large_distortion`` (the table of claim 14: figure 4's layout at
``rho delta`` up to 2) every time, and with ``--studies`` the reviewer's studies: a wrong speed
prior, noise and mismodelling together, the chi-square consistency of the residuals, and figure
8 / 9a with the Monte Carlo draws taken per grid point. Each study is a built-in scenario and
one or more figures with the solvers side by side and 95% intervals; :func:`save_study_figures`
writes ``<figure>.<fmt>`` for every study whose table is given.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure

from .consistency import draw_consistency
from .noise_mismodel import draw_noise_mismodel
from .registry import FORMATS, draw_fig4, draw_panels
from .wrong_prior import draw_wrong_prior

__all__ = ["ALWAYS", "STUDIES", "STUDY_FIGURES", "save_study_figures", "study_of"]

ALWAYS = ("large_distortion",)     # swept by every ctma reproduce (claim 14 reads it)
STUDIES = ("wrong_prior", "noise_mismodel", "consistency", "fig8_per_point")   # ctma reproduce --studies


def _large_distortion(table, solvers) -> Figure:
    return draw_fig4(table)     # every solver on one axes, as figure 4


# scenario -> [(figure file stem, draw(table, solvers) -> Figure)]
STUDY_FIGURES = {
    "large_distortion": [("large_distortion", _large_distortion)],
    "wrong_prior": [("wrong_prior", draw_wrong_prior)],
    "noise_mismodel": [("noise_mismodel", draw_noise_mismodel)],
    "consistency": [("consistency", draw_consistency)],
    "fig8_per_point": [("fig8_per_point", lambda table, solvers: draw_panels("fig8", table, solvers)),
                       ("fig9a_abs_per_point", lambda table, solvers: draw_panels("fig9a_abs", table, solvers))],
}


def study_of(stem: str) -> str | None:
    """The study scenario a figure file stem belongs to (None: not a study's)."""
    return next((name for name, figures in STUDY_FIGURES.items() if any(stem == s for s, _ in figures)), None)


def save_study_figures(tables: dict, out_dir, solvers=None, fmt: str = "png") -> list[Path]:
    """Draw and save the figures of every study in ``tables`` (scenario name -> sweep table)."""
    if fmt not in FORMATS:
        raise ValueError(f"fmt must be one of {FORMATS}, got {fmt!r}")
    out_dir = Path(out_dir)
    paths = []
    for name, figures in STUDY_FIGURES.items():
        table = tables.get(name)
        if table is None or table.empty:
            continue
        rows = table if solvers is None else table[table["solver"].isin(solvers)]
        for stem, draw in figures:
            path = out_dir / f"{stem}.{fmt}"
            draw(rows, list(dict.fromkeys(rows["solver"]))).savefig(path)
            paths.append(path)
    return paths
