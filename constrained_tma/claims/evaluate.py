"""The paper's checkable claims (sections III and V) evaluated from the sweep tables, with verdicts:
the section III claims of :mod:`.sensitivity` and the figure 6-9 claims of :mod:`.constraints`, in the
paper's order, then the statements added later (:mod:`.section3`: eqs. 3.8, 3.9, 3.12 and the
``(d/L)(R/L) > 1`` sentence, claims 11-14), on the shared rules of :mod:`.base`."""

from __future__ import annotations

import pandas as pd

from . import constraints, section3, sensitivity
from .base import COLUMNS, Claim, default_solver, guarded, sharing

__all__ = ["claims_frame", "evaluate"]


def evaluate(tables: dict[str, pd.DataFrame], solver: str | None = None, scenarios: dict | None = None) -> list[Claim]:
    """Every claim for ``solver`` (default :func:`default_solver`), in the paper's order.
    ``scenarios`` (name -> Scenario) supplies the fig4 geometry of the static-offset claim
    (default the built-in)."""
    solver = solver or default_solver(tables)
    specs = [*sensitivity.specs(tables, solver, scenarios or {}), *constraints.specs(tables, solver),
             *section3.specs(tables, solver, scenarios or {})]
    with sharing():
        return [guarded(*spec) for spec in specs]


def claims_frame(claims: list[Claim]) -> pd.DataFrame:
    """The claims as the report's table: ``#``, ``claim``, ``paper``, ``measured``, ``verdict``."""
    return pd.DataFrame([[c.number, c.claim, c.paper, c.measured, c.verdict] for c in claims], columns=COLUMNS)
