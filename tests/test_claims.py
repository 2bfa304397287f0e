"""The paper's claims: each verdict recomputed from a small synthetic table whose answer is known
by construction (one table where the claim holds, one where it does not)."""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd
import pytest

import constrained_tma as ctma
from constrained_tma import analysis
from constrained_tma.claims import base as claims_base, evaluate as claims

S, R = 0.01, 80.0           # true speed (L/s) and range (L) of the synthetic rows
SOLVER = "gauss-newton"
GRID = tuple(np.geomspace(0.1, 10.0, 25))


def row(scenario, mode, frequency, amplitude=1e-3, run=0, rel_speed=0.5, err=None, end=None, **extra) -> dict:
    """One successful sweep row; errors ``err`` (range L, bearing deg, course deg) at t = 0 and
    ``end`` at the last sample (default the same)."""
    err = {"range": 2.0, "bearing": 0.5, "course": 10.0, **(err or {})}
    end = {**err, **(end or {})}
    out = dict(scenario=scenario, solver=SOLVER, mode=mode, frequency=float(frequency), amplitude=amplitude,
               delay_std_s=0.0, run=run, success=True, est_speed=S * (1.0 + rel_speed), true_speed=S,
               true_range=R, true_range_end=R, err_speed=S * rel_speed, speed_min=math.nan, speed_max=math.nan,
               **{f"err_{p}": err[p] for p in ("range", "bearing", "course")},
               err_range_end=end["range"], err_bearing_end=end["bearing"])
    return out | extra


def speed_table(scenario, curves: dict) -> pd.DataFrame:
    """Unconstrained rows whose relative speed error is ``curves[amplitude](f)``."""
    frequencies = curves.pop("grid", GRID)
    return pd.DataFrame([row(scenario, "unconstrained", f, a, rel_speed=float(curve(f)))
                         for a, curve in curves.items() for f in frequencies])


def verdict(tables, number, solver=SOLVER) -> claims_base.Claim:
    (found,) = [c for c in claims.evaluate(tables, solver) if c.number == number]
    return found


# -- 1: eq. 3.12 ---------------------------------------------------------------------------------
def test_static_offset_follows_eq_3_12_at_80_L():
    (found,) = [c for c in claims.evaluate({}, SOLVER) if c.number == "1"]
    assert found.verdict == claims_base.REPRODUCED
    assert "fix 78.74 L" in found.measured and "78.72 L" in found.measured  # DESIGN section 4


def test_static_offset_far_outside_eq_3_12_deviates():
    # rho delta = 0.2: eq. 3.8's alpha = 1.4 shrinks the bias by 1/1.4, outside eq. 3.12's |delta| << 1/rho.
    data = ctma.load_scenario("fig4").to_dict()
    data["contact"]["range"] = 2000.0
    far = ctma.Scenario.from_dict(data)
    (found,) = [c for c in claims.evaluate({}, SOLVER, {"fig4": far}) if c.number == "1"]
    exact = analysis.range_bias(2000.0, 0.0, 1e-4, 0.0)  # eq. 3.8, the exact re-mapping
    assert f"bias {exact:+.3f} L" in found.measured
    assert abs(exact - (-800.0)) / 800.0 > 0.2 and found.verdict == claims_base.DEVIATES


# -- 2, 3: the peak and its smoothing --------------------------------------------------------------
def bump(f, centre=1.0, height=3.0, width=0.3):
    return height * np.exp(-0.5 * (np.log(f / centre) / width) ** 2)


def test_a_peak_in_an_intermediate_band_holds_and_one_at_an_end_of_the_grid_deviates():
    # The paper's words: "particularly sensitive ... in a certain intermediate frequency interval".
    held = {"fig4": speed_table("fig4", {1e-3: bump}), "fig5": speed_table("fig5", {5e-3: lambda f: bump(f, 3.0)})}
    found = verdict(held, "2")
    assert found.verdict == claims_base.REPRODUCED and "peak 3.00 S_true at f_n = 1.00" in found.measured
    growing = {"fig4": speed_table("fig4", {1e-3: lambda f: 0.3 * f})}     # largest at the highest f_n
    assert verdict(growing, "2").verdict == claims_base.DEVIATES
    plateau = {"fig4": speed_table("fig4", {1e-3: lambda f: 1.0 + 0.01 * bump(f)})}   # peak inside, ends as high
    assert verdict(plateau, "2").verdict == claims_base.DEVIATES
    mixed = {"fig4": speed_table("fig4", {1e-3: bump, 2e-3: lambda f: 3.0 / f})}   # one peaks at the lowest f_n
    assert verdict(mixed, "2").verdict == claims_base.PARTLY
    assert verdict({}, "2").verdict == claims_base.NOT_EVALUATED


