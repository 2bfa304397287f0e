"""The benchmark: a test set's problems across solvers at a settings preset, against a reference.

``run_benchmark`` solves every (problem, solver, preset, repeat) of a test set
(:mod:`constrained_tma.study.testsets`) by the public call, ``ctma.solve(problem, solver,
**options)`` (its overhead included: what a user runs), and keeps one row per task in a
resumable store (:class:`~constrained_tma.study.storage.TableStore` keyed by
:data:`BENCH_KEY`): an interrupt loses at most the batches in flight, a rerun solves only what
is missing, and a finished table reruns in seconds.

Timing: ``wall_s`` (``time.perf_counter``) and ``cpu_s`` (``time.process_time``, this process's
CPU) around the call. One-off costs are not a solve's: each worker solves a problem shape
(solver, options, samples, constraint kinds) once untimed before timing it (numba's compiled
loop is loaded, IPOPT's NLP built), as a user who solves more than one problem pays them once.
``repeat`` runs the same task again (``--repeats``): the summaries take the median time.
``starts`` (``--starts K``) solves every task from K starts (``ctma.solve(..., starts=K)``: the
best of them, its time that of all); a table holds one K (it is in the store's provenance).

A solver that refuses a problem (``Solver.check``: scipy-lsq and any constraint) is *not
applicable* there: its row says so (``applicable`` False) and the profiles leave it out of that
problem, not as a failure.

The reference (:func:`reference`): per problem, the best success (least cost) over every
installed solver, each at its defaults with :data:`REFERENCE_STARTS` starts, its certificate and
the distinct minima found; in its own store (``reference_<set>.parquet``, keyed by set and
problem, its provenance naming the set's digest), so it is computed once per set version.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .. import solvers as registry
from ..analysis.bounds import crlb_std
from ..dispatch import DISTINCT_RTOL, distinct_minima, solve
from ..metrics import PARAMETERS
from ..model.certificate import MEASURES
from ..numerics.failures import NUMERICAL_FAILURES, PROGRAMMING_ERRORS
from .executors import Executor, SerialExecutor, drive
from .presets import PRESETS, preset_options
from .rows import geometry_columns, outcome_columns
from .storage import TableStore
from .testsets import TestSet

__all__ = ["BENCH_KEY", "REFERENCE_KEY", "REFERENCE_STARTS", "TaskBatch", "applicable_reason", "bench_frame",
           "problem_batches", "realize_problem", "reference", "reference_frame", "run_benchmark"]

BENCH_KEY = ("set", "problem", "solver", "preset", "repeat")
REFERENCE_KEY = ("set", "problem")
REFERENCE_STARTS = 5
BENCH_TABLE = "benchmark-1"
REFERENCE_TABLE = "reference-1"
PROBLEMS_PER_BATCH = 8
_KKT = tuple(f"kkt_{m}" for m in MEASURES)
_CRB = tuple(f"crb_{p}" for p in PARAMETERS)
_STATE = tuple(f"x_{s}" for s in ("rx", "ry", "vx", "vy"))
_ERR = tuple(f"err_{p}" for p in PARAMETERS)
BENCH_COLUMNS = {
    "set": "str", "problem": "str", "solver": "str", "preset": "str", "repeat": "int64", "scenario": "str",
    "mode": "str", "tags": "str", "applicable": "bool", "success": "bool", "status": "str", "message": "str",
    "iterations": "int64", "evaluations": "int64", "wall_s": "float64", "cpu_s": "float64", "cost": "float64",
    "max_violation": "float64", "kernel": "str", "starts": "int64", "minima": "float64",
    **dict.fromkeys(_KKT, "float64"),
    **dict.fromkeys(_STATE, "float64"), **dict.fromkeys(_ERR, "float64"), **dict.fromkeys(_CRB, "float64"),
}
REFERENCE_COLUMNS = {
    "set": "str", "problem": "str", "ref_solver": "str", "ref_cost": "float64", "ref_max_violation": "float64",
    **{f"ref_{c}": "float64" for c in _STATE}, **{f"ref_{c}": "float64" for c in _KKT},
    "ref_minima": "int64", "ref_successes": "int64", "ref_time_s": "float64", "message": "str",
    **dict.fromkeys(_CRB, "float64"),
}


def _frame(rows, columns: dict) -> pd.DataFrame:
    frame = rows.copy() if isinstance(rows, pd.DataFrame) else pd.DataFrame(list(rows))
    for name, dtype in columns.items():
        if name not in frame:
            frame[name] = pd.Series(dtype=dtype, index=frame.index)
    fill = {"str": "", "int64": 0, "bool": False}    # a row that was not solved: no counts, no success
    for name, dtype in columns.items():
        if dtype in fill:
            frame[name] = frame[name].astype(object).fillna(fill[dtype])
    return frame[list(columns)].astype(columns).reset_index(drop=True)


def bench_frame(rows) -> pd.DataFrame:
    """Rows as the benchmark table: :data:`BENCH_COLUMNS` in order, with their dtypes."""
    return _frame(rows, BENCH_COLUMNS)


def reference_frame(rows) -> pd.DataFrame:
    """Rows as the reference table: :data:`REFERENCE_COLUMNS` in order, with their dtypes."""
    return _frame(rows, REFERENCE_COLUMNS)


@dataclass(frozen=True)
class TaskBatch:
    testset: TestSet            # the batch's problems only (TestSet.subset)
    solvers: tuple[str, ...]
    presets: tuple[str, ...]
    options: dict               # preset -> solver -> options
    repeats: int
    done: frozenset = frozenset()
    starts: int = 1


def realize_problem(testset: TestSet, spec):
    """``(problem, truth, message)``: a realization that fails numerically is every task's failed row."""
    try:
        with np.errstate(all="ignore"):
            problem, truth = testset.realize(spec)
        return problem, truth, ""
    except PROGRAMMING_ERRORS:
        raise
    except NUMERICAL_FAILURES as exc:
        return None, np.full(4, np.nan), f"realization failed: {type(exc).__name__}: {exc}"


