"""Claims 11-14: statements of section III (and section V's reading of it) checked on the exact fix.

Claims 11-13 re-map the exact delays of a statically perturbed array through eqs. (3.1)-(3.2)
(:func:`~constrained_tma.analysis.fix.perturbed_fix`) at the paper's geometry, taken from the
``fig4`` scenario (range and bearing of the contact from the presumed middle sensor at t = 0,
its side); claim 14 reads the ``large_distortion`` sweep table. See
:mod:`constrained_tma.claims.base` for the verdicts.

Sign conventions. The claims are stated in the paper's frame: the contact on the side toward
which ``y_i > 0``, the bearing positive toward sensor 3 (aft), ``delta > 0`` bending the middle
sensor toward the contact (convex), ``theta > 0`` turning sensor 3 toward it. :mod:`analysis.fix
<constrained_tma.analysis.fix>` measures the bearing positive toward sensor 1 and displacements
to starboard, so a paper ``delta``, ``theta`` is the array of ``side * delta``, ``side * theta``
there and the paper's ``Delta beta`` is minus its bearing bias (its module docstring).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy.optimize import brentq

from ..analysis.fix import bearing_bias, perturbed_delays, perturbed_fix, range_bias, shape_lateral
from ..model.geometry import array_frame
from ..scenario import UNCONSTRAINED, load_scenario
from .base import DEVIATES, PARTLY, REPRODUCED, NotEvaluated, from_tests, scenario_rows, speed_curve

__all__ = ["BEARING_RTOL", "LARGE_ERROR", "largest_speed_errors", "POLE_FRACTIONS", "PRINTED_BETA", "PRINTED_DELTA",
           "PRINTED_THETA", "ROTATIONS", "THRESHOLD", "UNBOUNDED_FACTOR", "concave_convex_verdict", "exact_pole",
           "paper_fix", "printed_bearing_bias", "printed_verdict", "scenario_geometry", "specs", "threshold_verdict",
           "tolerance_verdict"]

POLE_FRACTIONS = (1e-4, 1e-3, 1e-2, 0.1, 0.5, 0.9, 0.99, 0.999)  # |delta| over cos(beta) / (2 rho), claim 11
UNBOUNDED_FACTOR = 10.0          # claim 11: the concave fix at the last fraction beyond 10 R
BEYOND_POLE = 1.01               # claim 11: the fraction shown past the pole
ROTATIONS = (1e-4, -1e-4, 1e-3, -1e-3, 1e-2, -1e-2)  # rad, claim 12
BEARING_RTOL = (0.05, 0.20)      # relative error: reproduced, partly (claims 12, 13)
PRINTED_BETA = 0.3               # rad (17.2 deg), claim 13: the review's "beta = 17 deg"
PRINTED_DELTA = 1e-4             # d/L, claim 13 (distortion alone)
PRINTED_THETA = 1e-3             # rad, claim 13 (rotation alone)
THRESHOLD = 1.0                  # claim 14: (d/L)(R/L) > 1
LARGE_ERROR = 10.0               # claim 14: "very large" = max |S_hat - S_true| / S_true >= 10
THRESHOLD_ATOL = 1e-6            # claim 14: rho delta within this of 1 is at the threshold


# -- geometry in the paper's frame ----------------------------------------------------------------
def scenario_geometry(scenario) -> tuple[float, float, int]:
    """(rho, beta, side) of ``scenario`` at t = 0: range (L) and bearing (rad, from broadside,
    positive toward sensor 1 as in :mod:`analysis.fix <constrained_tma.analysis.fix>`) of the
    contact from the presumed middle sensor, and its side (+1 starboard)."""
    middle, axis, normal, spacing = array_frame(scenario.presumed_sensors(scenario.arrays[0])[0])
    offset = (scenario.truth()[:2] - middle) / spacing
    along, across = float(offset @ axis), float(offset @ normal)
    return math.hypot(along, across), math.atan2(along, abs(across)), scenario.side()


def _geometry(scenarios) -> tuple[float, float, int]:
    return scenario_geometry((scenarios or {}).get("fig4") or load_scenario("fig4"))


def _degrees(angle: float) -> str:
    return f"{round(math.degrees(angle), 6) + 0.0:g}"  # no -5e-15 deg for broadside


def paper_fix(rho, beta, delta, theta, side: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact fix (range L, bearing rad from the assumed broadside) of an array with the paper's
    static ``delta`` and ``theta`` (module docstring); the bearing in the frame of ``beta``."""
    lateral = shape_lateral(side * np.asarray(delta, dtype=float), side * np.asarray(theta, dtype=float))
    return perturbed_fix(rho, beta, lateral, side)


