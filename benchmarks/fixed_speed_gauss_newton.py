"""Study: is the figure-7a crawl of gauss-newton the slack penalty's doing, or Gauss-Newton's?

Solves the fixed-speed problem (speed held at S_true by construction: state r_x, r_y, course)
with plain step-halving Gauss-Newton, no penalty at all, from the unconstrained estimate, on
every third point of the figure-7 rotation grid, and prints iterations, halvings, cost and
course error. Where it needs hundreds of halvings, the limitation is the method's.

    python benchmarks/fixed_speed_gauss_newton.py [--max-iterations 200]
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.linalg import solve_triangular

import constrained_tma as ctma


def fixed_speed_state(q, speed):
    return np.array([q[0], q[1], speed * np.sin(q[2]), speed * np.cos(q[2])])


def residuals_and_jacobian(problem, q, speed):
    f, jac = problem.residuals_and_jacobian(fixed_speed_state(q, speed))
    chain = np.zeros((4, 3))
    chain[0, 0] = chain[1, 1] = 1.0
    chain[2, 2], chain[3, 2] = speed * np.cos(q[2]), -speed * np.sin(q[2])
    return f, jac @ chain


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-iterations", type=int, default=200)
    args = parser.parse_args(argv)
    scenario = ctma.load_scenario("fig7")
    speed = scenario.contact["speed"]
    print(f"{'f_n':>7} {'iterations':>10} {'halvings':>9} {'cost':>13} {'course error [deg]':>19}")
    for frequency in scenario.frequencies[::3]:
        case = scenario.realize(frequency=frequency)
        start = ctma.solve(case.problem, "gauss-newton").x
        q = np.array([start[0], start[1], np.arctan2(start[2], start[3])])
        f, jac = residuals_and_jacobian(case.problem, q, speed)
        iterations = halvings = 0
        while iterations < args.max_iterations:
            qmat, upper = np.linalg.qr(jac)
            step = solve_triangular(upper, -(qmat.T @ f))
            cost, z = float(f @ f), 1.0
            for _ in range(40):
                f_trial, jac_trial = residuals_and_jacobian(case.problem, q + z * step, speed)
                if f_trial @ f_trial < cost:
                    break
                z, halvings = z / 2, halvings + 1
            q, f, jac, iterations = q + z * step, f_trial, jac_trial, iterations + 1
            if (cost - f @ f) / cost < 1e-10:
                break
        course = ctma.errors(fixed_speed_state(q, speed), case.truth, case.problem)["course"]
        print(f"{frequency:7.3f} {iterations:10d} {halvings:9d} {float(f @ f):13.6e} {course:19.4f}")


if __name__ == "__main__":
    main()
