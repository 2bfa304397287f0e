"""Consistency tests (constrained_tma.analysis.consistency): the chi-square test of the final cost
against quantiles computed here (bisection of the regularized gamma function, and tabulated
values), the NEES by hand, the dof of constrained problems, the false-alarm rate on an
unperturbed array with matched weights, and the figure and report section of a tiny sweep."""

import numpy as np
import pandas as pd
import pytest
from scipy import special, stats

import constrained_tma as ctma
from constrained_tma.analysis.consistency import (ChiSquare, acceptance_bounds, chi_square_test, consistency_table,
                                                  covariance_rank, degrees_of_freedom, nees, nees_test, rate_interval,
                                                  row_statistics)
from constrained_tma.study.harness import sweep


def _scenario(**changes) -> ctma.Scenario:
    """The built-in consistency scenario with some sections replaced."""
    data = ctma.load_scenario("consistency").to_dict()
    for name, value in changes.items():
        data[name] = {**data[name], **value} if isinstance(value, dict) and name != "perturbation" else value
    return ctma.Scenario.from_dict(data)


def _quantile(p: float, dof: float) -> float:
    """The chi-square ``p`` quantile by bisection of the CDF ``P(dof/2, x/2)`` (scipy.special.gammainc)."""
    lo, hi = 0.0, dof + 20.0 * np.sqrt(2.0 * dof) + 50.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if special.gammainc(dof / 2.0, mid / 2.0) < p else (lo, mid)
    return 0.5 * (lo + hi)


# -- (b) the test against quantiles computed here -------------------------------------------------
@pytest.mark.parametrize("dof", [3, 4, 10, 196, 197])
def test_one_sided_bound_is_the_upper_quantile(dof):
    test = chi_square_test(dof + 1.0, dof)
    assert isinstance(test, ChiSquare) and not test.two_sided and test.level == 0.95
    assert test.lower == 0.0
    assert test.upper == pytest.approx(_quantile(0.95, dof), rel=1e-10)
    assert test.p_value == pytest.approx(special.gammaincc(dof / 2.0, (dof + 1.0) / 2.0), rel=1e-10)
    for level in (0.9, 0.99):
        assert acceptance_bounds(dof, level)[1] == pytest.approx(_quantile(level, dof), rel=1e-10)


def test_tabulated_quantiles():
    assert chi_square_test(1.0, 4).upper == pytest.approx(9.4877, abs=1e-4)
    assert chi_square_test(1.0, 3).upper == pytest.approx(7.8147, abs=1e-4)
    two = chi_square_test(1.0, 10, two_sided=True)
    assert (two.lower, two.upper) == (pytest.approx(3.2470, abs=1e-4), pytest.approx(20.4832, abs=1e-4))


def test_rejection_is_the_upper_tail_and_broadcasts():
    upper = _quantile(0.95, 196)
    costs = np.array([150.0, upper - 1e-6, upper + 1e-6, 400.0, np.nan])
    test = chi_square_test(costs, 196)
    np.testing.assert_array_equal(test.rejected, [False, False, True, True, False])
    np.testing.assert_allclose(test.p_value[:4], special.gammaincc(98.0, costs[:4] / 2.0), rtol=1e-10)
    assert np.isnan(test.p_value[4])
    np.testing.assert_array_equal(test.rejected[:4], test.p_value[:4] < 0.05)
    two = chi_square_test([100.0, 196.0, 300.0], 196, two_sided=True)   # too small is rejected too
    np.testing.assert_array_equal(two.rejected, [True, False, True])
    assert two.lower == pytest.approx(_quantile(0.025, 196), rel=1e-10)
    assert two.upper == pytest.approx(_quantile(0.975, 196), rel=1e-10)
    mixed = chi_square_test([10.0, 10.0], [4, 10])
    np.testing.assert_array_equal(mixed.rejected, [True, False])
    with pytest.raises(ValueError, match="level"):
        chi_square_test(1.0, 4, level=1.0)
    with pytest.raises(ValueError, match="dof"):
        chi_square_test(1.0, 0)


def test_rate_interval_is_clopper_pearson():
    low, high = rate_interval(3, 30)
    assert low == pytest.approx(stats.beta.ppf(0.025, 3, 28), rel=1e-9)
    assert high == pytest.approx(stats.beta.ppf(0.975, 4, 27), rel=1e-9)
    assert rate_interval(0, 30)[0] == 0.0 and rate_interval(30, 30)[1] == 1.0
    assert all(np.isnan(rate_interval(0, 0)))


