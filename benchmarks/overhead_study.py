"""Per-solve overhead of ``scipy-slsqp``, ``sqp-box`` and ``sqp-soc``: before against after, one run.

The problems are the sweeps' own, realized as the harness realizes them (seed
``realization_seed(sweep seed, run)``, the point's noise level and turn): fig8 at its
frequencies and its first ``--runs`` runs, the fig6 and fig7 grids (one run), crlb if asked
(its noise levels, first ``--runs`` runs), each in the modes unconstrained, equality and
inequality; and the general-bounds catalogue of ``tests/test_general_bounds.py`` (mode
``general``). Per problem and solver the script solves with

- *after*: the solver of this checkout;
- *before*: the same solver class from ``solvers/`` at git revision ``--before`` (extracted with
  ``git archive`` into a temporary directory and imported as a package of its own), unless
  ``--before none``;
- with ``--ablate``, scipy-slsqp of this checkout with one change undone each (:data:`ABLATIONS`);

all through the same copy of the front door's steps (options, ``check``, ``run``, the Result
of :func:`constrained_tma.dispatch.make_result`), so that only the solver differs; and
*baseline*, the user's SciPy code of issue 11 (:mod:`user_scipy`): ``least_squares_fit``
unconstrained, ``slsqp_fit`` with the speed bound (none for the catalogue's other bounds).
Interleaved in a new random order each repeat, the fastest of ``--repeats`` kept. It prints per
set, mode and solver the median and total time, after/before and after/baseline ratios (of the
medians), and the correctness gate: the same status and the cost within 1e-9 relative (or an
identical x) per problem, with the counts of identical x, iterations and evaluations.

    python benchmarks/overhead_study.py [--before 2221ead] [--sets fig8 fig6 fig7 catalogue crlb]
        [--runs 4] [--repeats 3] [--solvers scipy-slsqp sqp-box sqp-soc] [--ablate]
"""

from __future__ import annotations

import argparse
import importlib
import io
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

import constrained_tma as ctma
from constrained_tma import dispatch
from constrained_tma.study import harness
from constrained_tma.solvers import get_solver

sys.path.insert(0, str(Path(__file__).resolve().parent))
import user_scipy  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SOLVERS = ("scipy-slsqp", "sqp-box", "sqp-soc")
COST_RTOL = 1e-9


def solvers_at(rev: str):
    """The ``solvers`` package at git revision ``rev``, imported as ``solvers_<rev>``."""
    data = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "solvers"], check=True,
                          capture_output=True).stdout
    where = tempfile.mkdtemp(prefix="ctma_overhead_")
    name = "solvers_" + "".join(c if c.isalnum() else "_" for c in rev)
    with tarfile.open(fileobj=io.BytesIO(data)) as archive:
        archive.extractall(where, filter="data")
    os.rename(os.path.join(where, "solvers"), os.path.join(where, name))
    sys.path.insert(0, where)
    return importlib.import_module(name)


def front_door(impl, name: str):
    """``ctma.solve(problem, name, x0=x0)`` with the solver instance ``impl`` (dispatch.solve's
    steps; a solver raising past it would stop the study, as it should here)."""
    def solve(problem, x0):
        _, merged = dispatch.resolve_options(impl, {})
        impl.check(problem, merged)
        tic = time.perf_counter()
        outcome = impl.run(problem, np.array(x0, dtype=float), merged)
        elapsed = time.perf_counter() - tic
        return dispatch.make_result(problem, name, outcome.x, outcome.status, outcome.iterations,
                                outcome.evaluations, elapsed, outcome.extras, cost=getattr(outcome, "cost", None))
    return solve