def _crb(problem, truth) -> dict:
    try:
        std = crlb_std(problem, truth)
    except (np.linalg.LinAlgError, ValueError, FloatingPointError):
        std = dict.fromkeys(PARAMETERS, math.nan)
    return {f"crb_{p}": std[p] for p in PARAMETERS}


_WARM: set = set()      # problem shapes this process has solved once (module docstring, timing)


def _timed(problem, solver: str, options: dict, starts: int = 1):
    """``(result, wall_s, cpu_s)`` of the public call, the shape warmed up once per process."""
    shape = (solver, json.dumps(options, sort_keys=True, default=str), problem.samples,
             tuple(str(b.q.kind) for b in problem.bounds))
    if shape not in _WARM:
        solve(problem, solver, **options)
        _WARM.add(shape)
    wall, cpu = time.perf_counter(), time.process_time()
    result = solve(problem, solver, starts=starts, **options)
    return result, time.perf_counter() - wall, time.process_time() - cpu


def applicable_reason(problem, solver: str, options: dict) -> str:
    """"" where ``solver`` takes ``problem`` with ``options``, else its refusal."""
    impl = registry.get_solver(solver)
    try:
        impl.check(problem, {**impl.defaults, **options})
        return ""
    except ValueError as exc:
        return " ".join(str(exc).split())


def _task_row(base: dict, problem, truth, result, wall: float, cpu: float) -> dict:
    outcome = outcome_columns(result, "")
    geometry = geometry_columns(result.x, truth, problem)
    return {**base, "applicable": True, **{k: outcome[k] for k in ("success", "status", "message", "iterations",
                                                                    "evaluations", "cost", "max_violation", "kernel",
                                                                    "starts", "minima")},
            **{k: outcome[k] for k in _KKT}, **{k: geometry[k] for k in (*_STATE, *_ERR)},
            "wall_s": wall, "cpu_s": cpu}


def _bench_rows(batch: TaskBatch) -> list[dict]:
    """The rows of a batch's tasks not in ``batch.done`` (what a worker runs)."""
    rows = []
    for spec in batch.testset.problems:
        problem, truth, why = realize_problem(batch.testset, spec)
        crb = _crb(problem, truth) if problem is not None else dict.fromkeys(_CRB, math.nan)
        for preset in batch.presets:
            for solver in batch.solvers:
                options = batch.options[preset][solver]
                refused = why or applicable_reason(problem, solver, options)
                for repeat in range(batch.repeats):
                    key = (batch.testset.name, spec.id, solver, preset, repeat)
                    if key in batch.done:
                        continue
                    base = {**dict(zip(BENCH_KEY, key)), "scenario": spec.scenario, "mode": spec.mode,
                            "tags": "; ".join(spec.tags), **crb}
                    if refused:
                        rows.append({**base, "applicable": bool(why), "success": False,
                                     "status": "FAILED" if why else "NOT_APPLICABLE", "message": refused})
                        continue
                    result, wall, cpu = _timed(problem, solver, options, batch.starts)
                    rows.append(_task_row(base, problem, truth, result, wall, cpu))
    return rows


def problem_batches(testset: TestSet, make, workers: int) -> list:
    ids = [p.id for p in testset.problems]
    size = max(1, min(PROBLEMS_PER_BATCH, math.ceil(len(ids) / (4 * max(workers, 1)))))
    return [make(testset.subset(ids[i:i + size])) for i in range(0, len(ids), size)]