def exact_pole(rho, beta, side: int) -> float:
    """The paper's ``delta`` < 0 where the exact curvature ``tau_2 - tau_1`` vanishes (the fix's
    range is infinite); eq. (3.8) puts it at ``-cos(beta) / (2 rho)``."""
    guess = math.cos(beta) / (2.0 * rho)

    def curvature(delta):
        tau = perturbed_delays(rho, beta, shape_lateral(side * delta, 0.0), side)
        return float(tau[1] - tau[0])

    return brentq(curvature, -2.0 * guess, -0.5 * guess, xtol=1e-15 * guess, rtol=1e-14)


# -- rules ----------------------------------------------------------------------------------------
def concave_convex_verdict(rho: float, convex, concave) -> tuple[str, list[bool]]:
    """Claim 11 from the fix's ranges along increasing ``|delta|`` (convex, concave): short at
    every convex point, long at every concave one, and the concave range increasing and beyond
    :data:`UNBOUNDED_FACTOR` ``rho`` at the last point; reproduced when all three hold, partly
    when some do."""
    convex, concave = np.asarray(convex, dtype=float), np.asarray(concave, dtype=float)
    tests = [bool(np.all(convex < rho)), bool(np.all(concave > rho)),
             bool(np.all(np.diff(concave) > 0.0) and concave[-1] > UNBOUNDED_FACTOR * rho)]
    return from_tests(tests), tests


def tolerance_verdict(errors, rtol=BEARING_RTOL) -> str:
    """Reproduced when every relative error is within ``rtol[0]``, partly within ``rtol[1]``."""
    worst = float(np.max(np.abs(errors)))
    return REPRODUCED if worst <= rtol[0] else PARTLY if worst <= rtol[1] else DEVIATES


def printed_verdict(printed_errors, corrected_errors) -> str:
    """Claim 13: reproduced when the printed form is within :data:`BEARING_RTOL` [0] of the exact
    bias at every point, partly when only the corrected form is (a misprint), else deviates."""
    if tolerance_verdict(printed_errors) == REPRODUCED:
        return REPRODUCED
    return PARTLY if tolerance_verdict(corrected_errors) == REPRODUCED else DEVIATES


def threshold_verdict(products, largest) -> str:
    """Claim 14 from (d/L)(R/L) and the largest relative speed error per amplitude: reproduced
    when every product above :data:`THRESHOLD` is very large (>= :data:`LARGE_ERROR`) and none
    below; partly when those above are but some below too; deviates when one above is not.
    Products within :data:`THRESHOLD_ATOL` of the threshold do not count."""
    products, largest = np.asarray(products, dtype=float), np.asarray(largest, dtype=float)
    above, below = products > THRESHOLD + THRESHOLD_ATOL, products < THRESHOLD - THRESHOLD_ATOL
    if not above.any() or not below.any():
        raise NotEvaluated(f"no amplitude with (d/L)(R/L) {'above' if not above.any() else 'below'} {THRESHOLD:g}")
    large = largest >= LARGE_ERROR
    if not large[above].all():
        return DEVIATES
    return PARTLY if large[below].any() else REPRODUCED


