"""The comparison report (report.md): environment, the paper's claims with verdicts, per-scenario
solver tables, Monte Carlo intervals, figure links.

Statistics come from the long sweep table (one row per scenario, solver, mode, frequency,
amplitude, noise level and run). Each scenario's section opens with its modes and the
constraints each one puts on the estimate (the table's ``constraints`` column: speed, course,
range, bearing bounds, the known side, in absolute units), whatever the mix. Failed rows
(``success`` False) count towards the success rate and are listed by status; every other
statistic is over the successful rows only.

For a scenario without mismodelling (perturbation model ``"none"``, e.g. the built-in ``crlb``)
the report adds the efficiency of each solver and mode against the Cramer-Rao bound per noise
level (:func:`constrained_tma.analysis.theory.efficiency`), with the bounds themselves.
"""

from __future__ import annotations

import datetime
import os
import platform
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import pandas as pd

from ..analysis import theory
from ..figures.registry import FIGURES, RATIO_FIGURE, ratio_stem
from ..figures.studies import study_of
from ..metrics import PARAMETERS
from ..model.certificate import SADDLE_RTOL
from ..scenario import UNCONSTRAINED, Scenario
from ..study.comparison import COST_FLOOR, COST_GAP_TOL, TIME_SHIFT_MS, cost_gaps, shifted_geometric_mean
from .markdown import MISSING, markdown_table
from .sections import claims_section, monte_carlo_section, starts_section
from .studies import study_section

__all__ = ["mode_constraints", "modes_table", "summarize", "failures", "efficiency_tables", "environment",
           "write_report"]

UNITS = {"range": "L", "bearing": "deg", "speed": "L/s", "course": "deg"}
LIBRARIES = ("numpy", "scipy", "casadi", "qpsolvers", "clarabel", "cvxpy", "matplotlib", "pandas")
VIOLATION = "max violation (scaled)"  # violation over each constraint's scale, dimensionless
NO_BOUND = "-"  # an efficiency whose bound is zero (the speed under the speed-fixed bound)


def _ordered_groups(table: pd.DataFrame):
    """(solver, mode, rows) in table order of solvers, unconstrained first within a solver."""
    modes = sorted(pd.unique(table["mode"]), key=lambda m: m != UNCONSTRAINED)
    for solver in pd.unique(table["solver"]):
        for mode in modes:
            rows = table[(table["solver"] == solver) & (table["mode"] == mode)]
            if not rows.empty:
                yield solver, mode, rows


def mode_constraints(rows: pd.DataFrame) -> str:
    """A mode's constraints as the table describes them (``constraints``, its first non-empty
    value); ``"none"`` for a mode without any, ``MISSING`` for a table without the column."""
    if "constraints" not in rows.columns:
        return MISSING
    texts = [t for t in pd.unique(rows["constraints"].dropna()) if t]
    return "; ".join(texts) if texts else "none"


def modes_table(table: pd.DataFrame) -> pd.DataFrame:
    """One row per mode (unconstrained first): its constraints (:func:`mode_constraints`)."""
    modes = sorted(pd.unique(table["mode"]), key=lambda m: m != UNCONSTRAINED)
    return pd.DataFrame({"mode": modes, "constraints": [mode_constraints(table[table["mode"] == m]) for m in modes]})


def summarize(table: pd.DataFrame) -> pd.DataFrame:
    """One row per (solver, mode) of one scenario's table; columns carry their units."""
    gaps = cost_gaps(table)
    out = []
    for solver, mode, rows in _ordered_groups(table):
        ok = rows[rows["success"].astype(bool)]
        gap = gaps.loc[ok.index]
        times_ms = ok["solve_time"].to_numpy(dtype=float) * 1e3
        line = {
            "solver": solver, "mode": mode, "constraints": mode_constraints(rows), "tasks": len(rows),
            "succeeded": len(ok),
            "success (%)": 100.0 * len(ok) / len(rows),
            "median time (ms)": float(np.median(times_ms)) if len(ok) else float("nan"),
            f"SGM time (ms, shift {TIME_SHIFT_MS:g})": shifted_geometric_mean(times_ms, TIME_SHIFT_MS),
            "median iterations": float(ok["iterations"].median()),
            "median evaluations": float(ok["evaluations"].median()),
            VIOLATION: float(ok["max_violation"].max()),
        }
        for p in PARAMETERS:
            line[f"RMS {p} ({UNITS[p]})"] = float(np.sqrt((ok[f"err_{p}"] ** 2).mean()))
        line["max cost gap"] = float(gap.max())
        line[f"gaps > {COST_GAP_TOL:g}"] = int((gap > COST_GAP_TOL).sum())
        line["mirrors"] = int(ok["mirror"].astype(bool).sum())
        out.append(line)
    return pd.DataFrame(out)


