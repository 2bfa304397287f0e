"""Claims of section III and of figures 4, 5 (the unconstrained speed sensitivity); see
:mod:`constrained_tma.claims.evaluate` for the shared rules.

Peaks are located on the sweep's frequency grid and refined by the vertex of the parabola through
the largest |error| and its two neighbours in log f_n (the grid is log-spaced). A *lobe* of a
curve is the stretch between two consecutive interior local minima of |error| (the response has
zeros near half-integer f_n); a lobe counts when its peak is at least :data:`LOBE_FRACTION` of
the curve's largest.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..metrics import polar_state
from ..scenario import Scenario, load_scenario
from .base import DEVIATES, PARTLY, REPRODUCED, NotEvaluated, from_tests, scenario_rows, speed_curve

__all__ = ["BIAS_RTOL", "END_FRACTION", "HIGH_FREQUENCY", "LOBE_FRACTION", "MIRROR_RTOL", "SHIFT_RTOL",
           "SMOOTH_FRACTION", "lobe_peaks", "lobes", "refined_peak", "specs", "static_offset_fix"]

STATIC_OFFSET = 1e-4             # d/L of the static offset of the eq. 3.12 check (DESIGN section 4)
BIAS_RTOL = (0.05, 0.20)         # |bias - eq. 3.12| / |eq. 3.12|: reproduced, partly reproduced
END_FRACTION = 0.5               # claim 2: the errors at both ends of the grid below half the peak
HIGH_FREQUENCY = 5.0             # f_n from which the "smoothed" errors are looked at
SMOOTH_FRACTION = 0.25           # largest |error| there over the curve's peak
LOBE_FRACTION = 0.1
SHIFT_RTOL = 0.01                # a lobe peak moved by less than 1% of f_n has not moved
MIRROR_RTOL = (0.05, 0.20)       # largest curve difference over the peak: reproduced, partly


# -- curve shapes -----------------------------------------------------------------------------
def refined_peak(curve: pd.Series) -> tuple[float, float]:
    """(f_n, |error|) of the largest |error| of ``curve`` (indexed by increasing f_n > 0): the
    frequency refined by the parabola vertex in log f_n, the value the grid's."""
    values = np.abs(curve.to_numpy(dtype=float))
    freqs = curve.index.to_numpy(dtype=float)
    i = int(np.nanargmax(values))
    if 0 < i < len(values) - 1:
        x, y = np.log(freqs[i - 1:i + 2]), values[i - 1:i + 2]
        a, b, _ = np.polyfit(x, y, 2)
        if a < 0:
            return float(np.exp(np.clip(-b / (2 * a), x[0], x[2]))), float(values[i])
    return float(freqs[i]), float(values[i])


def lobes(boundaries: pd.Series) -> list[tuple[int, int]]:
    """Positions ``(first, last)`` of the lobes of a curve: split at the interior local minima
    of |``boundaries``|; stretches of fewer than three points are left out."""
    edges = np.abs(boundaries.to_numpy(dtype=float))
    minima = [i for i in range(1, len(edges) - 1) if edges[i] < edges[i - 1] and edges[i] < edges[i + 1]]
    cuts = [0, *minima, len(edges) - 1]
    return [(lo, hi) for lo, hi in zip(cuts[:-1], cuts[1:]) if hi - lo >= 2]


def lobe_peaks(curves: list[pd.Series], boundaries: pd.Series) -> list[list[tuple[float, float]]]:
    """Per lobe of |``boundaries``| (:func:`lobes`), the refined peak (f_n, |error|) of each of
    ``curves`` (on the same grid); lobes where no curve reaches :data:`LOBE_FRACTION` of its
    largest peak are left out."""
    tops = [float(np.nanmax(np.abs(c.to_numpy(dtype=float)))) for c in curves]
    out = []
    for lo, hi in lobes(boundaries):
        peaks = [refined_peak(c.iloc[lo:hi + 1]) for c in curves]
        if any(v >= LOBE_FRACTION * top for (_, v), top in zip(peaks, tops)):
            out.append(peaks)
    return out


def _paired_amplitudes(rows: pd.DataFrame) -> list[float]:
    """Positive amplitudes a whose -a is in the rows too."""
    amps = np.unique(rows["amplitude"].to_numpy(dtype=float))
    return [float(a) for a in amps if a > 0 and np.any(np.isclose(amps, -a, rtol=1e-9, atol=0.0))]


