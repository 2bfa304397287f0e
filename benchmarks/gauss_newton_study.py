"""Study: how often gauss-newton realizes its speed bound and converges, with and without the
second-order speed correction, on the figure 6a/6b/7a/7b grids and a figure-8 Monte Carlo subset.

    python benchmarks/gauss_newton_study.py [--runs 4] [--every 3]

Prints, per grid and setting: points, successes, points whose estimate misses its bound,
median and max iterations.
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

import constrained_tma as ctma


def figure_scenario(model: str, amplitude: float) -> ctma.Scenario:
    data = ctma.load_scenario("fig6").to_dict()
    data["perturbation"] = {**data["perturbation"], "model": model, "amplitude": amplitude}
    return ctma.Scenario.from_dict(data)


def study(problems, options) -> str:
    results = [ctma.solve(p, "gauss-newton", **options) for p in problems]
    tol = [1e-6 * p.speed_bounds[1] for p in problems]
    missed = sum(r.max_violation > t for r, t in zip(results, tol))
    its = [r.iterations for r in results]
    statuses = Counter(r.status.name for r in results if not r.success)
    return (f"{len(results):4d} {sum(r.success for r in results):8d} {missed:7d} "
            f"{np.median(its):6.0f} {max(its):4d}  {dict(statuses)}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=4, help="Monte Carlo runs of figure 8")
    parser.add_argument("--every", type=int, default=3, help="take every n-th figure-8 frequency")
    args = parser.parse_args(argv)
    grids = {}
    for figure, model, amplitude, mode in [("6a", "distortion", 1e-3, "equality"), ("6b", "distortion", 1e-3, "inequality"),
                                           ("7a", "rotation", 5e-3, "equality"), ("7b", "rotation", 5e-3, "inequality")]:
        scenario = figure_scenario(model, amplitude)
        grids[figure] = [scenario.realize(frequency=f).modes[mode] for f in scenario.frequencies]
    fig8 = ctma.load_scenario("fig8")
    grids["8 (equality)"] = [fig8.realize(frequency=f, seed=np.random.SeedSequence([fig8.sweep["seed"], run])).modes["equality"]
                             for f in fig8.frequencies[::args.every] for run in range(args.runs)]
    print(f"{'grid':<14}{'setting':<20}{'pts':>4} {'success':>8} {'missed':>7} {'med it':>6} {'max':>4}  failures")
    for name, problems in grids.items():
        for label, options in [("paper (no corr.)", {"speed_correction": False}), ("default", {})]:
            print(f"{name:<14}{label:<20}{study(problems, options)}")


if __name__ == "__main__":
    main()
