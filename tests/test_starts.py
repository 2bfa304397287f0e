"""Starts (ctma.solve(..., starts=K), constrained_tma/model/starts.py): the better of two minima
found, the same Results through solve_batch, the start list itself, and bad counts refused."""

from __future__ import annotations

import numpy as np
import pytest

import constrained_tma as ctma
from constrained_tma import Constraint, range_at, speed
from constrained_tma.cli.main import main
from constrained_tma.model.starts import MAX_STARTS, mirror, start_points


def two_minima():
    """Figure 7's rotated array with noise 5e-5 s, the contact's course 10 deg, speed in [0.98, 1.5]
    S_true and range_at(0) in [0.97, 1.0001] R_true: from the fix, sqp-box stops at a minimum with
    the course near 62 deg, 0.3% above the one near 16 deg (benchmarks/starts_study.py)."""
    data = ctma.load_scenario("fig7").to_dict()
    data["noise"] = {**data["noise"], "delay_std_s": 5e-5}
    data["contact"] = {**data["contact"], "course_deg": 10.0}
    case = ctma.Scenario.from_dict(data).realize(1.0, seed=0)
    base, truth = case.problem.with_constraints(), case.truth
    s_true = float(np.hypot(*truth[2:]))
    r_true = float(np.hypot(*(truth[:2] - base.sensors[0][1])))
    return base.with_constraints(Constraint(speed(), 0.98 * s_true, 1.5 * s_true),
                                 Constraint(range_at(0.0), 0.97 * r_true, 1.0001 * r_true))


def _course(x) -> float:
    return float(np.degrees(np.arctan2(x[2], x[3])) % 360.0)


@pytest.mark.parametrize("solver", ["sqp-box", "scipy-slsqp", "gauss-newton"])
def test_starts_find_the_better_of_two_minima(solver):
    problem = two_minima()
    one, three = ctma.solve(problem, solver), ctma.solve(problem, solver, starts=3)
    # The reference minimum: another solver's (ipopt reaches it from the fix), not this one's.
    reference = ctma.solve(problem, "ipopt")
    assert one.success and three.success and reference.success
    assert three.cost == pytest.approx(reference.cost, rel=1e-8)
    assert abs(_course(three.x) - _course(reference.x)) < 0.1
    if solver != "gauss-newton":   # gauss-newton finds the better one from the fix on this seed
        assert one.cost > reference.cost * (1 + 1e-3) and abs(_course(one.x) - _course(reference.x)) > 30.0
        assert three.extras["starts"]["distinct"] >= 2
    info = three.extras["starts"]
    assert info["count"] == 3 and info["succeeded"] <= 3 and info["costs"][0] == pytest.approx(three.cost)
    assert info["iterations"] >= three.iterations
    assert "starts" not in one.extras


def test_solve_batch_with_starts_is_solve_with_starts():
    case = ctma.load_scenario("fig8").realize(1.0, seed=4)
    problems = [two_minima(), *case.modes.values()]
    for solver in ("gauss-newton", "sqp-box"):
        batch = ctma.solve_batch(problems, solver, starts=3)
        for problem, result in zip(problems, batch):
            alone = ctma.solve(problem, solver, starts=3)
            assert np.array_equal(result.x, alone.x) and result.status == alone.status
            assert result.extras["starts"] == alone.extras["starts"]


def test_the_start_list():
    problem = two_minima()
    free = ctma.solve(problem.with_constraints(), "gauss-newton")
    points = start_points(problem, 8, anchor=free.x)
    assert len(points) == 8 and np.array_equal(points[0], problem.x0)
    assert all(np.all(np.isfinite(p)) for p in points)
    # The unconstrained estimate is slower than 0.98 S_true: two branches on the speed bound.
    s_low = problem.speed_bounds[0]
    if np.hypot(*free.x[2:]) < s_low:
        for p in points[1:3]:
            assert np.hypot(*p[2:]) == pytest.approx(s_low, rel=1e-12)
        assert abs(abs(_course(points[1]) - _course(points[2])) - 16.0) < 1e-9
    # The mirror: reflected across the axis through sensors 1 and 3 (twice: the point itself).
    assert np.allclose(mirror(problem, mirror(problem, problem.x0)), problem.x0, rtol=1e-12, atol=1e-9)
    assert any(np.allclose(p, mirror(problem, problem.x0)) for p in points)
    assert all(np.array_equal(a, b) for a, b in zip(points, start_points(problem, 8, anchor=free.x)))  # seeded
    side = problem.with_known_side()
    assert not any(np.allclose(p, mirror(side, side.x0)) for p in start_points(side, 8, anchor=free.x))


@pytest.mark.parametrize("value", [0, -1, 2.5, True, "3", MAX_STARTS + 1, 10**12])
def test_bad_starts_are_refused_with_their_value(value):
    problem = ctma.load_scenario("fig8").realize().modes["equality"]
    with pytest.raises(ValueError, match=rf"starts = {value!r}: expected an integer from 1 to {MAX_STARTS}"):
        ctma.solve(problem, starts=value)
    with pytest.raises(ValueError, match=r"starts = .*expected an integer"):
        ctma.solve_batch([problem], starts=value)
    data = ctma.load_scenario("fig8").to_dict()
    data["estimator"] = {"starts": value}
    with pytest.raises(ctma.ScenarioError, match=r"\[estimator\] starts = .*expected an integer from 1 to"):
        ctma.Scenario.from_dict(data)


@pytest.mark.parametrize("text", ["0", "-3", "2.5", "many", str(MAX_STARTS + 1)])
def test_bad_starts_on_the_command_line_exit_2_with_one_line(capsys, text):
    assert main(["solve", "fig8", "--starts", text]) == 2
    err = capsys.readouterr().err
    assert "argument --starts" in err and "Traceback" not in err


def test_a_scenario_with_starts_solves_with_them(capsys):
    data = ctma.load_scenario("fig8").to_dict()
    assert "starts" not in data.get("estimator", {})
    scenario = ctma.load_scenario("fig8").with_starts(3)
    assert scenario.to_dict()["estimator"]["starts"] == 3
    assert ctma.Scenario.from_dict(scenario.to_dict()).estimator["starts"] == 3
    assert main(["solve", "fig8", "--starts", "3"]) == 0
    out = capsys.readouterr().out
    assert "equality: 3 starts," in out and "KKT: stationarity" in out