# -- section III: eq. 3.12 ----------------------------------------------------------------------
def static_offset_fix(scenario, offset: float = STATIC_OFFSET) -> tuple[float, float]:
    """(true range, wavefront-curvature fix range) in L of ``scenario``'s geometry with the
    middle sensor held at a static lateral offset ``offset`` L (distortion at f_n = 0, phase
    90 deg), noise-free: the fix is the solvers' initial state (eqs. 3.1-3.2 on the perturbed
    delays of the first sample)."""
    data = scenario.to_dict()
    data["perturbation"].update(model="distortion", amplitude=offset, frequency=0.0, phase_deg=90.0,
                                random_phase=False)
    data["noise"]["delay_std_s"] = 0.0
    data["constraint"] = []
    data["sweep"].update(frequency=[0.0], amplitude=[offset], runs=1)
    data["sweep"].pop("delay_std_s", None)
    case = Scenario.from_dict(data, source="static offset (claims)").realize(0.0, offset, seed=0, delay_std_s=0.0)
    problem = case.problem
    return polar_state(case.truth, problem)["range"], polar_state(problem.x0, problem)["range"]


def _range_bias(scenarios: dict):
    scenario = scenarios.get("fig4") or load_scenario("fig4")
    rho, fix = static_offset_fix(scenario)
    bias, predicted = fix - rho, -2.0 * rho**2 * STATIC_OFFSET
    error = abs(bias - predicted) / abs(predicted)
    verdict = REPRODUCED if error <= BIAS_RTOL[0] else PARTLY if error <= BIAS_RTOL[1] else DEVIATES
    return (f"fix {fix:.2f} L (bias {bias:+.3f} L) from {rho:g} L; eq. 3.12: {rho + predicted:.2f} L "
            f"({predicted:+.3f} L); off by {100 * error:.1f}% of the predicted bias"), verdict


# -- figures 4, 5 -------------------------------------------------------------------------------
def _peak(tables, solver):
    """Claim 2 from the paper's words: for every amplitude of figures 4 and 5 the largest |error|
    lies at an interior f_n and the errors at both ends of the grid are below END_FRACTION of it."""
    present = [s for s in ("fig4", "fig5") if s in tables]
    if not present:
        raise NotEvaluated("no `fig4` or `fig5` table")
    parts, passed = [], []
    for scenario in present:
        rows = scenario_rows(tables, scenario, solver)
        for amplitude in sorted(pd.unique(rows["amplitude"]), key=abs):
            curve = speed_curve(rows, amplitude).abs()
            f, value = refined_peak(curve)
            top = int(np.nanargmax(curve.to_numpy(dtype=float)))
            ends = max(float(curve.iloc[0]), float(curve.iloc[-1])) / value if value > 0 else np.inf
            passed.append(0 < top < len(curve) - 1 and ends <= END_FRACTION)
            parts.append(f"{scenario} {amplitude:g}: peak {value:.2f} S_true at f_n = {f:.2f} (grid "
                         f"{curve.index[0]:g}-{curve.index[-1]:g}), ends {ends:.2f} of it")
    return f"{'; '.join(parts)}: {sum(passed)} of {len(passed)} curves peak in between", from_tests(passed)


def _smoothing(tables, solver):
    parts, passed = [], []
    for scenario in ("fig4", "fig5"):
        rows = scenario_rows(tables, scenario, solver)
        for amplitude in sorted(pd.unique(rows["amplitude"]), key=abs):
            curve = speed_curve(rows, amplitude).abs()
            high = curve[curve.index >= HIGH_FREQUENCY]
            if high.empty:
                raise NotEvaluated(f"`{scenario}` has no f_n >= {HIGH_FREQUENCY:g}")
            share = float(high.max() / curve.max())
            passed.append(share <= SMOOTH_FRACTION)
            parts.append(f"{scenario} {amplitude:g}: {share:.2f}")
    return "max |error| at f_n >= 5 over the peak: " + ", ".join(parts), from_tests(passed)


def _paired_curves(rows, amplitude):
    """The speed-error curves at +amplitude and -amplitude on their common frequencies."""
    plus, minus = speed_curve(rows, amplitude), speed_curve(rows, -amplitude)
    common = plus.index.intersection(minus.index)
    return plus.loc[common], minus.loc[common]


def _amplitude_pairs(tables, scenario: str, solver, pair: str):
    """The rows of ``scenario`` and its amplitudes a with both +a and -a swept; NotEvaluated without."""
    rows = scenario_rows(tables, scenario, solver)
    amplitudes = _paired_amplitudes(rows)
    if not amplitudes:
        raise NotEvaluated(f"`{scenario}` has no amplitude pair {pair}")
    return rows, amplitudes


