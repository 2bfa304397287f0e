"""The sweep engine: a scenario's sweep as tasks, solved a realization at a time, one row per task.

A task is one (scenario, solver, mode, frequency, amplitude, delay_std_s, turn_deg, run): the
scenario's sweep grid (frequency x amplitude x noise level x turn x run; the turn is the first
observer leg's heading change, :attr:`Scenario.turns`, 0 without legs) crossed with its modes
(unconstrained and each constraint setting) and the solvers. The tasks of one grid point are
solved on one realization (:meth:`Scenario.realize`, the same noise and the same phase for every mode and
solver), so a ratio constrained / unconstrained (figures 6-9) compares estimates from the same
delays.

A row describes its mode's constraints in ``constraints`` (:func:`describe_constraints`:
absolute bounds, e.g. ``"speed in [0, 0.03] L/s; course in [35, 55] deg"``), keeps the speed
constraint's bounds (L/s) in ``speed_min``/``speed_max`` (NaN without one), and reports the
solver's ``max_violation`` as the Problem recomputes it: the largest violation over each
constraint's scale (dimensionless).

Errors are taken on the contact's known side (:func:`constrained_tma.metrics.errors`: an exact
mirror is reflected back, and still flagged in ``mirror``). Range and bearing depend on the
reference time: ``err_range``/``err_bearing`` are at t = 0 (the contract), and
``err_range_end``/``err_bearing_end`` (with the truth's ``true_range_end``/``true_bearing_end``)
at the last sample time, the end of the window.

Seeds come from ``numpy.random.SeedSequence([sweep_seed, run])`` (with ``[sweep] draws =
"per-point"`` also the bits of the frequency and amplitude: :func:`realization_seed`): a row
depends on its key alone, never on the executor, the batching or the order of completion. The
noise levels of a run share its draws (scaled by the level), so levels compare like with like.

Realizations are grouped into batches (several per batch, so per-task overhead stays small);
an executor runs the batches and the store writes each finished batch as one part, so a
sweep is resumable and an interrupt loses at most the batches in flight (see
:mod:`constrained_tma.study.storage` for the layout). Within a batch the gauss-newton tasks of all its
realizations are solved by one :func:`~constrained_tma.batch.solve_batch` call (stacks handed to
the compiled loop; the same Result per task as ``solve``, bit for bit, except ``solve_time``,
which is the batch's time per problem); the other solvers' tasks one at a time.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .. import solvers as registry
from ..batch import solve_batch
from ..dispatch import solve
from ..model.result import Result
from ..numerics.failures import NUMERICAL_FAILURES, PROGRAMMING_ERRORS
from ..scenario import Scenario, load_scenario
from ..scenario.seeds import point_seed, realization_seed
from .executors import Executor, SerialExecutor, drive
from .rows import describe_constraints, noise_level, row, turn
from .storage import KEY, TABLE_VERSION, TableStore, to_frame

__all__ = ["Batch", "Realization", "batch_size", "check_solvers", "coarsen", "describe_constraints", "plan",
           "point_seed", "provenance", "realization_seed", "run_batch", "solve_realization", "solver_availability",
           "sort_table", "sweep", "task_keys", "task_pairs", "time_shares", "unsupported"]

# Realizations per batch: at most this many (a part file per batch; an interrupt loses the
# batches in flight), and about four batches per worker so the load stays balanced.
MAX_BATCH = 16
BATCHES_PER_WORKER = 4
# Solvers whose tasks of a batch are solved by one solve_batch call (the compiled loop over stacks).
BATCHED = ("gauss-newton",)


@dataclass(frozen=True)
class Realization:
    """One grid point of a sweep, and the (mode, solver) tasks still to solve on it.

    ``delay_std_s`` is the noise level (s); None: the scenario's ``[noise] delay_std_s``.
    ``turn_deg`` is the first observer leg's heading change (deg, :attr:`Scenario.turns`); None:
    the scenario's own.
    """

    frequency: float
    amplitude: float
    run: int
    tasks: tuple[tuple[str, str], ...]
    delay_std_s: float | None = None
    turn_deg: float | None = None


@dataclass(frozen=True)
class Batch:
    """What a worker receives: the scenario, some realizations, and per-solver options."""

    scenario: Scenario
    realizations: tuple[Realization, ...]
    options: dict = field(default_factory=dict)


# -- expansion ------------------------------------------------------------------------------
def _grid(scenario: Scenario):
    """(frequency, amplitude, delay_std_s, turn_deg, run) of every grid point, in key order."""
    for frequency in scenario.frequencies:
        for amplitude in scenario.amplitudes:
            for delay_std_s in scenario.delay_stds:
                for turn_deg in scenario.turns:
                    for run in range(scenario.sweep["runs"]):
                        yield frequency, amplitude, delay_std_s, turn_deg, run


def task_pairs(scenario: Scenario, solvers: Sequence[str], skip=()) -> list[tuple[str, str]]:
    """The (mode, solver) pairs solved at every grid point, less the (solver, mode) pairs in ``skip``."""
    return [(mode, solver) for mode in scenario.mode_names for solver in solvers if (solver, mode) not in skip]


def task_keys(scenario: Scenario, solvers: Sequence[str], skip=()) -> list[tuple]:
    """Every task of the sweep as a key ``(scenario, solver, mode, frequency, amplitude,
    delay_std_s, turn_deg, run)`` (:data:`~constrained_tma.study.storage.KEY`)."""
    pairs = task_pairs(scenario, solvers, skip)
    return [(scenario.name, solver, mode, f, a, s, t, run) for f, a, s, t, run in _grid(scenario)
            for mode, solver in pairs]


def plan(scenario: Scenario, solvers: Sequence[str], done=frozenset(), skip=()) -> list[Realization]:
    """The realizations with tasks not in ``done`` (keys as :func:`task_keys`), in grid order."""
    pairs = task_pairs(scenario, solvers, skip)
    out = []
    for f, a, s, t, run in _grid(scenario):
        tasks = tuple((mode, solver) for mode, solver in pairs
                      if (scenario.name, solver, mode, f, a, s, t, run) not in done)
        if tasks:
            out.append(Realization(f, a, run, tasks, s, t))
    return out


def unsupported(scenario: Scenario, solvers: Sequence[str], options: dict | None = None) -> dict[tuple[str, str], str]:
    """(solver, mode) -> reason, for each mode a solver refuses (``Solver.check``), e.g. scipy-lsq
    and speed bounds. Checked on the first grid point; such tasks are left out of the sweep
    rather than filling the table with rows that were never solved."""
    options = options or {}
    case = _first_case(scenario)
    if case is None:  # no point of the grid realizes: its tasks are failed rows, which say why
        return {}
    out = {}
    for solver in solvers:
        impl = registry.get_solver(solver)
        merged = {**impl.defaults, **{k: v for k, v in options.get(solver, {}).items() if k != "x0"}}
        for mode, problem in case.modes.items():
            try:
                impl.check(problem, merged)
            except ValueError as exc:
                out[solver, mode] = " ".join(str(exc).split())
    return out


def _first_case(scenario: Scenario, attempts: int = 8):
    """The case of the first grid point that realizes (of the first ``attempts``), or None: a
    realization that fails numerically (noise that loses the initial fix) is that task's failed
    row in the sweep, not a reason to stop it."""
    for (f, a, s, t, run), _ in zip(_grid(scenario), range(attempts)):
        try:
            with np.errstate(all="ignore"):
                seed = point_seed(scenario, scenario.sweep["seed"], run, f, a)
                return scenario.realize(f, a, seed=seed, delay_std_s=s, turn_deg=t)
        except PROGRAMMING_ERRORS:
            raise
        except NUMERICAL_FAILURES:
            continue
    return None


def batch_size(realizations: int, workers: int) -> int:
    """Realizations per batch: about ``BATCHES_PER_WORKER`` batches per worker, at most ``MAX_BATCH``."""
    return max(1, min(MAX_BATCH, math.ceil(realizations / (BATCHES_PER_WORKER * max(workers, 1)))))


# -- one realization -> rows (their columns: constrained_tma.study.rows) -------------------
def _solve_task(problem, solver: str, options: dict) -> tuple[Result | None, str]:
    """(result, message) of one task. The front door turns numerical failures into failed
    Results; a refusal of the Problem (``ValueError`` from ``Solver.check``) is a row that says
    so; a programming error raises and stops the sweep (:mod:`constrained_tma.numerics.failures`)."""
    try:
        return solve(problem, solver, **options), ""
    except ValueError as exc:  # Solver.check refused this Problem (the sweep drops modes refused up front)
        return None, f"refused: {exc}"


def solve_realization(scenario: Scenario, point: Realization, options: dict | None = None,
                      seed: int | None = None) -> list[dict]:
    """Realize ``point`` once and solve each of its (mode, solver) tasks on it: one row per task.

    ``seed`` defaults to the scenario's sweep seed. A failure (of the realization or of a
    solver, raising or not) becomes a row with ``success == False`` and its message.
    """
    return _solve_points(scenario, [point], options or {}, seed)


def run_batch(batch: Batch) -> list[dict]:
    """The rows of every realization in ``batch`` (what an executor runs in a worker), in
    realization order and, within one, in task order."""
    return _solve_points(batch.scenario, batch.realizations, batch.options)


def _solve_points(scenario: Scenario, points, options: dict, seed: int | None = None) -> list[dict]:
    """Realize each point and solve its tasks. The tasks of :data:`BATCHED` solvers are solved
    together, all points at once, by :func:`~constrained_tma.batch.solve_batch` (for
    gauss-newton stacks in the compiled loop: per problem the Result of ``solve``, the batch's time
    per problem as ``solve_time``); every other task by :func:`solve`."""
    seed = scenario.sweep["seed"] if seed is None else seed
    starts = scenario.estimator.get("starts", 1)    # [estimator] starts: each task's best of so many
    cases, failures = [], {}
    for k, point in enumerate(points):
        try:
            cases.append(scenario.realize(point.frequency, point.amplitude,
                                          seed=point_seed(scenario, seed, point.run, point.frequency, point.amplitude),
                                          delay_std_s=noise_level(scenario, point), turn_deg=turn(scenario, point)))
        except PROGRAMMING_ERRORS:
            raise
        except NUMERICAL_FAILURES as exc:  # every task of this point records why, and the sweep goes on
            cases.append(None)
            failures[k] = f"realization failed: {type(exc).__name__}: {exc}"
    solved = {}
    for solver in BATCHED:
        at = [(k, mode) for k, (point, case) in enumerate(zip(points, cases)) if case is not None
              for mode, name in point.tasks if name == solver]
        if at:
            problems = [cases[k].modes[mode] for k, mode in at]
            solved.update(zip(((k, mode, solver) for k, mode in at),
                              _solve_tasks(problems, solver, {**options.get(solver, {}), "starts": starts})))
    rows = []
    for k, (point, case) in enumerate(zip(points, cases)):
        for mode, solver in point.tasks:
            if case is None:
                result, message = None, failures[k]
            elif (k, mode, solver) in solved:
                result, message = solved[(k, mode, solver)]
            else:
                result, message = _solve_task(case.modes[mode], solver, {**options.get(solver, {}), "starts": starts})
            rows.append(row(scenario, point, seed, mode, solver, case, result, message))
    return rows


def _solve_tasks(problems, solver: str, options: dict) -> list[tuple[Result | None, str]]:
    """(result, message) of each problem by one :func:`solve_batch` call. A batch the front door
    refuses (one Problem the solver cannot take: ``ValueError``) is solved task by task, so that
    each refusal is recorded against its own task only."""
    try:
        return [(result, "") for result in solve_batch(problems, solver, **options)]
    except ValueError:
        return [_solve_task(problem, solver, options) for problem in problems]


# -- solvers --------------------------------------------------------------------------------
def solver_availability() -> dict[str, str | None]:
    """Every registered solver -> ``None`` if it loads here, else the reason it does not."""
    out = {}
    for name in registry.names():
        try:
            registry.get_solver(name)
            out[name] = None
        except ImportError as exc:  # a missing dependency, with the pip hint
            out[name] = " ".join(str(exc).split()) or type(exc).__name__
    return out


def check_solvers(solvers: Iterable[str], options: dict) -> tuple[str, ...]:
    """Solver names without repeats, each loaded here (``ValueError`` if unknown, ``ImportError``
    if missing), and ``options`` (solver -> option dict) checked against their defaults."""
    names = tuple(dict.fromkeys(solvers))
    if not names:
        raise ValueError("no solver given")
    impls = {name: registry.get_solver(name) for name in names}
    for name, opts in options.items():
        if name not in impls:
            raise ValueError(f"options given for solver {name!r}, which is not in the sweep ({', '.join(names)})")
        unknown = sorted(set(opts) - set(impls[name].defaults) - {"x0"})
        if unknown:
            raise ValueError(f"solver {name!r} has no option {', '.join(map(repr, unknown))}; "
                             f"valid: {', '.join(['x0', *sorted(impls[name].defaults)])}")
    return names


# -- the sweep ------------------------------------------------------------------------------
def provenance(scenario: Scenario, options: dict) -> dict:
    """What the rows of a store were made with: the scenario's dict, the solver options, the
    task key (a store written before the noise level joined the key is refused, not mixed) and
    the table version (:data:`~constrained_tma.study.storage.TABLE_VERSION`; an older store is refused)."""
    return {"scenario": scenario.to_dict(), "options": options, "key": list(KEY), "table": TABLE_VERSION}


def sweep(scenario: Scenario | str, solvers: Sequence[str] = ("gauss-newton",), *, out=None,
          executor: Executor | None = None, batch: int | None = None, options: dict | None = None,
          progress: bool | None = None) -> pd.DataFrame:
    """Run every task of ``scenario``'s sweep for ``solvers``; the long-format table, one row per task.

    Parameters
    ----------
    scenario : a Scenario, a built-in name or a TOML path.
    solvers : registered solver names.
    out : table file (``.parquet`` or ``.csv``) whose store keeps the rows as they finish; a
        rerun skips finished tasks (and with none left writes nothing), and a different scenario or
        options under it, or a file that is not a sweep table, is refused
        (:class:`~constrained_tma.study.storage.StoreError`). ``None``: in memory only.
    executor : where batches run (default in-process); reused, not closed.
    batch : realizations per batch (default :func:`batch_size`).
    options : solver name -> that solver's options (see its ``defaults``).
    progress : a tqdm bar with rate and ETA on stderr; default when stderr is a terminal.

    Modes a solver refuses (:func:`unsupported`) are left out.

    Returns
    -------
    The rows of ``solvers`` for this scenario, sorted by key. With ``out`` the table file also
    holds any other solver's rows already in the store.
    """
    scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    options = {name: dict(opts) for name, opts in (options or {}).items()}
    solvers = check_solvers(solvers, options)
    executor = executor or SerialExecutor()
    skip = unsupported(scenario, solvers, options)
    if out is None:
        rows: list[dict] = []
        _run(scenario, solvers, options, skip, set(), executor, batch, progress, rows.extend)
        return sort_table(to_frame(rows), scenario)
    store = TableStore(out, provenance(scenario, options))
    table = store.finished(task_keys(scenario, solvers, skip))  # nothing left: read only, no lock taken
    if table is None:
        with store:
            _run(scenario, solvers, options, skip, store.done_keys(), executor, batch, progress, store.append)
            table = sort_table(store.read(), scenario)
            store.write_table(table)
    else:
        table = sort_table(table, scenario)
    return table[table["solver"].isin(solvers)].reset_index(drop=True)


def _run(scenario: Scenario, solvers, options, skip, done: set, executor: Executor, batch: int | None,
         progress: bool | None, write: Callable[[list[dict]], object]) -> None:
    points = plan(scenario, solvers, done, skip)
    size = batch or batch_size(len(points), executor.workers)
    if size < 1:
        raise ValueError(f"batch size must be >= 1, got {size!r}")
    batches = [Batch(scenario, tuple(points[i:i + size]), options) for i in range(0, len(points), size)]
    total = len(task_keys(scenario, solvers, skip))
    pending = sum(len(point.tasks) for point in points)
    drive(executor, run_batch, batches, write, total=total, initial=total - pending, desc=scenario.name,
          progress=progress)


def sort_table(table: pd.DataFrame, scenario: Scenario | None = None) -> pd.DataFrame:
    """Rows by scenario, solver (registry order), mode (the scenario's order), frequency, amplitude,
    noise level, turn, run."""
    solver_rank = {name: i for i, name in enumerate(registry.names())}
    modes = scenario.mode_names if scenario is not None else ["unconstrained"]
    mode_rank = {name: i for i, name in enumerate(modes)}
    ranks = pd.DataFrame({
        "_solver": table["solver"].map(lambda s: solver_rank.get(s, len(solver_rank))),
        "_mode": table["mode"].map(lambda m: mode_rank.get(m, len(mode_rank))),
    }, index=table.index)
    order = pd.concat([table, ranks], axis=1).sort_values(
        ["scenario", "_solver", "solver", "_mode", "mode", "frequency", "amplitude", "delay_std_s", "turn_deg",
         "run"],
        kind="stable").index
    return table.loc[order].reset_index(drop=True)


def coarsen(scenario: Scenario, frequencies: int = 9, runs: int = 5, noise_levels: int = 3) -> Scenario:
    """The scenario on a coarse grid (``reproduce --quick``): at most ``frequencies`` points over
    the same range (log-spaced when it starts above 0), at most ``runs`` Monte Carlo runs, and at
    most ``noise_levels`` of its noise levels (the lowest, the highest, and evenly between)."""
    data = scenario.to_dict()
    grid = scenario.frequencies
    if len(grid) > frequencies:
        lo, hi = min(grid), max(grid)
        values = np.geomspace(lo, hi, frequencies) if lo > 0 else np.linspace(lo, hi, frequencies)
        data["sweep"]["frequency"] = [float(v) for v in values]
    data["sweep"]["runs"] = min(runs, scenario.sweep["runs"])
    levels = sorted(scenario.delay_stds)
    if len(levels) > noise_levels:
        picks = np.unique(np.round(np.linspace(0, len(levels) - 1, max(noise_levels, 1))).astype(int))
        data["sweep"]["delay_std_s"] = [levels[i] for i in picks]
    return Scenario.from_dict(data, source=scenario.source)


# -- summaries ------------------------------------------------------------------------------
def time_shares(table: pd.DataFrame) -> pd.DataFrame:
    """Total solve time per solver (s) and its share of the table's total solve time."""
    seconds = table.groupby("solver", sort=False)["solve_time"].sum()
    return pd.DataFrame({"solve_time_s": seconds, "share": seconds / seconds.sum()})
