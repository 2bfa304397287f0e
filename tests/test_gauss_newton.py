"""The paper's estimator: recovery, the DESIGN reference values, the paper's claims, speed bounds."""

import functools

import numpy as np
import pytest

import constrained_tma as ctma
from catalogue import RECOVERY_RTOL, STRAIGHT, figure_scenario, straight_scenario

FREQUENCIES = (0.25, 0.5, 1.0, 2.0, 5.0, 8.0)
# DESIGN section 4: (S_hat - S_true)/S_true from an independent implementation of section III,
# noise-free, unconstrained, from the wavefront-curvature fix; printed to two decimals.
REFERENCE = {
    ("distortion", 1e-3): (1.07, 0.00, 3.08, 1.26, 0.29, 0.12),
    ("distortion", -1e-3): (1.99, 0.01, 3.12, 1.28, 0.29, 0.12),
    ("rotation", 5e-3): (0.04, 0.00, 0.15, 0.07, 0.03, 0.02),
}
REFERENCE_ATOL = 0.0051     # the reference is rounded to 0.01


def relative_speed_error(case, result):
    return ctma.errors(result.x, case.truth, case.problem)["speed"] / np.hypot(*case.truth[2:])


@pytest.mark.parametrize("name", list(STRAIGHT))
def test_recovers_the_truth_on_straight_arrays(name):
    case = straight_scenario(name).realize()
    res = ctma.solve(case.problem, "gauss-newton")
    assert res.success, res.message
    t = case.truth
    assert np.linalg.norm(res.x[:2] - t[:2]) <= RECOVERY_RTOL * np.linalg.norm(t[:2])
    assert np.linalg.norm(res.x[2:] - t[2:]) <= RECOVERY_RTOL * np.linalg.norm(t[2:])
    assert not ctma.is_mirror(res.x, case.problem)
    assert res.evaluations >= res.iterations + 1


@pytest.mark.parametrize("model, amplitude", list(REFERENCE))
def test_unconstrained_speed_error_matches_the_design_reference(model, amplitude):
    scenario = figure_scenario(model, amplitude)
    for frequency, expected in zip(FREQUENCIES, REFERENCE[(model, amplitude)]):
        case = scenario.realize(frequency=frequency, amplitude=amplitude)
        res = ctma.solve(case.problem, "gauss-newton")
        assert res.success
        assert relative_speed_error(case, res) == pytest.approx(expected, abs=REFERENCE_ATOL), frequency


def test_paper_claims_for_distortion():
    scenario = ctma.load_scenario("fig6")
    at_1 = scenario.realize(frequency=1.0)
    at_8 = scenario.realize(frequency=8.0)
    assert relative_speed_error(at_1, ctma.solve(at_1.problem, "gauss-newton")) > 2.0
    assert abs(relative_speed_error(at_8, ctma.solve(at_8.problem, "gauss-newton"))) < 0.2


@functools.lru_cache(maxsize=None)
def grid_results(model, amplitude, mode):
    """(frequency, constrained problem, constrained result, unconstrained result) over the grid."""
    scenario = figure_scenario(model, amplitude)
    out = []
    for f in scenario.frequencies:
        case = scenario.realize(frequency=f)
        out.append((f, case.modes[mode], ctma.solve(case.modes[mode], "gauss-newton"),
                    ctma.solve(case.problem, "gauss-newton")))
    return out


def bound_realized(problem, x):
    lo, hi = problem.speed_bounds
    s = problem.speed(x)
    if problem.is_equality:
        return abs(s - hi) <= 1e-6 * hi
    return lo * (1 - 1e-6) <= s <= hi * (1 + 1e-6)


def unrealized(results):
    """Points whose estimate misses its bound; each of them must be flagged as a failure."""
    misses = []
    for f, problem, res, _ in results:
        if not bound_realized(problem, res.x):
            assert not res.success, (f, res.message)
            misses.append((round(f, 3), res.status.name))
    return misses


GRIDS = {"6a": ("distortion", 1e-3, "equality"), "6b": ("distortion", 1e-3, "inequality"),
         "7a": ("rotation", 5e-3, "equality"), "7b": ("rotation", 5e-3, "inequality")}


@pytest.mark.parametrize("figure", list(GRIDS))
def test_constrained_grids_realize_their_bounds(figure):
    misses = unrealized(grid_results(*GRIDS[figure]))
    assert misses == [], f"figure {figure}: {len(misses)} points miss their bound: {misses}"


# On the rotation grid with an equality bound the fixed-speed problem has large residuals and a
# flat, curved valley: the step-halving Gauss-Newton realizes the bound but does not converge
# at every point within the paper's 50 iterations (solvers/gauss_newton.py, "Known
# limitation"). The strict xfail records it and fails as soon as the limitation is lifted.
EQUALITY_LIMITATION = pytest.mark.xfail(strict=True, reason="step-halving Gauss-Newton crawls in the "
                                        "fixed-speed valley of the rotation grid (see solvers/gauss_newton.py)")


@pytest.mark.parametrize("figure", [pytest.param(f, marks=EQUALITY_LIMITATION) if f == "7a" else f for f in GRIDS])
def test_constrained_grids_converge(figure):
    results = grid_results(*GRIDS[figure])
    failed = [(round(f, 3), r.status.name) for f, _, r, _ in results if not r.success]
    for _, _, r, _ in results:
        assert r.success or r.status in (ctma.Status.MAX_ITERATIONS, ctma.Status.INFEASIBLE, ctma.Status.STALLED)
    assert failed == [], f"figure {figure}: {len(failed)} points did not converge: {failed}"


def test_inequality_estimate_equals_unconstrained_inside_the_bounds():
    inside = 0
    for f, problem, res, free in grid_results("distortion", 1e-3, "inequality"):
        lo, hi = problem.speed_bounds
        if lo < problem.speed(free.x) < hi:
            inside += 1
            np.testing.assert_allclose(res.x, free.x, rtol=1e-9, err_msg=str(f))
            assert res.extras["lambda"] == 0.0 and not res.extras["bound_active"]
        else:
            assert res.extras["bound_active"], f
    assert 0 < inside < 61
