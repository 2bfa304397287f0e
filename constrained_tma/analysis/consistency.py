"""Consistency tests: can the residuals (or, knowing the truth, the errors) reveal a wrong model?

The cost test (:func:`chi_square_test`)
    The final cost is ``PI = sum f^2`` with ``f = (tau_measured - tau_model(x)) / sigma`` (eqs.
    4.2-4.3). When the weighting std ``sigma`` equals the delays' noise std and the model (the
    presumed array) is right, PI at the least-squares estimate is, to first order in the noise,
    chi-square with ``dof = 2N - 4`` degrees of freedom (2N residuals, 4 fitted state
    parameters), and ``2N - 4 + m`` with ``m`` active equality constraints (each removes one
    free parameter: ``2N - 3`` under the equality speed bound ``S = S_true``; see
    :func:`degrees_of_freedom`). A mismodelled array adds a deterministic residual the state
    cannot absorb, so the alternative is "cost too large": the test is **one-sided, upper
    tail**. At ``level`` (default 0.95) a run is rejected when ``PI > chi2.ppf(level, dof)``
    (the acceptance region is ``[0, chi2.ppf(level, dof)]``), a false-alarm rate of
    ``1 - level`` under the right model; ``p_value = chi2.sf(PI, dof)``, the upper tail, so
    ``rejected`` is ``p_value < 1 - level``. ``two_sided=True`` accepts
    ``[chi2.ppf((1 - level)/2, dof), chi2.ppf((1 + level)/2, dof)]`` instead (a cost too small
    says the weights are too large); the p-value stays the upper tail.

The NEES (:func:`nees`, :func:`nees_test`)
    The normalized estimation error squared ``e^T C^+ e``, ``e = x - truth``, with ``C`` the
    Cramer-Rao bound at the truth (:func:`~constrained_tma.analysis.bounds.crlb`, computed from
    the Problem's presumed sensors and the noise std). It needs the truth, so it is the
    reference (what the user cannot see), not a test on the data. With an efficient unbiased
    estimate it is chi-square with ``rank C`` degrees of freedom: 4 unconstrained, 3 under the
    speed-fixed bound, which has no variance along ``grad S``. ``C^+`` is the Moore-Penrose
    pseudo-inverse: the error's part in the null space of ``C`` (for the speed-fixed bound,
    along ``grad S``: the speed error, second order under the bound) is dropped by an orthogonal
    projection in the state, as the bound's own orthonormal basis is, and the rest weighed by
    ``C`` on its range. The rank is found on the correlation matrix ``D^-1 C D^-1`` (``D`` the
    standard deviations), so that positions in L and velocities in L/s, variances decades apart,
    weigh alike: eigenvalues below :data:`RANK_RTOL` of the largest are the null space. The
    test is one-sided at the same level: too large an error.

A sweep table (:func:`row_statistics`, :func:`consistency_table`)
    The table's ``cost`` per row, tested against the dof of its mode's Problem; the NEES of the
    row's estimate (``x_*`` on the known side: an exact mirror is reflected back, as the
    errors are) against ``true_*``. The Problem of each (mode, frequency, amplitude, noise
    level, turn) is realized once from the scenario (seed 0 at the row's noise level): the
    Cramer-Rao bound depends on the presumed sensors, ``sigma`` and the truth, not on the
    noise draw or the delays, and the dof on the mode's constraints only. (A presumption
    ``"true"`` depends on the run's phase: its Problem is realized per run, seeded as the
    harness seeds it.) The bound is ``crlb(problem, truth, speed_fixed, noise_std=delay_std_s)``:
    speed-fixed when the mode has an equality speed bound (other constraints are not in the
    bound); with noise-free delays the NEES is NaN. Failed rows (``success`` false or a
    non-finite cost) are left out of every rate and median.

Rates have ``level`` binomial intervals, Clopper-Pearson (``scipy.stats.binomtest(...).
proportion_ci(method="exact")``).

Measured under the right model (the ``consistency`` scenario with ``[perturbation] model =
"none"``, 2000 runs, gauss-newton; ``tests/test_consistency.py`` checks 400)
    At 5e-5 s the cost test rejects 5.05% of the runs unconstrained (interval 4.1-6.1%) and 5.40%
    under the equality bound (4.5-6.5%); PI has mean 196.5 and variance 377 (chi-square: 196
    and 392), 198.0 and 382 with the bound (197 and 394). The NEES exceeds its bound in 5.1% of
    the runs unconstrained (mean 4.00), but in 11.0% under the equality bound (mean 3.57 on 3
    dof), and still in 8.0% at 1e-6 s (mean 3.36; 7.2% of 600 runs with every solver of the
    registry alike, so not a matter of convergence): there the estimate's standard deviations
    are 0.96 of the speed-fixed bound's, but its correlations (r_x-r_y and v_x-v_y about
    -0.99999 in the bound) differ slightly, and the NEES weighs that nearly degenerate direction
    heavily. The NEES reference of an equality mode flags 8-11% of the runs of a right model,
    not 5%.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from ..metrics import known_side_state
from ..model.certificate import certify
from ..model.problem import STATE_SIZE, Problem
from ..scenario import Scenario, load_scenario
from ..scenario.seeds import point_seed
from .bounds import crlb

__all__ = ["LEVEL", "RANK_RTOL", "GROUP", "ChiSquare", "acceptance_bounds", "chi_square_test", "degrees_of_freedom",
           "nees", "nees_test", "covariance_rank", "rate_interval", "row_statistics", "consistency_table"]

LEVEL = 0.95
RANK_RTOL = 1e-9    # a correlation eigenvalue below this times the largest is the covariance's null space
# A consistency_table row: one point of the sweep grid for one solver and mode.
GROUP = ["solver", "mode", "amplitude", "delay_std_s", "turn_deg", "frequency"]
_STATE_COLUMNS = ("rx", "ry", "vx", "vy")


@dataclass(frozen=True)
class ChiSquare:
    """A chi-square test of ``statistic`` on ``dof`` degrees of freedom (module docstring).

    ``p_value`` is the upper tail ``chi2.sf(statistic, dof)``; ``[lower, upper]`` the acceptance
    region (``lower = 0`` one-sided); ``rejected``: the statistic is outside it. Scalars for a
    scalar input, arrays (broadcast) for arrays; a NaN statistic has a NaN p-value and is not
    rejected.
    """

    statistic: float
    dof: float
    p_value: float
    lower: float
    upper: float
    level: float
    two_sided: bool
    rejected: bool


def _level(level: float) -> float:
    level = float(level)
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    return level


def acceptance_bounds(dof, level: float = LEVEL, two_sided: bool = False):
    """``(lower, upper)``: the acceptance region of the chi-square test on ``dof`` at ``level``."""
    level, dof = _level(level), np.asarray(dof, dtype=float)
    if np.any(dof <= 0):
        raise ValueError(f"dof must be > 0, got {dof!r}")
    if two_sided:
        lower, upper = stats.chi2.ppf((1.0 - level) / 2.0, dof), stats.chi2.ppf((1.0 + level) / 2.0, dof)
    else:
        lower, upper = np.zeros_like(dof), stats.chi2.ppf(level, dof)
    return _out(lower), _out(upper)


def _out(value):
    value = np.asarray(value)
    return value.item() if value.ndim == 0 else value


def chi_square_test(cost, dof, level: float = LEVEL, two_sided: bool = False) -> ChiSquare:
    """Test a final cost ``PI = sum f^2`` (or any chi-square statistic) on ``dof`` degrees of freedom.

    One-sided upper tail by default (the alternative of a mismodelled array: cost too large);
    see the module docstring. ``cost`` and ``dof`` broadcast.
    """
    statistic = np.asarray(cost, dtype=float)
    dof_array = np.asarray(dof, dtype=float)
    lower, upper = acceptance_bounds(dof_array, level, two_sided)
    with np.errstate(invalid="ignore"):
        rejected = (statistic > upper) | (statistic < lower) if two_sided else statistic > upper
    return ChiSquare(statistic=_out(statistic), dof=_out(dof_array), p_value=_out(stats.chi2.sf(statistic, dof_array)),
                     lower=lower, upper=upper, level=float(level), two_sided=bool(two_sided),
                     rejected=_out(np.asarray(rejected, dtype=bool)))


def degrees_of_freedom(problem: Problem, result=None, inequalities: bool = False) -> int:
    """``2N - 4 + m``: the cost's chi-square degrees of freedom (module docstring).

    ``m`` counts the active equality constraints: with ``result`` (a :class:`Result` or a state
    x), the sides its certificate finds active (``Result.kkt.active``, or :func:`certify` at x:
    an equality is active wherever it is finite); without, or where the point cannot be judged,
    the Problem's equality constraints. ``inequalities``: also count the inequality sides active
    at the point (as if they were equalities: right when the bound holds at the truth, e.g.
    ``S_max = S_true``; off by default, a side active by chance does not remove a dof from the
    noise). The constraints' gradients are taken as independent.
    """
    base = 2 * problem.samples - STATE_SIZE
    active = None
    if result is not None:
        kkt = result.kkt if hasattr(result, "kkt") else certify(problem, np.asarray(result, dtype=float))
        active = None if kkt is None else list(kkt.active.values())
    if active is None:
        return base + sum(1 for bound in problem.bounds if bound.is_equality)
    return base + sum(1 for side in active if side == "equality" or (inequalities and side in ("upper", "lower")))


def _whitened(covariance) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(scale, eigenvalues, eigenvectors) of the correlation matrix of ``covariance`` on its range,
    and an orthonormal basis (4, k) of the covariance's own null space (module docstring)."""
    cov = np.asarray(covariance, dtype=float)
    if cov.shape != (STATE_SIZE, STATE_SIZE) or not np.all(np.isfinite(cov)):
        raise ValueError(f"covariance must be a finite {STATE_SIZE} x {STATE_SIZE} matrix, got shape {cov.shape}")
    scale = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    scale = np.where(scale > 0.0, scale, 1.0)
    values, vectors = np.linalg.eigh(0.5 * (cov + cov.T) / np.outer(scale, scale))
    keep = values > RANK_RTOL * max(float(values.max(initial=0.0)), 0.0)
    if not keep.any():
        raise ValueError("covariance is zero: no NEES")
    null = vectors[:, ~keep] / scale[:, None]      # C (D^-1 u) = D R u = 0
    null = np.linalg.qr(null)[0] if null.shape[1] else null
    return scale, values[keep], vectors[:, keep], null


