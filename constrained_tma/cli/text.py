"""Plain-text output of the ``ctma`` command: aligned tables and JSON-ready values.

The tables are the report's (:mod:`constrained_tma.report.markdown`) in plain text: the same
cell rule, with 6 significant digits and NaN as ``-``.
"""

from __future__ import annotations

import math

from ..model.certificate import SADDLE_RTOL
from ..report.markdown import text_table

__all__ = ["certificate_text", "failed_text", "format_table", "frame_text", "plain", "status_counts"]


def format_table(headers, rows) -> str:
    """A plain text table: numbers right-aligned, text left-aligned, NaN as ``-``."""
    return text_table(headers, rows, missing="-", digits=6)


def frame_text(frame) -> str:
    return format_table(list(frame.columns), [[plain(v) for v in row] for row in frame.itertuples(index=False)])


def status_counts(table) -> str:
    """The statuses of the failed rows of a sweep table, most frequent first (ties by name):
    ``"12 DIVERGED, 4 RANK_DEFICIENT"``; ``""`` when no row failed."""
    statuses = table.loc[~table["success"].astype(bool), "status"].astype(str)
    counts = statuses.value_counts()
    return ", ".join(f"{n} {status}" for status, n in sorted(counts.items(), key=lambda item: (-item[1], item[0])))


def failed_text(table) -> str:
    """How many rows failed, and with which statuses: ``"16 (12 DIVERGED, 4 RANK_DEFICIENT)"``, ``"0"``."""
    failed = int((~table["success"].astype(bool)).sum())
    return f"{failed} ({status_counts(table)})" if failed else "0"


def certificate_text(row) -> str:
    """A sweep row's KKT certificate in one line (``kkt_*`` columns, docs/solvers.md):
    ``"KKT: stationarity 2.3e-08, violation 4.7e-13, complementarity 1.1e-14, wrong sign 0,
    curvature 3.8e-05"``, ``" (a saddle)"`` after a negative curvature; ``"KKT: not judged"``
    without one."""
    if not math.isfinite(row.get("kkt_stationarity", math.nan)):
        return "KKT: not judged"
    names = (("stationarity", row["kkt_stationarity"]), ("violation", row["max_violation"]),
             ("complementarity", row["kkt_complementarity"]), ("wrong sign", row["kkt_wrong_sign"]),
             ("curvature", row["kkt_curvature"]))
    text = ", ".join(f"{name} {value:.2g}" for name, value in names)
    return "KKT: " + text + (" (a saddle)" if row["kkt_curvature"] < -SADDLE_RTOL else "")


def plain(value):
    """numpy scalars as Python ones (for the table cells and JSON); NaN and inf as None."""
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