def problems(sets, runs: int):
    """``(set, mode, problem, x0)`` of every problem studied: a scenario's sweep points (realized
    as the harness realizes them) with ``run < runs``; the set ``catalogue`` is the
    general-bounds catalogue of ``tests/test_general_bounds.py`` (mode ``general``), each case
    from the test's start and from ``problem.x0``."""
    out = []
    for name in sets:
        if name == "catalogue":
            sys.path.insert(0, str(ROOT / "tests"))  # the test modules import their helpers flat
            import test_general_bounds as catalogue

            for case_id in catalogue.CASES:
                p, truth = catalogue.build(case_id)
                out += [(name, "general", p, catalogue.start_for(p, truth)), (name, "general", p, p.x0)]
            continue
        scenario = ctma.load_scenario(name)
        seed = scenario.sweep["seed"]
        for point in harness.plan(scenario, ("gauss-newton",)):  # the sweep's grid points, in order
            if point.run >= runs:
                continue
            noise = scenario.noise["delay_std_s"] if point.delay_std_s is None else float(point.delay_std_s)
            turn = scenario.turns[0] if point.turn_deg is None else float(point.turn_deg)
            case = scenario.realize(point.frequency, point.amplitude, seed=harness.realization_seed(seed, point.run),
                                    delay_std_s=noise, turn_deg=turn)
            out += [(name, mode, p, p.x0) for mode, p in case.modes.items()]
    return out


# --ablate: scipy-slsqp with one change undone each (the same numbers; what each change buys).
ABLATIONS = ("slsqp:solve_triangular",)


def ablated(name: str):
    """scipy-slsqp of this checkout with the change ``name`` undone: solve_triangular (with its
    checks) instead of the direct trtrs."""
    from scipy.linalg import solve_triangular

    from constrained_tma.solvers.scipy_ import slsqp as module

    patches = {
        "slsqp:solve_triangular": {"solve_upper": lambda upper, rhs, trans=0, finite=False:
                                   solve_triangular(upper, rhs, trans=trans)},
    }[name]
    solve = front_door(get_solver("scipy-slsqp"), "scipy-slsqp")

    def run(problem, x0):
        saved = {key: getattr(module, key) for key in patches}
        for key, value in patches.items():
            setattr(module, key, value)
        try:
            return solve(problem, x0)
        finally:
            for key, value in saved.items():
                setattr(module, key, value)
    return run


def baseline(problem, x0):
    """The user's SciPy code (from ``problem.x0``); ``None`` for bounds other than one on speed."""
    if not problem.bounds:
        return user_scipy.least_squares_fit(problem)
    if len(problem.bounds) > 1 or problem.bounds[0].q.name != "speed":
        return None
    (bound,) = problem.bounds  # the figures' modes: one speed bound
    return user_scipy.slsqp_fit(problem, bound.lower, bound.upper)


def _solver_of(name: str) -> str:
    return "scipy-slsqp" if name in ABLATIONS else name


def timed(fn, problem, x0):
    tic = time.perf_counter()
    out = fn(problem, x0)
    return out, time.perf_counter() - tic


