"""The report's consistency section: can the residuals reveal the mismodelling?

:func:`consistency_section` turns a sweep table into markdown lines: a heading, a paragraph on
the test (the one-sided chi-square test of the final cost PI on ``2N - 4`` degrees of freedom,
one more per active equality constraint, at 95%; the weights and the noise std; the NEES as
the truth-aware reference), the table of
:func:`~constrained_tma.analysis.consistency.consistency_table` (:func:`markdown_table`), and
findings computed from its numbers:

*undetectable*
    the f_n where the test rejects in fewer than :data:`DETECTED` (50%) of the runs while the
    median ``|S_hat - S_true| / S_true`` exceeds :data:`LARGE_ERROR` (50%): the speed is badly
    wrong and the residuals look like noise;
*reliably detected*
    the f_n from which on the test rejects in at least :data:`RELIABLE` (95%) of the runs.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..analysis.consistency import LEVEL, consistency_table
from ..scenario import Scenario
from .markdown import markdown_table

__all__ = ["DETECTED", "LARGE_ERROR", "RELIABLE", "consistency_section", "findings"]

DETECTED = 0.5      # a mismodelling the test rejects in fewer runs than this is "undetectable"
LARGE_ERROR = 0.5   # ... when the median relative speed error exceeds this
RELIABLE = 0.95     # the test rejects in at least this share of runs: "reliably detected"
HEADING = "### Can the residuals reveal the mismodelling?"
# consistency_table column -> the report's header
COLUMNS = {
    "solver": "solver", "mode": "mode", "amplitude": "amplitude", "delay_std_s": "noise std (s)",
    "turn_deg": "turn (deg)", "frequency": "f_n", "solved": "runs", "dof": "dof",
    "cost_dof_median": "median PI/dof", "rejection_rate": "rejected", "rejection_low": "rejected low",
    "rejection_high": "rejected high", "nees_dof": "NEES dof", "nees_median": "median NEES",
    "nees_above": "NEES > bound", "speed_error": "median abs speed err / S_true",
    "range_error": "median abs range err / R_true",
}
# Shown in the text, not the table, when constant over it
_CONSTANT_TEXT = {"amplitude": "amplitude {}", "delay_std_s": "delay noise std {} s", "turn_deg": "turn {} deg"}
_CONSTANT_OK = tuple(_CONSTANT_TEXT)


def _span(values) -> str:
    values = sorted(float(v) for v in values)
    return f"{values[0]:.3g}" if len(values) == 1 else f"{values[0]:.3g}-{values[-1]:.3g}"


def _percent(values) -> str:
    """``"a% to b%"`` of the finite ``values`` (shares), or ``"a%"`` when they round alike."""
    values = np.asarray(values, dtype=float)
    low, high = f"{np.nanmin(values):.0%}", f"{np.nanmax(values):.0%}"
    return low if low == high else f"{low} to {high}"


def findings(summary: pd.DataFrame) -> list[str]:
    """One sentence per solver and mode (and amplitude, noise level, turn where they vary) of a
    consistency table (module docstring)."""
    sentences = []
    varying = [c for c in _CONSTANT_OK if summary[c].nunique() > 1]
    for key, part in summary.groupby(["solver", "mode", *varying], sort=False):
        part = part.sort_values("frequency")
        rate, error = part["rejection_rate"].to_numpy(float), part["speed_error"].to_numpy(float)
        hidden = part["frequency"][(rate < DETECTED) & (error > LARGE_ERROR)]   # NaN compares false
        where = [_CONSTANT_TEXT[c].format(f"{v:g}") for c, v in zip(varying, key[2:])]
        text = ", ".join([*map(str, key[:2]), *where]) + ": "
        if len(hidden):
            errors, rates = part.loc[hidden.index, "speed_error"], part.loc[hidden.index, "rejection_rate"]
            text += (f"at f_n {_span(hidden)} ({len(hidden)} of {len(part)} points) the test rejects in fewer than "
                     f"{DETECTED:.0%} of the runs ({_percent(rates)}) while the median speed "
                     f"error is {_percent(errors)} of S_true: an undetectable mismodelling")
            above = part.loc[hidden.index, "nees_above"]
            if above.notna().any():
                text += f" (the NEES, knowing the truth, is above its bound in {_percent(above)} of them)"
        else:
            text += (f"no f_n where the test rejects in fewer than {DETECTED:.0%} of the runs with a median speed "
                     f"error above {LARGE_ERROR:.0%} of S_true")
        reliable = rate >= RELIABLE
        tail = np.flatnonzero(~reliable)
        start = 0 if not tail.size else tail[-1] + 1
        if start < len(part):
            first = part["frequency"].iloc[start]
            text += f"; rejected in at least {RELIABLE:.0%} of the runs from f_n = {first:.3g} on"
        else:
            last = part["frequency"].iloc[-1]
            text += f"; rejected in fewer than {RELIABLE:.0%} of the runs at the last f_n ({last:.3g})"
        sentences.append(text + ".")
    return sentences


def _intro(summary: pd.DataFrame, level: float) -> str:
    dofs = "; ".join(f"{d:g} for {', '.join(map(str, pd.unique(part['mode'])))}"
                     for d, part in summary.groupby("dof", sort=True))
    weights, noise = pd.unique(summary["weight_std_s"]), pd.unique(summary["delay_std_s"])
    matched = len(weights) == len(noise) == 1 and np.isclose(weights[0], noise[0])
    weighting = (f"the residuals are weighted by the delay noise std itself ({noise[0]:g} s, weights matched), "
                 "so that under the right array model PI is chi-square to first order" if matched else
                 f"the weighting std ({_span(weights)} s) is not the delay noise std ({_span(noise)} s): "
                 "PI is then not chi-square on this dof even under the right model, and the rates below do not "
                 "measure the test")
    fixed = [f"{name.format(_span(summary[c].unique()))}" for c, name in _CONSTANT_TEXT.items()
             if summary[c].nunique() == 1]
    return (f"Each run's final cost PI = sum f^2 is tested against chi-square with dof = 2N - 4, plus one per "
            f"active equality constraint ({dofs}); {weighting}. A mismodelled array makes the cost too "
            f"large, so the test is one-sided: a run is rejected when PI > chi2.ppf({level:g}, dof), a "
            f"{1 - level:.0%} false-alarm rate under the right model; rates have {level:.0%} Clopper-Pearson "
            "intervals. The NEES (x - x_true)^T C^+ (x - x_true), C the Cramer-Rao bound at the truth (4 dof; 3 "
            "under the equality speed bound), needs the truth: it is the reference, not a test a user can make. "
            f"Grid: {', '.join(fixed) or 'see the table'}.")


def consistency_section(table: pd.DataFrame, scenario: Scenario | str | None = None, level: float = LEVEL
                        ) -> list[str]:
    """Markdown lines of the consistency section (module docstring) of a sweep table (or of its
    :func:`consistency_table`); ``scenario``: the one it was swept from (default the built-in named)."""
    summary = table if "rejection_rate" in table.columns else consistency_table(table, scenario, level)
    if summary.empty:
        return [HEADING, "", "No rows to test."]
    shown = [c for c in COLUMNS if not (c in _CONSTANT_OK and summary[c].nunique() == 1)]
    frame = summary[shown].rename(columns=COLUMNS)
    return [HEADING, "", _intro(summary, level), "", *markdown_table(frame).splitlines(), "",
            " ".join(findings(summary)), ""]
