"""The claims' shared ground: the verdicts, the thresholds, :class:`Claim`, the table access and the ratios.

The paper's checkable claims (sections III and V) are evaluated from the sweep tables, with verdicts.

Each claim is a function of the tables of the built-in scenarios (``fig4`` ... ``fig8``, keyed by
scenario name as :func:`constrained_tma.report.report.write_report` takes them) and one solver, and
returns a :class:`Claim`: the statement with the rule that decides it, what the paper says, the
measured numbers, and a verdict, one of :data:`VERDICTS`. A claim whose table (or amplitude,
mode, column) is absent is "not evaluated" with the reason; nothing is guessed.

Rules share a few thresholds (module constants, named in each rule's text):

- a *share* rule holds at >= :data:`SHARE_HOLDS` (80%) of the grid points it counts, partly at
  >= :data:`SHARE_PARTLY` (50%); over several figures: reproduced when every figure holds,
  partly reproduced when one holds or all reach the partial share, else deviates;
- a ratio constrained / unconstrained is taken as in figures 6, 7 (mean |error| over the paired
  successful runs, masked where the unconstrained error is at or below its floor,
  :func:`constrained_tma.study.comparison.ratio_floor`); *significantly improved* is a ratio below
  :data:`SIGNIFICANT_RATIO` (0.5), *unchanged* within :data:`UNCHANGED_RTOL` (1%) of 1.

Range and bearing depend on the reference time; the claims that use them are evaluated at t = 0
(the contract, ``err_range``) and at the last sample t = T (``err_range_end``), one row each.
The evaluations live in :mod:`constrained_tma.claims.sensitivity` (section III, figures 4, 5)
and :mod:`constrained_tma.claims.constraints` (figures 6-9), and :mod:`constrained_tma.claims.evaluate`
runs them; this module holds the shared rules, the table access and the ratios. While
:func:`~constrained_tma.claims.evaluate.evaluate` runs, a solver's rows and ratios are
made once and shared by the claims that read them (the ratios of one figure, mode and
reference time enter up to four claims): 97 ratio tables -> 47 per report of ``ctma
reproduce``'s six solvers.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..metrics import PARAMETERS
from ..scenario import UNCONSTRAINED
from ..study.comparison import ratio_floor

__all__ = ["Claim", "DEFAULT_SOLVER", "DEVIATES", "PAPER_ITERATION", "NOT_EVALUATED", "NotEvaluated", "PARTLY",
           "REFERENCE_LABELS", "REPRODUCED", "SHARE_HOLDS", "SHARE_PARTLY", "SIGNIFICANT_RATIO", "UNCHANGED_RTOL",
           "VERDICTS", "default_solver", "error_ratios", "from_shares", "from_tests", "guarded", "percent",
           "scenario_rows", "sharing", "solvers_of", "speed_curve"]

REPRODUCED, PARTLY, DEVIATES, NOT_EVALUATED = "reproduced", "partly reproduced", "deviates", "not evaluated"
VERDICTS = (REPRODUCED, PARTLY, DEVIATES, NOT_EVALUATED)
SHARE_HOLDS = 0.8
SHARE_PARTLY = 0.5
SIGNIFICANT_RATIO = 0.5
UNCHANGED_RTOL = 0.01
REFERENCE_LABELS = {"start": "t = 0", "end": "t = T (last sample)"}
# The claims table's solver: the default estimator (the paper's Householder Gauss-Newton with the
# toolkit's single-root slack, curvature rows, correction and feasibility step); the paper's own
# iteration is the registered variant PAPER_ITERATION, whose verdicts the report shows beside.
DEFAULT_SOLVER = "gauss-newton"
PAPER_ITERATION = "gauss-newton-paper"
COLUMNS = ["#", "claim", "paper", "measured", "verdict"]
# Columns every claim reads (a sweep table has them; a hand-made one may not).
REQUIRED = ("solver", "mode", "amplitude", "frequency", "run", "success", "est_speed", "true_speed", "true_range",
            *(f"err_{p}" for p in PARAMETERS))


@dataclass(frozen=True)
class Claim:
    """One row of the claims table (``verdict`` one of :data:`VERDICTS`)."""

    number: str
    claim: str
    paper: str
    measured: str
    verdict: str

    def __post_init__(self):
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS}, got {self.verdict!r}")


class NotEvaluated(Exception):
    """Raised by a claim's evaluation when the table it needs is absent; the message says why."""


