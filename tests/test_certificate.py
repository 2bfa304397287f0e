"""The KKT certificate (constrained_tma/model/certificate.py) against expectations computed apart:
multipliers against the finite-difference sensitivity of the optimal cost to each bound, a point
made non-optimal (moved along the bound, or the bound's side flipped), a saddle of a residual
function built for it (closed form), and the certificates the solvers' successes reach."""

from __future__ import annotations

import numpy as np
import pytest

import constrained_tma as ctma
from constrained_tma import Constraint, range_at, speed
from constrained_tma.model.certificate import FD_STEP, SADDLE_RTOL, certify

CONSTRAINED = [name for name in ctma.solvers.names() if name != "scipy-lsq"]


def _two_bounds(a: float, b: float):
    """fig7 (the rotated array) with speed <= a and range_at(0) >= b, both active at the optimum."""
    case = ctma.load_scenario("fig7").realize(frequency=1.0)
    return case.problem.with_constraints(Constraint(speed(), None, a), Constraint(range_at(0.0), b, None)), case.truth


def _optimal_half_cost(problem) -> float:
    res = ctma.solve(problem, "ipopt", tol=1e-13)
    assert res.success, res.message
    return 0.5 * res.cost


def test_multipliers_are_the_sensitivity_of_the_optimal_cost():
    # L = phi + sum nu (q - b) at the optimum: d phi* / d b = -nu for each active bound (an
    # upper side nu >= 0, a lower side nu <= 0), by central differences of the optimal cost.
    case = ctma.load_scenario("fig7").realize(frequency=1.0)
    truth = case.truth
    s_true, r_true = float(np.hypot(*truth[2:])), float(np.hypot(*(truth[:2] - case.problem.sensors[0][1])))
    a, b = 1.05 * s_true, r_true
    problem, _ = _two_bounds(a, b)
    res = ctma.solve(problem, "ipopt", tol=1e-13)
    for kkt in (res.kkt, certify(problem, res.x)):       # the solver's multipliers and least squares
        assert kkt.active == {"speed": "upper", "range_at(0)": "lower"}
        da, db = 1e-4 * a, 1e-4 * b
        half = _optimal_half_cost
        sens_a = (half(_two_bounds(a + da, b)[0]) - half(_two_bounds(a - da, b)[0])) / (2 * da)
        sens_b = (half(_two_bounds(a, b + db)[0]) - half(_two_bounds(a, b - db)[0])) / (2 * db)
        assert kkt.multipliers["speed"] == pytest.approx(-sens_a, rel=1e-4)
        assert kkt.multipliers["range_at(0)"] == pytest.approx(-sens_b, rel=1e-4)
        assert kkt.multipliers["speed"] > 0 > kkt.multipliers["range_at(0)"] and kkt.wrong_sign == 0.0
        assert kkt.stationarity < 1e-8 and not kkt.saddle
    assert res.kkt.source == "ipopt" and certify(problem, res.x).source == "least squares"


def test_a_point_moved_along_the_bound_or_held_by_the_wrong_side_is_not_optimal():
    case = ctma.load_scenario("fig8").realize(frequency=1.0)
    problem = case.modes["equality"]
    res = ctma.solve(problem, "ipopt", tol=1e-13)
    assert res.kkt.stationarity < 1e-8
    # The velocity turned by 0.5 deg at the same speed: feasible, on the bound, not stationary.
    c, s = np.cos(np.radians(0.5)), np.sin(np.radians(0.5))
    x = res.x.copy()
    x[2:] = [c * x[2] + s * x[3], -s * x[2] + c * x[3]]
    moved = certify(problem, x)
    assert moved.violation < 1e-12 and moved.stationarity > 1e-3
    # The same optimum against a lower bound at the same speed: the data pull the speed up, the
    # multiplier has the sign of an upper side.
    s_opt = float(np.hypot(*res.x[2:]))
    pulled = certify(problem.with_constraints(Constraint(speed(), s_opt, None)), res.x)
    assert pulled.active == {"speed": "lower"} and pulled.multipliers["speed"] > 0.0 and pulled.wrong_sign > 1e-3


class SaddleResiduals:
    """``f = (x0^2 - x1^2 - 1, x0, x1, x2, x3)``: at x = 0, ``grad phi = 0``, ``J^T J = I`` (positive
    definite) and ``Hess phi = diag(-1, 3, 1, 1)`` (a saddle), in closed form. The certificate
    reads only these methods of a Problem."""

    bounds = constraints = ()

    def residuals_and_jacobian(self, x):
        x0, x1, x2, x3 = x
        f = np.array([x0 * x0 - x1 * x1 - 1.0, x0, x1, x2, x3])
        jac = np.vstack([[2 * x0, -2 * x1, 0.0, 0.0], np.eye(4)])
        return f, jac

    def max_violation(self, x):
        return 0.0


def test_the_certificate_sees_a_saddle_where_j_t_j_is_positive_definite():
    kkt = certify(SaddleResiduals(), np.zeros(4))
    assert kkt.stationarity == 0.0
    # Column norms 1, so D = I; the smallest eigenvalue -1 over the Gauss-Newton part's largest, 1.
    # Central differences of the cubic gradient err by h^2 / 6 times its third derivative, 12
    # along x0: 2 h^2.
    truncation = 3.0 * FD_STEP**2
    assert kkt.curvature == pytest.approx(-1.0, abs=truncation) and kkt.saddle and kkt.curvature < -SADDLE_RTOL
    # A minimum beside it: phi = ((x0^2 - 1)^2 + x0^2) / 2 + ... is least at x0^2 = 1/2, where
    # Hess phi = diag(2, 2, 1, 1) and J^T J = diag(3, 1, 1, 1) (column norms sqrt(3), 1, 1, 1).
    beside = certify(SaddleResiduals(), np.array([np.sqrt(0.5), 0.0, 0.0, 0.0]))
    assert beside.stationarity < 1e-15 and not beside.saddle
    assert beside.curvature == pytest.approx(2.0 / 3.0, abs=truncation)   # min of diag(2/3, 2, 1, 1) over max of I


@pytest.mark.parametrize("solver", ctma.solvers.names())
def test_every_success_on_fig8_and_crlb_is_stationary_to_1e_6(solver):
    for name, frequency in (("fig8", 1.0), ("crlb", None)):
        scenario = ctma.load_scenario(name)
        case = scenario.realize(frequency=frequency) if frequency else scenario.realize()
        for mode, problem in case.modes.items():
            if solver == "scipy-lsq" and problem.constraints:
                continue
            res = ctma.solve(problem, solver)
            assert res.success, (name, mode, res.message)
            kkt = res.kkt
            assert kkt.stationarity <= 1e-6 and kkt.wrong_sign <= 1e-6 and not kkt.saddle, (name, mode, kkt)


class Cliff(SaddleResiduals):
    """The saddle's residuals, NaN for x0 > 0 (a difference point beyond a contact on a sensor)."""

    def residuals_and_jacobian(self, x):
        f, jac = super().residuals_and_jacobian(x)
        return (f * np.nan, jac) if x[0] > 0.0 else (f, jac)


def test_a_difference_point_with_nan_residuals_leaves_the_curvature_unjudged():
    kkt = certify(Cliff(), np.zeros(4))
    assert kkt.stationarity == 0.0 and np.isnan(kkt.curvature) and not kkt.saddle
