"""The ``ctma`` command: scenarios, solvers, solve, sweep, figure, compare, reproduce, benchmark, hard-set
(:mod:`constrained_tma.cli.benchmark`), estimate and record (:mod:`constrained_tma.cli.estimate`) and
``--version``.

Bad input (an unknown scenario, solver or figure, a malformed scenario file, an unreachable
Dask scheduler, an output that holds another set-up or is not a sweep table, an output path
that cannot be created or written, an empty path) gives a one-line message on stderr and
exit status 2, never a traceback (a malformed ``[[constraint]]`` table: one line naming the
file, the table and the key). Numbers are checked as they are parsed
(:mod:`constrained_tma.cli.options`), and ``--option KEY=VALUE`` against the selected solvers'
options before anything is solved. Default output names made from a scenario's ``name`` or a
mode label are sanitized to one file-name component (:func:`~.options.safe_file_stem`).

Exit status: 0 done; 1 a worker process died; 2 bad input; 130 Ctrl-C; 143 (128 + SIGTERM)
terminated; 141 (128 + SIGPIPE, what a shell reports for a writer whose reader left, e.g.
``ctma compare fig6 | head -1``) when stdout is closed early, quietly. An interrupted or
terminated sweep keeps the rows of its finished batches, and rerunning the same command resumes it.

Modes are the scenario's constraint labels, any of them: ``solve`` prints each mode's
constraints, ``compare`` lists them, and ``figure ratio --mode LABEL`` draws the generic
ratio figure of any mode (figures 6a-7b keep the paper's ``equality`` and ``inequality``).
Plain-text tables are :mod:`constrained_tma.cli.text`; the scenario, solvers, executor and sweep of
the shared arguments, :mod:`constrained_tma.cli.inputs`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from .. import __version__
from ..scenario import Scenario, builtin_scenarios, load_scenario
from ..scenario.limits import amplitude_reason
from ..study import harness
from ..study.outputs import OutputError, make_folder
from . import options as cli_options
from .benchmark import add_benchmark_commands
from .estimate import add_estimate_commands
from .inputs import (DEFAULT_SOLVER, QUICK_FREQUENCIES, QUICK_RUNS, default_out, executor_of, figure_out,
                     figures_module, run_sweep, scenario_of, solver_names, usable_solvers)
from .options import (EXIT_USAGE, add_executor_arguments, add_option_argument, add_quick_argument, add_solver_argument,
                      check_frequency, finite_float, frequency, nonempty_path, nonnegative_float, nonnegative_int,
                      run_command, safe_file_stem, say)
from .reproduce import add_reproduce_command
from .text import certificate_text, format_table, frame_text, plain, status_counts


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, like every other bad input (argparse prints usage too)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# -- commands -------------------------------------------------------------------------------
def cmd_scenarios(args) -> int:
    rows = [[name, load_scenario(name).title] for name in builtin_scenarios()]
    print(format_table(["scenario", "title"], rows))
    return 0


def cmd_solvers(args) -> int:
    rows = [[name, reason is None, reason or ""] for name, reason in harness.solver_availability().items()]
    print(format_table(["solver", "installed", "note"], rows))
    return 0


_POLAR_HEADERS = ["range [L]", "bearing [deg]", "speed [L/s]", "course [deg]"]
_POLAR = ("range", "bearing", "speed", "course")


def cmd_solve(args) -> int:
    scenario = scenario_of(args)
    solvers = solver_names(args) or [DEFAULT_SOLVER]
    if len(solvers) > 1:
        raise ValueError(f"solve takes one --solver, got {', '.join(solvers)} (compare runs several)")
    solver = harness.check_solvers(solvers, {})[0]
    options = cli_options.solver_options_of(args, scenario, [solver])
    p = scenario.perturbation
    frequency = p["frequency"] if args.frequency is None else args.frequency
    amplitude = p["amplitude"] if args.amplitude is None else args.amplitude
    if args.frequency is not None:
        check_frequency(frequency, scenario.sampling["samples"])
    reason = None if args.amplitude is None else amplitude_reason(scenario, amplitude, frequency)
    if reason:
        raise ValueError(f"--amplitude {amplitude:g}: {reason}")
    point = harness.Realization(frequency, amplitude, args.run, tuple((m, solver) for m in scenario.mode_names))
    rows = harness.solve_realization(scenario, point, options, seed=args.seed)
    if args.json:
        print(json.dumps([{k: plain(v) for k, v in row.items()} for row in rows], indent=1))
        return 0
    first = rows[0]
    kernels = ", ".join(dict.fromkeys(row["kernel"] for row in rows if row["kernel"])) or "none ran"
    print(f"{scenario.name}: f_n = {frequency:g}, amplitude = {amplitude:g}, phase = {first['phase_deg']:g} deg, "
          f"seed = {first['seed']}, run = {args.run}, solver = {solver} (kernel: {kernels})")
    table = [["", "truth", *(first[f"true_{q}"] for q in _POLAR), None, ""]]
    for row in rows:
        table.append([row["mode"], "estimate", *(row[f"est_{q}"] for q in _POLAR), row["iterations"], row["status"]])
        table.append(["", "error", *(row[f"err_{q}"] for q in _POLAR), None, ""])
    print(format_table(["mode", "", *_POLAR_HEADERS, "iterations", "status"], table))
    for row in rows:
        if row["constraints"]:
            print(f"{row['mode']}: {row['constraints']}")
    for row in rows:
        print(f"{row['mode']}: {certificate_text(row)}")
        if row["starts"] > 1:
            one = row["minima"] == 1
            found, costs = ("1 minimum", "cost") if one else (f"{row['minima']:.0f} distinct minima", "costs")
            print(f"{row['mode']}: {row['starts']} starts, {found} among the successes ({costs} "
                  f"{row['minima_costs'] or 'none'})")
    for row in rows:
        if not row["success"]:
            print(f"{row['mode']}: {row['message']}")
    return 0


def cmd_sweep(args) -> int:
    scenario = scenario_of(args)
    solvers = solver_names(args) or [DEFAULT_SOLVER]
    out = Path(args.out) if args.out else default_out(scenario)
    tic = time.perf_counter()
    with executor_of(args) as executor:
        table = run_sweep(args, scenario, solvers, executor, out)
    statuses = status_counts(table)
    failed = f"{int((~table['success']).sum())} failed" + (f": {statuses}" if statuses else "")
    print(f"{scenario.name}: {len(table)} rows ({failed}) for {', '.join(solvers)} -> {out} "
          f"in {time.perf_counter() - tic:.1f} s")
    return 0


def _figure_table(args, scenario_name: str | None, solvers):
    """(table, scenario) a figure draws: ``--from`` TABLE (and the scenario recorded with it), or
    a sweep now of ``--scenario`` (default the figure's built-in ``scenario_name``)."""
    if args.table:
        if args.scenario:  # the table records its scenario: a second one would be ignored
            raise ValueError(f"figure {args.name}: give --from TABLE or --scenario NAME_OR_TOML, not both "
                             "(the table's own scenario is drawn)")
        table, recorded = cli_options.read_sweep_table(args.table)
        return table, Scenario.from_dict(recorded, source=f"{args.table} (provenance)") if recorded else None
    name = args.scenario or scenario_name
    if name is None:
        raise ValueError(f"figure {args.name}: give the sweep table (--from TABLE) or the scenario to sweep "
                         "(--scenario NAME_OR_TOML)")
    scenario = scenario_of(args, name)
    with executor_of(args) as executor:
        return run_sweep(args, scenario, solvers or [DEFAULT_SOLVER], executor), scenario


def cmd_figure(args) -> int:
    figures = figures_module()
    names = [*figures.FIGURES, figures.RATIO_FIGURE]
    if args.name not in names:
        raise ValueError(f"unknown figure {args.name!r}; available: {', '.join(names)}")
    generic = args.name == figures.RATIO_FIGURE
    if args.mode is not None and not generic:
        raise ValueError(f"--mode names the mode of the generic ratio figure; {args.name} draws its own "
                         f"modes (for another mode: ctma figure {figures.RATIO_FIGURE} --mode {args.mode})")
    scenario_name, draw = (None, None) if generic else figures.FIGURES[args.name]
    stem = args.name if not generic or args.mode is None else "ratio_" + safe_file_stem(args.mode, "mode label")
    out = figure_out(args.out, stem)
    solvers = solver_names(args)
    table, scenario = _figure_table(args, scenario_name, solvers)
    solver = solvers[0] if solvers and len(solvers) == 1 else None
    if solvers and len(solvers) > 1:
        table = table[table["solver"].isin(solvers)]
    if args.delay_std is not None:
        levels = sorted(set(table["delay_std_s"]))
        table = table[[math.isclose(v, args.delay_std, rel_tol=1e-9) for v in table["delay_std_s"]]]
        if table.empty:
            raise ValueError(f"--delay-std {args.delay_std:g}: not in the table (it holds {', '.join(f'{v:g}' for v in levels)})")
    many = solver is None and table["solver"].nunique() > 1   # side by side, one axes per solver
    if generic:
        figure = (figures.draw_panels(figures.RATIO_FIGURE, table, mode=args.mode, scenario=scenario) if many
                  else figures.draw_ratio(table, args.mode, solver=solver, scenario=scenario))
    elif many and args.name not in figures.OVERLAY_FIGURES:
        figure = figures.draw_panels(args.name, table, scenario=scenario)
    else:
        figure = draw(table, solver=solver, scenario=scenario)
    make_folder(out.parent, out)
    try:
        figure.savefig(out, bbox_inches="tight")
    except OSError as exc:
        raise OutputError(f"{out}: cannot be written: {exc.strerror or exc}") from None
    print(out)
    return 0


def _comparison(table) -> str:
    from ..report.report import summarize

    summary = summarize(table)
    keep = [c for c in summary.columns if c in ("solver", "mode", "tasks") or
            c.startswith(("success", "median time", "median iterations", "RMS", "mirrors"))]
    keep += ["constraints"] if "constraints" in summary.columns else []  # last: the one long, free-text column
    return frame_text(summary[keep or list(summary.columns)])


def cmd_compare(args) -> int:
    scenario = scenario_of(args)
    solvers = solver_names(args) or usable_solvers()
    with executor_of(args) as executor:
        table = run_sweep(args, scenario, solvers, executor, Path(args.out) if args.out else None)
    print(f"{scenario.name}: {scenario.title}")
    print(_comparison(table))
    return 0


# -- parser ---------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ctma", description="Constrained passive contact tracking: solve, sweep, compare, "
                     "and reproduce the paper's figures.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("scenarios", help="list the built-in scenarios with their titles")
    p.set_defaults(handler=cmd_scenarios)

    p = sub.add_parser("solvers", help="list the registered solvers, installed or not (with the reason)")
    p.set_defaults(handler=cmd_solvers)

    p = sub.add_parser("solve", help="solve one realization of a scenario in every mode")
    p.add_argument("scenario", help="built-in scenario name (e.g. fig6) or path to a TOML file")
    add_solver_argument(p, f"solver (default {DEFAULT_SOLVER})")
    add_option_argument(p)
    p.add_argument("--frequency", type=frequency, help="f_n, cycles per window, 0 <= f_n <= N/2 "
                   "(default: the scenario's [perturbation])")
    p.add_argument("--amplitude", type=finite_float, help="d0/L, theta0 (rad) or h/L (default: the scenario's)")
    p.add_argument("--seed", type=nonnegative_int, help="sweep seed >= 0 (default: the scenario's); the "
                   "realization is seeded SeedSequence([seed, run]) as in a sweep")
    p.add_argument("--run", type=nonnegative_int, default=0, help="Monte Carlo run index (default 0)")
    p.add_argument("--json", action="store_true", help="print the rows (sweep-table columns) as JSON")
    p.set_defaults(handler=cmd_solve)

    p = sub.add_parser("sweep", help="run a scenario's sweep into a resumable table")
    p.add_argument("scenario", help="built-in scenario name or path to a TOML file")
    add_solver_argument(p, f"solver(s) to run (default {DEFAULT_SOLVER})")
    add_option_argument(p)
    p.add_argument("--out", metavar="FILE", type=nonempty_path,
                   help="table file, .parquet or .csv (default SCENARIO.parquet); rows are saved as they finish "
                   "in FILE.parts/ (gone once a .parquet table is written), and rerunning resumes; an existing "
                   "file that is not a sweep table is never overwritten")
    add_quick_argument(p, QUICK_FREQUENCIES, QUICK_RUNS)
    add_executor_arguments(p)
    p.set_defaults(handler=cmd_sweep)

    p = sub.add_parser("figure", help="draw one of the paper's figures (fig4 ... fig9b), the efficiency plot, "
                       "or the ratio figure of any mode")
    p.add_argument("name", help="figure name: fig4, fig5, fig6a, fig6b, fig7a, fig7b, fig8, fig9a, fig9b, efficiency, "
                   "or ratio (constrained / unconstrained |error| of any mode, see --mode)")
    p.add_argument("--from", dest="table", metavar="TABLE", type=nonempty_path,
                   help="sweep table to draw from (default: run the scenario now, see --scenario)")
    p.add_argument("--scenario", metavar="NAME_OR_TOML", type=nonempty_path,
                   help="scenario to sweep now, not with --from (default: the figure's built-in; ratio needs one)")
    p.add_argument("--mode", metavar="LABEL",
                   help="ratio figure: the mode to draw, any [[constraint]] label (default: the table's only one)")
    add_solver_argument(p, f"solver to show (default {DEFAULT_SOLVER} when sweeping now)")
    p.add_argument("--out", metavar="FILE", type=nonempty_path,
                   help="image file, .png, .svg or .pdf (default NAME.png)")
    p.add_argument("--delay-std", dest="delay_std", type=nonnegative_float, metavar="SECONDS",
                   help="noise level to draw, when the table holds several (figures 4-9 show one)")
    add_quick_argument(p, QUICK_FREQUENCIES, QUICK_RUNS)
    add_executor_arguments(p)
    p.set_defaults(handler=cmd_figure)

    p = sub.add_parser("compare", help="sweep a scenario with several solvers and print the comparison")
    p.add_argument("scenario", help="built-in scenario name or path to a TOML file")
    add_solver_argument(p, "solvers to compare (default: every installed one)")
    add_option_argument(p)
    p.add_argument("--out", metavar="FILE", type=nonempty_path,
                   help="also keep the table in FILE (.parquet or .csv; resumable)")
    add_quick_argument(p, QUICK_FREQUENCIES, QUICK_RUNS)
    add_executor_arguments(p)
    p.set_defaults(handler=cmd_compare)

    add_reproduce_command(sub)
    add_benchmark_commands(sub)
    add_estimate_commands(sub)
    parser.commands = list(sub.choices)  # for the one-line refusal of no command
    return parser


def main(argv=None) -> int:
    """Run ``ctma`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version (0) or a usage error (2), already printed
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    if args.command is None:  # one line, like every usage error
        commands = ", ".join(parser.commands)
        say(f"ctma: error: a command is required: {commands} (see ctma --help)")
        return EXIT_USAGE
    return run_command(args.handler, args)


if __name__ == "__main__":
    sys.exit(main())