def test_smoothing_holds_for_falling_curves_and_deviates_for_growing_ones():
    falling = {"fig4": speed_table("fig4", {1e-3: bump}), "fig5": speed_table("fig5", {5e-3: bump})}
    assert verdict(falling, "3").verdict == claims_base.REPRODUCED
    growing = {"fig4": speed_table("fig4", {1e-3: lambda f: 0.3 * f}),  # eq. 3.14 unsmoothed: grows with f_n
               "fig5": speed_table("fig5", {5e-3: lambda f: 0.1 * f})}
    assert verdict(growing, "3").verdict == claims_base.DEVIATES
    partly = {"fig4": speed_table("fig4", {1e-3: bump}), "fig5": speed_table("fig5", {5e-3: lambda f: 0.1 * f})}
    assert verdict(partly, "3").verdict == claims_base.PARTLY


# -- 4, 5: negative distortion, mirrored rotation ----------------------------------------------------
LOBE_GRID = tuple(np.geomspace(0.1, 2.4, 200))


def lobes(skew):
    """|sin(2 pi f)| f^skew: zeros at every half-integer f_n (as the response's, for +d and -d
    alike), each lobe's peak pulled left (skew < 0) or right (> 0) of the quarter-integers."""
    return lambda f: np.abs(np.sin(2 * np.pi * f)) * f**skew


def tilted(a):
    """|sin(2 pi f)| (1 - a u), u = 2 f mod 1 the position within each lobe: a > 0 moves every
    lobe's peak left by the same fraction of the lobe (a = 0.6: from u = 0.5 to u = 0.42,
    tan(pi u) = pi (1 - a u) / a), a < 0 (as 1 + |a| u ...) right."""
    def curve(f):
        u = np.mod(2 * f, 1.0)
        return np.abs(np.sin(2 * np.pi * f)) * ((1 - a * u) if a >= 0 else (1 + a - a * u))
    return curve


def test_negative_distortion_peaks_shifted_left_holds_and_shifted_right_deviates():
    left = {"fig4": speed_table("fig4", {"grid": LOBE_GRID, 1e-3: lobes(0.0), -1e-3: tilted(0.6)})}
    assert verdict(left, "4").verdict == claims_base.REPRODUCED
    right = {"fig4": speed_table("fig4", {"grid": LOBE_GRID, 1e-3: lobes(0.0), -1e-3: tilted(-0.6)})}
    found = verdict(right, "4")
    assert found.verdict == claims_base.DEVIATES and "(0 of" in found.measured
    same = {"fig4": speed_table("fig4", {"grid": LOBE_GRID, 1e-3: lobes(0.0), -1e-3: lobes(0.0)})}
    assert verdict(same, "4").verdict == claims_base.DEVIATES


def test_negative_distortion_lobe_peaks_are_located():
    from scipy.optimize import brentq

    left = {"fig4": speed_table("fig4", {"grid": LOBE_GRID, 1e-3: lobes(0.0), -1e-3: lobes(-0.5)})}
    measured = verdict(left, "4").measured
    pairs = re.findall(r"([0-9.]+) vs ([0-9.]+)", measured.split("lobe peaks at f_n ")[1].split(";")[0])
    # Peaks of sin(2 pi f) f^-0.5: tan(2 pi f) = 4 pi f in each lobe; of sin(2 pi f): k/2 + 1/4.
    for k, (minus, plus) in enumerate(pairs):
        root = brentq(lambda f: np.sin(2 * np.pi * f) - 4 * np.pi * f * np.cos(2 * np.pi * f), k / 2 + 1e-9,
                      k / 2 + 0.25)
        assert float(minus) == pytest.approx(root, rel=5e-3) and float(plus) == pytest.approx(k / 2 + 0.25, rel=5e-3)
    assert len(pairs) == 5       # lobes [0.1, 0.5], ..., [2, 2.4]


def test_rotation_curves_that_coincide_hold_and_sign_flipped_ones_deviate():
    same = {"fig5": speed_table("fig5", {5e-3: bump, -5e-3: bump})}
    assert verdict(same, "5").verdict == claims_base.REPRODUCED
    flipped = {"fig5": speed_table("fig5", {5e-3: bump, -5e-3: lambda f: -bump(f)})}
    found = verdict(flipped, "5")
    assert found.verdict == claims_base.DEVIATES                 # signed curves differ by twice the peak
    assert "200.0% signed, 0.0% |error|" in found.measured and "|error| curves: reproduced" in found.measured


# -- 6-8: figures 6, 7 -----------------------------------------------------------------------------
UNC = {"range": 2.0, "bearing": 0.5, "course": 10.0}


