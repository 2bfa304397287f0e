"""Study: how many starts (``ctma.solve(..., starts=K)``) remove the wrong minima, and what they cost.

    python benchmarks/starts_study.py [--starts 1 3 5] [--runs 30] [--workers 2]

Task sets, each solved by every constrained solver with each K:

- ``fig8``: figure 8's grid (25 frequencies x ``--runs`` Monte Carlo runs), equality and inequality modes;
- ``crlb``: the Cramer-Rao scenario, ``--runs`` x 10 runs, equality and inequality modes;
- ``combined``: bounds active together on harder geometries, 20 noise seeds each: the rotated array
  of figure 7 (theta0 = 0.005, f_n = 1) with noise 5e-5 s and speed in [0.98, 1.5] S_true plus
  ``range_at(0)`` in [0.97, 1.0001] R_true (an independent review found sqp-box and sqp-soc at 7
  times the best cost there in 20 of 20 seeds); the same with the contact's course 10 deg (where
  one start finds the worse minimum for 8 to 10 of 10 seeds); the same with the speed held at S_true and the known
  side; and figure 8's distorted array off broadside (bearing 160 deg) with speed <= 1.2 S_true and
  a course arc of 20 deg about the truth.

The best known cost of a task is the least cost of any successful solve of it (every solver, every
K). Printed per set, solver and K: the share of successes more than ``WORSE_RTOL`` (1e-5) relative
above it (a worse minimum), the success rate, and the median time as a ratio to the same solver's
with one start, measured in the same run (solves interleaved by task); then ``solve_batch``'s cost
per problem with the most starts against one. Slow (minutes): not part of the test suite.
"""

from __future__ import annotations

import argparse
import statistics
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

import constrained_tma as ctma
from constrained_tma import Constraint, course, range_at, speed
from constrained_tma.study.harness import realization_seed

WORSE_RTOL = 1e-5
SOLVERS = ("gauss-newton", "ipopt", "sqp-box", "sqp-soc", "scipy-slsqp")


def _grid_problems(name: str, runs: int) -> list[tuple[str, str, object]]:
    scenario = ctma.load_scenario(name)
    seed = scenario.sweep["seed"]
    out = []
    frequencies = scenario.frequencies if name == "fig8" else [scenario.perturbation["frequency"]]
    count = runs if name == "fig8" else 10 * runs
    for frequency in frequencies:
        for run in range(count):
            case = scenario.realize(frequency, seed=realization_seed(seed, run))
            out += [(name, mode, case.modes[mode]) for mode in ("equality", "inequality")]
    return out


def _noisy(name: str, noise: float, seed: int, **contact):
    data = ctma.load_scenario(name).to_dict()
    data["noise"] = {**data["noise"], "delay_std_s": noise}
    data["contact"] = {**data["contact"], **contact}
    return ctma.Scenario.from_dict(data, source=f"<{name} noisy>").realize(1.0, seed=seed)


def _combined_problems() -> list[tuple[str, str, object]]:
    out = []
    for seed in range(20):
        case = _noisy("fig7", 5e-5, seed)
        base, truth = case.problem.with_constraints(), case.truth
        s_true = float(np.hypot(*truth[2:]))
        r_true = float(np.hypot(*(truth[:2] - base.sensors[0][1])))
        band = base.with_constraints(Constraint(speed(), 0.98 * s_true, 1.5 * s_true),
                                     Constraint(range_at(0.0), 0.97 * r_true, 1.0001 * r_true))
        turned = _noisy("fig7", 5e-5, seed, course_deg=10.0)
        t_base, t_truth = turned.problem.with_constraints(), turned.truth
        t_range = float(np.hypot(*(t_truth[:2] - t_base.sensors[0][1])))
        course10 = t_base.with_constraints(Constraint(speed(), 0.98 * s_true, 1.5 * s_true),
                                           Constraint(range_at(0.0), 0.97 * t_range, 1.0001 * t_range))
        held = base.with_constraints(Constraint(speed(), s_true, s_true),
                                     Constraint(range_at(0.0), 0.97 * r_true, 1.0001 * r_true)).with_known_side()
        off = _noisy("fig8", 5e-5, seed, bearing_deg=160.0)
        c_true = float(np.degrees(np.arctan2(*off.truth[2:])) % 360.0)
        arc = off.problem.with_constraints(Constraint(speed(), None, 1.2 * s_true),
                                           Constraint(course(), c_true - 10.0, c_true + 10.0))
        out += [("combined", "speed+range", band), ("combined", "speed+range c=10", course10),
                ("combined", "speed=+range+side", held),
                ("combined", "off-broadside", arc)]
    return out


