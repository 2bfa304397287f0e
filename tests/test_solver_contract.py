"""One catalogue, every solver: the contract each registered solver is held to.

Solvers that are not installed show up as skipped, with the reason, never as absent.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

import constrained_tma as ctma
from catalogue import BOUNDS, STRAIGHT, figure_scenario, near, recovered, solver_param, straight_problems
from constrained_tma import solvers

CONSTRAINED = [name for name in solvers.names() if name != "scipy-lsq"]

# Tolerances (next to the cases).
# max_violation is dimensionless (violation over each constraint's scale; speed: S_max): the
# front door's acceptance rule.
FEASIBILITY_RTOL = ctma.tolerances.FEASIBILITY_RTOL
COST_RTOL = 1e-6             # relative to the best cost any solver reached on the case
# Position agreement with the best solver: 1e-4 L, looser on the rotation grid, whose
# fixed-speed problem has a flat valley in (course, range): there costs agree to 1e-10 while
# positions differ by up to 4e-4 L between converged solvers.
POSITION_ATOL = {"distortion": 1e-4, "rotation": 1e-3}

# Known departures, each a strict xfail so a change of behaviour shows up.
KNOWN_STRAIGHT = {
    # ipopt's first steps from the fix cross the array axis to the mirror solution (zero
    # residual too). Since its default Gauss-Newton Hessian and phase one, only
    # short-range "upper" still does; unconstrained, inequality and forward-quarter equality pass.
    ("ipopt", "short-range", "upper"): "ipopt jumps to the mirror solution",
}
# With the truth exactly on a bound (modes "upper" and "lower": the unconstrained optimum sits on
# the boundary with a zero multiplier) IPOPT's interior-point iterates stop ~1e-5 short of it.
KNOWN_STRAIGHT.update({("ipopt", case, mode): "ipopt: degenerate active bound, stops ~1e-5 relative off"
                       for case in ("forward-quarter", "aft-crossing", "closing", "port-side", "forward-60")
                       for mode in ("upper", "lower")})
KNOWN_STRAIGHT[("ipopt", "short-range", "lower")] = "ipopt: degenerate active bound, stops ~1e-5 relative off"
# (gauss-newton's crawl in the fixed-speed valley of the rotation grid is gone with its curvature
# rows; ipopt's local minimum at 0.25 and mirror at 2.0 with its Gauss-Newton Hessian.)
KNOWN_PERTURBED: dict = {}


def start_for(problem, truth):
    """Modes with S_min > 0 start near the truth: at the fix v = 0 a binding lower bound has no
    usable gradient, and the straight-array problem with the speed held up has other local
    minima (e.g. course 255 instead of 45 at forward-60) that some solvers reach from there.
    ``problem.speed_bounds`` is ``(S_min, S_max)`` of the speed constraint (None -> 0 / inf)."""
    if problem.speed_bounds is not None and problem.speed_bounds[0] > 0.0:
        return near(truth)
    return problem.x0


STRAIGHT_PARAMS = [solver_param(name, case, mode, known=KNOWN_STRAIGHT.get((name, case, mode)))
                   for name in solvers.names() for case in STRAIGHT
                   for mode in ["unconstrained", *BOUNDS] if name in CONSTRAINED or mode == "unconstrained"]


@pytest.mark.parametrize("solver, case, mode", STRAIGHT_PARAMS)
def test_recovers_the_truth_on_straight_arrays(solver, case, mode):
    truth_case, problems = straight_problems(case)
    problem = problems[mode]
    res = ctma.solve(problem, solver, x0=start_for(problem, truth_case.truth))
    assert res.success, res.message
    assert recovered(res.x, truth_case.truth)
    assert not ctma.is_mirror(res.x, problem)


PERTURBED = [(model, amplitude, f, mode) for model, amplitude in [("distortion", 1e-3), ("rotation", 5e-3)]
             for f in (0.25, 1.0, 2.0, 8.0) for mode in ("equality", "inequality")]


@functools.lru_cache(maxsize=None)
def perturbed_results(model, amplitude, frequency, mode):
    """Every installed constrained solver on one grid point, and the best non-mirror success."""
    problem = figure_scenario(model, amplitude).realize(frequency=frequency).modes[mode]
    results = {name: ctma.solve(problem, name) for name in CONSTRAINED if solvers.is_installed(name)}
    good = [r for r in results.values() if r.success and not ctma.is_mirror(r.x, problem)]
    return problem, results, min(good, key=lambda r: r.cost)


@pytest.mark.parametrize("solver, model, amplitude, frequency, mode", [
    solver_param(name, *point, known=KNOWN_PERTURBED.get((name, point[0], point[2], point[3])))
    for point in PERTURBED for name in CONSTRAINED])
def test_constrained_solvers_reach_the_same_optimum(solver, model, amplitude, frequency, mode):
    problem, results, best = perturbed_results(model, amplitude, frequency, mode)
    res = results[solver]
    assert res.success, res.message
    assert res.max_violation <= FEASIBILITY_RTOL
    assert not ctma.is_mirror(res.x, problem)
    assert (res.cost - best.cost) <= COST_RTOL * best.cost, f"cost gap {(res.cost - best.cost) / best.cost:.1e}"
    assert np.linalg.norm(res.x[:2] - best.x[:2]) <= POSITION_ATOL[model]


@pytest.fixture(scope="module")
def fig6():
    return ctma.load_scenario("fig6").realize(frequency=1.0)


@pytest.mark.parametrize("solver", [solver_param(n) for n in solvers.names()])
@pytest.mark.parametrize("mode", ["unconstrained", "equality", "inequality"])
def test_one_iteration_is_not_a_success(solver, mode, fig6):
    if solver == "scipy-lsq" and mode != "unconstrained":
        pytest.skip("scipy-lsq refuses speed bounds (tested below)")
    res = ctma.solve(fig6.modes[mode], solver, max_iterations=1)
    assert not res.success and res.iterations == 1, (res.status, res.iterations)


@pytest.mark.parametrize("solver", [solver_param(n) for n in solvers.names()])
def test_unknown_option_is_a_value_error(solver, fig6):
    with pytest.raises(ValueError, match="no option 'colour'"):
        ctma.solve(fig6.problem, solver, colour="red")


@pytest.mark.parametrize("mode", ["equality", "inequality"])
def test_scipy_lsq_refuses_speed_bounds_before_solving(mode, fig6):
    if not solvers.is_installed("scipy-lsq"):
        pytest.skip("scipy-lsq is not installed")
    with pytest.raises(ValueError, match="speed bounds"):
        ctma.solve(fig6.modes[mode], "scipy-lsq")
