"""The reviewer studies: a wrong speed prior (constrained_tma.analysis.wrong_prior) and noise with
mismodelling (constrained_tma.analysis.noise_mismodel). Hand-built tables with answers computed
here (ratios, bias, std, RMSE, the crossover), the Cramer-Rao stds against the efficiency table's
own route, both built-in scenarios, and a tiny sweep of each through the numbers, the report
sections and the figures (one and two solvers, saved as PNG)."""

import math

import numpy as np
import pandas as pd
import pytest

import constrained_tma as ctma
from constrained_tma.analysis import theory
from constrained_tma.analysis.noise_mismodel import bias_crossover, noise_table
from constrained_tma.analysis.uncertainty import mean_ci
from constrained_tma.analysis.wrong_prior import prior_findings, prior_kind, prior_table
from constrained_tma.figures.noise_mismodel import draw_noise_mismodel
from constrained_tma.figures.wrong_prior import draw_wrong_prior
from constrained_tma.report.noise_mismodel import noise_mismodel_section
from constrained_tma.report.wrong_prior import wrong_prior_section
from constrained_tma.study.harness import coarsen, sweep

S_TRUE = 0.01
R_TRUE = 80.0
TWO = ["gauss-newton", "scipy-slsqp"]


def _row(mode, run, err_range, err_speed, *, solver="gauss-newton", frequency=1.0, bounds=(math.nan, math.nan),
         success=True, level=5e-5, scenario="wrong_prior"):
    """One sweep-table row with only the columns the studies read."""
    return {"scenario": scenario, "solver": solver, "mode": mode, "frequency": frequency, "amplitude": 0.001,
            "delay_std_s": level, "turn_deg": 0.0, "run": run, "success": success, "mirror": False,
            "speed_min": bounds[0] * S_TRUE, "speed_max": bounds[1] * S_TRUE, "true_speed": S_TRUE,
            "true_range": R_TRUE, "err_range": err_range, "err_speed": err_speed}


# -- a wrong prior, by hand ------------------------------------------------------------------
UNC_RANGE = np.array([3.0, -1.0, 4.0, -1.5, 5.0, -9.0, 2.0, 6.0, -5.0, 3.5])
UNC_SPEED = np.array([2e-3, -1e-3, 3e-3, 1e-3, -4e-3, 2e-3, 5e-3, -1e-3, 2e-3, 3e-3])


def _prior_rows():
    rows = [_row("unconstrained", k, e, s) for k, (e, s) in enumerate(zip(UNC_RANGE, UNC_SPEED))]
    # equality at S_true: range errors half the unconstrained ones, speed errors a quarter (signs flipped)
    rows += [_row("S=1.00", k, e / 2, -s / 4, bounds=(1.0, 1.0)) for k, (e, s) in enumerate(zip(UNC_RANGE, UNC_SPEED))]
    # an inactive upper bound: the same estimate; the last run failed
    rows += [_row("S<=5", k, e, s, bounds=(0.0, 5.0), success=k < 9) for k, (e, s) in enumerate(zip(UNC_RANGE,
                                                                                                      UNC_SPEED))]
    return pd.DataFrame(rows)


def test_prior_kind():
    assert prior_kind(1.0, 1.0) == ("equality", 1.0)
    assert prior_kind(0.9, 0.9 * (1 + 1e-12)) == ("equality", 0.9)
    assert prior_kind(0.0, 3.0) == ("upper", 3.0)
    assert prior_kind(0.5, 2.0)[0] == "interval" and math.isnan(prior_kind(0.5, 2.0)[1])
    assert prior_kind(math.nan, math.nan)[0] == "unconstrained"


def test_prior_table_ratios_intervals_and_rmse_by_hand():
    prior = prior_table(_prior_rows()).set_index("mode")
    assert list(prior.index) == ["unconstrained", "S=1.00", "S<=5"]
    eq, up, unc = prior.loc["S=1.00"], prior.loc["S<=5"], prior.loc["unconstrained"]
    assert (eq["kind"], eq["factor"], up["kind"], up["factor"]) == ("equality", 1.0, "upper", 5.0)
    assert eq["ratio_range"] == pytest.approx(0.5, rel=1e-12)
    assert eq["ratio_range_low"] <= 0.5 + 1e-12 and eq["ratio_range_high"] >= 0.5 - 1e-12
    assert eq["ratio_speed"] == pytest.approx(0.25, rel=1e-12)
    assert eq["ratio_speed_low"] == pytest.approx(0.25) and eq["ratio_speed_high"] == pytest.approx(0.25)
    assert eq["rmse_range"] == pytest.approx(math.sqrt(np.mean((UNC_RANGE / 2) ** 2)), rel=1e-12)
    assert unc["rmse_speed"] == pytest.approx(math.sqrt(np.mean(UNC_SPEED**2)), rel=1e-12)
    assert math.isnan(unc["ratio_range"]) and math.isnan(unc["pairs"])
    # the failed run is left out of the pairs and of the RMSE; an identical estimate has ratio 1 exactly
    assert (up["tasks"], up["runs"], up["pairs"]) == (10, 9, 9)
    assert up["ratio_range"] == pytest.approx(1.0) and up["ratio_range_low"] == pytest.approx(1.0)
    assert up["rmse_range"] == pytest.approx(math.sqrt(np.mean(UNC_RANGE[:9] ** 2)))


