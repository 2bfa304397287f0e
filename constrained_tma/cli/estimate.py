"""``ctma estimate`` (a track with its uncertainty from a recording) and ``ctma record`` (a
recording written from a scenario).

``ctma estimate RECORDING [--nav NAV] [--header FILE] [--set KEY=VALUE ...] [--solver ...]
[--option KEY=VALUE ...] [--window SECONDS --step SECONDS] [--at end|middle|start]
[--constraint TEXT ...] [--starts K] --out DIR`` (or ``--example`` for the shipped recording)
writes ``DIR/estimates.csv`` and ``DIR/estimates.parquet`` (one row per window and solver,
:mod:`constrained_tma.study.estimate`), ``DIR/track.png`` (:mod:`constrained_tma.figures.track`)
and prints the loader's notes and a summary. Bad input (a malformed recording, a header key, a
constraint, a window) is one line and exit 2; Ctrl-C keeps the rows finished so far
(``estimates.partial.csv``).

``ctma record SCENARIO --out FILE [--nav NAV] [--presumed ARRAY] [--frequency F] [--amplitude A]
[--seed S] [--origin EAST,NORTH]`` writes one realization of a scenario in the recording format
(docs/recordings.md), with its truth.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from ..recording import example_path, read_recording, write_scenario_recording
from ..study import harness
from ..study.estimate import estimate_notes, estimate_rows, preflight
from ..study.limits_text import parse_limits
from ..study.outputs import make_folder
from ..study.storage import write_table
from ..study.windows import AT, MIN_SAMPLES, windows
from .inputs import DEFAULT_SOLVER, scenario_of, solver_names
from .options import (add_option_argument, add_solver_argument, checked_options, finite_float, frequency, nonempty_path,
                      nonnegative_int, positive_float)
from .text import format_table, plain

__all__ = ["add_estimate_commands", "cmd_estimate", "cmd_record"]

SUMMARY = (("solver", "solver"), ("window", "window"), ("at_s", "at (s)"), ("range_m", "range (m)"),
           ("range_std_m", "+- (m)"), ("bearing_deg", "bearing (deg)"), ("bearing_std_deg", "+- (deg)"),
           ("speed_mps", "speed (m/s)"), ("speed_std_mps", "+- (m/s)"), ("course_deg", "course (deg)"),
           ("course_std_deg", "+- (deg)"), ("err_range_m", "range err (m)"), ("err_speed_mps", "speed err (m/s)"),
           ("status", "status"), ("consistent", "consistent"))
PRESUMED = ("straight", "tow-path", "sensors")


def _recording(args):
    if args.example and args.recording:
        raise ValueError("give a RECORDING file or --example, not both")
    if not args.example and not args.recording:
        raise ValueError("give a RECORDING file (.csv or .parquet), or --example for the shipped one")
    path = example_path() if args.example else Path(args.recording)
    return read_recording(path, nav=args.nav, header=args.header, overrides=args.set or ())


def _summary(table: pd.DataFrame) -> str:
    shown = [c for c, _ in SUMMARY if c in table.columns]
    headers = [h for c, h in SUMMARY if c in table.columns]
    return format_table(headers, [[plain(v) for v in row] for row in table[shown].itertuples(index=False)])


def _progress(total: int, quiet: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc="windows", unit="solve", disable=quiet or not sys.stderr.isatty(),
                dynamic_ncols=True, file=sys.stderr)


def cmd_estimate(args) -> int:
    recording = _recording(args)
    solvers = list(harness.check_solvers(solver_names(args) or [DEFAULT_SOLVER], {}))
    options = checked_options(args.option, solvers)
    limits = parse_limits(args.constraint, recording.spacing_m)
    if recording.samples < MIN_SAMPLES:
        raise ValueError(f"{recording.source}: {recording.samples} data rows: an estimate needs at least {MIN_SAMPLES}")
    chosen, notes = windows(recording.times, args.window, args.step)
    preflight(recording, chosen[0], solvers, limits, args.at, options)
    out = Path(args.out)
    make_folder(out, out / "estimates.csv")
    for note in (*recording.notes, *notes):
        print(f"note: {note}")
    rows: list = []
    try:
        with _progress(len(chosen) * len(solvers), args.quiet) as bar:
            table = estimate_rows(recording, chosen, solvers, limits, args.at, args.starts or 1, options, rows=rows,
                                  progress=bar.update, carry=not args.cold)
    except KeyboardInterrupt:
        if rows:
            pd.DataFrame(rows).to_csv(out / "estimates.partial.csv", index=False)
            print(f"interrupted: {len(rows)} rows kept in {out / 'estimates.partial.csv'}", file=sys.stderr)
        raise
    if recording.sigma is None:
        print("note: the recording gives no delay std: sigma is estimated per window from its residuals "
              "(sigma_s), and the chi-square test is not made")
    table.to_csv(out / "estimates.csv", index=False)
    write_table(table, out / "estimates.parquet", {"recording": recording.source, "table": "estimates-1"})
    (out / "estimates.partial.csv").unlink(missing_ok=True)     # an interrupted run's rows, now superseded
    figure = _figure(table, recording, out, len(chosen))
    print(_summary(table))
    for note in estimate_notes(recording, table):
        print(f"note: {note}")
    print(f"{len(table)} estimate(s) ({len(chosen)} window(s) x {len(solvers)} solver(s)): {out / 'estimates.csv'}"
          + (f", {figure}" if figure else ""))
    return 0


def _figure(table: pd.DataFrame, recording, out: Path, windows_count: int) -> Path | None:
    """``out/track.png``, or None (and no stale figure left) when no window has an estimate to draw."""
    from ..figures.track import save_track_figure

    path = out / "track.png"
    if "east_m" not in table or not table["east_m"].notna().any():
        path.unlink(missing_ok=True)
        print("note: no window has an estimate to draw: no figure", file=sys.stderr)
        return None
    truth = None if recording.truth is None else recording.truth * recording.spacing_m
    return save_track_figure(table, path, observer_m=recording.observer * recording.spacing_m, truth_m=truth,
                             times_s=recording.times, title=f"{Path(recording.source).name}: {windows_count} window(s)")


def _origin(text: str) -> tuple[float, float]:
    """``--origin EAST,NORTH`` (m), checked as parsed."""
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected EAST,NORTH in metres, got {text!r}")
    return finite_float(parts[0]), finite_float(parts[1])


def cmd_record(args) -> int:
    scenario = scenario_of(args)
    if args.nav and Path(args.nav).resolve() == Path(args.out).resolve():
        raise ValueError(f"--nav {args.nav}: the navigation would overwrite the recording (--out): give another file")
    for target in (Path(args.out), *([Path(args.nav)] if args.nav else [])):
        make_folder(target.parent, target)
    paths = write_scenario_recording(scenario, args.out, frequency=args.frequency, amplitude=args.amplitude,
                                     seed=args.seed, presumed=args.presumed, nav_path=args.nav,
                                     origin_m=args.origin)
    print(f"{scenario.name}: {', '.join(str(p) for p in paths)}")
    return 0


def add_estimate_commands(sub) -> None:
    p = sub.add_parser("estimate", help="estimate a contact track with its uncertainty from a recording of "
                       "delays and navigation (docs/recordings.md)")
    p.add_argument("recording", nargs="?", help="recording file (.csv or .parquet) with its header")
    p.add_argument("--example", action="store_true", help="use the recording shipped with the package")
    p.add_argument("--nav", metavar="FILE", type=nonempty_path, help="navigation table (default: the header's "
                   "navigation.file, else the recording's own columns)")
    p.add_argument("--header", metavar="FILE.toml", type=nonempty_path, help="a header file over the embedded one")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="header key over the files' (repeatable), e.g. geometry.sensor_spacing_m=250, "
                        "contact.side=port")
    add_solver_argument(p, f"solver(s) (default {DEFAULT_SOLVER})")
    add_option_argument(p)
    p.add_argument("--window", type=positive_float, metavar="SECONDS", help="window length (default: the whole "
                   "recording, one estimate)")
    p.add_argument("--step", type=positive_float, metavar="SECONDS", help="step between windows (default: a "
                   "quarter of the window)")
    p.add_argument("--at", choices=AT, default="end", help="the time each window's state refers to (default end)")
    p.add_argument("--constraint", action="append", metavar="TEXT",
                   help="constraint in absolute units (repeatable): 'speed <= 4 m/s', '1 kn <= speed <= 8 kn', "
                        "'course in [30, 60] deg', 'range >= 2 km', 'known side'")
    p.add_argument("--cold", action="store_true", help="start each window from its own initial fix alone (the "
                   "paper's start; default: also from the previous window's estimate)")
    p.add_argument("--out", metavar="DIR", type=nonempty_path, required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=cmd_estimate)

    p = sub.add_parser("record", help="write one realization of a scenario as a recording (delays, navigation, "
                       "truth)")
    p.add_argument("scenario", help="built-in scenario name or path to a TOML file")
    p.add_argument("--out", metavar="FILE", type=nonempty_path, required=True, help="recording file, .csv or .parquet")
    p.add_argument("--nav", metavar="FILE", type=nonempty_path,
                   help="write the navigation to this file at 1 s (default: in the recording's rows)")
    p.add_argument("--presumed", choices=PRESUMED, default="tow-path", help="the header's presumed array")
    p.add_argument("--frequency", type=frequency, help="f_n (default: the scenario's)")
    p.add_argument("--amplitude", type=finite_float, help="perturbation amplitude (default: the scenario's)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="realization seed (default 0)")
    p.add_argument("--origin", type=_origin, default=(0.0, 0.0), metavar="EAST,NORTH",
                   help="the frame's origin in metres (default 0,0)")
    p.set_defaults(handler=cmd_record)