def _negative_shift(tables, solver):
    rows, amplitudes = _amplitude_pairs(tables, "fig4", solver, "+d, -d")
    parts, moved, main_left = [], [], []
    for a in amplitudes:
        plus, minus = _paired_curves(rows, a)
        both = plus.abs() + minus.abs()  # the lobes of both curves: split where the sum has its zeros
        peaks = lobe_peaks([plus, minus], both)
        shifts = [(fm - fp) / fp for (fp, _), (fm, _) in peaks]
        moved += [s < -SHIFT_RTOL for s in shifts]
        if not peaks:
            raise NotEvaluated(f"no lobe of three grid points at d/L = ±{a:g}")
        main = int(np.argmax([vp for (_, vp), _ in peaks]))  # the lobe of the +d curve's largest peak
        main_left.append(shifts[main] < -SHIFT_RTOL)
        pairs = ", ".join(f"{fm:.3g} vs {fp:.3g}" for (fp, _), (fm, _) in peaks)
        (f_plus, _), (f_minus, _) = peaks[main]
        parts.append(f"d/L = -{a:g} vs +{a:g}: lobe peaks at f_n {pairs}; in the largest lobe {f_minus:.3g} vs "
                     f"{f_plus:.3g}")
    verdict = REPRODUCED if all(moved) else PARTLY if any(moved) or any(main_left) else DEVIATES
    return f"{'; '.join(parts)} ({sum(moved)} of {len(moved)} lobes moved left)", verdict


def _rotation_mirror(tables, solver):
    rows, amplitudes = _amplitude_pairs(tables, "fig5", solver, "+theta0, -theta0")
    signed, magnitude, parts = [], [], []
    for a in amplitudes:
        plus, minus = _paired_curves(rows, a)
        peak = float(plus.abs().max())
        signed.append(float((minus - plus).abs().max()) / peak)
        magnitude.append(float((minus.abs() - plus.abs()).abs().max()) / peak)
        parts.append(f"theta0 = ±{a:g}: {100 * signed[-1]:.1f}% signed, {100 * magnitude[-1]:.1f}% |error|")

    def verdict(worst):
        return REPRODUCED if worst <= MIRROR_RTOL[0] else PARTLY if worst <= MIRROR_RTOL[1] else DEVIATES

    other = verdict(max(magnitude))
    return (f"largest difference over the peak: {'; '.join(parts)} (verdict on |error| curves: {other})",
            verdict(max(signed)))


def specs(tables, solver, scenarios) -> list[tuple]:
    """(number, claim with its rule, paper, evaluation) of this module's claims."""
    return [
        ("1", "Range bias of a static distortion follows eq. 3.12, dR/L = -2 rho^2 delta. Rule: the "
         f"wavefront-curvature fix (the solvers' initial state) with the middle sensor offset d = {STATIC_OFFSET:g} L, "
         f"within {100 * BIAS_RTOL[0]:g}% of the predicted bias (partly: {100 * BIAS_RTOL[1]:g}%)",
         "eq. 3.12: 80 L -> 78.72 L at d = 1e-4 L", lambda: _range_bias(scenarios)),
        ("2", "Unconstrained speed errors are largest in an intermediate frequency interval (figures 4, 5). "
         "Rule: for every amplitude, the largest |S_hat - S_true| / S_true lies at an interior f_n of the grid "
         f"(neither the lowest nor the highest) and the errors at both ends are below {END_FRACTION:g} of it; "
         "partly: some amplitudes",
         "sec. V: 'speed estimates are shown to be particularly sensitive to array perturbations in a certain "
         "intermediate frequency interval'", lambda: _peak(tables, solver)),
        ("3", "Speed errors are 'smoothed' at high f_n although eq. 3.14's rates grow with f_n (figures 4, "
         f"5). Rule: for every amplitude the largest |error| at f_n >= {HIGH_FREQUENCY:g} is at most "
         f"{SMOOTH_FRACTION:g} of the curve's peak; partly: some amplitudes",
         "sec. V: 'particularly sensitive ... in a certain intermediate frequency interval'",
         lambda: _smoothing(tables, solver)),
        ("4", "Negative distortion shifts the speed-error peaks to lower f_n (figure 4). Rule: every lobe "
         f"peak (refined, lobes >= {LOBE_FRACTION:g} of the largest) of -d lies more than {100 * SHIFT_RTOL:g}% "
         "below that of +d; partly: some lobes, or the lobe of the largest peak",
         "sec. V: 'for negative distortion values, the speed error peaks are shifted left'",
         lambda: _negative_shift(tables, solver)),
        ("5", "Speed-error curves of -theta0 coincide with those of +theta0 (figure 5). Rule: the largest "
         f"difference of the signed curves is at most {100 * MIRROR_RTOL[0]:g}% of the peak "
         f"(partly: {100 * MIRROR_RTOL[1]:g}%); the |error| curves' verdict is shown too",
         "sec. V: curves for negative rotation 'coincide with those in figure 5'",
         lambda: _rotation_mirror(tables, solver)),
    ]