# -- (c) the NEES by hand -----------------------------------------------------------------------
def test_nees_of_a_known_vector_and_covariance():
    rng = np.random.default_rng(3)
    root = rng.normal(size=(4, 4)) * np.array([10.0, 10.0, 1e-3, 1e-3])[:, None]   # L and L/s scales
    covariance = root @ root.T
    truth = np.array([40.0, -56.0, 0.007, 0.007])
    errors = rng.normal(size=(6, 4)) * np.array([5.0, 5.0, 1e-3, 1e-3])
    x = truth + errors
    by_hand = [e @ np.linalg.solve(covariance, e) for e in errors]
    np.testing.assert_allclose(nees(x, truth, covariance), by_hand, rtol=1e-8)
    assert nees(x[0], truth, covariance) == pytest.approx(by_hand[0], rel=1e-8)
    diagonal = np.diag([4.0, 9.0, 1e-8, 4e-8])
    e = np.array([2.0, -3.0, 1e-4, 2e-4])
    assert nees(truth + e, truth, diagonal) == pytest.approx(1.0 + 1.0 + 1.0 + 1.0, rel=1e-10)
    test = nees_test(truth + e, truth, diagonal)
    assert test.dof == 4 and test.upper == pytest.approx(9.4877, abs=1e-4) and not test.rejected


def test_nees_of_a_singular_covariance_is_on_its_range():
    """The speed-fixed bound's shape: no variance along one direction; the NEES on the other three."""
    basis = np.linalg.qr(np.random.default_rng(5).normal(size=(4, 4)))[0][:, :3]
    covariance = basis @ np.diag([2.0, 0.5, 3.0]) @ basis.T
    e = basis @ np.array([1.0, -1.0, 3.0]) + 7.0 * np.linalg.qr(np.random.default_rng(5).normal(size=(4, 4)))[0][:, 3]
    assert covariance_rank(covariance) == 3
    assert nees(e, np.zeros(4), covariance) == pytest.approx(1.0 / 2.0 + 1.0 / 0.5 + 9.0 / 3.0, rel=1e-8)
    assert nees_test(e, np.zeros(4), covariance).dof == 3
    with pytest.raises(ValueError, match="zero"):
        nees(e, np.zeros(4), np.zeros((4, 4)))


def test_nees_with_the_cramer_rao_bound_of_a_scenario():
    scenario = _scenario(perturbation={"model": "none"})
    case = scenario.realize(1.0, 0.0, seed=1)
    from constrained_tma.analysis.bounds import crlb
    c = crlb(case.modes["equality"], case.truth, speed_fixed=True)
    assert covariance_rank(c) == 3 and covariance_rank(crlb(case.problem, case.truth)) == 4


# -- (d) degrees of freedom ------------------------------------------------------------------------
def test_degrees_of_freedom_count_active_equalities():
    case = _scenario().realize(1.0, 0.001, seed=0)
    free, fixed = case.modes["unconstrained"], case.modes["equality"]
    n = free.samples
    assert n == 100
    assert degrees_of_freedom(free) == 2 * n - 4 == 196
    assert degrees_of_freedom(fixed) == 2 * n - 3 == 197
    result = ctma.solve(fixed, "gauss-newton")
    assert result.kkt.active == {"speed": "equality"}
    assert degrees_of_freedom(fixed, result) == 197 and degrees_of_freedom(fixed, result.x) == 197
    assert degrees_of_freedom(free, ctma.solve(free, "gauss-newton")) == 196
    # an inequality side counts only when asked, and only where it is active
    speed = ctma.Problem.speed(case.truth)
    capped = free.with_speed_bounds(0.0, 0.5 * speed)
    below = ctma.solve(capped, "gauss-newton")
    assert below.kkt.active == {"speed": "upper"}
    assert degrees_of_freedom(capped, below) == 196 and degrees_of_freedom(capped, below, inequalities=True) == 197
    loose = free.with_speed_bounds(0.0, 100.0 * speed)
    assert degrees_of_freedom(loose, ctma.solve(loose, "gauss-newton"), inequalities=True) == 196


