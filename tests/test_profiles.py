"""Performance profiles, data profiles, the wide solved matrix and convergence summaries on small
tables whose expectations are worked out by hand here, and their figures (lines per axes, PNG)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from constrained_tma.figures.profiles import MARGIN, convergence_figure, data_profile_figure, performance_profile_figure
from constrained_tma.study.profiles import (ITERATION_FLOOR, convergence_summary, data_profile, performance_profile,
                                            profile_at, ratio_axis_max, solved_matrix)

INF, NAN = math.inf, math.nan


def _values() -> pd.DataFrame:
    """4 problems x 3 solvers: a failure (inf), not applicable (NaN), p3 solved by no one."""
    return pd.DataFrame({"A": [1.0, 3.0, INF, NAN],
                         "B": [2.0, 1.5, INF, 0.5],
                         "C": [4.0, INF, NAN, 1.0]}, index=pd.Index(["p1", "p2", "p3", "p4"], name="problem"))


def _close(profile, x, y) -> None:
    np.testing.assert_allclose(profile[0], x, rtol=0, atol=1e-15)
    np.testing.assert_allclose(profile[1], y, rtol=0, atol=1e-15)


# -- performance profile --------------------------------------------------------------------------
def test_performance_profile_by_hand():
    # best per problem: p1 1.0 (A), p2 1.5 (B), p3 none, p4 0.5 (B).
    # A: applicable p1 p2 p3 -> ratios 1, 3/1.5 = 2, inf (3 problems).
    # B: applicable all 4 -> ratios 2, 1, inf, 1.
    # C: applicable p1 p2 p4 -> ratios 4, inf, 1.0/0.5 = 2 (3 problems).
    prof = performance_profile(_values())
    assert list(prof) == ["A", "B", "C"]
    _close(prof["A"], [1.0, 2.0], [1 / 3, 2 / 3])
    _close(prof["B"], [1.0, 2.0], [2 / 4, 3 / 4])
    _close(prof["C"], [2.0, 4.0], [1 / 3, 2 / 3])
    assert ratio_axis_max(prof) == 4.0


def test_profile_at_is_right_continuous():
    prof = performance_profile(_values())
    got = profile_at(prof["C"], [0.5, 1.0, 1.999, 2.0, 3.0, 4.0, 100.0, INF])
    np.testing.assert_allclose(got, [0, 0, 0, 1 / 3, 1 / 3, 2 / 3, 2 / 3, 2 / 3], atol=1e-15)
    np.testing.assert_array_equal(profile_at((np.empty(0), np.empty(0)), [1.0, 5.0]), [0.0, 0.0])


def test_zero_metric_floors():
    # times 0 and 1e-13 both floor at 1e-12: a tie at ratio 1, no division by zero
    prof = performance_profile(pd.DataFrame({"A": [0.0, 2.0], "B": [1e-13, 1.0]}))
    _close(prof["A"], [1.0, 2.0], [0.5, 1.0])
    _close(prof["B"], [1.0], [1.0])
    # iterations: 0 counts as 1, so 3 iterations against 0 is a ratio of 3
    prof = performance_profile(pd.DataFrame({"A": [0.0], "B": [3.0]}), floor=ITERATION_FLOOR)
    _close(prof["A"], [1.0], [1.0])
    _close(prof["B"], [3.0], [1.0])


def test_degenerate_solvers():
    values = pd.DataFrame({"ok": [1.0, 2.0], "never": [INF, INF], "nowhere": [NAN, NAN]})
    prof = performance_profile(values)
    assert set(prof) == {"ok", "never"}            # no applicable problem: no share defined
    _close(prof["ok"], [1.0], [1.0])
    assert prof["never"][0].size == 0 and prof["never"][1].size == 0
    assert ratio_axis_max(prof) == 2.0             # every finite ratio is 1: the axis keeps a length
    assert ratio_axis_max({}) == 2.0
    assert performance_profile(pd.DataFrame({"A": [1.0, 3.0]}))["A"][0].tolist() == [1.0]


# -- data profile ---------------------------------------------------------------------------------
def test_data_profile_by_hand():
    prof = data_profile(_values())
    _close(prof["A"], [1.0, 3.0], [1 / 3, 2 / 3])             # solved 1.0 and 3.0 of 3 applicable
    _close(prof["B"], [0.5, 1.5, 2.0], [1 / 4, 2 / 4, 3 / 4])  # of 4
    _close(prof["C"], [1.0, 4.0], [1 / 3, 2 / 3])
    ties = data_profile(pd.DataFrame({"A": [2.0, 2.0, 5.0, INF]}))
    _close(ties["A"], [2.0, 5.0], [2 / 4, 3 / 4])
    np.testing.assert_allclose(profile_at(ties["A"], [1.0, 2.0, 4.9, 5.0]), [0, 0.5, 0.5, 0.75])


# -- solved matrix --------------------------------------------------------------------------------
def test_solved_matrix_repeats():
    rows = [("p1", "A", 1.0, True, True), ("p1", "A", 3.0, True, True), ("p1", "A", 2.0, True, True),
            # 2 of 3 solved: solved, median over the solved repeats (4, 6) = 5
            ("p1", "B", 4.0, True, True), ("p1", "B", 10.0, False, True), ("p1", "B", 6.0, True, True),
            # 1 of 2 is no majority: unsolved
            ("p2", "A", 1.0, True, True), ("p2", "A", 2.0, False, True),
            ("p2", "B", 1.0, True, False), ("p2", "B", 1.0, True, False),     # not applicable
            ("p3", "A", NAN, True, True),                                      # solved, metric not recorded
            # the not-applicable row is left out of the vote: the only applicable repeat failed
            ("p4", "A", 0.1, True, False), ("p4", "A", 9.0, False, True)]
    table = pd.DataFrame(rows, columns=["problem", "solver", "time", "solved", "applicable"])
    wide = solved_matrix(table, "time")
    assert list(wide.index) == ["p1", "p2", "p3", "p4"] and list(wide.columns) == ["A", "B"]
    expected = pd.DataFrame({"A": [2.0, INF, NAN, INF], "B": [5.0, NAN, NAN, NAN]}, index=wide.index)
    np.testing.assert_array_equal(wide.to_numpy(), expected.to_numpy())   # NaN == NaN here
    # no applicable column: every row applicable
    wide = solved_matrix(table.drop(columns="applicable"), "time")
    assert wide.loc["p2", "B"] == 1.0 and wide.loc["p4", "A"] == INF   # 1 of 2 solved: inf


# -- convergence ----------------------------------------------------------------------------------
def _curves() -> pd.DataFrame:
    rows = [  # (problem, solver, k, time, gap, violation)
        ("P1", "S", 0, 0.0, 1.0, 0.5), ("P1", "S", 1, 0.08, 0.1, 0.0), ("P1", "S", 2, 0.5, 0.01, 0.0),
        ("P1", "S", 3, 1.0, 0.001, 0.0),
        ("P2", "S", 0, 0.01, 3.0, 1.0), ("P2", "S", 1, 0.2, 0.3, 0.2),    # stops at k = 1
        ("Q1", "T", 1, NAN, 0.5, 0.0),                                     # first record at k = 1
        ("Q2", "T", 0, NAN, 2.0, 0.0), ("Q2", "T", 2, NAN, 0.2, 0.0),
    ]
    return pd.DataFrame(rows, columns=["problem", "solver", "iteration", "time", "gap", "violation"])


def test_convergence_by_iteration_carries_forward():
    out = convergence_summary(_curves())
    s = out[out["solver"] == "S"].set_index("iteration")
    assert list(s.index) == [0, 1, 2, 3]
    assert s["problems"].tolist() == [2, 2, 2, 2]
    # k = 2, 3: P2 keeps its final gap 0.3 and violation 0.2
    np.testing.assert_allclose(s["gap_median"], [2.0, 0.2, (0.01 + 0.3) / 2, (0.001 + 0.3) / 2])
    np.testing.assert_allclose(s["gap_q25"], [1.5, 0.15, 0.01 + 0.25 * 0.29, 0.001 + 0.25 * 0.299])
    np.testing.assert_allclose(s["gap_q75"], [2.5, 0.25, 0.01 + 0.75 * 0.29, 0.001 + 0.75 * 0.299])
    np.testing.assert_allclose(s["violation_median"], [0.75, 0.1, 0.1, 0.1])
    t = out[out["solver"] == "T"].set_index("iteration")
    assert t["problems"].tolist() == [1, 2, 2]                # Q1 has no value before its first record
    np.testing.assert_allclose(t["gap_median"], [2.0, 1.25, 0.35])


def test_convergence_non_finite_is_worst():
    curves = pd.DataFrame({"problem": ["a", "b", "c"], "solver": "U", "iteration": 0, "time": NAN,
                           "gap": [NAN, 1.0, 2.0], "violation": [0.0, INF, 0.0]})
    row = convergence_summary(curves).iloc[0]
    # sorted gaps [1, 2, inf]: median 2, q25 halfway 1..2, q75 halfway 2..inf
    assert (row["gap_median"], row["gap_q25"], row["gap_q75"]) == (2.0, 1.5, INF)
    assert (row["violation_median"], row["violation_q75"]) == (0.0, INF)


def test_convergence_by_time():
    curves = _curves()
    curves = pd.concat([curves, pd.DataFrame([("P3", "S", 0, 0.05, 5.0, 0.0)], columns=curves.columns)])
    out = convergence_summary(curves, x="time", points=3)
    assert set(out["solver"]) == {"S"}                       # T recorded no time
    np.testing.assert_allclose(out["time"], [0.01, 0.1, 1.0])  # log-spaced, smallest positive to largest
    # t = 0.01: P1 1.0 (its t = 0 record), P2 3.0, P3 none yet; t = 0.1: 0.1, 3.0, 5.0;
    # t = 1: 0.001, 0.3 (carried), 5.0
    assert out["problems"].tolist() == [2, 3, 3]
    np.testing.assert_allclose(out["gap_median"], [2.0, 3.0, 0.3])
    assert convergence_summary(curves.assign(time=NAN), x="time").empty


# -- figures --------------------------------------------------------------------------------------
def _lines(fig: Figure) -> list[int]:
    return [len(ax.get_lines()) for ax in fig.axes]


def _texts(fig: Figure) -> list[str]:
    return [t.get_text() for ax in fig.axes for t in ax.texts]


def test_performance_profile_figure(tmp_path):
    fig = performance_profile_figure(performance_profile(_values()), "solve time (s)", "test set")
    assert isinstance(fig, Figure) and _lines(fig) == [3]
    ax = fig.axes[0]
    line = ax.get_lines()[0]
    np.testing.assert_allclose(line.get_xdata(), [1.0, 1.0, 2.0, 4.0 * MARGIN])
    np.testing.assert_allclose(line.get_ydata(), [1 / 3, 1 / 3, 2 / 3, 2 / 3])
    assert ax.get_xlim() == (1.0, 4.0 * MARGIN) and ax.get_ylim() == (0.0, 1.0) and ax.get_xscale() == "log"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["A: best 33 %, solved 67 %", "B: best 50 %, solved 75 %", "C: best 0 %, solved 67 %"]
    fig.savefig(tmp_path / "x.png")
    assert (tmp_path / "x.png").stat().st_size > 0


@pytest.mark.parametrize("values", [pd.DataFrame({"never": [INF, INF]}), pd.DataFrame({"only": [1.0, INF]}),
                                    pd.DataFrame({"ok": [1.0], "never": [INF]})])
def test_profile_figures_degenerate(tmp_path, values):
    for draw, profiles in ((performance_profile_figure, performance_profile(values)),
                           (data_profile_figure, data_profile(values))):
        fig = draw(profiles, "time (s)", "degenerate")
        assert _lines(fig) == [values.shape[1]]
        if "never" in values:
            flat = fig.axes[0].get_lines()[list(values.columns).index("never")]
            assert np.all(np.asarray(flat.get_ydata()) == 0.0)
        fig.savefig(tmp_path / "x.png")


def test_profile_figures_empty(tmp_path):
    for draw in (performance_profile_figure, data_profile_figure):
        fig = draw({}, "time (s)", "empty")
        assert _lines(fig) == [0] and "no data" in _texts(fig)
        fig.savefig(tmp_path / "x.png")


def test_data_profile_figure(tmp_path):
    fig = data_profile_figure(data_profile(_values()), "solve time (s)", "test set")
    assert _lines(fig) == [3]
    ax = fig.axes[0]
    lo, hi = 0.5 / MARGIN, 4.0 * MARGIN                       # the budgets 0.5 .. 4, MARGIN beyond
    np.testing.assert_allclose(ax.get_xlim(), (lo, hi))
    assert ax.get_xscale() == "log"
    b = ax.get_lines()[1]                                     # B: 0 left of its first solve, then its steps
    np.testing.assert_allclose(b.get_xdata(), [lo, 0.5, 1.5, 2.0, hi])
    np.testing.assert_allclose(b.get_ydata(), [0.0, 0.25, 0.5, 0.75, 0.75])
    fig.savefig(tmp_path / "x.png")


def test_convergence_figure(tmp_path):
    curves = _curves()
    by_k, by_t = convergence_summary(curves), convergence_summary(curves, x="time", points=5)
    fig = convergence_figure(by_k, by_t, "convergence")
    assert isinstance(fig, Figure) and _lines(fig) == [2, 2, 1, 1]   # T has no time record
    assert all(ax.get_yscale() == "log" for ax in fig.axes)
    # drawn floored: the zero violations of T (and S's from k = 1) are drawn at 1e-16, nothing below
    assert min(np.min(line.get_ydata()) for ax in fig.axes for line in ax.get_lines()) >= 1e-16
    fig.savefig(tmp_path / "x.png")
    fig = convergence_figure(by_k[by_k["solver"] == "S"], None, "one solver, no times")
    assert len(fig.axes) == 2 and _lines(fig) == [1, 1]
    fig.savefig(tmp_path / "y.png")


def test_convergence_figure_empty(tmp_path):
    empty = convergence_summary(_curves().iloc[:0])
    assert empty.empty
    fig = convergence_figure(empty, convergence_summary(_curves().iloc[:0], x="time"), "empty")
    assert _lines(fig) == [0, 0, 0, 0] and _texts(fig).count("no data") == 4
    fig.savefig(tmp_path / "x.png")