def covariance_rank(covariance) -> int:
    """Rank of ``covariance`` (4, or 3 for the speed-fixed bound): the NEES's degrees of freedom."""
    return int(_whitened(covariance)[1].size)


def nees(x, truth, covariance) -> float | np.ndarray:
    """``(x - truth)^T C^+ (x - truth)`` (module docstring); ``x``, ``truth`` broadcast over leading axes (..., 4)."""
    scale, values, vectors, null = _whitened(covariance)
    error = np.asarray(x, dtype=float) - np.asarray(truth, dtype=float)
    error = error - (error @ null) @ null.T      # off the null space, orthogonally: the Moore-Penrose inverse
    projected = (error / scale) @ vectors
    return _out(np.sum(projected**2 / values, axis=-1))


def nees_test(x, truth, covariance, level: float = LEVEL, two_sided: bool = False) -> ChiSquare:
    """:func:`chi_square_test` of :func:`nees` on ``rank C`` degrees of freedom (4; 3 speed-fixed)."""
    return chi_square_test(nees(x, truth, covariance), covariance_rank(covariance), level, two_sided)


def rate_interval(successes: int, trials: int, level: float = LEVEL) -> tuple[float, float]:
    """Clopper-Pearson interval of a rate ``successes / trials``; ``(nan, nan)`` without trials."""
    if trials <= 0:
        return math.nan, math.nan
    ci = stats.binomtest(int(successes), int(trials)).proportion_ci(confidence_level=_level(level), method="exact")
    return float(ci.low), float(ci.high)