# -- eq. 3.9 as printed ---------------------------------------------------------------------------
def printed_bearing_bias(rho, beta, delta, theta):
    """Eq. (3.9) exactly as printed, in the paper's frame (module docstring):
    ``[-cos^2(beta) sin(beta) / (2 rho^3)] delta + [1 + (3 cos^2(beta) - 2) / (2 rho^2)] tan(theta)``."""
    cos2 = np.cos(beta) ** 2
    distortion = -cos2 * np.sin(beta) / (2.0 * rho**3)
    rotation = 1.0 + (3.0 * cos2 - 2.0) / (2.0 * rho**2)
    return distortion * delta + rotation * np.tan(theta)


# -- evaluations ----------------------------------------------------------------------------------
def _concave_convex(scenarios):
    rho, beta, side = _geometry(scenarios)
    pole = math.cos(beta) / (2.0 * rho)  # eq. 3.8's alpha = 0 at delta = -pole
    deltas = pole * np.asarray(POLE_FRACTIONS)
    convex = paper_fix(rho, beta, deltas, 0.0, side)[0]
    concave = paper_fix(rho, beta, -deltas, 0.0, side)[0]
    verdict, (short, long, unbounded) = concave_convex_verdict(rho, convex, concave)
    both = np.concatenate([deltas, -deltas])
    exact = np.concatenate([convex, concave]) - rho
    relative = np.abs(range_bias(rho, beta, side * both, 0.0, side) - exact) / np.abs(exact)
    worst = int(np.argmax(relative))
    inner = np.abs(both) <= 0.9 * pole + 1e-18
    beyond = float(paper_fix(rho, beta, -BEYOND_POLE * pole, 0.0, side)[0])
    found = exact_pole(rho, beta, side)
    fractions = ", ".join(f"{f:g}" for f in POLE_FRACTIONS)
    at_pole = found / -pole
    text = (f"rho = {rho:g}, beta = {_degrees(beta)} deg, |delta| = ({fractions}) x cos(beta)/(2 rho); "
            f"convex: fix {convex[0]:.4g} .. {convex[-1]:.4g} L ({'all' if short else 'not all'} short of "
            f"{rho:g}); concave: {concave[0]:.4g} .. {concave[-1]:.5g} L ({'all' if long else 'not all'} long, "
            f"{'increasing' if np.all(np.diff(concave) > 0) else 'not increasing'}, {concave[-1] / rho:.4g} R at "
            f"{POLE_FRACTIONS[-1]:g}{'' if unbounded else ': not unbounded by the rule'}). Exact pole "
            f"(tau_2 - tau_1 = 0) at delta = -{at_pole:.6f} cos(beta)/(2 rho) (eq. 3.8: 1); past it the "
            f"curvature and eq. 3.1's range change sign: {beyond:.4g} L at {BEYOND_POLE:g} x, no valid fix (the "
            "initializer rejects it; eq. 3.8 flips alike, alpha < 0). Eq. 3.8 against the exact bias: largest "
            f"{100 * relative[worst]:.2g}% (at delta = {both[worst] / pole:+.4g} x: the exact pole is at "
            f"{at_pole:.6f} x, eq. 3.8's at 1), at most {100 * relative[inner].max():.2g}% for |delta| <= 0.9 x")
    return text, verdict


def _rotation_bearing(scenarios):
    rho, beta, side = _geometry(scenarios)
    thetas = np.asarray(ROTATIONS)
    paper_bias = -(paper_fix(rho, beta, 0.0, thetas, side)[1] - beta)  # positive toward sensor 3
    ratios = paper_bias / np.tan(thetas)
    worst = float(np.max(np.abs(ratios - 1.0)))
    parts = ", ".join(f"{t:+g}: {r:.6f}" for t, r in zip(thetas, ratios))
    return (f"rho = {rho:g}, beta = {_degrees(beta)} deg, static rotation about sensor 1 (eqs. 2.7-2.8); "
            f"exact Delta beta / tan(theta) (bearing positive toward sensor 3, theta turning sensor 3 toward the "
            f"contact; analysis.fix's forward-positive bearing gives -side tan(theta)): {parts}; largest deviation "
            f"{100 * worst:.2g}%"), tolerance_verdict(ratios - 1.0)


