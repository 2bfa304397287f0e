"""Coverage of the Result's covariance on the crlb scenario: the share of Monte Carlo estimates
inside the 95% ellipsoid of the state (4 dof; 3 under the equality bound), the 95% position
ellipse at t = 0 (2 dof), and the range's +-1.96 std interval, with 99% Clopper-Pearson
intervals. ``tests/test_covariance.py`` checks the cases that hold; this prints them all.

    python benchmarks/covariance_coverage.py [--runs 1000] [--solver gauss-newton]
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import stats

import constrained_tma as ctma
from constrained_tma.analysis.consistency import nees
from constrained_tma.model.covariance import polar_jacobian


def _share(inside) -> str:
    inside = np.asarray(inside, dtype=bool)
    ci = stats.binomtest(int(inside.sum()), inside.size).proportion_ci(0.99, method="exact")
    return f"{inside.mean():.3f} [{ci.low:.3f}, {ci.high:.3f}]"


def coverage(noise: float, mode: str, runs: int, solver: str) -> list[str]:
    data = ctma.load_scenario("crlb").to_dict()
    scenario = ctma.Scenario.from_dict({**data, "noise": {"delay_std_s": noise}}, source="<crlb>")
    cases = [scenario.realize(frequency=1.0, amplitude=0.0, seed=seed) for seed in range(runs)]
    results = ctma.solve_batch([c.modes[mode] for c in cases], solver)
    pairs = [(c, r) for c, r in zip(cases, results) if r.success]
    problem = cases[0].modes[mode]
    dof = 3 if mode == "equality" else 4
    state, position, ranges = [], [], []
    for case, result in pairs:
        e, cov = result.x - case.truth, result.covariance
        state.append(nees(e, np.zeros(4), cov) <= stats.chi2.ppf(0.95, dof))
        position.append(e[:2] @ np.linalg.inv(cov[:2, :2]) @ e[:2] <= stats.chi2.ppf(0.95, 2))
        g = polar_jacobian(problem, result.x)[0]
        error = ctma.polar_state(result.x, problem)["range"] - ctma.polar_state(case.truth, problem)["range"]
        ranges.append(abs(error) <= 1.959963984540054 * np.sqrt(g @ cov @ g))
    return [f"{noise:g}", mode, str(len(pairs)), _share(state), _share(position), _share(ranges)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--solver", default="gauss-newton")
    args = parser.parse_args()
    print("| delay std (s) | mode | runs | state ellipsoid | position ellipse | range interval |")
    print("|---|---|---|---|---|---|")
    for noise in (1e-7, 1e-6, 1e-5, 5e-5):
        for mode in ("unconstrained", "inequality", "equality"):
            print("| " + " | ".join(coverage(noise, mode, args.runs, args.solver)) + " |", flush=True)


if __name__ == "__main__":
    main()