def run_benchmark(testset: TestSet, solvers, presets=("default",), *, overrides: dict | None = None,
                  repeats: int = 1, starts: int = 1, out=None, executor: Executor | None = None,
                  progress: bool | None = None) -> pd.DataFrame:
    """Every task of ``testset`` x ``solvers`` x ``presets`` x ``repeats`` (module docstring):
    the table, one row per task, from the store ``out`` (a ``.parquet`` path) when given.
    ``overrides``: solver -> options over each preset's (``--option``); ``starts``: each solve's
    (module docstring)."""
    solvers, presets = tuple(solvers), tuple(presets)
    options = {preset: preset_options(preset, solvers, overrides) for preset in presets}
    executor = executor or SerialExecutor()
    keys = [(testset.name, p.id, s, preset, r) for p in testset.problems for preset in presets for s in solvers
            for r in range(repeats)]
    provenance = {"set": testset.name, "source": testset.source, "version": testset.version, "digest": testset.digest,
                  "overrides": overrides or {}, "starts": starts, "presets": PRESETS, "options": options,
                  "table": BENCH_TABLE,
                  "key": list(BENCH_KEY)}

    def make(part, done):
        return TaskBatch(part, solvers, presets, options, repeats, done, starts)

    return _collect(testset, keys, out, provenance, (BENCH_KEY, bench_frame), _bench_rows, make, executor, progress,
                    f"{testset.name} benchmark")


def _collect(testset: TestSet, keys, out, provenance: dict, schema, fn, make, executor: Executor,
             progress: bool | None, desc: str) -> pd.DataFrame:
    """The rows of ``keys``: ``fn`` over batches of the problems (``make(part, done)``) in memory,
    or from and into the store ``out`` (``schema``: its key and frame function), solving only
    the keys it does not hold."""
    key, frame = schema
    if out is None:
        rows: list[dict] = []
        batches = problem_batches(testset, lambda part: make(part, frozenset()), executor.workers)
        drive(executor, fn, batches, rows.extend, total=len(keys), initial=0, desc=desc, progress=progress)
        return frame(rows)
    store = TableStore(out, provenance, key=key, frame=frame)
    table = store.finished(keys)
    if table is None:
        with store:
            done = frozenset(store.done_keys())
            todo = testset.subset({k[1] for k in keys if k not in done})
            batches = problem_batches(todo, lambda part: make(part, done), executor.workers) if todo.problems else []
            drive(executor, fn, batches, store.append, total=len(keys), initial=len(set(keys) & done), desc=desc,
                  progress=progress)
            table = store.read()
            store.write_table(table)
    wanted = set(keys)
    held = zip(*(table[k].tolist() for k in key))
    return table[[k in wanted for k in held]].reset_index(drop=True)


def _reference_rows(batch: TaskBatch) -> list[dict]:
    """Each problem's reference row (module docstring)."""
    rows = []
    for spec in batch.testset.problems:
        tic = time.perf_counter()
        base = {"set": batch.testset.name, "problem": spec.id}
        problem, truth, why = realize_problem(batch.testset, spec)
        if problem is None:
            rows.append({**base, "message": why, "ref_minima": 0, "ref_successes": 0})
            continue
        results = [solve(problem, solver, starts=REFERENCE_STARTS) for solver in batch.solvers
                   if not applicable_reason(problem, solver, {})]
        good = [r for r in results if r.success]
        costs = [c for r in good for c in r.extras.get("starts", {}).get("costs", [r.cost])]
        row = {**base, "ref_minima": len(distinct_minima(costs)), "ref_successes": len(good), **_crb(problem, truth)}
        if good:
            best = min(good, key=lambda r: r.cost)
            kkt = best.kkt
            row |= {"ref_solver": best.solver, "ref_cost": best.cost, "ref_max_violation": best.max_violation,
                    **{f"ref_{c}": float(v) for c, v in zip(_STATE, best.x)},
                    **{f"ref_{c}": math.nan if kkt is None else float(getattr(kkt, c[4:])) for c in _KKT}}
        else:
            row["message"] = "no solver succeeded: " + "; ".join(f"{r.solver} {r.status.name}" for r in results)
        rows.append({**row, "ref_time_s": time.perf_counter() - tic})
    return rows


def reference(testset: TestSet, *, out=None, executor: Executor | None = None,
              progress: bool | None = None) -> pd.DataFrame:
    """The reference of every problem of ``testset`` (module docstring), from (or into) the store ``out``."""
    solvers = tuple(registry.available_solvers())
    executor = executor or SerialExecutor()
    keys = [(testset.name, p.id) for p in testset.problems]
    provenance = {"set": testset.name, "version": testset.version, "digest": testset.digest, "solvers": list(solvers),
                  "starts": REFERENCE_STARTS, "distinct_rtol": DISTINCT_RTOL, "table": REFERENCE_TABLE,
                  "key": list(REFERENCE_KEY)}

    def make(part, done):
        return TaskBatch(part, solvers, (), {}, 1, done)

    return _collect(testset, keys, out, provenance, (REFERENCE_KEY, reference_frame), _reference_rows, make, executor,
                    progress, f"{testset.name} reference")
