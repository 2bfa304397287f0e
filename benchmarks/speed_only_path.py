"""Benchmark: the speed-only path, comparable across versions of the toolkit.

    python benchmarks/speed_only_path.py [--repeats 3] [--solvers NAME ...] [--scenario fig6]

On the figure-6 grid (61 frequencies, d/L = 1e-3; ``--scenario fig7`` for figure 7's), per
solver and mode (unconstrained, equality, inequality), the median over the grid of the fastest
of ``--repeats`` solves, in ms and as a ratio to a plain ``scipy.optimize.least_squares(
method="trf")`` call on the same residuals, timed in the same run (code that does not change
between versions of this project, so the ratios of two versions, each run on its own, can be
compared on a shared machine). Uses only the public API that every version has: run it with
each version installed to compare them.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from scipy.optimize import least_squares

import constrained_tma as ctma


def fastest(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        tic = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - tic)
    return best


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--solvers", nargs="+", default=None)
    parser.add_argument("--scenario", default="fig6", help="a scenario with a frequency grid (fig6, fig7)")
    args = parser.parse_args(argv)
    scenario = ctma.load_scenario(args.scenario)
    cases = [scenario.realize(frequency=f) for f in scenario.frequencies]
    solvers = args.solvers or ctma.available_solvers()
    for name in solvers:  # imports and IPOPT builds before timing
        for mode in ("unconstrained", "equality", "inequality"):
            if name != "scipy-lsq" or mode == "unconstrained":
                ctma.solve(cases[0].modes[mode], name)
    times: dict[tuple[str, str], list[float]] = {}
    reference = []
    for case in cases:
        p = case.problem
        reference.append(fastest(lambda: least_squares(p.residuals, p.x0, jac=p.jacobian, method="trf"), args.repeats))
        for mode in ("unconstrained", "equality", "inequality"):
            for name in solvers:
                if name == "scipy-lsq" and mode != "unconstrained":
                    continue
                times.setdefault((name, mode), []).append(
                    fastest(lambda: ctma.solve(case.modes[mode], name), args.repeats))
    ref_ms = statistics.median(reference) * 1e3
    print(f"version {ctma.__version__}; reference least_squares(trf): {ref_ms:.2f} ms median")
    print(f"{'mode':<14}{'solver':<14}{'median ms':>10}{'/ reference':>12}")
    for (name, mode), values in sorted(times.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        ms = statistics.median(values) * 1e3
        print(f"{mode:<14}{name:<14}{ms:>10.2f}{ms / ref_ms:>12.2f}")


if __name__ == "__main__":
    main()
