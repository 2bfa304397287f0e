"""Benchmark: median solve time of gauss-newton against scipy.optimize.least_squares.

Both use the Problem's analytic Jacobian on the same problems (the figure-6 distortion grid,
unconstrained), measured in one run and reported as a ratio, so machine load cancels out.

    python benchmarks/bench.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from scipy.optimize import least_squares

import constrained_tma as ctma


def time_call(fn, repeats: int) -> float:
    best = []
    for _ in range(repeats):
        tic = time.perf_counter()
        fn()
        best.append(time.perf_counter() - tic)
    return min(best)


def scipy_reference(problem):
    return least_squares(problem.residuals, problem.x0, jac=problem.jacobian, method="trf",
                         x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timings per problem (the minimum is kept)")
    args = parser.parse_args(argv)
    scenario = ctma.load_scenario("fig6")
    problems = [scenario.realize(frequency=f).problem for f in scenario.frequencies]
    gn, sp, gn_cost, sp_cost, gn_iters, sp_nfev = [], [], [], [], [], []
    for p in problems:
        gn.append(time_call(lambda: ctma.solve(p, "gauss-newton"), args.repeats))
        sp.append(time_call(lambda: scipy_reference(p), args.repeats))
        r, s = ctma.solve(p, "gauss-newton"), scipy_reference(p)
        gn_cost.append(r.cost); sp_cost.append(p.cost(s.x)); gn_iters.append(r.iterations); sp_nfev.append(s.nfev)
    gap = np.max(np.abs(np.array(gn_cost) - sp_cost) / np.maximum(sp_cost, 1e-300))
    med_gn, med_sp = statistics.median(gn), statistics.median(sp)
    print(f"figure-6 grid, unconstrained, {len(problems)} problems, N = {problems[0].samples} samples")
    print(f"{'solver':<30}{'median time [ms]':>18}{'median iters/nfev':>20}")
    print(f"{'gauss-newton':<30}{med_gn * 1e3:>18.3f}{statistics.median(gn_iters):>20.0f}")
    print(f"{'scipy least_squares (trf)':<30}{med_sp * 1e3:>18.3f}{statistics.median(sp_nfev):>20.0f}")
    print(f"ratio gauss-newton / scipy: {med_gn / med_sp:.3f}   max relative cost gap: {gap:.1e}")


if __name__ == "__main__":
    main()
