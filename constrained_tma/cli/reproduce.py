"""``ctma reproduce``: every figure scenario (and with ``--studies`` the reviewer's studies) x every
installed solver into resumable tables, the figures and ``report.md``.

The scenarios are those of the paper's figures (``constrained_tma.figures.FIGURES``), the
efficiency and maneuver scenarios, ``large_distortion`` (claim 14's table,
:data:`constrained_tma.figures.studies.ALWAYS`) and with ``--studies`` the studies of
:data:`constrained_tma.figures.studies.STUDIES`, each with its figures and report section.
"""

from __future__ import annotations

import concurrent.futures
import time
import warnings
from pathlib import Path

from ..study import harness
from ..study.comparison import RECOMMENDED_STARTS
from ..study.executors import cores
from ..study.storage import check_output, read_table
from .inputs import (QUICK_FREQUENCIES, QUICK_RUNS, default_out, executor_of, figures_module, run_sweep, scenario_of,
                     solver_names, starts_samples, usable_solvers)
from .options import (add_executor_arguments, add_option_argument, add_quick_argument, add_solver_argument,
                      nonempty_path, safe_file_stem, say)
from .text import failed_text, format_table

__all__ = ["add_reproduce_command", "cmd_reproduce"]


def _figure_workers(args) -> int:
    """Processes drawing the figures: ``--workers``, default the machine's cores (with
    ``--dask``, this machine's)."""
    return args.workers or cores()


def cmd_reproduce(args) -> int:
    figures = figures_module()
    from ..report.report import write_report

    out_dir = Path(args.out or ("results/quick" if args.quick else "results"))
    solvers = solver_names(args) or usable_solvers()
    names = list(dict.fromkeys([*(scenario for scenario, _ in figures.FIGURES.values()), *figures.ALWAYS,
                                *(figures.STUDIES if args.studies else ())]))
    scenarios = [scenario_of(args, name) for name in names]
    harness.check_solvers(solvers, {})
    outs = {scenario.name: default_out(scenario, out_dir) for scenario in scenarios}
    for out in outs.values():  # every table's path, before the first sweep writes anything
        check_output(out)
    samples = starts_samples(args, scenarios, out_dir)
    tables, seconds, starts = {}, {}, {}
    tic = time.perf_counter()
    with executor_of(args) as executor:
        for scenario in scenarios:
            start = time.perf_counter()
            tables[scenario.name] = run_sweep(args, scenario, solvers, executor, outs[scenario.name])
            seconds[scenario.name] = time.perf_counter() - start
        for name, (sample, out) in samples.items():
            start = time.perf_counter()
            starts[name] = run_sweep(args, sample, solvers, executor, out)
            seconds[f"{name}, {RECOMMENDED_STARTS} starts"] = time.perf_counter() - start
    sweeps_s = time.perf_counter() - tic
    import pandas as pd

    # The report and figures cover every solver the tables hold (an earlier run into the same
    # folder with another --solver included), not only this run's.
    held = {name: read_table(out_dir / f"{safe_file_stem(name)}.parquet") for name in tables}
    every = list(dict.fromkeys([*solvers, *(s for t in held.values() for s in pd.unique(t["solver"]))]))
    others = [s for s in every if s not in solvers]
    if others:
        say(f"note: {out_dir} also holds rows of {', '.join(others)}: reported beside {', '.join(solvers)}")
    by_name = {s.name: s for s in scenarios}
    drawn: concurrent.futures.Future = concurrent.futures.Future()
    with warnings.catch_warnings(record=True) as caught, concurrent.futures.ThreadPoolExecutor(1) as writer:
        warnings.simplefilter("always")
        # The figures are independent files: drawn by a process per core (or per --workers); the
        # report is computed in this process meanwhile (a thread started once the workers are
        # forked), and links the figures once they are drawn.
        report_job = []

        def start_report():
            report_job.append(writer.submit(write_report, held, out_dir, drawn.result, scenarios=by_name,
                                            starts=starts))

        studies = {k: t for k, t in held.items() if k in figures.STUDY_FIGURES}   # their own figures only
        paper = [t for k, t in held.items() if k not in studies]
        try:
            paths = figures.save_figures(pd.concat(paper, ignore_index=True), out_dir, solvers=every,
                                         scenarios=by_name, workers=_figure_workers(args), meanwhile=start_report)
            paths += figures.save_study_figures(studies, out_dir, solvers=every)
        except BaseException as exc:
            drawn.set_exception(exc)
            raise
        drawn.set_result(paths)
        figures_s = time.perf_counter() - tic - sweeps_s
        report = (report_job[0] if report_job else writer.submit(write_report, held, out_dir, paths,
                                                                scenarios=by_name, starts=starts)).result()
    for warning in caught:
        say(f"note: {warning.message}")
    every_table = [*tables.items(), *((f"{name}, {RECOMMENDED_STARTS} starts", t) for name, t in starts.items())]
    rows = [[name, len(table), seconds[name], failed_text(table)] for name, table in every_table]
    print(format_table(["scenario", "rows", "wall time [s]", "failed (by status)"], rows))
    shares = harness.time_shares(pd.concat(tables.values(), ignore_index=True))
    print(format_table(["solver", "solve time [s]", "share of solve time"],
                       [[name, float(r.solve_time_s), float(r.share)] for name, r in shares.iterrows()]))
    print(f"sweeps {sweeps_s:.1f} s, figures {figures_s:.1f} s (the report computed meanwhile), "
          f"total {time.perf_counter() - tic:.1f} s; "
          f"{len(paths)} figures and {report} in {out_dir}")
    return 0


def add_reproduce_command(sub) -> None:
    p = sub.add_parser("reproduce", help="every figure scenario x every installed solver: tables, figures, report.md")
    p.add_argument("--out", metavar="DIR", type=nonempty_path,
                   help="output directory (default results, or results/quick with --quick)")
    add_solver_argument(p, "solvers (default: every installed one)")
    add_option_argument(p)
    add_quick_argument(p, QUICK_FREQUENCIES, QUICK_RUNS)
    p.add_argument("--studies", action="store_true",
                   help="also the reviewer's studies: a wrong speed prior, noise with mismodelling, the residuals' "
                        "chi-square consistency, figure 8 with per-point draws (docs/paper.md)")
    add_executor_arguments(p)
    p.set_defaults(handler=cmd_reproduce)
