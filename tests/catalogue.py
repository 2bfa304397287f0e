"""One catalogue of cases for every solver, and the tolerances next to it.

Straight-array cases: noise-free, true and assumed arrays straight, so the truth is the
exact zero-residual minimizer. Perturbed cases: points of the figure 6 and 7 grids, where
the constrained optimum is not the truth.
"""

from __future__ import annotations

import constrained_tma as ctma

# Geometries beyond the paper's figure 3: off-broadside bearings, crossing and closing
# courses, port side, several ranges and sample counts. Bearings are true (clockwise from
# north) from the middle sensor; the observer heading is given per case.
STRAIGHT = {
    "paper-fig3": dict(range=80.0, bearing_deg=135.0, speed=0.01, course_deg=45.0, heading=45.0, samples=100, interval=6.0),
    "forward-quarter": dict(range=50.0, bearing_deg=100.0, speed=0.01, course_deg=45.0, heading=45.0, samples=80, interval=6.0),
    "aft-crossing": dict(range=30.0, bearing_deg=170.0, speed=0.02, course_deg=300.0, heading=45.0, samples=60, interval=6.0),
    "closing": dict(range=60.0, bearing_deg=135.0, speed=0.015, course_deg=315.0, heading=45.0, samples=40, interval=10.0),
    "port-side": dict(range=40.0, bearing_deg=330.0, speed=0.015, course_deg=90.0, heading=0.0, samples=50, interval=8.0),
    "short-range": dict(range=20.0, bearing_deg=80.0, speed=0.012, course_deg=180.0, heading=350.0, samples=30, interval=10.0),
}

# Relative accuracy of the noise-free straight-array recovery (issue: 1e-6 in position and velocity).
RECOVERY_RTOL = 1e-6
# Jacobian against central finite differences.
JACOBIAN_RTOL = 1e-6


def straight_scenario(name: str, **overrides) -> ctma.Scenario:
    g = {**STRAIGHT[name], **overrides}
    return ctma.Scenario.from_dict({
        "name": name,
        "observer": {"speed": 0.01, "heading_deg": g["heading"]},
        "contact": {k: g[k] for k in ("range", "bearing_deg", "speed", "course_deg")},
        "sampling": {"samples": g["samples"], "interval_s": g["interval"]},
    }, source=f"<catalogue {name}>")


def figure_scenario(model: str, amplitude: float) -> ctma.Scenario:
    """The fig6 scenario with another perturbation model (fig7 is rotation, theta0 = 0.005)."""
    data = ctma.load_scenario("fig6").to_dict()
    data["perturbation"] = {**data["perturbation"], "model": model, "amplitude": amplitude}
    return ctma.Scenario.from_dict(data, source=f"<fig6 {model} {amplitude}>")
