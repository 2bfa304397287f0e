"""What the ``ctma`` commands make of their shared arguments: the solvers (``--solver``), the
scenario (a name or TOML file, coarsened by ``--quick``), the executor (``--workers``, ``--dask``),
a default output name, and the sweep run with them (with a note for each mode a solver skips).
"""

from __future__ import annotations

from pathlib import Path

from ..scenario import Scenario, builtin_scenarios, load_scenario
from ..study import harness
from ..study.comparison import RECOMMENDED_STARTS, STARTS_SAMPLE
from ..study.executors import make_executor
from ..study.storage import check_output
from . import options as cli_options
from .options import safe_file_stem, say

__all__ = ["DEFAULT_SOLVER", "FIGURE_SUFFIXES", "QUICK_FREQUENCIES", "QUICK_RUNS", "default_out", "executor_of",
           "figures_module", "figure_out", "run_sweep", "scenario_of", "solver_names", "starts_samples",
           "usable_solvers"]

DEFAULT_SOLVER = "gauss-newton"
QUICK_FREQUENCIES, QUICK_RUNS = 9, 5
FIGURE_SUFFIXES = (".png", ".svg", ".pdf")  # what ``ctma figure --out`` writes


def solver_names(args) -> list[str] | None:
    """``--solver a --solver b`` or ``--solver a,b`` (split as parsed); None when not given."""
    if not args.solver:
        return None
    return [name for names in args.solver for name in names]


def usable_solvers() -> list[str]:
    """Installed solvers that load here; a note on stderr for each one that does not."""
    usable = []
    for name, reason in harness.solver_availability().items():
        if reason is None:
            usable.append(name)
        else:
            say(f"note: skipping solver {name}: {reason}")
    return usable


def scenario_of(args, name: str | None = None) -> Scenario:
    name = args.scenario if name is None else name
    if name and Path(name).is_dir() and name not in builtin_scenarios():  # "" is refused by load_scenario
        raise ValueError(f"{name}: is a directory, not a scenario file (give a .toml file or a built-in name)")
    scenario = load_scenario(name)
    if getattr(args, "quick", False):
        scenario = harness.coarsen(scenario, QUICK_FREQUENCIES, QUICK_RUNS)
    if getattr(args, "starts", None) is not None:
        scenario = scenario.with_starts(args.starts)
    return scenario


def executor_of(args):
    return make_executor(workers=args.workers, dask=args.dask, timeout=args.dask_timeout)


def run_sweep(args, scenario: Scenario, solvers, executor, out=None):
    options = cli_options.solver_options_of(args, scenario, solvers)
    refused = harness.unsupported(scenario, solvers, options)
    for solver in solvers:
        modes = [mode for name, mode in refused if name == solver]
        if modes:
            say(f"note: {scenario.name}: {solver} skips mode(s) {', '.join(map(repr, modes))}: {refused[solver, modes[0]]}")
    return harness.sweep(scenario, solvers, out=out, executor=executor, batch=args.batch_size, options=options,
                         progress=False if args.quiet else None)


def default_out(scenario: Scenario, folder: Path | None = None, suffix: str = ".parquet") -> Path:
    """``folder/NAME.parquet`` with the scenario's name made safe (a note when it changed)."""
    stem = safe_file_stem(scenario.name)
    if stem != scenario.name:
        say(f"note: scenario name {scenario.name!r} is written as {stem!r}")
    return (folder or Path()) / f"{stem}{suffix}"


def figure_out(out: str | None, stem: str) -> Path:
    """The image ``ctma figure`` writes: ``--out`` (a .png, .svg or .pdf file, not a folder:
    matplotlib would add ``.png`` to a name without one) or ``STEM.png``; checked before any sweep."""
    if out is None:
        return Path(f"{stem}.png")
    path = Path(out)
    if path.is_dir():
        raise ValueError(f"--out {out}: is a folder; give an image file ({', '.join(FIGURE_SUFFIXES)})")
    if path.suffix.lower() not in FIGURE_SUFFIXES:
        raise ValueError(f"--out {out}: expected an image file ending in {', '.join(FIGURE_SUFFIXES)}")
    return path


def starts_samples(args, scenarios, out_dir: Path) -> dict:
    """The starts' measure of the report (``STARTS_SAMPLE``: the first runs of figure 8 and crlb with
    ``RECOMMENDED_STARTS``): scenario name -> (sample scenario, its table's path); none with
    ``--starts`` (the main sweeps have them already) or ``--quick``."""
    if args.starts is not None or args.quick:
        return {}
    out = {}
    for scenario in scenarios:
        runs = STARTS_SAMPLE.get(scenario.name)
        if runs is None:
            continue
        sample = harness.coarsen(scenario, len(scenario.frequencies), runs, len(scenario.delay_stds))
        path = out_dir / f"{safe_file_stem(scenario.name)}_{RECOMMENDED_STARTS}starts.parquet"
        check_output(path)
        out[scenario.name] = (sample.with_starts(RECOMMENDED_STARTS), path)
    return out


def figures_module():
    """:mod:`constrained_tma.figures`, imported when a command draws (matplotlib on the Agg backend:
    the CLI only writes files, never needs a display)."""
    import matplotlib

    matplotlib.use("Agg")
    from .. import figures

    return figures