# -- a sweep table ----------------------------------------------------------------------------------
def _scenario_of(table: pd.DataFrame, scenario) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario
    if scenario is not None:
        return load_scenario(scenario)
    names = list(pd.unique(table["scenario"])) if "scenario" in table.columns else []
    if len(names) != 1:
        raise ValueError(f"pass scenario=: the table holds scenarios {names}, not one")
    return load_scenario(names[0])


def _reference(scenario: Scenario, mode: str, first) -> tuple[Problem, np.ndarray, float | None]:
    """(Problem, truth, noise std) of ``mode`` at the grid point of table row ``first`` (module docstring)."""
    noise = float(first["delay_std_s"])
    if scenario.mode_arrays[mode][1] == "true" and scenario.perturbation["random_phase"]:
        seed = point_seed(scenario, int(first["seed"]), int(first["run"]), float(first["frequency"]),
                          float(first["amplitude"]))
    else:
        seed = 0
    turn = float(first["turn_deg"]) if scenario.observer["legs"] else None
    with np.errstate(all="ignore"):
        case = scenario.realize(float(first["frequency"]), float(first["amplitude"]), seed=seed,
                                delay_std_s=noise, turn_deg=turn)
    return case.modes[mode], case.truth, (noise if noise > 0.0 else None)


