"""Benchmark profiles of solvers over a test set: performance profiles, data profiles, convergence
summaries, computed from the benchmark's tables (pure numpy / pandas; the figures are drawn by
:mod:`constrained_tma.figures.profiles`).

Definitions (``t_ps`` the metric, solve time or iterations, of solver ``s`` on problem ``p``):

Performance profile (Dolan & More 2002, "Benchmarking optimization software with performance
profiles", Math. Program. 91, 201-213)
    The ratio ``r_ps = t_ps / min_s' t_ps'`` (the best over the solvers that solved ``p``),
    ``inf`` where ``s`` did not solve ``p`` or no solver did; ``rho_s(tau)`` is the share of the
    problems applicable to ``s`` with ``r_ps <= tau``. ``rho_s(1)`` is the share on which ``s`` was
    (one of) the fastest, ``rho_s(tau)`` for ``tau`` to infinity the share it solved.
Data profile (More & Wild 2009, "Benchmarking derivative-free optimization algorithms", SIAM J.
Optim. 20, 172-191)
    ``d_s(b)``: the share of the problems applicable to ``s`` that ``s`` solved within a budget
    ``b`` of the metric (here the raw metric, e.g. seconds; More & Wild count simplex gradients).

The wide matrix both take (:func:`solved_matrix`): index problem, columns solver, the metric
where the solver solved the problem, ``inf`` where it attempted and did not, ``NaN`` where the
problem is not applicable to it (left out of that solver's shares, numerator and denominator).
A problem no solver solved stays in every applicable solver's denominator, as unsolved.

Zero metrics: a ratio must not divide by zero, so every finite metric is floored, ``max(t,
floor)``, before the ratios: :data:`TIME_FLOOR` (1e-12 s, far below any timer's resolution) for
times, :data:`ITERATION_FLOOR` (1: a start that is already optimal takes 0 iterations and counts
as one) for iteration counts. Two solvers both at the floor tie at ratio 1.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["TIME_FLOOR", "ITERATION_FLOOR", "VALUE_FLOOR", "performance_profile", "profile_at", "ratio_axis_max",
           "data_profile", "solved_matrix", "convergence_summary", "SUMMARY_COLUMNS", "TIME_POINTS"]

TIME_FLOOR = 1e-12        # s: the least time a ratio divides by
ITERATION_FLOOR = 1.0     # the least iteration count a ratio divides by (0 iterations count as 1)
VALUE_FLOOR = 1e-16       # the least gap / violation the convergence figures draw on a log axis
TIME_POINTS = 60          # points of convergence_summary's log-spaced time grid
SUMMARY_COLUMNS = ("solver", "problems", "gap_median", "gap_q25", "gap_q75", "violation_median", "violation_q25",
                   "violation_q75")

Profile = tuple[np.ndarray, np.ndarray]


def _step(values: np.ndarray, applicable: int) -> Profile:
    """(sorted distinct finite values, share of the ``applicable`` problems at or below each)."""
    finite = np.sort(values[np.isfinite(values)])
    x, counts = np.unique(finite, return_counts=True)
    return x, np.cumsum(counts) / float(applicable)


def _steps(matrix: np.ndarray, solvers) -> dict[str, Profile]:
    """Each solver's (column's) step function over its applicable (non-NaN) problems; a solver
    with none is left out."""
    out = {}
    for j, solver in enumerate(solvers):
        applicable = int(np.count_nonzero(~np.isnan(matrix[:, j])))
        if applicable:
            out[str(solver)] = _step(matrix[:, j], applicable)
    return out


def _floored(values: pd.DataFrame, floor: float) -> np.ndarray:
    if not floor > 0:
        raise ValueError(f"floor must be > 0, got {floor!r}")
    v = values.to_numpy(dtype=float, copy=True)
    if np.any(v == -np.inf):
        raise ValueError("a metric of -inf has no ratio")
    finite = np.isfinite(v)
    v[finite] = np.maximum(v[finite], floor)
    return v


def performance_profile(values: pd.DataFrame, floor: float = TIME_FLOOR) -> dict[str, Profile]:
    """Dolan & More performance profile of each solver (column) of the wide matrix ``values``.

    ``values``: index problem, columns solver; the metric where solved, ``inf`` where attempted
    and not solved, ``NaN`` where not applicable (see the module docstring). Finite metrics are
    floored at ``floor`` (> 0; :data:`TIME_FLOOR` for times, pass :data:`ITERATION_FLOOR` for
    iteration counts) before ``r_ps = t_ps / best_p``, ``best_p`` the least floored finite metric
    of problem ``p`` over all solvers; ``r_ps = inf`` where ``t_ps`` is inf or no solver solved ``p``.

    Returns ``{solver: (tau, rho)}``: ``tau`` the distinct finite ratios of the solver, sorted
    (all >= 1), ``rho[i]`` the share of its applicable (non-NaN) problems with ``r <= tau[i]``;
    the step function is right-continuous (:func:`profile_at`) and 0 below ``tau[0]``. A solver
    that solved nothing has empty arrays (its profile is 0 everywhere); a solver with no
    applicable problem has no defined share and is left out of the result.
    """
    v = _floored(values, floor)
    solved = np.isfinite(v)
    best = np.min(np.where(solved, v, np.inf), axis=1, initial=np.inf)  # inf: no solver solved p
    with np.errstate(invalid="ignore", divide="ignore"):
        ratios = np.where(solved & np.isfinite(best)[:, None], v / best[:, None], np.inf)
    ratios[np.isnan(v)] = np.nan
    return _steps(ratios, values.columns)


def profile_at(profile: Profile, taus) -> np.ndarray:
    """The step function ``(x, share)`` (a performance or data profile) at ``taus``: the share at
    the largest ``x <= tau`` (right-continuous), 0 below the first ``x``."""
    x, share = (np.asarray(a, dtype=float) for a in profile)
    taus = np.asarray(taus, dtype=float)
    i = np.searchsorted(x, taus, side="right") - 1
    return np.where(i >= 0, share[np.clip(i, 0, None)] if share.size else 0.0, 0.0)


def ratio_axis_max(profiles: dict[str, Profile]) -> float:
    """The largest finite ratio of ``profiles`` (the right end of a performance profile's axis),
    at least 2 (so that the axis has a length when every solver is the best or none solved)."""
    tops = [float(np.max(tau)) for tau, _ in profiles.values() if np.size(tau)]
    return max([2.0, *tops])


def data_profile(values: pd.DataFrame, floor: float = TIME_FLOOR) -> dict[str, Profile]:
    """Data profile of each solver (column) of the wide matrix ``values`` (conventions of
    :func:`performance_profile`): ``{solver: (b, d)}``, ``b`` the distinct finite metrics of the
    solver, floored at ``floor`` (a log budget axis has no 0), sorted, ``d[i]`` the share of its
    applicable (non-NaN) problems solved within the budget ``b[i]`` (metric ``<= b[i]``). Empty
    arrays for a solver that solved nothing; a solver with no applicable problem is left out."""
    return _steps(_floored(values, floor), values.columns)


def solved_matrix(table: pd.DataFrame, metric: str, solved_column: str = "solved", problem: str = "problem",
                  solver: str = "solver", applicable_column: str = "applicable") -> pd.DataFrame:
    """The wide matrix of :func:`performance_profile` from a long table (one row per problem, solver
    and repeat: columns ``problem``, ``solver``, ``metric``, boolean ``solved_column`` and, if
    present, boolean ``applicable_column``; without it every row is applicable).

    Per (problem, solver), over its applicable rows (its repeats):

    * no applicable row (or no row at all): ``NaN``, not applicable;
    * solved when a strict majority of the repeats solved (1 of 2 is not solved); the entry is
      then the median of ``metric`` over the solved repeats (a failed repeat's time measures no
      solve), ``NaN`` (not measured: left out like not applicable) when none of them recorded
      the metric (e.g. a solver that reports no iteration count);
    * otherwise ``inf``, attempted and not solved.

    Index: the problems, columns: the solvers, both in order of first appearance in ``table``.
    """
    rows = table
    if applicable_column in table.columns:
        rows = table[table[applicable_column].fillna(False).astype(bool)]
    ok = rows[solved_column].fillna(False).astype(bool)
    groups = [rows[problem], rows[solver]]
    share = ok.groupby(groups, sort=False).mean()
    median = rows[metric].astype(float).where(ok).groupby(groups, sort=False).median()
    entry = pd.Series(np.where(share > 0.5, median.reindex(share.index), np.inf), index=share.index)
    wide = entry.unstack(solver) if len(entry) else pd.DataFrame(dtype=float)
    wide = wide.reindex(index=pd.unique(table[problem]), columns=pd.unique(table[solver]))
    wide.index.name, wide.columns.name = problem, solver
    return wide.astype(float)


# -- convergence ----------------------------------------------------------------------------------
def _quantiles(block: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(count, q25, median, q75) of each row of ``block`` over its non-NaN entries (linear
    interpolation; ``inf`` entries allowed: a quantile falling on or next to one is ``inf``)."""
    s = np.sort(block, axis=1)           # NaN sorts last
    n = np.count_nonzero(~np.isnan(block), axis=1)
    rows = np.arange(block.shape[0])
    out = [n]
    for q in (0.25, 0.5, 0.75):
        h = (np.maximum(n, 1) - 1) * q
        lo, hi = np.floor(h).astype(int), np.ceil(h).astype(int)
        a, b, w = s[rows, lo], s[rows, hi], h - lo
        with np.errstate(invalid="ignore"):
            value = np.where(w > 0, a + w * (b - a), a)
        value = np.where((w > 0) & np.isinf(b), b, value)
        out.append(np.where(n > 0, value, np.nan))
    return out[0], out[1], out[2], out[3]


def _stats(x_name: str, x: np.ndarray, solver: str, gap: np.ndarray, violation: np.ndarray) -> pd.DataFrame:
    """``gap`` and ``violation``: (len(x), problems) blocks; NaN where a problem has no value."""
    n, g25, g50, g75 = _quantiles(gap)
    _, v25, v50, v75 = _quantiles(violation)
    return pd.DataFrame({"solver": solver, x_name: x, "problems": n, "gap_median": g50, "gap_q25": g25,
                         "gap_q75": g75, "violation_median": v50, "violation_q25": v25, "violation_q75": v75})


def _last_at(xs: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The last of ``values`` (in ``xs`` order, ``xs`` sorted) with ``xs <= t`` at each ``t`` of
    ``grid``; NaN before the first."""
    i = np.searchsorted(xs, grid, side="right") - 1
    return np.where(i >= 0, values[np.clip(i, 0, None)], np.nan)


def convergence_summary(curves: pd.DataFrame, x: str = "iteration", points: int = TIME_POINTS) -> pd.DataFrame:
    """Median and 25 / 75 % quantiles, over the problems, of the cost gap and the violation of
    each solver's iterates, against the iteration (``x="iteration"``) or the time (``x="time"``).

    ``curves``: one row per (problem, solver, k), columns ``problem``, ``solver``, ``iteration``
    (int k), ``time`` (s, may be NaN), ``gap`` (relative cost above the reference minimum, may be
    slightly negative by round-off: kept as is, the figures floor it) and ``violation`` (>= 0).
    A non-finite gap or violation (inf, or NaN for a non-finite cost) counts as ``+inf``, the
    worst value: it stays in the quantiles, and a quantile falling on it is inf. A repeated
    (problem, solver, k) keeps its last row.

    ``x="iteration"``: per solver, at every k that some problem of the solver recorded, up to
    the largest (between them no statistic changes); each problem's value at k is its last
    record at or before k, so a problem whose solve stopped early keeps its final value to
    the end; before its first record it has none and is left out (``problems`` counts those in).
    ``x="time"``: on a grid common to all solvers, ``points`` times log-spaced from the smallest
    positive recorded time to the largest; each problem's value at t is its last record at or
    before t (records in time, then iteration order; rows with a NaN time are dropped), none
    before its first record (left out); carried forward after its last.

    Returns a long frame: ``solver``, ``x`` (the iteration or time), ``problems`` (how many have
    a value there) and ``gap_median``, ``gap_q25``, ``gap_q75``, ``violation_median``,
    ``violation_q25``, ``violation_q75``; empty (with those columns) for no rows.
    """
    if x not in ("iteration", "time"):
        raise ValueError(f"x must be 'iteration' or 'time', got {x!r}")
    columns = [SUMMARY_COLUMNS[0], x, *SUMMARY_COLUMNS[1:]]
    data = curves.copy()
    for name in ("gap", "violation"):
        v = data[name].astype(float)
        data[name] = v.where(np.isfinite(v), np.inf)
    data = data.drop_duplicates(["problem", "solver", "iteration"], keep="last")
    if x == "time":
        data = data[np.isfinite(data["time"].astype(float))]
        positive = data["time"].astype(float)
        positive = positive[positive > 0]
        if positive.empty:
            return pd.DataFrame(columns=columns)
        grid = np.geomspace(positive.min(), positive.max(), points if positive.max() > positive.min() else 1)
    parts = []
    for solver, rows in data.groupby("solver", sort=False):
        if x == "iteration":
            grid = np.unique(rows["iteration"].to_numpy(dtype=float))
        blocks = {"gap": [], "violation": []}
        for _, one in rows.groupby("problem", sort=False):
            one = one.sort_values([x, "iteration"] if x == "time" else "iteration", kind="stable")
            xs = one[x].to_numpy(dtype=float)
            for name, block in blocks.items():
                block.append(_last_at(xs, one[name].to_numpy(dtype=float), grid))
        gap, violation = (np.column_stack(blocks[k]) for k in ("gap", "violation"))
        stats = _stats(x, grid, str(solver), gap, violation)
        if x == "iteration":
            stats[x] = stats[x].astype(int)
        parts.append(stats)
    if not parts:
        return pd.DataFrame(columns=columns)
    return pd.concat(parts, ignore_index=True)[columns]