# -- (a) the false-alarm rate on an unperturbed array --------------------------------------------
def test_false_alarm_rate_is_nominal_on_a_straight_array_with_matched_weights():
    runs = 400
    scenario = _scenario(perturbation={"model": "none"}, name="null",
                         sweep={"frequency": [1.0], "amplitude": [0.0], "runs": runs})
    assert scenario.weight_std_s == scenario.noise["delay_std_s"]
    table = sweep(scenario, ["gauss-newton"], progress=False)
    assert table["success"].all()
    per_row = row_statistics(table, scenario)
    # the two-sided 95% binomial acceptance region of the nominal 5% rate over `runs` trials
    low, high = stats.binom.ppf(0.025, runs, 0.05), stats.binom.ppf(0.975, runs, 0.05)
    for mode, dof in (("unconstrained", 196), ("equality", 197)):
        rows = per_row[(table["mode"] == mode).to_numpy()]
        assert (rows["dof"] == dof).all()
        rejected = int(rows["rejected"].sum())
        assert len(rows) == runs and low <= rejected <= high, (mode, rejected, low, high)
        assert stats.binomtest(rejected, runs, 0.05).pvalue > 0.05
        # and the cost is chi-square on dof as a whole
        assert stats.kstest(table.loc[rows.index, "cost"], "chi2", args=(dof,)).pvalue > 0.01
    summary = consistency_table(table, scenario)
    assert list(summary["mode"]) == ["unconstrained", "equality"]
    assert (summary["rejection_low"] <= 0.05).all() and (summary["rejection_high"] >= 0.05).all()


# -- (e) the figure and the section of a tiny sweep ----------------------------------------------
@pytest.fixture(scope="module")
def tiny():
    scenario = _scenario(sweep={"frequency": [0.2, 1.0, 5.0], "amplitude": [0.001], "runs": 4, "seed": 0})
    return scenario, sweep(scenario, ["gauss-newton"], progress=False)


def test_consistency_table_of_a_tiny_sweep(tiny):
    scenario, table = tiny
    summary = consistency_table(table, scenario)
    assert len(summary) == 6 and (summary["runs"] == 4).all() and (summary["solved"] == 4).all()
    assert list(summary["dof"]) == [196] * 3 + [197] * 3 and list(summary["nees_dof"]) == [4] * 3 + [3] * 3
    stats_ = row_statistics(table, scenario)
    first = (table["mode"] == "unconstrained") & (table["frequency"] == 0.2)
    np.testing.assert_allclose(summary["cost_dof_median"][0], np.median(table.loc[first, "cost"]) / 196)
    rate = stats_.loc[first, "rejected"].mean()
    assert summary["rejection_rate"][0] == rate
    np.testing.assert_allclose(summary["speed_error"][0],
                               np.median(np.abs(table.loc[first, "err_speed"]) / table.loc[first, "true_speed"]))
    assert (summary.loc[summary["mode"] == "equality", "speed_error"] < 1e-9).all()   # the speed is fixed


def test_figure_draws_and_saves(tiny, tmp_path):
    pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure

    from constrained_tma.figures.consistency import draw_consistency
    _, table = tiny
    fig = draw_consistency(table)
    assert isinstance(fig, Figure) and len(fig.axes) == 4
    assert all(ax.get_xscale() == "log" for ax in fig.axes)
    path = tmp_path / "consistency.png"
    fig.savefig(path)
    assert path.stat().st_size > 10_000
    both = pd.concat([table, table.assign(solver="alpha")], ignore_index=True)
    fig2 = draw_consistency(both)
    labels = [t.get_text() for t in fig2.legends[0].get_texts()]
    assert {"gauss-newton", "alpha", "unconstrained", "equality"} <= set(labels)
    assert len(draw_consistency(both, ["alpha"]).legends[0].get_texts()) == len(labels) - 1
    fig2.savefig(tmp_path / "two.png")


def test_section_has_the_heading_the_table_and_the_findings(tiny):
    from constrained_tma.report.consistency import consistency_section
    scenario, table = tiny
    lines = consistency_section(table, scenario)
    assert lines[0] == "### Can the residuals reveal the mismodelling?"
    assert "one-sided" in lines[2] and "196 for unconstrained; 197 for equality" in lines[2]
    assert "weights matched" in lines[2]
    rows = [line for line in lines if line.startswith("|")]
    assert len(rows) == 2 + 6 and "median PI/dof" in rows[0] and "rejected" in rows[0]
    assert "gauss-newton, unconstrained:" in lines[-2] and "gauss-newton, equality:" in lines[-2]
