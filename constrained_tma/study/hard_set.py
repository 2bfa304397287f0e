"""Collecting the ``hard`` test set: the problems of finished tables where some solver failed or
stopped at a worse minimum (``ctma hard-set TABLE ... --out FILE.json``).

Two kinds of table are read:

- a benchmark table (``ctma benchmark``'s ``<set>.parquet``, with ``reference_<set>.parquet``
  beside it): a problem is hard where some applicable solver did not reach the reference
  (:func:`~constrained_tma.study.bench_summary.hard_problems`) at any preset; its entry is copied
  from the set (a built-in by name, or the set file the table's provenance names);
- a sweep table (``ctma sweep`` / ``ctma reproduce``): a task (every key column but the solver)
  is hard where some solver's row failed (but a refusal) or its cost is more than
  :data:`~constrained_tma.study.comparison.COST_GAP_TOL` above the best solver's on it
  (:func:`~constrained_tma.study.comparison.cost_gaps`); its problem is the grid point and mode,
  its scenario the table's provenance.

Problems keep their ids (a sweep task's id is built from its key), and a problem met twice is
kept once.
"""

from __future__ import annotations

from pathlib import Path

from .bench_summary import hard_problems, scored
from .benchmark import BENCH_KEY, bench_frame, reference_frame
from .comparison import COST_GAP_TOL, cost_gaps
from .outputs import read_provenance
from .storage import StoreError, read_table
from .testsets import BenchProblem, TestSet, TestSetError, load_set

__all__ = ["HARD_VERSION", "collect_hard"]

HARD_VERSION = 1


def _benchmark_problems(path: Path, provenance: dict) -> tuple[dict, list[BenchProblem]]:
    """The hard problems of a benchmark table (module docstring)."""
    reference_path = path.with_name(f"reference_{path.name}")
    if not reference_path.is_file():
        raise TestSetError(f"{path}: no reference table {reference_path.name} beside it (ctma benchmark writes it)")
    testset = load_set(provenance.get("source") or provenance["set"])
    if testset.digest != provenance.get("digest"):
        raise TestSetError(f"{path}: written for set {provenance['set']!r} digest {provenance.get('digest')}, "
                           f"but that set is now {testset.digest}: rerun the benchmark")
    rows = scored(read_table(path, bench_frame), read_table(reference_path, reference_frame))
    keep = set(hard_problems(rows))
    chosen = testset.subset(keep)
    return chosen.scenarios, list(chosen.problems)


def _sweep_problems(path: Path, provenance: dict) -> tuple[dict, list[BenchProblem]]:
    """The hard tasks of a sweep table (module docstring)."""
    scenario = provenance.get("scenario")
    if not isinstance(scenario, dict):
        raise TestSetError(f"{path}: no scenario in its provenance: not a sweep table of this toolkit")
    table = read_table(path)
    refused = table["message"].str.startswith("refused")
    gaps = cost_gaps(table)
    bad = (~table["success"] & ~refused) | (gaps > COST_GAP_TOL)
    key = scenario.get("name", path.stem)
    problems = []
    for row in table[bad].drop_duplicates(["mode", "frequency", "amplitude", "delay_std_s", "turn_deg", "run"]) \
            .itertuples():
        name = (f"{key}/{row.mode}/f{row.frequency:.6g}/a{row.amplitude:.6g}/s{row.delay_std_s:.6g}"
                f"/t{row.turn_deg:g}/r{row.run}")
        problems.append(BenchProblem(name, key, row.mode, float(row.frequency), float(row.amplitude),
                                     float(row.delay_std_s), float(row.turn_deg), int(row.run), int(row.seed),
                                     (key, row.mode, "from a sweep")))
    return {key: scenario}, problems


def collect_hard(paths, name: str = "hard", version: int = HARD_VERSION) -> TestSet:
    """The hard problems of every table in ``paths`` as one test set (module docstring)."""
    scenarios, problems = {}, {}
    for path in map(Path, paths):
        if not path.exists():
            raise TestSetError(f"{path}: no such table")
        try:
            provenance = read_provenance(path)
        except (OSError, ValueError) as exc:
            raise TestSetError(f"{path}: not a readable table ({exc})") from None
        if not isinstance(provenance, dict):
            raise TestSetError(f"{path}: not a table of this toolkit (no provenance)")
        try:
            found = (_benchmark_problems(path, provenance) if provenance.get("key") == list(BENCH_KEY)
                     else _sweep_problems(path, provenance))
        except StoreError as exc:
            raise TestSetError(str(exc)) from None
        for key, data in found[0].items():
            if scenarios.setdefault(key, data) != data:
                raise TestSetError(f"{path}: scenario {key!r} differs from the one of that name in an earlier table")
        for problem in found[1]:
            problems.setdefault(problem.id, problem)
    if not problems:
        raise TestSetError(f"no hard problem in {', '.join(map(str, paths))}: every solver reached the best minimum")
    description = "problems where some solver failed or stopped at a worse minimum, from " + \
        ", ".join(Path(p).name for p in paths)
    return TestSet(name, version, description, scenarios, tuple(problems.values()))