# -- verdict rules ----------------------------------------------------------------------------
def from_shares(shares) -> str:
    """Verdict of a share rule over one or more figures (module docstring)."""
    shares = [float(s) for s in shares]
    if not shares or any(np.isnan(shares)):
        raise NotEvaluated("no grid point to count")
    if all(s >= SHARE_HOLDS for s in shares):
        return REPRODUCED
    if any(s >= SHARE_HOLDS for s in shares) or all(s >= SHARE_PARTLY for s in shares):
        return PARTLY
    return DEVIATES


def from_tests(passed) -> str:
    """Reproduced when every test passed, partly when some did, else deviates."""
    passed = [bool(p) for p in passed]
    return REPRODUCED if all(passed) else PARTLY if any(passed) else DEVIATES


def percent(share: float) -> str:
    return "n/a" if np.isnan(share) else f"{100.0 * share:.0f}%"


# -- table access -----------------------------------------------------------------------------
def solvers_of(tables: dict[str, pd.DataFrame]) -> list[str]:
    """Every solver of the tables, in order of first appearance."""
    names: list[str] = []
    for table in tables.values():
        names += [s for s in pd.unique(table["solver"]) if s not in names]
    return names


def default_solver(tables: dict[str, pd.DataFrame]) -> str | None:
    """The default estimator (gauss-newton) when the tables hold it, else their first solver."""
    names = solvers_of(tables)
    return DEFAULT_SOLVER if DEFAULT_SOLVER in names else (names[0] if names else None)


# While evaluate() runs: the rows and ratios its claims share, made once per solver (the same
# (scenario, mode, reference) ratios enter up to four claims); None outside evaluate().
_SHARED: dict | None = None


@contextmanager
def sharing():
    """Within the block, :func:`_shared` makes each key once (the block of one :func:`evaluate`)."""
    global _SHARED
    outer, _SHARED = _SHARED, {}
    try:
        yield
    finally:
        _SHARED = outer


def _shared(key: tuple, make):
    """``make()``, once per ``key`` during :func:`evaluate`; an exception is not kept."""
    if _SHARED is None:
        return make()
    if key not in _SHARED:
        _SHARED[key] = make()
    return _SHARED[key]


def scenario_rows(tables: dict[str, pd.DataFrame], scenario: str, solver: str) -> pd.DataFrame:
    """The rows of one solver in the table of ``scenario``, at its one noise level."""
    return _shared(("rows", id(tables.get(scenario)), scenario, solver),
                   lambda: _scenario_rows(tables, scenario, solver))


def _scenario_rows(tables: dict[str, pd.DataFrame], scenario: str, solver: str) -> pd.DataFrame:
    table = tables.get(scenario)
    if table is None or table.empty:
        raise NotEvaluated(f"no `{scenario}` table")
    missing = [c for c in REQUIRED if c not in table.columns]
    if missing:
        raise NotEvaluated(f"`{scenario}` has no column {', '.join(missing)}")
    rows = table[table["solver"] == solver]
    if rows.empty:
        raise NotEvaluated(f"no {solver} rows in `{scenario}`")
    if "delay_std_s" in rows.columns and rows["delay_std_s"].nunique() > 1:
        raise NotEvaluated(f"`{scenario}` holds {rows['delay_std_s'].nunique()} noise levels; the paper's figure one")
    return rows


def _amplitude_rows(rows: pd.DataFrame, amplitude: float) -> pd.DataFrame:
    hits = rows[np.isclose(rows["amplitude"], amplitude, rtol=1e-9, atol=0.0)]
    if hits.empty:
        raise NotEvaluated(f"no amplitude {amplitude:g} in `{rows['scenario'].iloc[0]}`")
    return hits