def test_prior_table_interval_is_the_paired_bootstrap():
    """A noisy constrained mode: the interval holds the ratio and is narrower than an unpaired one."""
    rng = np.random.default_rng(1)
    unc = rng.normal(0.0, 5.0, 30)
    con = 0.6 * unc + rng.normal(0.0, 0.3, 30)
    table = pd.DataFrame([_row("unconstrained", k, e, 0.0) for k, e in enumerate(unc)]
                         + [_row("S=1.00", k, e, 0.0, bounds=(1.0, 1.0)) for k, e in enumerate(con)])
    line = prior_table(table).iloc[1]
    ratio = np.mean(np.abs(con)) / np.mean(np.abs(unc))
    assert line["ratio_range"] == pytest.approx(ratio)
    assert line["ratio_range_low"] < ratio < line["ratio_range_high"]
    assert line["ratio_range_high"] - line["ratio_range_low"] < 0.3


def _findings_frame():
    """A prior table by hand: equality priors helping for k in [0.95, 1.1], upper bounds up to 2."""
    rows = []
    for k, ratio, high in [(0.9, 1.4, 1.9), (0.95, 0.5, 0.8), (1.0, 0.1, 0.2), (1.05, 0.3, 0.5), (1.1, 0.6, 0.9)]:
        rows.append({"solver": "gauss-newton", "frequency": 1.0, "kind": "equality", "factor": k,
                     "ratio_range": ratio, "ratio_range_high": high})
    for k, ratio, high in [(1.1, 0.2, 0.3), (2.0, 0.7, 0.95), (3.0, 0.9, 1.01), (5.0, 1.0, 1.0)]:
        rows.append({"solver": "gauss-newton", "frequency": 1.0, "kind": "upper", "factor": k,
                     "ratio_range": ratio, "ratio_range_high": high})
    return pd.DataFrame(rows)


def test_prior_findings_by_hand():
    line = prior_findings(_findings_frame()).iloc[0]
    assert (line["equality_low"], line["equality_high"]) == (0.95, 1.1)
    assert (line["equality_worst"], line["equality_worst_factor"]) == (1.4, 0.9)
    assert (line["upper_reach"], line["upper_best"], line["upper_best_factor"]) == (2.0, 0.2, 1.1)
    # the right prior not helping: no reach on either side
    frame = _findings_frame()
    frame.loc[(frame["kind"] == "equality") & (frame["factor"] == 1.0), "ratio_range_high"] = 1.2
    line = prior_findings(frame).iloc[0]
    assert math.isnan(line["equality_low"]) and math.isnan(line["equality_high"])


# -- noise and mismodelling, by hand ----------------------------------------------------------
RANGE_ERRORS = np.array([1.0, 2.0, 3.0, 6.0])       # bias 3, std sqrt(3.5), RMSE sqrt(12.5)
SPEED_ERRORS = np.array([1e-3, -1e-3, 3e-3, 1e-3])  # bias 1e-3, std sqrt(2e-6), RMSE sqrt(3e-6)


@pytest.fixture(scope="module")
def noise_scenario():
    return ctma.load_scenario("noise_mismodel")


def _noise_rows(level=1e-6, mode="unconstrained", frequency=1.0):
    bounds = (1.0, 1.0) if mode == "equality" else (math.nan, math.nan)
    return [_row(mode, k, e, s, frequency=frequency, bounds=bounds, level=level, scenario="noise_mismodel")
            for k, (e, s) in enumerate(zip(RANGE_ERRORS, SPEED_ERRORS))]


