"""Convergence curves of the benchmark: cost above the reference and violation against iteration and time.

For a sample of a test set's problems (:func:`curve_sample`: evenly spread over the set), each
solver solves each problem once with ``record=True`` (``docs/solvers.md``, "Recording the
iterates"): its history gives the iterates x_k and, for the Python loops, the clock at each.
The compiled Gauss-Newton loop reads no clock; its curve is timed as benchopt times a solver
that cannot be stopped from outside: rerun with ``max_iterations = k`` for each k, the time of
iterate k being that run's ``solve_time`` (the front door's clock around the solver, as the
other solvers' in-loop clocks start at their ``run``), made non-decreasing (a running maximum:
the run to k + 1 contains the run to k, so an inversion is the clock's noise). The cost and violation of each x_k are
the Problem's (``problem.cost``, ``problem.max_violation``): one formula for every solver.
The gap to the reference is taken later (:mod:`constrained_tma.study.bench_summary`).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .. import solvers as registry
from ..dispatch import solve
from .benchmark import TaskBatch, applicable_reason, problem_batches, realize_problem
from .executors import Executor, SerialExecutor, drive
from .presets import preset_options
from .testsets import TestSet

__all__ = ["CURVE_COLUMNS", "CURVE_PROBLEMS", "curve_sample", "curves"]

CURVE_PROBLEMS = 24
CURVE_COLUMNS = ("set", "problem", "solver", "preset", "iteration", "time", "cost", "violation")


def curve_sample(testset: TestSet, count: int = CURVE_PROBLEMS) -> TestSet:
    """``count`` problems spread evenly over the set (all of them when it has fewer)."""
    problems = testset.problems
    if count >= len(problems):
        return testset
    picks = np.unique(np.linspace(0, len(problems) - 1, count).round().astype(int))
    return testset.subset([problems[i].id for i in picks])


def _times(problem, solver: str, options: dict, history: dict) -> np.ndarray:
    """The history's clock, or (compiled code: NaN) each iterate's time by a rerun to it."""
    times = np.asarray(history["time"], dtype=float)
    if np.all(np.isfinite(times)):
        return times
    out = np.zeros(len(times))
    for k in range(1, len(times)):
        out[k] = solve(problem, solver, **{**options, "max_iterations": k}).solve_time
    return np.maximum.accumulate(out)     # a run to k + 1 contains the run to k: an inversion is the clock's noise


def _point(problem, x) -> tuple[float, float]:
    if not np.all(np.isfinite(x)):
        return math.nan, math.nan
    with np.errstate(all="ignore"):
        return float(problem.cost(x)), float(problem.max_violation(x))


def _curve_rows(batch: TaskBatch) -> list[dict]:
    """The curves of a batch's problems: one row per (problem, preset, solver, iterate)."""
    rows = []
    for spec in batch.testset.problems:
        problem, _, why = realize_problem(batch.testset, spec)
        for preset in batch.presets:
            for solver in batch.solvers:
                options = batch.options[preset][solver]
                if why or applicable_reason(problem, solver, options):
                    continue
                solve(problem, solver, **options)    # warm: the first solve of a shape builds what it needs
                result = solve(problem, solver, record=True, **options)
                history = result.extras.get("history")
                if history is None:
                    continue
                times = _times(problem, solver, options, history)
                for k, (x, t) in enumerate(zip(history["x"], times)):
                    cost, violation = _point(problem, x)
                    rows.append({"set": batch.testset.name, "problem": spec.id, "solver": solver, "preset": preset,
                                 "iteration": k, "time": float(t), "cost": cost, "violation": violation})
    return rows


def curves(testset: TestSet, solvers, presets=("default",), *, overrides: dict | None = None,
           count: int = CURVE_PROBLEMS, executor: Executor | None = None, progress: bool | None = None) -> pd.DataFrame:
    """The convergence curves (module docstring) of ``count`` problems of ``testset``."""
    solvers, presets = tuple(solvers), tuple(presets)
    options = {preset: preset_options(preset, solvers, overrides) for preset in presets}
    sample = curve_sample(testset, count)
    executor = executor or SerialExecutor()
    rows: list[dict] = []

    def make(part):
        return TaskBatch(part, solvers, presets, options, 1)

    batches = problem_batches(sample, make, executor.workers)
    drive(executor, _curve_rows, batches, rows.extend, total=len(batches), initial=0, desc=f"{testset.name} curves",
          progress=progress, count=lambda _: 1, unit="batch")
    frame = pd.DataFrame(rows, columns=list(CURVE_COLUMNS))
    rank = {name: i for i, name in enumerate(registry.names())}
    frame["_rank"] = frame["solver"].map(rank)
    frame = frame.sort_values(["preset", "_rank", "problem", "iteration"], kind="stable")
    return frame.drop(columns="_rank").reset_index(drop=True)
