"""``ctma benchmark`` (test sets x solvers x presets into tables, ``benchmark.md`` and figures) and
``ctma hard-set`` (the problems of finished tables that some solver got wrong, as a set file).

``ctma benchmark [--set NAME|FILE.json ...] [--settings PRESET ...] [--solver ...] [--option KEY=VALUE ...]
[--repeats R] [--curves N] [--workers N | --dask ADDRESS] --out DIR`` writes per set
``DIR/reference_<set>.parquet`` (computed once per set version, then read), ``DIR/<set>.parquet``
(resumable: rerunning solves only what is missing and a finished table reruns in seconds),
``DIR/<set>_curves.parquet`` (recomputed when its settings change), then ``DIR/benchmark.md``
with the figures. Bad input (an unknown set or preset, an empty set, a malformed set file, an
option no solver has) is one line and exit 2 (:func:`constrained_tma.cli.options.run_command`).
"""

from __future__ import annotations

import time
from pathlib import Path

import pandas as pd

from ..study import harness
from ..study.bench_summary import scored, summary
from ..study.benchmark import reference, run_benchmark
from ..study.convergence import CURVE_PROBLEMS, curves
from ..study.hard_set import collect_hard
from ..study.outputs import canonical, make_folder, read_provenance
from ..study.presets import PRESETS
from ..study.storage import write_table
from ..study.testsets import BUILT_IN_SETS, load_set, write_set
from .inputs import executor_of, solver_names, usable_solvers
from .options import (add_executor_arguments, checked_options, nonempty_path, nonnegative_int, option_pair,
                      positive_int, solver_list, start_count)
from .text import format_table

__all__ = ["add_benchmark_commands", "cmd_benchmark", "cmd_hard_set"]

DEFAULT_SET = "tma"
SHOWN = ("solver", "problems", "success", "reached", "worse_minimum", "sgm_cpu_ms", "sgm_iterations")


def _presets(args) -> list[str]:
    names = list(dict.fromkeys(n for group in (args.settings or [["default"]]) for n in group))
    unknown = [n for n in names if n not in PRESETS]
    if unknown:
        raise ValueError(f"unknown settings preset {unknown[0]!r}; presets: {', '.join(PRESETS)}")
    return names


def _curves(testset, solvers, presets, overrides, args, executor, out_dir: Path) -> pd.DataFrame:
    """The set's convergence curves, read back where they were computed with these settings."""
    path = out_dir / f"{testset.name}_curves.parquet"
    provenance = {"set": testset.name, "digest": testset.digest, "solvers": list(solvers), "presets": presets,
                  "overrides": overrides, "count": args.curves, "table": "curves-1"}
    if path.is_file() and read_provenance(path) == canonical(provenance):
        return pd.read_parquet(path)
    frame = curves(testset, solvers, presets, overrides=overrides, count=args.curves, executor=executor,
                   progress=False if args.quiet else None)
    write_table(frame, path, provenance)
    return frame


def cmd_benchmark(args) -> int:
    from ..report.benchmark import SetResult, write_benchmark_report

    sets = [load_set(name) for name in dict.fromkeys(args.set or [DEFAULT_SET])]
    presets = _presets(args)
    solvers = list(harness.check_solvers(solver_names(args) or usable_solvers(), {}))
    overrides = checked_options(args.option, solvers)
    out_dir = Path(args.out)
    make_folder(out_dir, out_dir / "benchmark.md")
    progress = False if args.quiet else None
    results = []
    with executor_of(args) as executor:
        for testset in sets:
            seconds, tic = {}, time.perf_counter()
            ref = reference(testset, out=out_dir / f"reference_{testset.name}.parquet", executor=executor,
                            progress=progress)
            seconds["reference"], tic = time.perf_counter() - tic, time.perf_counter()
            table = run_benchmark(testset, solvers, presets, overrides=overrides, repeats=args.repeats,
                                  starts=args.starts, out=out_dir / f"{testset.name}.parquet", executor=executor,
                                  progress=progress)
            seconds["benchmark"], tic = time.perf_counter() - tic, time.perf_counter()
            lines = _curves(testset, solvers, presets, overrides, args, executor, out_dir) if args.curves else \
                pd.DataFrame(columns=["preset", "problem"])
            seconds["curves"] = time.perf_counter() - tic
            results.append(SetResult(testset, table, ref, lines, seconds))
    settings = {"sets": ", ".join(s.name for s in sets), "presets": ", ".join(presets), "solvers": ", ".join(solvers),
                "options": overrides or "none", "repeats": args.repeats, "starts": args.starts,
                "curve problems": args.curves,
                "executor": f"{args.workers or 'all'} workers" + (f", Dask {args.dask}" if args.dask else "")}
    tic = time.perf_counter()
    path = write_benchmark_report(results, out_dir, settings=settings)
    _print(results)
    print(f"report and figures in {time.perf_counter() - tic:.1f} s: {path}")
    return 0