def parse_args(argv=None) -> argparse.Namespace:
    """The command line of the module docstring."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default="2221ead", help="git revision of the old solvers (default: the last one "
                        "before these changes; 'none': skip)")
    parser.add_argument("--sets", nargs="+", default=["fig8", "fig6", "fig7", "catalogue"])
    parser.add_argument("--runs", type=int, default=4, help="Monte Carlo runs per point (fig8: 30, crlb: 100)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--solvers", nargs="+", default=list(SOLVERS))
    parser.add_argument("--ablate", action="store_true", help=f"also time {', '.join(ABLATIONS)}")
    return parser.parse_args(argv)


def variants_of(solver_names, ablations, old) -> dict:
    """The timed variants by ``(name, "after" | "before")``: each solver of this checkout, of the
    old ``solvers`` package ``old`` (if any), and the ablations."""
    variants = {}
    for name in solver_names:
        variants[name, "after"] = front_door(get_solver(name), name)
        if old is not None:
            variants[name, "before"] = front_door(old.get_solver(name), name)
    for name in ablations:
        variants[name, "after"] = ablated(name)
    return variants


def time_all(cases, variants: dict, repeats: int) -> tuple[dict, dict]:
    """Per ``(set, mode, key)`` the fastest of ``repeats`` times of every problem, and per
    ``(problem index, key)`` the last result; the variants and the baseline interleaved."""
    times: dict = {}
    results: dict = {}
    order = np.random.default_rng(0)
    for index, (set_name, mode, p, x0) in enumerate(cases):
        keys = [*variants, ("baseline", "baseline")]
        best = dict.fromkeys(keys, np.inf)
        for repeat in range(repeats):
            # A new random order each time: a variant run right after its twin, or after the
            # baseline's SciPy code, finds code and data warm (measured: up to 12% faster in a
            # fixed order).
            for k in order.permutation(len(keys)):
                key = keys[k]
                fn = baseline if key[0] == "baseline" else variants[key]
                out, elapsed = timed(fn, p, x0)
                if elapsed < best[key]:
                    best[key] = elapsed
                results[index, key] = out
        for key in keys:
            times.setdefault((set_name, mode, key), []).append(best[key])
    return times, results


def print_times(sets, names, cases, times: dict, results: dict) -> None:
    """The table of median and total times per set, mode and solver, with their ratios."""
    print(f"\n{'set':<10}{'mode':<15}{'solver':<24}{'after ms':>9}{'before ms':>10}{'after/before':>13}"
          f"{'baseline ms':>12}{'after/base':>11}{'after s':>9}{'before s':>9}")
    for set_name in sets:
        for mode in ("unconstrained", "equality", "inequality", "general"):
            base = times.get((set_name, mode, ("baseline", "baseline")))
            if not base:
                continue
            with_baseline = [b for b, r in zip(base, [results[i, ("baseline", "baseline")] for i, c in
                                                      enumerate(cases) if c[:2] == (set_name, mode)]) if r is not None]
            base_ms = statistics.median(with_baseline) * 1e3 if with_baseline else np.nan
            for name in names:
                after = times[set_name, mode, (name, "after")]
                before = times.get((set_name, mode, (_solver_of(name), "before")))
                a_ms = statistics.median(after) * 1e3
                b_ms = statistics.median(before) * 1e3 if before else np.nan
                print(f"{set_name:<10}{mode:<15}{name:<24}{a_ms:>9.3f}{b_ms:>10.3f}{a_ms / b_ms:>13.2f}"
                      f"{base_ms:>12.3f}{a_ms / base_ms:>11.2f}{sum(after):>9.3f}"
                      f"{sum(before) if before else np.nan:>9.3f}")


def check_correctness(names, cases, results: dict) -> int:
    """Print the correctness gate (after against before, per problem) and any mismatch; 1 if one."""
    print(f"\ncorrectness: same status and cost within {COST_RTOL:g} relative (or identical x), per problem")
    print(f"{'solver':<24}{'problems':>9}{'gate ok':>8}{'same x':>8}{'same it':>8}{'same ev':>8}{'worst cost rel':>16}")
    failures = []
    for name in names:
        ok = same_x = same_it = same_ev = 0
        worst = 0.0
        for index, (set_name, mode, p, _) in enumerate(cases):
            a, b = results[index, (name, "after")], results[index, (_solver_of(name), "before")]
            identical = np.array_equal(a.x, b.x)
            rel = abs(a.cost - b.cost) / max(abs(b.cost), 1e-300) if np.isfinite(b.cost) else (
                0.0 if not np.isfinite(a.cost) else np.inf)
            worst = max(worst, rel) if np.isfinite(rel) else worst
            good = a.status == b.status and (identical or rel <= COST_RTOL)
            ok += good
            same_x += identical
            same_it += a.iterations == b.iterations
            same_ev += a.evaluations == b.evaluations
            if not good:
                failures.append((name, set_name, mode, index, b.status.name, a.status.name, b.cost, a.cost))
        print(f"{name:<24}{len(cases):>9}{ok:>8}{same_x:>8}{same_it:>8}{same_ev:>8}{worst:>16.2e}")
    for row in failures:
        print("  MISMATCH", *row)
    return 1 if failures else 0


def main(argv=None) -> int:
    """Time every variant on every problem, print the table and the correctness gate; 1 on a mismatch."""
    args = parse_args(argv)
    ablations = list(ABLATIONS) if args.ablate and "scipy-slsqp" in args.solvers else []
    old = solvers_at(args.before) if args.before != "none" else None
    variants = variants_of(args.solvers, ablations, old)
    cases = problems(args.sets, args.runs)
    print(f"{len(cases)} problems ({', '.join(args.sets)}; runs 0..{args.runs - 1}), fastest of "
          f"{args.repeats}, before = {args.before}")
    for fn in variants.values():  # warm up imports and caches
        fn(cases[0][2], cases[0][3])
    times, results = time_all(cases, variants, args.repeats)
    print_times(args.sets, args.solvers + ablations, cases, times, results)
    if old is None:
        return 0
    return check_correctness(args.solvers + ablations, cases, results)


if __name__ == "__main__":
    sys.exit(main())