def _speed_fixed(problem: Problem) -> bool:
    bounds = problem.speed_bounds
    return bounds is not None and bounds[0] == bounds[1]


def _reference_groups(table: pd.DataFrame, scenario: Scenario):
    """The table's rows by the Problem they are referred to (module docstring), as index arrays."""
    keys = ["mode", "frequency", "amplitude", "delay_std_s", "turn_deg"]
    per_run = scenario.perturbation["random_phase"] and "true" in scenario.arrays
    for (mode, *_), rows in table.groupby(keys + (["run"] if per_run else []), sort=False):
        if mode not in scenario.mode_arrays:
            raise ValueError(f"mode {mode!r} of the table is not a mode of scenario {scenario.name!r} "
                             f"({', '.join(scenario.mode_names)}): pass the scenario it was swept from")
        yield mode, rows


def _known_side(x: np.ndarray, mirror: np.ndarray, problem: Problem) -> np.ndarray:
    """Estimates (n, 4) on the contact's known side: the rows flagged mirror reflected back, as the errors are."""
    x = x.copy()
    for k in np.flatnonzero(mirror & np.all(np.isfinite(x), axis=1)):
        x[k] = known_side_state(x[k], problem)
    return x


def row_statistics(table: pd.DataFrame, scenario: Scenario | str | None = None, level: float = LEVEL) -> pd.DataFrame:
    """Per row of a sweep table: the cost test and the NEES (module docstring), on the table's index.

    Columns: ``solved`` (success and a finite cost), ``dof``, ``weight_std_s`` (the Problem's
    sigma, s), ``cost_dof`` (PI / dof), ``p_value``, ``rejected``, ``nees``, ``nees_dof``,
    ``nees_rejected``, ``speed_error`` (``|err_speed| / true_speed``), ``range_error``
    (``|err_range| / true_range``). ``scenario``: the one the table was swept from (default the
    built-in named in its ``scenario`` column).
    """
    scenario = _scenario_of(table, scenario)
    floats = ["dof", "weight_std_s", "cost_dof", "p_value", "nees", "nees_dof"]
    out = pd.DataFrame({name: np.nan for name in floats}, index=table.index)
    out["rejected"] = out["nees_rejected"] = False
    cost = table["cost"].to_numpy(dtype=float)
    out["solved"] = table["success"].to_numpy(dtype=bool) & np.isfinite(cost)
    for mode, rows in _reference_groups(table, scenario):
        problem, truth, noise = _reference(scenario, mode, rows.iloc[0])
        dof = degrees_of_freedom(problem)
        test = chi_square_test(rows["cost"].to_numpy(dtype=float), dof, level)
        out.loc[rows.index, ["dof", "weight_std_s"]] = dof, problem.sigma
        out.loc[rows.index, "cost_dof"] = test.statistic / dof
        out.loc[rows.index, "p_value"] = test.p_value
        out.loc[rows.index, "rejected"] = test.rejected
        if noise is None:
            continue
        covariance = crlb(problem, truth, speed_fixed=_speed_fixed(problem), noise_std=noise)
        x = _known_side(rows[[f"x_{s}" for s in _STATE_COLUMNS]].to_numpy(dtype=float),
                        rows["mirror"].to_numpy(dtype=bool), problem)
        error = nees_test(x, rows[[f"true_{s}" for s in _STATE_COLUMNS]].to_numpy(dtype=float), covariance, level)
        out.loc[rows.index, ["nees", "nees_dof"]] = np.column_stack([np.atleast_1d(error.statistic),
                                                                     np.full(len(rows), error.dof)])
        out.loc[rows.index, "nees_rejected"] = error.rejected
    with np.errstate(invalid="ignore", divide="ignore"):
        for name in ("speed", "range"):
            out[f"{name}_error"] = (np.abs(table[f"err_{name}"].to_numpy(dtype=float))
                                    / table[f"true_{name}"].to_numpy(dtype=float))
    return out