def _printed_bearing(scenarios):
    rho, _, side = _geometry(scenarios)
    beta = PRINTED_BETA  # paper's frame, toward sensor 3; analysis.fix's bearing is -beta
    cases = [(PRINTED_DELTA, 0.0), (0.0, PRINTED_THETA)]
    parts, printed_errors, corrected_errors = [], [], []
    for delta, theta in cases:
        exact = -float(paper_fix(rho, -beta, delta, theta, side)[1] + beta)
        printed = float(printed_bearing_bias(rho, beta, delta, theta))
        corrected = -float(bearing_bias(rho, -beta, side * delta, side * theta, side))
        printed_errors.append((printed - exact) / exact)
        corrected_errors.append((corrected - exact) / exact)
        what = f"delta = {delta:g}" if delta else f"theta = {theta:g} rad"
        parts.append(f"{what}: exact {exact:+.4g} rad, printed {printed:+.4g} ({printed / exact:.3g} x exact), "
                     f"corrected {corrected:+.4g} ({100 * corrected_errors[-1]:+.2g}%)")
    return (f"rho = {rho:g}, beta = {beta:g} rad ({math.degrees(beta):.1f} deg: the review's '17 deg', whose "
            f"2.6e-11 and 7.45e-7 these are), paper's signs; {'; '.join(parts)}. The printed distortion "
            "coefficient -cos^2(beta) sin(beta)/(2 rho^3) has the opposite sign (signs mapped as analysis.fix "
            f"does) and is 4 rho^2/cos^2(beta) = {4 * rho**2 / math.cos(beta) ** 2:.0f} times too small: the exact "
            "one is sin(beta)(1 + alpha)/rho ~ 2 sin(beta)/rho "
            "(analysis.fix.bearing_bias, which also writes the rotation coefficient 1 + sin(beta)/rho for the "
            "printed 1 + (3 cos^2(beta) - 2)/(2 rho^2))"), printed_verdict(printed_errors, corrected_errors)


def largest_speed_errors(rows: pd.DataFrame, unsolved: str = "raise") -> pd.DataFrame:
    """Per amplitude of one solver's unconstrained rows (claim 14; the report's section on the
    ``large_distortion`` sweep): ``amplitude``, ``rho_delta`` ((d/L)(R/L), R the true range at
    t = 0), ``largest`` (the largest |S_hat - S_true| / S_true over f_n of the run-mean curve),
    ``at`` (its f_n), ``failed`` and ``solves``. An amplitude without a successful row raises
    :class:`NotEvaluated` (``unsolved="raise"``) or is left out (``"skip"``)."""
    rows = rows[rows["mode"] == UNCONSTRAINED]
    out = []
    for a in sorted(float(a) for a in np.unique(rows["amplitude"].to_numpy(dtype=float))):
        mine = rows[np.isclose(rows["amplitude"], a, rtol=1e-9, atol=0.0)]
        if unsolved == "skip" and not mine["success"].astype(bool).any():
            continue
        curve = speed_curve(rows, a).abs()
        out.append({"amplitude": a, "rho_delta": a * float(mine["true_range"].mean()), "largest": float(curve.max()),
                    "at": float(curve.idxmax()), "failed": int((~mine["success"].astype(bool)).sum()),
                    "solves": len(mine)})
    return pd.DataFrame(out, columns=["amplitude", "rho_delta", "largest", "at", "failed", "solves"])