def test_noise_table_bias_std_rmse_by_hand(noise_scenario):
    table = pd.DataFrame(_noise_rows() + [{**_noise_rows()[0], "run": 9, "success": False, "err_range": 1e6}])
    line = noise_table(table, noise_scenario).iloc[0]
    assert line["runs"] == 4
    assert line["bias_range"] == pytest.approx(3.0) and line["std_range"] == pytest.approx(math.sqrt(3.5))
    assert line["rmse_range"] == pytest.approx(math.sqrt(12.5))
    assert line["rmse_range"] ** 2 == pytest.approx(line["bias_range"] ** 2 + line["std_range"] ** 2)
    assert line["bias_speed"] == pytest.approx(1e-3) and line["std_speed"] == pytest.approx(math.sqrt(2e-6))
    assert line["rmse_speed"] == pytest.approx(math.sqrt(3e-6))
    for stat in ("bias", "std", "rmse"):
        for p in ("range", "speed"):
            assert line[f"{stat}_{p}_low"] <= line[f"{stat}_{p}"] <= line[f"{stat}_{p}_high"]
    # the RMSE's interval ends: the square roots of the mean's interval of e^2
    low, high = mean_ci(RANGE_ERRORS**2)
    assert (line["rmse_range_low"], line["rmse_range_high"]) == pytest.approx((math.sqrt(low), math.sqrt(high)))


def test_noise_table_bounds_match_the_efficiency_tables(noise_scenario):
    """The bound of each mode at its level: the same stds as theory.crlb_std_table (the efficiency section's)."""
    rows = _noise_rows(1e-6) + _noise_rows(2e-4) + _noise_rows(1e-6, "equality") + _noise_rows(1e-6, frequency=5.0)
    noise = noise_table(pd.DataFrame(rows), noise_scenario).set_index(["mode", "frequency", "delay_std_s"])
    stds = theory.crlb_std_table(noise_scenario, [1e-6, 2e-4])
    for mode, bound in (("unconstrained", "unconstrained"), ("equality", "speed-fixed")):
        line, ref = noise.loc[(mode, 1.0, 1e-6)], stds.loc[(bound, 1e-6)]
        assert line["bound"] == bound
        assert line["crb_range"] == pytest.approx(ref["range"], rel=1e-9)
        assert line["crb_speed"] == pytest.approx(ref["speed"], rel=1e-9, abs=1e-300)
        assert line["efficiency_range"] == pytest.approx(line["rmse_range"] / ref["range"], rel=1e-9)
    assert noise.loc[("equality", 1.0, 1e-6), "crb_speed"] == 0.0
    assert math.isnan(noise.loc[("equality", 1.0, 1e-6), "efficiency_speed"])
    # the bound scales with the level and, on the presumed straight array, not with f_n
    unc = noise.loc["unconstrained"]
    assert unc.loc[(1.0, 2e-4), "crb_range"] == pytest.approx(200.0 * unc.loc[(1.0, 1e-6), "crb_range"], rel=1e-9)
    assert unc.loc[(5.0, 1e-6), "crb_range"] == pytest.approx(unc.loc[(1.0, 1e-6), "crb_range"], rel=1e-9)


def test_noise_table_finds_the_built_in_scenario_by_name():
    assert noise_table(pd.DataFrame(_noise_rows()))["crb_range"].iloc[0] > 0.0
    with pytest.raises(ValueError, match="pass scenario="):
        noise_table(pd.DataFrame(_noise_rows()).assign(scenario="mine"))


def _crossover_frame(pairs):
    return pd.DataFrame([{"solver": "gauss-newton", "mode": "unconstrained", "frequency": 1.0, "delay_std_s": s,
                          "bias_speed": b, "std_speed": d} for s, b, d in pairs])


def test_bias_crossover_by_hand():
    # |bias|/std = 2 at 1e-6 and 1/2 at 1e-5: the crossing is midway in log sigma
    line = bias_crossover(_crossover_frame([(1e-7, 4.0, 1.0), (1e-6, -2.0, 1.0), (1e-5, 1.0, 2.0)])).iloc[0]
    assert line["where"] == "between" and line["crossover_s"] == pytest.approx(math.sqrt(1e-6 * 1e-5), rel=1e-12)
    above = bias_crossover(_crossover_frame([(1e-6, 3.0, 1.0), (1e-5, 2.0, 1.0)])).iloc[0]
    assert above["where"] == "above" and math.isnan(above["crossover_s"]) and above["highest_s"] == 1e-5
    below = bias_crossover(_crossover_frame([(1e-6, 1.0, 3.0), (1e-5, 2.0, 1.0)])).iloc[0]
    assert below["where"] == "below" and math.isnan(below["crossover_s"])