def _summary(rows: pd.DataFrame, level: float) -> dict:
    """One consistency_table row from the :func:`row_statistics` of one grid point's solved rows."""
    solved = rows[rows["solved"]]
    n, k = len(solved), int(solved["rejected"].sum())
    with_nees = solved[np.isfinite(solved["nees"].to_numpy(dtype=float))]
    m, j = len(with_nees), int(with_nees["nees_rejected"].sum())
    dof = float(rows["dof"].iloc[0])
    median = (lambda c: float(np.median(solved[c])) if n else math.nan)  # noqa: E731
    quantile = (lambda c, q: float(np.quantile(solved[c], q)) if n else math.nan)  # noqa: E731
    nees_dof = float(with_nees["nees_dof"].iloc[0]) if m else math.nan
    return {
        "weight_std_s": float(rows["weight_std_s"].iloc[0]), "runs": len(rows), "solved": n, "dof": dof,
        "bound_dof": float(acceptance_bounds(dof, level)[1]) / dof,
        "cost_dof_median": median("cost_dof"), "cost_dof_q25": quantile("cost_dof", 0.25),
        "cost_dof_q75": quantile("cost_dof", 0.75),
        "rejection_rate": k / n if n else math.nan, **dict(zip(("rejection_low", "rejection_high"),
                                                               rate_interval(k, n, level))),
        "nees_dof": nees_dof, "nees_median": float(np.median(with_nees["nees"])) if m else math.nan,
        "nees_above": j / m if m else math.nan, **dict(zip(("nees_above_low", "nees_above_high"),
                                                           rate_interval(j, m, level))),
        "speed_error": median("speed_error"), "range_error": median("range_error"),
    }


def consistency_table(table: pd.DataFrame, scenario: Scenario | str | None = None, level: float = LEVEL
                      ) -> pd.DataFrame:
    """Per (solver, mode, amplitude, noise level, turn, f_n) of a sweep table: can the cost tell?

    Columns (besides :data:`GROUP`): ``weight_std_s``, ``runs``, ``solved``, ``dof``,
    ``bound_dof`` (the acceptance bound over dof), ``cost_dof_median``/``_q25``/``_q75`` (PI /
    dof), ``rejection_rate`` of the cost test with its ``level`` Clopper-Pearson interval
    ``rejection_low``/``_high``, ``nees_dof`` (4, or 3 speed-fixed), ``nees_median``,
    ``nees_above`` (the share of NEES above its bound, with ``nees_above_low``/``_high``), and
    the medians ``speed_error`` (``|S_hat - S_true| / S_true``) and ``range_error`` (``|R_hat -
    R_true| / R_true``). Failed rows are left out (``solved`` counts the rest). Rows in the
    table's solver and mode order, then by amplitude, noise level, turn and f_n.
    """
    level = _level(level)
    per_row = pd.concat([table[GROUP], row_statistics(table, scenario, level)], axis=1)
    out = pd.DataFrame([{**dict(zip(GROUP, key)), **_summary(rows, level)}
                        for key, rows in per_row.groupby(GROUP, sort=False)])
    if out.empty:
        return out
    rank = {c: {v: i for i, v in enumerate(pd.unique(table[c]))} for c in ("solver", "mode")}
    order = out.assign(_solver=out["solver"].map(rank["solver"]), _mode=out["mode"].map(rank["mode"]))
    order = order.sort_values(["_solver", "_mode", *GROUP[2:]], kind="stable").index
    return out.loc[order].reset_index(drop=True)