def ratio_table(scenario, modes: dict, violated=lambda f: False, end=None) -> pd.DataFrame:
    """Unconstrained rows (errors UNC, speed error 0.5 S, or 3 S where ``violated(f)``) and, per
    mode, rows whose errors are ``ratios(f)[p]`` times the unconstrained ones (``end``: the
    ratios at the last sample, default the same)."""
    rows = []
    for f in GRID:
        rel = 3.0 if violated(f) else 0.5
        rows.append(row(scenario, "unconstrained", f, rel_speed=rel, err=UNC))
        for mode, ratios in modes.items():
            r = {"range": 1.0, "bearing": 1.0, "speed": 1.0, "course": 1.0, **ratios(f)}
            r_end = {**r, **(end(f) if end else {})}
            bounds = dict(speed_min=0.0, speed_max=3 * S) if mode == "inequality" else dict(speed_min=S, speed_max=S)
            rows.append(row(scenario, mode, f, rel_speed=rel * r["speed"], err={p: UNC[p] * r[p] for p in UNC},
                            end={p: UNC[p] * r_end[p] for p in ("range", "bearing")}, **bounds))
    return pd.DataFrame(rows)


def both(modes, **kw):
    return {"fig6": ratio_table("fig6", modes, **kw), "fig7": ratio_table("fig7", modes, **kw)}


def test_inequality_unchanged_within_the_bound_and_improving_where_violated():
    peak = lambda f: 0.7 < f < 1.4  # noqa: E731
    holds = both({"inequality": lambda f: {"speed": 0.3} if peak(f) else {}}, violated=peak)
    found = verdict(holds, "6")
    assert found.verdict == claims_base.REPRODUCED and "unchanged at 100%" in found.measured
    broken = both({"inequality": lambda f: {"speed": 1.5} if peak(f) else {"range": 0.5}}, violated=peak)
    assert verdict(broken, "6").verdict == claims_base.DEVIATES


def test_equality_improvement_depends_on_the_reference_time():
    # Range 3x worse at t = 0 everywhere, 10x better at the last sample.
    tables = both({"equality": lambda f: {"range": 3.0, "speed": 0.0, "course": 0.1}},
                  end=lambda f: {"range": 0.1})
    start, end = verdict(tables, "7a"), verdict(tables, "7b")
    assert start.verdict == claims_base.DEVIATES and "range < 1 at 0% of 25 f_n, worst x3" in start.measured
    assert end.verdict == claims_base.REPRODUCED and "range < 1 at 100% of 25 f_n" in end.measured
    half = both({"equality": lambda f: {"range": 0.5 if f > 1.0 else 2.0}})  # better at 12 of 25
    assert verdict(half, "7a").verdict == claims_base.DEVIATES
    most = both({"equality": lambda f: {"range": 0.5 if f > 0.2 else 2.0}})  # better at 21 of 25 = 84%
    assert verdict(most, "7a").verdict == claims_base.REPRODUCED


def test_equality_at_the_end_needs_the_end_columns():
    tables = both({"equality": lambda f: {"range": 0.5}})
    for table in tables.values():
        table["err_range_end"] = np.nan
    found = verdict(tables, "7b")
    assert found.verdict == claims_base.NOT_EVALUATED and "end-of-window" in found.measured
    assert verdict(tables, "7a").verdict == claims_base.REPRODUCED


def test_one_parameter_at_a_time_holds_and_several_at_once_deviate():
    one = both({"equality": lambda f: {"speed": 0.0}, "inequality": lambda f: {"speed": 0.2}})
    assert verdict(one, "8a").verdict == claims_base.REPRODUCED
    several = both({"equality": lambda f: {"speed": 0.0, "course": 0.1, "range": 0.2},
                    "inequality": lambda f: {"speed": 0.2, "range": 0.3}})
    found = verdict(several, "8a")
    assert found.verdict == claims_base.DEVIATES and "6a: 0% of 25 f_n" in found.measured
    mixed = both({"equality": lambda f: {"speed": 0.0, "course": 0.1}, "inequality": lambda f: {"speed": 0.2}})
    found = verdict(mixed, "8a")   # 6a, 7a fail (speed and course), 6b, 7b hold
    assert found.verdict == claims_base.PARTLY


def test_one_parameter_does_not_pass_where_nothing_improves():
    # 6b, 7b: no ratio below 0.5 anywhere (the review's 0.61 and 0.54): not "only one improved"
    vacuous = both({"equality": lambda f: {"speed": 0.0}, "inequality": lambda f: {"speed": 0.61}})
    found = verdict(vacuous, "8a")
    assert found.verdict == claims_base.PARTLY and "6b: 0% of 25 f_n, improved at 0%" in found.measured
    assert "nothing improved: counted 0" in found.measured
    # at the threshold 0.7 the 0.61 ratios count as improved, one parameter at a time: reproduced there
    assert "0.7: reproduced" in found.measured and "0.3: partly reproduced" in found.measured
    nothing = both({"equality": lambda f: {"speed": 0.9}, "inequality": lambda f: {"speed": 0.9}})
    assert verdict(nothing, "8a").verdict == claims_base.DEVIATES


