"""Benchmark: per solver and mode on the figure-6 grid, median solve time, median iterations and
success rate, with each time as a ratio to the SciPy baseline measured in the same run
(``scipy-lsq`` for the unconstrained mode, ``scipy-slsqp`` for the constrained ones); then the
paper's ``gauss-newton`` against ``scipy.optimize.least_squares`` with the same analytic
Jacobian, and IPOPT's build cost against its per-solve overhead once built.

    python benchmarks/bench.py [--repeats 3] [--solvers gauss-newton ipopt ...]

Solvers are interleaved case by case and the fastest of ``--repeats`` solves is kept, so the
shared machine's load falls on every solver alike; compare the ratios, not the absolute times.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from scipy.optimize import least_squares

import constrained_tma as ctma

BASELINE = {"unconstrained": "scipy-lsq"}
CONSTRAINED_BASELINE = "scipy-slsqp"


def fastest(fn, repeats: int):
    """The result with the smallest wall time over ``repeats`` calls, and that time."""
    best, best_time = None, np.inf
    for _ in range(repeats):
        tic = time.perf_counter()
        out = fn()
        elapsed = time.perf_counter() - tic
        if elapsed < best_time:
            best, best_time = out, elapsed
    return best, best_time


def solver_table(cases, modes, solvers, repeats):
    rows = {}
    for case in cases:
        for mode in modes:
            for name in solvers:
                if name == "scipy-lsq" and mode != "unconstrained":
                    continue
                res, _ = fastest(lambda: ctma.solve(case.modes[mode], name), repeats)
                rows.setdefault((name, mode), []).append(res)
    print(f"figure-6 grid: {len(cases)} frequencies, d/L = 1e-3, fastest of {repeats} solves per case")
    print(f"{'mode':<14}{'solver':<14}{'median ms':>10}{'ratio':>8}{'median it':>10}{'success':>9}")
    for mode in modes:
        base = BASELINE.get(mode, CONSTRAINED_BASELINE)
        base_ms = statistics.median(r.solve_time for r in rows[(base, mode)]) * 1e3 if (base, mode) in rows else np.nan
        for name in solvers:
            if (name, mode) not in rows:
                continue
            results = rows[(name, mode)]
            ms = statistics.median(r.solve_time for r in results) * 1e3
            print(f"{mode:<14}{name:<14}{ms:>10.2f}{ms / base_ms:>8.2f}"
                  f"{statistics.median(r.iterations for r in results):>10.0f}"
                  f"{np.mean([r.success for r in results]):>9.2f}")
        print(f"{'':<14}(ratio: time / {base})")


def gauss_newton_vs_least_squares(cases, repeats):
    gn, sp, gap = [], [], []
    for case in cases:
        p = case.problem
        r, t_gn = fastest(lambda: ctma.solve(p, "gauss-newton"), repeats)
        s, t_sp = fastest(lambda: least_squares(p.residuals, p.x0, jac=p.jacobian, method="trf", x_scale="jac",
                                                xtol=1e-12, ftol=1e-12, gtol=1e-12), repeats)
        gn.append(t_gn); sp.append(t_sp); gap.append(abs(r.cost - p.cost(s.x)) / p.cost(s.x))
    med_gn, med_sp = statistics.median(gn) * 1e3, statistics.median(sp) * 1e3
    print(f"\nunconstrained, same analytic Jacobian: gauss-newton {med_gn:.2f} ms, "
          f"scipy least_squares(trf) {med_sp:.2f} ms, ratio {med_gn / med_sp:.2f}, max cost gap {max(gap):.1e}")


def ipopt_overhead(scenario):
    from constrained_tma.solvers import casadi_

    base = scenario.realize(frequency=1.0).modes["inequality"]
    odd = ctma.Problem(times=base.times[:-3], delays=base.delays[:-3], sensors=base.sensors[:-3], sigma=base.sigma,
                       sound_speed=base.sound_speed, speed_bounds=base.speed_bounds)   # a shape not built yet
    builds = casadi_.build_count()
    tic = time.perf_counter()
    first = ctma.solve(odd, "ipopt")
    first_ms = (time.perf_counter() - tic) * 1e3
    again = [ctma.solve(odd, "ipopt") for _ in range(10)]
    solve_ms = statistics.median(r.solve_time for r in again) * 1e3
    own_ms = statistics.median(r.extras.get("t_wall_total", np.nan) for r in again) * 1e3
    print(f"\nipopt: first solve of a new shape {first_ms:.1f} ms ({casadi_.build_count() - builds} build, "
          f"{first.status.name}); once built {solve_ms:.2f} ms per solve, of which IPOPT itself {own_ms:.2f} ms")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="solves per case; the fastest is kept")
    parser.add_argument("--solvers", nargs="+", default=None, help="default: every installed solver")
    args = parser.parse_args(argv)
    solvers = args.solvers or ctma.available_solvers()
    scenario = ctma.load_scenario("fig6")
    cases = [scenario.realize(frequency=f) for f in scenario.frequencies]
    for name in solvers:                 # build and import everything before timing
        for mode in scenario.mode_names:
            if not (name == "scipy-lsq" and mode != "unconstrained"):
                ctma.solve(cases[0].modes[mode], name)
    solver_table(cases, scenario.mode_names, solvers, args.repeats)
    gauss_newton_vs_least_squares(cases, args.repeats)
    if "ipopt" in solvers:
        ipopt_overhead(scenario)


if __name__ == "__main__":
    main()