STATIONARY = 1e-6      # the certificate's stationarity a success is expected to reach (issue 21)


def certificates(table: pd.DataFrame) -> pd.DataFrame:
    """Per (solver, mode), the KKT certificates of the successful rows (``kkt_*``,
    :mod:`constrained_tma.model.certificate`) and the share at a worse minimum than another solver's."""
    gaps = cost_gaps(table)
    out = []
    for solver, mode, rows in _ordered_groups(table):
        ok = rows[rows["success"].astype(bool)]
        stationarity = ok.get("kkt_stationarity", pd.Series(np.nan, index=ok.index)).astype(float)
        curvature = ok.get("kkt_curvature", pd.Series(np.nan, index=ok.index)).astype(float)
        wrong = ok.get("kkt_wrong_sign", pd.Series(np.nan, index=ok.index)).astype(float)
        out.append({
            "solver": solver, "mode": mode, "succeeded": len(ok),
            "median stationarity": float(stationarity.median()), "max stationarity": float(stationarity.max()),
            f"stationarity > {STATIONARY:g}": int((stationarity > STATIONARY).sum()),
            "not judged": int(stationarity.isna().sum()),
            "max wrong sign": float(wrong.max()), "saddles": int((curvature < -SADDLE_RTOL).sum()),
            f"worse minimum (%, gap > {COST_GAP_TOL:g})":
                100.0 * float((gaps.loc[ok.index] > COST_GAP_TOL).mean()) if len(ok) else float("nan"),
        })
    return pd.DataFrame(out)