# -- the scenarios ----------------------------------------------------------------------------
def test_the_scenarios_are_built_in():
    assert {"wrong_prior", "noise_mismodel"} <= set(ctma.builtin_scenarios())
    wrong = ctma.load_scenario("wrong_prior")
    assert wrong.name == "wrong_prior" and wrong.sweep["runs"] == 20 and wrong.perturbation["random_phase"]
    assert wrong.noise["delay_std_s"] == 5e-5 and wrong.amplitudes == (0.001,)
    assert wrong.mode_names == ["unconstrained", "S=0.90", "S=0.95", "S=1.00", "S=1.05", "S=1.10",
                                "S<=1.1", "S<=1.5", "S<=2", "S<=3", "S<=5"]
    assert [c.speed for c in wrong.constraints] == [(0.9, 0.9), (0.95, 0.95), (1.0, 1.0), (1.05, 1.05), (1.1, 1.1),
                                                   (0.0, 1.1), (0.0, 1.5), (0.0, 2.0), (0.0, 3.0), (0.0, 5.0)]
    noise = ctma.load_scenario("noise_mismodel")
    assert noise.delay_stds == (1e-7, 1e-6, 1e-5, 5e-5, 2e-4) and noise.frequencies == (1.0, 5.0)
    assert noise.mode_names == ["unconstrained", "equality"] and noise.perturbation["model"] == "distortion"
    assert theory.mode_bounds(noise) == {"unconstrained": "unconstrained", "equality": "speed-fixed"}


# -- a tiny sweep of each, through the numbers, the sections and the figures -----------------------
@pytest.fixture(scope="module")
def wrong_table():
    scenario = coarsen(ctma.load_scenario("wrong_prior"), runs=3)
    return sweep(scenario, TWO, progress=False)


@pytest.fixture(scope="module")
def noise_sweep():
    scenario = coarsen(ctma.load_scenario("noise_mismodel"), runs=3, noise_levels=3)
    return scenario, sweep(scenario, TWO, progress=False)


def test_tiny_wrong_prior_sweep_gives_the_table_and_section(wrong_table):
    prior = prior_table(wrong_table)
    assert len(prior) == 2 * 11 * 3 and set(prior["kind"]) == {"unconstrained", "equality", "upper"}
    eq = prior[(prior["kind"] == "equality") & (prior["factor"] == 1.0)]
    assert (eq["ratio_speed"] < 1e-6).all()      # the right equality prior holds the speed exactly
    loose = prior[(prior["mode"] == "S<=5")]
    assert len(loose)
    # Never active: the same minimum as unconstrained, to the solver's stopping tolerance (so the
    # ratio of |range error| is 1 to that tolerance over the error). gauss-newton stops within a
    # cost excess of about rtol * PI of the minimum, so two stops are within 2 sqrt(rtol * PI)
    # standard deviations (the rows' std_range) of each other, with or without the inactive bound.
    rows = wrong_table[wrong_table["solver"] == "gauss-newton"].set_index(["frequency", "amplitude", "run", "mode"])
    free, bounded = rows.xs("unconstrained", level="mode"), rows.xs("S<=5", level="mode")
    rtol = ctma.solvers.get_solver("gauss-newton").defaults["rtol"]
    allowed = 2.0 * np.sqrt(rtol * free["cost"]) * free["std_range"]
    assert (np.abs(bounded["err_range"] - free["err_range"]) <= allowed).all()
    section = wrong_prior_section(wrong_table)
    assert section[0] == "### A wrong speed prior"
    assert any(line.startswith("With gauss-newton, an equality prior") for line in section)
    assert any(line.startswith("| solver") for line in section)


def test_tiny_noise_sweep_gives_the_table_and_section(noise_sweep):
    scenario, table = noise_sweep
    noise = noise_table(table, scenario)
    assert len(noise) == 2 * 2 * 2 * 3
    assert (noise["runs"] == 3).all() and (noise["crb_range"] > 0).all()
    section = noise_mismodel_section(table)
    assert section[0] == "### Noise and mismodelling together"
    assert any(line.startswith("Unconstrained, with gauss-newton: the speed's bias") for line in section)


@pytest.mark.parametrize("solvers", [["gauss-newton"], TWO])
def test_the_figures_draw_and_save(wrong_table, noise_sweep, solvers, tmp_path):
    fig = draw_wrong_prior(wrong_table, solvers)
    assert len(fig.axes) == 3 * 4
    fig.savefig(tmp_path / "wrong_prior.png", dpi=50)   # a small file: the test checks it is written
    scenario, table = noise_sweep
    fig = draw_noise_mismodel(table, solvers, scenario=scenario)
    assert len(fig.axes) == 2 * 3      # speed and range unconstrained, range under the equality: 2 f_n each
    fig.savefig(tmp_path / "noise_mismodel.png", dpi=50)
    for name in ("wrong_prior.png", "noise_mismodel.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert {text.get_text() for text in fig.legends[0].get_texts()} >= set(solvers)