def _large_distortion(tables, solver):
    rows = scenario_rows(tables, "large_distortion", solver)
    if not (rows["mode"] == UNCONSTRAINED).any():
        raise NotEvaluated("no unconstrained rows in `large_distortion`")
    found = largest_speed_errors(rows)
    products, largest, parts = found["rho_delta"].tolist(), found["largest"].tolist(), []
    for row in found.itertuples():
        note = f", {row.failed} of {row.solves} solves failed" if row.failed else ""
        parts.append(f"{row.rho_delta:.3g}: {row.largest:.3g} at f_n = {row.at:.3g}{note}")
    verdict = threshold_verdict(products, largest)
    count = rows.loc[rows["mode"] == UNCONSTRAINED, "frequency"].nunique()
    return (f"largest |S_hat - S_true|/S_true over {count} f_n, by (d/L)(R/L): {'; '.join(parts)}. Very large "
            f"(>= {LARGE_ERROR:g}) at {sum(v >= LARGE_ERROR for v in largest)} of {len(largest)} amplitudes"
            + ("; the errors grow with rho delta without a step at 1" if verdict == PARTLY else "")), verdict


def specs(tables, solver, scenarios) -> list[tuple]:
    """(number, claim with its rule, paper, evaluation) of this module's claims."""
    fractions = f"|delta| = {POLE_FRACTIONS[0]:g} .. {POLE_FRACTIONS[-1]:g} of 1/(2 rho)"
    return [
        ("11", "Concave arrays bias the range long, without bound as delta -> -1/(2 rho); convex ones short. Rule: "
         f"the exact fix (static distortion, fig4 geometry) at {fractions} (cos(beta)/(2 rho) off broadside) of "
         "both signs: short at every convex delta, long at every concave one, and the concave range increasing "
         f"along the grid and beyond {UNBOUNDED_FACTOR:g} R at the last; partly: some of the three. Eq. 3.8 and "
         "the fix past the pole are shown",
         "sec. III after eq. 3.12: 'When array shape is concave (delta < 0), contact range is biased long, "
         "approaching infinity for delta -> -1/2rho, while for a convex array shape, range is biased short.'",
         lambda: _concave_convex(scenarios)),
        ("12", "The bearing bias of a rotation is tan(theta) (eq. 3.12). Rule: the exact fix of a static rotation "
         f"theta = ±1e-4 .. ±1e-2 rad (fig4 geometry) within {100 * BEARING_RTOL[0]:g}% of tan(theta) at every "
         f"theta (partly: {100 * BEARING_RTOL[1]:g}%), in the paper's signs (bearing positive toward sensor 3)",
         "eq. 3.12: 'for small rotation and near broadside bearing ... Delta beta = tan theta'",
         lambda: _rotation_bearing(scenarios)),
        ("13", "Eq. 3.9 gives the bearing bias. Rule: eq. 3.9 as printed against the exact fix at beta = "
         f"{PRINTED_BETA:g} rad, rho of fig4, for delta = {PRINTED_DELTA:g} alone and theta = {PRINTED_THETA:g} "
         f"rad alone: reproduced when it is within {100 * BEARING_RTOL[0]:g}% at both; partly when only the "
         "corrected form (analysis.fix.bearing_bias) is (a misprint); else deviates",
         "eq. 3.9: Delta beta = [-cos^2(beta_1) sin(beta_1)/(2 rho^3)] delta + [1 + (3 cos^2(beta_1) - 2)/"
         "(2 rho^2)] tan(theta)", lambda: _printed_bearing(scenarios)),
        ("14", "Speed errors are very large for (d/L)(R/L) > 1 (sec. V). Rule: on the large_distortion sweep "
         f"(unconstrained, noise-free), 'very large' = a largest |S_hat - S_true|/S_true over the f_n grid of at "
         f"least {LARGE_ERROR:g} (an order of magnitude above S_true); reproduced when every amplitude with "
         "rho delta > 1 is very large and none below 1 is (rho delta = 1 not counted); partly when those above "
         "are but some below too (no threshold at 1); deviates when one above is not. rho = true range / L at t = 0",
         "sec. V: 'As indicated in the perturbation analysis, for (d/L)(R/L) > 1, very large speed errors are "
         "generated; this was also observed experimentation.'", lambda: _large_distortion(tables, solver)),
    ]