def failures(table: pd.DataFrame) -> pd.DataFrame:
    """Failed rows counted by solver, mode and status."""
    failed = table[~table["success"].astype(bool)]
    counts = failed.groupby(["solver", "mode", "status"], sort=False).size()
    return counts.rename("rows").reset_index()


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment() -> dict[str, str]:
    """Where the numbers were measured: CPU, cores, Python, library versions, date (UTC)."""
    env = {
        "date (UTC)": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S"),
        "CPU": _cpu_model(),
        "cores": str(os.cpu_count()),
        "platform": platform.platform(),
        "Python": sys.version.split()[0],
    }
    for name in ("constrained-tma", *LIBRARIES):
        try:
            env[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            env[name] = "not installed"
    return env


def _figure_groups(figure_paths, scenarios=()) -> dict[str, list[tuple[str, Path]]]:
    """Figure paths grouped by the scenario of their figure key (file ``fig6a_<solver>.png``
    belongs to fig6; a generic ratio figure ``ratio_<scenario>_...`` to that one of
    ``scenarios``); unknown names under ``""``."""
    groups: dict[str, list[tuple[str, Path]]] = {}
    ratio_prefixes = sorted(((ratio_stem(name, "", "")[:-1], name) for name in scenarios), reverse=True)
    for path in map(Path, figure_paths):
        key = next((k for k in FIGURES if path.stem == k or path.stem.startswith(f"{k}_")), None)
        scenario = study_of(path.stem) or (FIGURES[key][0] if key else "")
        if path.stem.startswith(f"{RATIO_FIGURE}_"):  # the longest scenario name that prefixes it
            scenario = next((name for prefix, name in ratio_prefixes if path.stem.startswith(prefix)), "")
        groups.setdefault(scenario, []).append((path.stem, path))
    return groups


def _figure_links(items, out_dir: Path) -> list[str]:
    lines = []
    for stem, path in items:
        link = Path(os.path.relpath(Path(path).resolve(), out_dir.resolve())).as_posix()
        lines.append(f"- [{stem}]({link})" if path.suffix == ".pdf" else f"- {stem}: ![{stem}]({link})")
    return lines


def _grid_text(values) -> str:
    values = np.sort(pd.unique(values))
    return f"{len(values)} ({values[0]:g} .. {values[-1]:g})" if len(values) > 1 else f"{values[0]:g}"


def efficiency_tables(table: pd.DataFrame, scenario: Scenario) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The report's efficiency table (RMSE / Cramer-Rao std per solver, mode, noise level and
    parameter, :func:`constrained_tma.analysis.theory.efficiency`) and the bounds it divides by."""
    eff = theory.efficiency(table, scenario)
    if eff.empty:
        return eff, eff
    shown = eff.rename(columns={"delay_std_s": "delay std (s)", "mirrors": "mirrors left out"})
    columns = ["solver", "mode", "bound", "delay std (s)", "runs", "mirrors left out", *PARAMETERS,
               theory.SPEED_SECOND_ORDER]
    stds = theory.crlb_std_table(scenario, sorted(eff["delay_std_s"].unique())).reset_index()
    stds = stds.rename(columns={"delay_std_s": "delay std (s)", theory.SPEED_SECOND_ORDER: "speed RMSE, 2nd order (L/s)",
                                **{p: f"{p} ({UNITS[p]})" for p in PARAMETERS}})
    return shown[columns], stds


EFFICIENCY_NOTES = [
    "- efficiency: Monte Carlo RMSE (successful rows, mirror solutions left out) over the Cramér-Rao std "
    "at the truth, for the row's noise level; the equality mode (S_min = S_max = S_true) against the "
    "speed-fixed bound (Stoica and Ng 1998), the unconstrained and inequality modes against the "
    "unconstrained bound (a bound inactive at the truth changes nothing asymptotically). 1: efficient; "
    f"`{NO_BOUND}`: the speed under the speed-fixed bound (zero error, zero bound).",
    "- the stds are first order (`polar_std`): the speed's std misses the course spread, which adds about "
    "S s_c²/2 (s_c the course std in rad) to |v_hat| at second order, so the first-order speed efficiency "
    f"grows with the noise; `{theory.SPEED_SECOND_ORDER}` divides the speed RMSE by the second-order "
    "prediction sqrt(s_S² + 3 (S s_c²/2)²) instead. Below 1 the first-order bound no longer describes the "
    "estimator (outside the linear regime, e.g. the equality estimate on the curved speed circle), "
    "not an estimator better than efficient.",
]


def _efficiency_section(table: pd.DataFrame, scenario: Scenario) -> list[str]:
    eff, stds = efficiency_tables(table, scenario)
    if eff.empty:
        return []
    return ["### Efficiency against the Cramér-Rao bound", "", *EFFICIENCY_NOTES, "",
            markdown_table(eff, missing=NO_BOUND), "", "Cramér-Rao standard deviations at the truth:", "",
            markdown_table(stds), ""]


def _report_scenario(name: str, table: pd.DataFrame, scenarios: dict) -> Scenario | None:
    """The scenario of an efficiency section: ``scenarios[name]``, else the built-in of that name if
    it describes the table; only a straight array (perturbation model ``"none"``) qualifies."""
    scenario = scenarios.get(name) or theory.builtin(name)
    if scenario is None or scenario.perturbation["model"] != "none":
        return None
    return scenario if name in scenarios or theory.describes(scenario, table) else None


# Studies whose own section gives their Monte Carlo statistics (report/studies.py): no figure 8-9
# interval table for them.
OWN_STATISTICS = frozenset({"wrong_prior", "noise_mismodel", "consistency"})


def _scenario_section(name: str, table: pd.DataFrame, scenario: Scenario | None = None) -> list[str]:
    """A scenario's section of the report but its figure links."""
    summary = summarize(table)
    failed = failures(table)
    split = summary.columns.get_loc(f"RMS {PARAMETERS[0]} ({UNITS[PARAMETERS[0]]})")
    reliability = [c for c in summary.columns[:split] if c != "constraints"]  # in the modes table instead
    accuracy = ["solver", "mode", *summary.columns[split:]]
    lines = [f"## Scenario `{name}`", "",
             f"- rows: {len(table)}; solvers: {', '.join(pd.unique(table['solver']))}; "
             f"modes: {', '.join(sorted(pd.unique(table['mode']), key=lambda m: m != UNCONSTRAINED))}",
             f"- frequencies f_n: {_grid_text(table['frequency'])}; amplitudes: {_grid_text(table['amplitude'])}; "
             f"runs: {table['run'].nunique()}",
             f"- failed rows: {int(failed['rows'].sum())} of {len(table)}, excluded from every statistic but the "
             "success rate", "", "Modes and their constraints (absolute bounds at the scenario's truth):", "",
             markdown_table(modes_table(table)), ""]
    if not failed.empty:
        lines += ["Failures by status:", "", markdown_table(failed), ""]
    lines += ["### Reliability and effort (successful rows)", "", markdown_table(summary[reliability]), "",
              "### Accuracy (successful rows)", "", markdown_table(summary[accuracy]), "",
              "### Optimality certificates (successful rows)", "", markdown_table(certificates(table)), ""]
    if scenario is not None:
        lines += _efficiency_section(table, scenario)
    if name not in OWN_STATISTICS:
        lines += monte_carlo_section(table)
    return lines


