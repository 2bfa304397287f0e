"""The report sections of the studies beyond figures 4-9 (issue 23), by scenario: each a heading,
what is compared, its numbers and a finding computed from them.

``large_distortion`` (claim 14's table: figure 4's layout up to ``rho delta = 2``) and, with
``ctma reproduce --studies``, the reviewer's studies: a wrong speed prior
(:mod:`.wrong_prior`), noise with mismodelling (:mod:`.noise_mismodel`), the residuals'
chi-square consistency (:mod:`.consistency`), and figure 8 / 9a with per-point draws.
"""

from __future__ import annotations

import pandas as pd

from ..claims.section3 import largest_speed_errors
from ..scenario import UNCONSTRAINED
from .consistency import consistency_section
from .markdown import markdown_table
from .noise_mismodel import noise_mismodel_section
from .wrong_prior import wrong_prior_section

__all__ = ["large_distortion_section", "per_point_section", "study_section"]


def large_distortion_section(table: pd.DataFrame) -> list[str]:
    """"### Speed errors up to rho delta = 2": per solver and amplitude, the largest unconstrained
    |S_hat - S_true| / S_true over f_n and where it is (claim 14's numbers,
    :func:`~constrained_tma.claims.section3.largest_speed_errors`)."""
    ok = table[(table["mode"] == UNCONSTRAINED) & table["success"].astype(bool)]
    if ok.empty:
        return []
    parts = [largest_speed_errors(table[table["solver"] == solver], unsolved="skip").assign(solver=solver)
             for solver in pd.unique(ok["solver"])]
    found = pd.concat(parts, ignore_index=True)
    shown = pd.DataFrame({"solver": found["solver"], "d/L": found["amplitude"], "rho delta": found["rho_delta"],
                          "largest |speed error| / S_true": found["largest"], "at f_n": found["at"],
                          "failed f_n": found["failed"]})
    return ["### Speed errors up to rho delta = 2 (claim 14)", "",
            "Figure 4's set-up (distortion, noise-free, unconstrained) at d/L up to 0.025, rho delta = (d/L)(R/L) "
            "from 0.08 to 2: the paper says 'for (d/L)(R/L) > 1, very large speed errors are generated'.", "",
            markdown_table(shown), ""]


def per_point_section(table: pd.DataFrame) -> list[str]:
    """"### Figure 8 with per-point draws": what changes against ``fig8`` (the intervals follow in
    the scenario's Monte Carlo section)."""
    ok = table[(table["mode"] == UNCONSTRAINED) & table["success"].astype(bool)]
    if ok.empty:
        return []
    curve = ((ok["est_speed"] - ok["true_speed"]) / ok["true_speed"]).groupby(ok["frequency"]).mean()
    return ["### Figure 8 with the draws per grid point", "",
            "The same Monte Carlo as `fig8` but each f_n of a run draws its own random phase and noise "
            "(`[sweep] draws = \"per-point\"`); in `fig8` one draw per run serves every f_n, so the 30 runs' "
            "curves are 30 smooth curves and one unlucky draw shifts a whole curve. Here the points of the "
            f"mean curve are independent: its peak is {float(curve.abs().max()):.2f} S_true at f_n = "
            f"{float(curve.abs().idxmax()):.3g}. Figure `fig9a_abs_per_point` reads 9a as the ratio of mean |range "
            "error|: the mean error is near zero under a random phase, which leaves 9a's own ratio undecided.", ""]


SECTIONS = {"large_distortion": large_distortion_section, "wrong_prior": wrong_prior_section,
            "noise_mismodel": noise_mismodel_section, "consistency": consistency_section,
            "fig8_per_point": per_point_section}


def study_section(name: str, table: pd.DataFrame) -> list[str]:
    """The section of study ``name`` (empty for any other scenario)."""
    section = SECTIONS.get(name)
    return section(table) if section is not None and not table.empty else []