# -- 9, 10: Monte Carlo against single runs -----------------------------------------------------------
RUNS = 12


def monte_carlo_table(curve, ratio=lambda f: 0.5) -> pd.DataFrame:
    """fig8 rows: unconstrained speed error curve(f) + noise, range error 5 + noise; constrained
    range errors ``ratio(f)`` times the unconstrained ones, run by run."""
    rng = np.random.default_rng(0)
    rows = []
    for f in GRID:
        for run in range(RUNS):
            e = 5.0 + rng.normal()
            rows.append(row("fig8", "unconstrained", f, run=run, rel_speed=curve(f) + 0.05 * rng.normal(),
                            err={"range": e}))
            for mode in ("equality", "inequality"):
                rows.append(row("fig8", mode, f, run=run, rel_speed=0.0, err={"range": ratio(f) * e}))
    return pd.DataFrame(rows)


def test_monte_carlo_speed_consistent_with_figure_4_and_not_when_peaking_elsewhere():
    tables = {"fig4": speed_table("fig4", {1e-3: bump}), "fig8": monte_carlo_table(lambda f: 0.7 * bump(f))}
    found = verdict(tables, "9")
    assert found.verdict == claims_base.REPRODUCED and f"{RUNS} runs" in found.measured
    late = {"fig4": speed_table("fig4", {1e-3: bump}), "fig8": monte_carlo_table(lambda f: bump(f, centre=6.0))}
    assert verdict(late, "9").verdict == claims_base.DEVIATES


def test_monte_carlo_ratios_agree_with_the_single_run_or_not():
    single = both({"equality": lambda f: {"range": 0.5}, "inequality": lambda f: {"range": 0.5}})
    tables = {**single, "fig8": monte_carlo_table(bump)}
    assert verdict(tables, "10a").verdict == claims_base.REPRODUCED
    assert verdict(tables, "10b").verdict == claims_base.REPRODUCED
    worse = both({"equality": lambda f: {"range": 2.0}, "inequality": lambda f: {"range": 2.0}})
    found = verdict({**worse, "fig8": monte_carlo_table(bump)}, "10a")
    assert found.verdict == claims_base.DEVIATES and "9a agrees at 0% of 25 f_n" in found.measured


def test_agreement_counts_intervals_holding_one_as_inconclusive():
    single = pd.Series([0.5, 2.0, 1.0, 0.5])
    low, high = pd.Series([0.4, 1.5, 0.9, 0.8]), pd.Series([0.6, 2.5, 1.1, 1.2])
    from constrained_tma.claims.constraints import agreement

    # helps/helps, hurts/hurts, unchanged/holds 1: agree; the 4th holds 1 against a single-run help
    assert agreement(single, low, high) == (1.0, 3, 1)


def test_a_bound_that_never_binds_does_not_count_as_agreement():
    from constrained_tma.claims.constraints import agreement

    single = pd.Series([1.0, 1.0, 0.5])           # the first two: the bound inactive in every run
    low, high = pd.Series([1.0, 0.9, 0.4]), pd.Series([1.0, 1.1, 0.6])
    # the first (ratio 1, interval [1, 1]) is left out; the second binds in some Monte Carlo run
    assert agreement(single, low, high) == (1.0, 2, 0)
    assert agreement(single[:1], low[:1], high[:1])[1:] == (0, 0)


# -- the rules and the table ---------------------------------------------------------------------------
def test_share_rule_and_missing_tables():
    assert claims_base.from_shares([0.9, 0.8]) == claims_base.REPRODUCED
    assert claims_base.from_shares([0.9, 0.1]) == claims_base.PARTLY
    assert claims_base.from_shares([0.6, 0.5]) == claims_base.PARTLY
    assert claims_base.from_shares([0.6, 0.4]) == claims_base.DEVIATES
    found = claims.evaluate({}, SOLVER)
    assert [c.number for c in found] == ["1", "2", "3", "4", "5", "6", "7a", "7b", "8a", "8b", "9", "10a", "10b",
                                         "11", "12", "13", "14"]
    from_tables = [c for c in found if c.number not in ("1", "11", "12", "13")]   # those need no table
    assert all(c.verdict == claims_base.NOT_EVALUATED and "no `" in c.measured for c in from_tables)
    frame = claims.claims_frame(found)
    assert list(frame.columns) == ["#", "claim", "paper", "measured", "verdict"]
    with pytest.raises(ValueError):
        claims_base.Claim("x", "c", "p", "m", "maybe")