def write_report(tables: dict[str, pd.DataFrame], out_dir, figure_paths=(),
                 scenarios: dict[str, Scenario] | None = None, starts: dict[str, pd.DataFrame] | None = None) -> Path:
    """Write ``out_dir/report.md`` for the sweep tables keyed by scenario name; link the figures
    (paths made relative to ``out_dir``; ``figure_paths`` may be a callable returning them, called
    once everything else is computed). The tables of the paper's scenarios (``fig4`` ...
    ``fig8``) give the "Paper claims" section (:mod:`constrained_tma.claims.evaluate`); a table with
    several runs per grid point gets the Monte Carlo intervals; a table of a straight-array
    scenario gets an efficiency section, its bounds computed from ``scenarios[name]`` (default:
    the built-in scenario of that name, if it describes the table); ``starts[name]``, a sweep of
    some of the table's tasks with several starts, gives the section "Local minima and starts"
    (:func:`~constrained_tma.report.sections.starts_section`). Returns the report's path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    env = environment()
    lines = ["# constrained-tma: solver comparison", "", "## Environment", "",
             markdown_table(pd.DataFrame({"item": list(env), "value": list(env.values())})), "",
             "## Definitions", "",
             "- success (%): share of the rows (tasks) whose Result succeeded; failed rows are excluded "
             "from every other statistic and counted by status.",
             f"- times in ms (wall time around the solver); SGM: shifted geometric mean "
             f"exp(mean(ln(t + s))) - s with shift s = {TIME_SHIFT_MS:g} ms.",
             "- RMS error: sqrt(mean(err^2)) of the signed errors, range in L, bearing in deg, speed in L/s, "
             "course in deg.",
             "- cost gap: (cost - c_min) / max(c_min, "
             f"{COST_FLOOR:g}), c_min the least cost of any successful solver on the same task (scenario, "
             f"mode, frequency, amplitude, noise level and run); `gaps > {COST_GAP_TOL:g}` counts tasks where the "
             "solver most likely stopped in another local minimum (0 by definition when only one solver ran).",
             "- mirrors: successful estimates on the other side of the array axis than the contact.",
             "- constraints: each mode's bounds on the estimate (eq. 4.8) in absolute units, from the "
             "scenario's settings relative to the truth (speed, course, range and bearing at a sample time, "
             "the known side of the array); `none` for the unconstrained mode.",
             f"- {VIOLATION}: largest violation of any of the mode's constraints over that constraint's scale "
             "(dimensionless: speed over S_max, range over its largest bound, angles over 1 deg; "
             "`constrained_tma.model.constraints`); 0 for the unconstrained mode.",
             "- optimality certificates (`constrained_tma.model.certificate`, docs/solvers.md): stationarity "
             "max_j |(J^T f + sum nu_i grad q_i)_j| / (|J_j| max(1, |f|)) with the solver's multipliers or "
             "least-squares ones over the active sides; wrong sign: the largest multiplier of the wrong sign "
             "on the same scale; saddles: a negative curvature of the Lagrangian on the active bounds' "
             f"tangent space; worse minimum: the share of successes with a cost gap above {COST_GAP_TOL:g}.", ""]
    lines += claims_section(tables, scenarios)
    sections = {name: _scenario_section(name, table, _report_scenario(name, table, scenarios or {}))
                + starts_section(table, (starts or {}).get(name)) + study_section(name, table)
                for name, table in tables.items()}
    # The figures are linked last: ``figure_paths`` may be a callable that waits for them to be
    # drawn (``ctma reproduce`` computes the report while its workers draw).
    groups = _figure_groups(figure_paths() if callable(figure_paths) else figure_paths, tables)
    for name, section in sections.items():
        figures = groups.pop(name, [])
        lines += section + (["### Figures", "", *_figure_links(figures, out_dir), ""] if figures else [])
    leftover = [item for items in groups.values() for item in items]
    if leftover:
        lines += ["## Other figures", "", *_figure_links(leftover, out_dir), ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    return path
