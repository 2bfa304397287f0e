"""``benchmark.md`` and its figures: one section per test set, one table and four figures per preset.

Per (set, preset): the metrics table (:func:`~constrained_tma.study.bench_summary.summary`),
the performance profiles of CPU time and of iterations and the data profile of CPU time
(a problem counts solved where the solver reached the reference), and the convergence curves
(cost gap to the best known cost, and violation, against iteration and time). The header
records the environment (CPU, cores, versions), the command's settings and the repeats; each set
its size, digest and how long its reference took.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .. import solvers as registry
from ..figures.profiles import convergence_figure, data_profile_figure, performance_profile_figure
from ..study.bench_summary import REACHED_RTOL, hard_problems, scored, summary
from ..study.benchmark import REFERENCE_STARTS
from ..study.comparison import COST_FLOOR, TIME_SHIFT_MS
from ..study.presets import PRESETS
from ..study.profiles import ITERATION_FLOOR, convergence_summary, data_profile, performance_profile, solved_matrix
from .markdown import markdown_table
from .report import environment

__all__ = ["SetResult", "write_benchmark_report"]

COLUMNS = {"solver": "solver", "problems": "problems", "success": "success", "reached": "reached ref",
           "worse_minimum": "worse minimum", "beat_reference": "beat ref", "sgm_cpu_ms": "SGM CPU ms",
           "sgm_wall_ms": "SGM wall ms", "sgm_iterations": "SGM iterations",
           "stationarity_median": "stationarity (median)",
           "stationarity_max": "stationarity (max)", "violation_max": "violation (max)",
           "range_err_over_crb": "|range err| / CRB std", "speed_err_over_crb": "|speed err| / CRB std"}


@dataclass
class SetResult:
    """What ``ctma benchmark`` computed for one test set."""

    testset: object
    table: pd.DataFrame
    reference: pd.DataFrame
    curves: pd.DataFrame
    seconds: dict = field(default_factory=dict)    # phase -> wall seconds of this run


def _ordered(profiles: dict) -> dict:
    rank = {name: i for i, name in enumerate(registry.names())}
    return dict(sorted(profiles.items(), key=lambda item: rank.get(item[0], len(rank))))


def _gaps(curves: pd.DataFrame, rows: pd.DataFrame) -> pd.DataFrame:
    best = rows.drop_duplicates("problem").set_index("problem")["best_cost"]
    ref = curves["problem"].map(best)
    return curves.assign(gap=(curves["cost"] - ref) / np.maximum(ref.abs(), COST_FLOOR))


def _figures(result: SetResult, rows: pd.DataFrame, preset: str, out_dir: Path, fmt: str) -> list[tuple[str, Path]]:
    name = result.testset.name
    at = rows[rows["preset"] == preset]
    cpu = solved_matrix(at, "cpu_s", solved_column="reached")
    iterations = solved_matrix(at, "iterations", solved_column="reached")
    title = f"set {name!r} ({len(cpu)} problems), preset {preset}: solved = reached the reference (gap <= " \
            f"{REACHED_RTOL:g})"
    figures = [
        ("performance profile, CPU time", performance_profile_figure(
            _ordered(performance_profile(cpu)), "CPU time", title)),
        ("performance profile, iterations", performance_profile_figure(
            _ordered(performance_profile(iterations, floor=ITERATION_FLOOR)), "iterations", title)),
        ("data profile, CPU time", data_profile_figure(_ordered(data_profile(cpu)), "CPU time budget per problem (s)",
                                                       title)),
    ]
    curves = result.curves[result.curves["preset"] == preset]
    if len(curves):
        curves = _gaps(curves, at)
        by_time = convergence_summary(curves, x="time")
        figures.append(("convergence", convergence_figure(
            convergence_summary(curves), by_time if len(by_time) else None,
            f"set {name!r}, preset {preset}: {curves['problem'].nunique()} problems, median and 25-75 % band")))
    paths = []
    for label, fig in figures:
        stem = label.replace(", ", "_").replace(" ", "_")
        path = out_dir / f"{stem}_{name}_{preset}.{fmt}"
        fig.savefig(path)
        paths.append((label, path))
    return paths


def _set_section(result: SetResult, out_dir: Path, fmt: str) -> list[str]:
    testset, reference = result.testset, result.reference
    rows = scored(result.table, reference)
    several = int((reference["ref_minima"] > 1).sum())
    lines = [f"## Set `{testset.name}` (version {testset.version}, digest `{testset.digest}`)", "",
             f"{testset.description}. {len(testset.problems)} problems; reference: the best success over "
             f"{', '.join(sorted(set(reference['ref_solver']) - {''}))} with {REFERENCE_STARTS} starts each "
             f"({reference['ref_time_s'].sum():.1f} s of solver time to compute, cached in "
             f"`reference_{testset.name}.parquet`); {several} problems have more than one distinct minimum, "
             f"{int((reference['ref_successes'] == 0).sum())} none that any solver reached. Hard problems "
             f"(some applicable solver did not reach the reference): {len(hard_problems(rows))}.", ""]
    if result.seconds:
        lines += ["This run: " + ", ".join(f"{k} {v:.1f} s" for k, v in result.seconds.items()) + ".", ""]
    for preset in pd.unique(rows["preset"]):
        table = summary(rows[rows["preset"] == preset])
        rank = {name: i for i, name in enumerate(registry.names())}
        table = table.sort_values("solver", key=lambda s: s.map(rank)).drop(columns="preset")
        seconds = rows[rows["preset"] == preset].groupby("solver")["wall_s"].sum()
        table.insert(2, "wall s (all)", table["solver"].map(seconds))
        lines += [f"### Preset `{preset}`", "", markdown_table(table.rename(columns=COLUMNS)), ""]
        for label, path in _figures(result, rows, preset, out_dir, fmt):
            lines += [f"![{label}]({path.name})", ""]
    return lines


def _presets_table() -> str:
    solvers = registry.names()
    cells = {preset: [", ".join(f"{k}={v:g}" for k, v in PRESETS[preset].get(s, {}).items()) or "defaults"
                      for s in solvers] for preset in PRESETS}
    return markdown_table(pd.DataFrame({"solver": solvers, **cells}))


def write_benchmark_report(results: list[SetResult], out_dir, *, settings: dict, fmt: str = "png") -> Path:
    """Write ``benchmark.md`` (module docstring) and its figures into ``out_dir``; its path."""
    out_dir = Path(out_dir)
    env = environment()
    lines = ["# Benchmark", "", "How to read it: docs/benchmark.md. Success is the solver's SUCCESS; *reached ref*: "
             f"a success within {REACHED_RTOL:g} (relative) of the best known cost; *worse minimum*: the share of "
             "successes that did not reach it; *beat ref*: rows below the reference (then the best known). SGM: "
             f"shifted geometric mean (time shift {TIME_SHIFT_MS:g} ms, iterations 1). Stationarity: the KKT "
             "certificate's (docs/solvers.md). Errors over the Cramer-Rao std at the truth, the weighting std's.",
             "", "## Environment", "", markdown_table(pd.DataFrame({"": list(env), "value": list(env.values())})), "",
             "## Settings", "", markdown_table(pd.DataFrame({"": list(settings),
                                                              "value": [str(v) for v in settings.values()]})), "",
             "Presets (docs/benchmark.md; `default` is each solver's defaults):", "", _presets_table(), ""]
    for result in results:
        lines += _set_section(result, out_dir, fmt)
    path = out_dir / "benchmark.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