def _print(results) -> None:
    for result in results:
        rows = summary(scored(result.table, result.reference))
        for preset, block in rows.groupby("preset", sort=False):
            print(f"set {result.testset.name}, preset {preset}: "
                  + ", ".join(f"{k} {v:.1f} s" for k, v in result.seconds.items()))
            print(format_table(list(SHOWN), block[list(SHOWN)].values.tolist()))


def cmd_hard_set(args) -> int:
    testset = collect_hard(args.tables, name=args.name)
    path = write_set(testset, args.out)
    print(f"{len(testset.problems)} hard problems of {len(args.tables)} table(s) in {path} (digest {testset.digest})")
    return 0


def add_benchmark_commands(sub) -> None:
    p = sub.add_parser("benchmark", help="test sets x solvers x settings presets: tables, benchmark.md, profiles")
    p.add_argument("--set", action="append", metavar="NAME_OR_JSON", type=nonempty_path,
                   help=f"test set (repeatable): {', '.join(BUILT_IN_SETS)}, or a set file (.json; default "
                        f"{DEFAULT_SET})")
    p.add_argument("--settings", action="append", type=solver_list, metavar="PRESET",
                   help=f"settings preset (repeatable or comma-separated): {', '.join(PRESETS)} (default default)")
    p.add_argument("--solver", action="append", type=solver_list, metavar="NAME",
                   help="solvers (repeat, or comma-separated; default: every installed one)")
    p.add_argument("--option", action="append", type=option_pair, metavar="KEY=VALUE",
                   help="solver option over the preset's (repeatable), VALUE in TOML; given to every selected "
                        "solver that has KEY")
    p.add_argument("--repeats", type=positive_int, default=1, metavar="R",
                   help="solve each task R times; times are the median (default 1)")
    p.add_argument("--starts", type=start_count, default=1, metavar="K",
                   help="starts per solve, 1 to 1000: each task's best of K, timed as all of them (default 1; one "
                        "K per output folder)")
    p.add_argument("--curves", type=nonnegative_int, default=CURVE_PROBLEMS, metavar="N",
                   help=f"problems with convergence curves (default {CURVE_PROBLEMS}; 0: none)")
    p.add_argument("--out", metavar="DIR", type=nonempty_path, default="benchmark",
                   help="output folder (default benchmark)")
    add_executor_arguments(p)
    p.set_defaults(handler=cmd_benchmark)

    p = sub.add_parser("hard-set", help="the problems of benchmark or sweep tables that some solver failed or "
                       "solved to a worse minimum, as a test set file")
    p.add_argument("tables", nargs="+", metavar="TABLE", type=nonempty_path,
                   help="benchmark tables (DIR/<set>.parquet) or sweep tables (.parquet)")
    p.add_argument("--out", metavar="FILE.json", type=nonempty_path, required=True, help="the set file to write")
    p.add_argument("--name", default="hard", help="the set's name (default hard)")
    p.set_defaults(handler=cmd_hard_set)
