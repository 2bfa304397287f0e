"""One catalogue, every solver: the contract each registered solver is held to.

Solvers that are not installed show up as skipped, with the reason, never as absent.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

import constrained_tma as ctma
from catalogue import (BOUNDS, RECOVERY_RTOL, SHORT_RTOL, STRAIGHT, StopsShort, assert_recovers, figure_scenario, near,
                       recovered, relative_error, solver_param, straight_problems)
from constrained_tma import solvers

CONSTRAINED = [name for name in solvers.families() if name != "scipy-lsq"]   # a variant: its family with other defaults

# Tolerances (next to the cases).
# max_violation is dimensionless (violation over each constraint's scale; speed: S_max): the
# front door's acceptance rule.
FEASIBILITY_RTOL = ctma.tolerances.FEASIBILITY_RTOL
COST_RTOL = 1e-6             # relative to the best cost any solver reached on the case
# Position agreement with the best solver: 1e-4 L, looser on the rotation grid, whose
# fixed-speed problem has a flat valley in (course, range): there costs agree to 1e-10 while
# positions differ by up to 4e-4 L between converged solvers.
POSITION_ATOL = {"distortion": 1e-4, "rotation": 1e-3}

# Known departures, each a strict xfail pinning how the solver departs (``raises=``: a success
# short of the truth, at its mirror, elsewhere, or a failed status are different exceptions of
# catalogue.py, so another departure fails the test). With the truth exactly on a bound (modes
# "upper" and "lower": the unconstrained optimum sits on the boundary with a zero multiplier)
# IPOPT's interior-point iterates stop 1.6e-6 to 2.4e-4 relative short of it (measured from
# the catalogue's starts). short-range "upper", once at the mirror, now stops short like the rest.
KNOWN_STRAIGHT: dict[tuple[str, str, str], tuple[type, str]] = {
    ("ipopt", case, mode): (StopsShort, "ipopt: degenerate active bound, stops 1e-6..1e-3 relative off")
    for case in ("forward-quarter", "aft-crossing", "closing", "port-side", "short-range", "forward-60")
    for mode in ("upper", "lower")}
# (gauss-newton's crawl in the fixed-speed valley of the rotation grid is gone with its curvature
# rows; ipopt's local minimum at 0.25 and mirror at 2.0 with its Gauss-Newton Hessian.)
KNOWN_PERTURBED: dict = {}


def start_for(problem, truth):
    """Modes with S_min > 0 start near the truth: at the fix v = 0 a binding lower bound has no
    usable gradient, and the straight-array problem with the speed held up has other local
    minima (e.g. course 255 instead of 45 at forward-60) that some solvers reach from there
    (:data:`FROM_THE_FIX` pins which). ``problem.speed_bounds`` is ``(S_min, S_max)`` of the
    speed constraint (None -> 0 / inf)."""
    if problem.speed_bounds is not None and problem.speed_bounds[0] > 0.0:
        return near(truth)
    return problem.x0


def _known(name, case, mode):
    raises, reason = KNOWN_STRAIGHT.get((name, case, mode), (None, None))
    return {"known": reason, "raises": raises}


STRAIGHT_PARAMS = [solver_param(name, case, mode, **_known(name, case, mode))
                   for name in solvers.families() for case in STRAIGHT
                   for mode in ["unconstrained", *BOUNDS] if name in CONSTRAINED or mode == "unconstrained"]


@pytest.mark.parametrize("solver, case, mode", STRAIGHT_PARAMS)
def test_recovers_the_truth_on_straight_arrays(solver, case, mode):
    truth_case, problems = straight_problems(case)
    problem = problems[mode]
    res = ctma.solve(problem, solver, x0=start_for(problem, truth_case.truth))
    assert_recovers(res, truth_case.truth, STRAIGHT[case]["heading"])
    assert not ctma.is_mirror(res.x, problem)


# What the modes with S_min > 0 return from problem.x0 (the zero-velocity fix, as the harness
# starts), measured: every entry is a SUCCESS, "short" 1e-6..1e-3 relative off the truth, or at
# another local minimum of the straight-array problem with the speed held up, given by its
# cost over the cost at x0 (the truth's cost is 0: noise-free), to 1 % (about 2 digits). Every
# solver that reaches a local minimum reaches the same one (the same ratio): forward-quarter
# course 335 deg at the true speed; forward-60 course 255 deg at the true speed, and course
# 271 deg on S_min = 0.5 S_true ("band"). Entries not listed recover the truth.
_FIX_MINIMA = {("forward-quarter", "equality"): 2.95e-5, ("forward-quarter", "lower"): 2.95e-5,
               ("forward-60", "equality"): 3.10e-5, ("forward-60", "lower"): 3.10e-5,
               ("forward-60", "band"): 1.62e-5}
FROM_THE_FIX: dict[tuple[str, str, str], float | str] = {
    **{(name, case, mode): ratio for name in ("gauss-newton", "sqp-box", "sqp-soc")
       for (case, mode), ratio in _FIX_MINIMA.items()},
    **{("scipy-slsqp", case, mode): ratio for (case, mode), ratio in _FIX_MINIMA.items()
       if (case, mode) != ("forward-quarter", "equality")},    # slsqp recovers that one
}   # ipopt recovers every one (forward-60 lower stopped 1e-6..1e-3 short before its round-off floor stop)
FIX_MODES = [mode for mode, (lo, _) in BOUNDS.items() if lo > 0.0]   # the others start at x0 above


@pytest.mark.parametrize("solver, case, mode", [solver_param(name, case, mode) for name in CONSTRAINED
                                                for case in STRAIGHT for mode in FIX_MODES])
def test_bounded_straight_arrays_from_the_fix(solver, case, mode):
    truth_case, problems = straight_problems(case)
    problem, truth = problems[mode], truth_case.truth
    res = ctma.solve(problem, solver)    # x0 = problem.x0
    assert res.status is ctma.Status.SUCCESS, res.message
    assert res.max_violation <= FEASIBILITY_RTOL
    assert not ctma.is_mirror(res.x, problem)
    expected = FROM_THE_FIX.get((solver, case, mode))
    error = relative_error(res.x, truth)
    if expected is None:
        assert recovered(res.x, truth), f"{error:.1e} relative off the truth"
    elif expected == "short":
        assert RECOVERY_RTOL < error <= SHORT_RTOL, f"{error:.1e} relative off the truth"
    else:
        assert error > SHORT_RTOL
        assert res.cost / problem.cost(problem.x0) == pytest.approx(expected, rel=0.01)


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


@pytest.mark.parametrize("solver", [solver_param(n) for n in solvers.families()])
@pytest.mark.parametrize("mode", ["unconstrained", "equality", "inequality"])
def test_one_iteration_is_not_a_success(solver, mode, fig6):
    if solver == "scipy-lsq" and mode != "unconstrained":
        pytest.skip("scipy-lsq refuses speed bounds (tested below)")
    res = ctma.solve(fig6.modes[mode], solver, max_iterations=1)
    assert not res.success and res.iterations == 1, (res.status, res.iterations)


@pytest.mark.parametrize("solver", [solver_param(n) for n in solvers.families()])
def test_unknown_option_is_a_value_error(solver, fig6):
    with pytest.raises(ValueError, match="no option 'colour'"):
        ctma.solve(fig6.problem, solver, colour="red")


@pytest.mark.parametrize("mode", ["equality", "inequality"])
def test_scipy_lsq_refuses_speed_bounds_before_solving(mode, fig6):
    if not solvers.is_installed("scipy-lsq"):
        pytest.skip("scipy-lsq is not installed")
    with pytest.raises(ValueError, match="speed bounds"):
        ctma.solve(fig6.modes[mode], "scipy-lsq")
