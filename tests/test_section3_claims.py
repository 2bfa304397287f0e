"""Claims 11-14 (constrained_tma.claims.section3): each rule on inputs whose answer is known by
construction, and the evaluations on the paper's geometry checked against the fix computed here
from the sensor positions in a few lines (eqs. 3.1-3.2, L = c = 1), not by the module's helpers."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from constrained_tma.claims import base, section3
from constrained_tma.study.harness import sweep

RHO = 80.0                   # the paper's R/L (fig. 3), contact at starboard broadside
SOLVER = "gauss-newton"
FREQUENCIES = tuple(np.geomspace(0.1, 10.0, 13))


def claim(number, tables=None, scenarios=None) -> base.Claim:
    specs = {spec[0]: spec for spec in section3.specs(tables or {}, SOLVER, scenarios or {})}
    return base.guarded(*specs[number])


def fix(along, across, lateral):
    """Range and bearing (positive toward sensor 1) of eqs. 3.1-3.2 from a contact at (along,
    across) and sensors at along = 1, 0, -1 displaced by ``lateral`` toward it."""
    ranges = [math.hypot(along - a, across - y) for a, y in zip((1.0, 0.0, -1.0), lateral)]
    tau_1, tau_2 = ranges[1] - ranges[0], ranges[2] - ranges[1]
    rng = (1.0 - (tau_1**2 + tau_2**2) / 2.0) / (tau_2 - tau_1)
    return rng, math.asin((tau_1 + tau_2) / 2.0 - (tau_1**2 - tau_2**2) / (4.0 * rng))


# -- 11: concave long, convex short ---------------------------------------------------------------
def test_concave_convex_rule():
    short, long = [79.9, 70.0, 41.0], [80.1, 100.0, 5000.0]
    assert section3.concave_convex_verdict(RHO, short, long)[0] == base.REPRODUCED
    assert section3.concave_convex_verdict(RHO, short, [80.1, 100.0, 500.0])[0] == base.PARTLY  # < 10 R
    assert section3.concave_convex_verdict(RHO, short, [80.1, 5000.0, 4000.0])[0] == base.PARTLY  # not monotone
    assert section3.concave_convex_verdict(RHO, [79.0, 81.0, 70.0], long)[0] == base.PARTLY
    assert section3.concave_convex_verdict(RHO, long, [79.0, 78.0, 77.0])[0] == base.DEVIATES


def test_concave_convex_on_the_paper_geometry():
    pole = 1.0 / (2.0 * RHO)
    convex = [fix(0.0, RHO, (0.0, f * pole, 0.0))[0] for f in section3.POLE_FRACTIONS]
    concave = [fix(0.0, RHO, (0.0, -f * pole, 0.0))[0] for f in section3.POLE_FRACTIONS]
    assert max(convex) < RHO < min(concave) and np.all(np.diff(concave) > 0) and concave[-1] > 10 * RHO
    found = claim("11")
    assert found.verdict == base.REPRODUCED
    assert f"{concave[-1]:.5g} L" in found.measured and f"{convex[-1]:.4g} L" in found.measured
    # The curvature R_1 + R_3 - 2 R_2 vanishes at delta = rho - sqrt(rho^2 + 1); past it the range is negative.
    assert f"-{(math.hypot(RHO, 1.0) - RHO) / pole:.6f} cos(beta)" in found.measured
    beyond = fix(0.0, RHO, (0.0, -1.01 * pole, 0.0))[0]
    assert beyond < 0 and f"{beyond:.4g} L at 1.01 x" in found.measured
    # Eq. 3.8 at broadside without rotation: -(delta (1 + 2 rho^2) + rho delta^2) / (1 + 2 rho delta).
    deltas = [sign * f * pole for sign in (1, -1) for f in section3.POLE_FRACTIONS]
    worst = max(abs(-(d * (1 + 2 * RHO**2) + RHO * d**2) / (1 + 2 * RHO * d) - (r - RHO)) / abs(r - RHO)
                for d, r in zip(deltas, [*convex, *concave]))
    assert 0.02 < worst < 0.06 and f"largest {100 * worst:.2g}%" in found.measured


# -- 12: Delta beta = tan(theta) ------------------------------------------------------------------
def test_tolerance_rule():
    assert section3.tolerance_verdict([0.01, -0.049]) == base.REPRODUCED
    assert section3.tolerance_verdict([0.01, -0.1]) == base.PARTLY
    assert section3.tolerance_verdict([0.3, 0.0]) == base.DEVIATES


def test_rotation_bearing_on_the_paper_geometry():
    for theta in section3.ROTATIONS:
        t = math.tan(theta)
        bias = -fix(0.0, RHO, (0.0, t, 2.0 * t))[1]  # the paper's bearing: positive toward sensor 3
        assert bias == pytest.approx(t, rel=0.05)
    found = claim("12")
    assert found.verdict == base.REPRODUCED
    t = math.tan(0.01)
    assert f"+0.01: {-fix(0.0, RHO, (0.0, t, 2.0 * t))[1] / t:.6f}" in found.measured


# -- 13: eq. 3.9 as printed -----------------------------------------------------------------------
def test_printed_rule():
    assert section3.printed_verdict([0.01, 0.02], [0.0, 0.5]) == base.REPRODUCED
    assert section3.printed_verdict([-1.0, 0.004], [0.0, 0.001]) == base.PARTLY
    assert section3.printed_verdict([-1.0, 0.004], [0.5, 0.001]) == base.DEVIATES


def test_printed_eq_3_9_on_the_paper_geometry():
    beta, delta, theta = 0.3, 1e-4, 1e-3  # beta toward sensor 3: the contact at along = -rho sin(beta)
    along, across = -RHO * math.sin(beta), RHO * math.cos(beta)
    exact = -fix(along, across, (0.0, delta, 0.0))[1] - beta
    assert exact == pytest.approx(7.45e-7, rel=1e-3)                    # the review's exact bias
    printed = -math.cos(beta) ** 2 * math.sin(beta) / (2 * RHO**3) * delta
    assert abs(printed) == pytest.approx(2.6e-11, rel=0.02)             # the review's printed value
    assert exact == pytest.approx(2 * math.sin(beta) * delta / RHO, rel=0.05)  # leading order, corrected
    t = math.tan(theta)
    rotated = -fix(along, across, (0.0, t, 2 * t))[1] - beta
    assert rotated == pytest.approx(t, rel=0.05)                          # printed and corrected alike
    found = claim("13")
    assert found.verdict == base.PARTLY                                   # the distortion term: a misprint
    assert f"exact {exact:+.4g} rad, printed {printed:+.4g}" in found.measured


def test_claims_follow_the_scenario_geometry():
    # Range 40 L: the exact fix at the pole's fractions is concave-long and convex-short there too.
    import constrained_tma as ctma

    data = ctma.load_scenario("fig4").to_dict()
    data["contact"]["range"] = 40.0
    found = claim("11", scenarios={"fig4": ctma.Scenario.from_dict(data)})
    assert found.measured.startswith("rho = 40, beta = 0 deg") and found.verdict == base.REPRODUCED
    assert claim("13", scenarios={"fig4": ctma.Scenario.from_dict(data)}).measured.startswith("rho = 40,")


# -- 14: (d/L)(R/L) > 1 -------------------------------------------------------------------------
def table(errors: dict) -> pd.DataFrame:
    """Unconstrained successful rows at R = 80 L: relative speed error ``errors[rho delta]`` at
    f_n = 1, a tenth of it elsewhere."""
    rows = []
    for product, peak in errors.items():
        for f in FREQUENCIES:
            rel = peak if f == FREQUENCIES[6] else 0.1 * peak
            rows.append(dict(scenario="large_distortion", solver=SOLVER, mode="unconstrained", amplitude=product / RHO,
                             frequency=f, delay_std_s=0.0, run=0, success=True, est_speed=0.01 * (1 + rel),
                             true_speed=0.01, true_range=RHO, err_range=0.0, err_bearing=0.0, err_speed=0.01 * rel,
                             err_course=0.0))
    return pd.DataFrame(rows)


def test_threshold_rule_on_hand_made_tables():
    found = claim("14", {"large_distortion": table({0.08: 0.5, 0.48: 5.0, 1.0: 9.0, 2.0: 30.0, 4.0: 12.0})})
    assert found.verdict == base.REPRODUCED and "2: 30 at f_n = 1" in found.measured
    assert claim("14", {"large_distortion": table({0.08: 0.5, 0.48: 15.0, 2.0: 30.0})}).verdict == base.PARTLY
    assert claim("14", {"large_distortion": table({0.08: 0.5, 2.0: 30.0, 4.0: 3.0})}).verdict == base.DEVIATES
    assert claim("14", {"large_distortion": table({0.08: 0.5, 2.0: -30.0})}).verdict == base.REPRODUCED  # |error|
    # The threshold itself counts on neither side: rho delta = 1 large or not changes nothing.
    assert claim("14", {"large_distortion": table({0.5: 1.0, 1.0: 50.0, 2.0: 30.0})}).verdict == base.REPRODUCED
    assert claim("14").verdict == base.NOT_EVALUATED
    assert claim("14", {"large_distortion": table({2.0: 30.0})}).verdict == base.NOT_EVALUATED  # nothing below 1
    assert claim("14", {"large_distortion": table({0.5: 1.0})}).verdict == base.NOT_EVALUATED


def test_threshold_on_the_large_distortion_sweep():
    rows = sweep("large_distortion", [SOLVER])
    assert sorted(rows["amplitude"].unique() * RHO) == pytest.approx([0.08, 0.16, 0.48, 1.0, 2.0])
    ok = rows[rows["success"]]
    largest = ((ok["est_speed"] - ok["true_speed"]).abs() / ok["true_speed"]).groupby(ok["amplitude"]).max()
    products = largest.index * ok.groupby("amplitude")["true_range"].mean()
    above, below = largest[products > 1 + 1e-6], largest[products < 1 - 1e-6]
    expected = (base.DEVIATES if (above < 10).any() else base.PARTLY if (below >= 10).any() else base.REPRODUCED)
    found = claim("14", {"large_distortion": rows})
    assert found.verdict == expected
    for product, value in zip(products, largest):
        assert f"{product:.3g}: {value:.3g} at" in found.measured