def _solve_task(args):
    """Every (solver, K) on one task, interleaved: (cost, success, seconds) per pair."""
    problem, starts = args
    out = {}
    for solver in SOLVERS:
        for k in starts:
            tic = time.perf_counter()
            try:
                res = ctma.solve(problem, solver, starts=k)
                out[solver, k] = (res.cost, res.success, time.perf_counter() - tic)
            except ValueError:      # a solver that refuses the problem: not applicable
                out[solver, k] = (np.nan, False, np.nan)
    return out


def batch_ratio(starts: int, repeats: int = 3) -> str:
    """``solve_batch`` of 120 fig8 problems (40 runs x 3 modes) with ``starts`` against one start:
    gauss-newton's stacks hold every start and anchor; the fastest of ``repeats``, CPU time."""
    scenario = ctma.load_scenario("fig8")
    problems = [p for run in range(40) for p in scenario.realize(1.0, seed=realization_seed(7, run)).modes.values()]
    times = {}
    for k in (1, starts):
        best = np.inf
        for _ in range(repeats):
            tic = time.process_time()
            ctma.solve_batch(problems, "gauss-newton", starts=k)
            best = min(best, time.process_time() - tic)
        times[k] = best / len(problems)
    return (f"solve_batch, gauss-newton, fig8 (120 problems): {1e6 * times[1]:.0f} us a problem with one start, "
            f"{1e6 * times[starts]:.0f} us with {starts} (x{times[starts] / times[1]:.1f}: {starts} starts and one anchor)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, nargs="+", default=[1, 3, 5])
    parser.add_argument("--runs", type=int, default=30, help="fig8 runs per frequency (crlb: 10 times as many)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    tasks = _grid_problems("fig8", args.runs) + _grid_problems("crlb", args.runs) + _combined_problems()
    tic = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        solved = list(pool.map(_solve_task, [(p, args.starts) for _, _, p in tasks], chunksize=8))
    print(f"{len(tasks)} tasks x {len(SOLVERS)} solvers x K in {args.starts}: {time.perf_counter() - tic:.0f} s")
    print(f"{'set':9s} {'mode':18s} {'solver':12s} " + " ".join(f"{'K=' + str(k):>22s}" for k in args.starts))
    groups: dict = {}
    for (name, mode, _), result in zip(tasks, solved):
        groups.setdefault((name, mode), []).append(result)
    for (name, mode), results in groups.items():
        best = [np.nanmin([c if ok else np.nan for c, ok, _ in r.values()] + [np.inf]) for r in results]
        for solver in SOLVERS:
            cells = []
            base = statistics.median(r[solver, args.starts[0]][2] for r in results
                                     if np.isfinite(r[solver, args.starts[0]][2]))
            for k in args.starts:
                ok = [(r[solver, k][0], b) for r, b in zip(results, best) if r[solver, k][1]]
                worse = sum(c > b * (1 + WORSE_RTOL) for c, b in ok)
                times = [r[solver, k][2] for r in results if np.isfinite(r[solver, k][2])]
                ratio = statistics.median(times) / base if times else np.nan
                share, done = 100 * worse / max(len(ok), 1), 100 * len(ok) / len(results)
                cells.append(f"{share:5.1f}% w {done:5.1f}% ok x{ratio:4.1f}")
            print(f"{name:9s} {mode:18s} {solver:12s} " + " ".join(f"{c:>22s}" for c in cells))
    print("cells: worse minimum among the successes, success rate, median time over one start's")
    print(batch_ratio(max(args.starts)))


if __name__ == "__main__":
    main()