def speed_curve(rows: pd.DataFrame, amplitude: float) -> pd.Series:
    """Unconstrained (S_hat - S_true) / S_true averaged over successful runs, by frequency."""
    mine = _amplitude_rows(rows, amplitude)
    ok = mine[(mine["mode"] == UNCONSTRAINED) & mine["success"].astype(bool)]
    if ok.empty:
        raise NotEvaluated(f"no successful unconstrained row at amplitude {amplitude:g}")
    relative = (ok["est_speed"] - ok["true_speed"]) / ok["true_speed"]
    return relative.groupby(ok["frequency"]).mean().sort_index()


def _reference_columns(rows: pd.DataFrame, reference: str) -> dict[str, tuple[str, str]]:
    """Parameter -> (error column, true-range column for its floor) at ``reference``."""
    if reference == "start":
        return {p: (f"err_{p}", "true_range") for p in PARAMETERS}
    columns = ("err_range_end", "err_bearing_end", "true_range_end")
    ok = rows[rows["success"].astype(bool)]
    if any(c not in ok.columns for c in columns) or ok[list(columns)].isna().all().any():
        raise NotEvaluated("the table has no end-of-window errors (err_range_end: written before that "
                           "column; re-run into a new output)")
    return {"range": ("err_range_end", "true_range_end"), "bearing": ("err_bearing_end", "true_range_end"),
            "speed": ("err_speed", "true_range"), "course": ("err_course", "true_range")}


def error_ratios(rows: pd.DataFrame, mode: str, reference: str = "start") -> pd.DataFrame:
    """Ratios constrained / unconstrained of mean |error| per (amplitude, frequency) and parameter
    (figures 6, 7), range and bearing at ``reference``; NaN where masked or no pair succeeded."""
    return _shared(("ratios", id(rows), mode, reference), lambda: _error_ratios(rows, mode, reference))


def _error_ratios(rows: pd.DataFrame, mode: str, reference: str) -> pd.DataFrame:
    if not (rows["mode"] == mode).any():
        raise NotEvaluated(f"no mode `{mode}` in `{rows['scenario'].iloc[0]}`")
    columns = _reference_columns(rows, reference)
    pairs = _shared(("pairs", id(rows), mode), lambda: _successful_pairs(rows, mode))
    group = [pairs["amplitude"], pairs["frequency"]]
    out = {}
    for p, (error, true_range) in columns.items():
        unc = pairs[f"{error}_unc"].abs().groupby(group).mean()
        con = pairs[f"{error}_con"].abs().groupby(group).mean()
        floor = pd.Series(ratio_floor(p, pairs[f"{true_range}_unc"], pairs["true_speed_unc"]),
                          index=pairs.index).groupby(group).mean()
        with np.errstate(divide="ignore", invalid="ignore"):
            out[p] = (con / unc).where(unc > floor)
    grid = rows[["amplitude", "frequency"]].drop_duplicates().sort_values(["amplitude", "frequency"])
    return pd.DataFrame(out, columns=list(PARAMETERS)).reindex(pd.MultiIndex.from_frame(grid))


def _successful_pairs(rows: pd.DataFrame, mode: str) -> pd.DataFrame:
    """Unconstrained and ``mode`` rows where both succeeded, joined on the realization (suffixes
    ``_unc``, ``_con``): the same at every reference time."""
    ok = rows[rows["success"].astype(bool)]
    keys = [k for k in ("amplitude", "frequency", "delay_std_s", "run") if k in ok.columns]
    return ok[ok["mode"] == UNCONSTRAINED].merge(ok[ok["mode"] == mode], on=keys, suffixes=("_unc", "_con"))


# -- the table --------------------------------------------------------------------------------
def guarded(number: str, claim: str, paper: str, evaluate: Callable[[], tuple[str, str]]) -> Claim:
    try:
        measured, verdict = evaluate()
    except NotEvaluated as exc:
        return Claim(number, claim, paper, f"not evaluated: {exc}", NOT_EVALUATED)
    return Claim(number, claim, paper, measured, verdict)
