"""The covariance on every Result (``Result.covariance``, ``Result.polar_std``, the sweep's ``std_*``).

Expectations come from elsewhere: the inverse of ``J^T J`` with the reference Jacobian
(``reference_formulas``, written apart from the model), the bordered KKT matrix for active
constraints (another formula than the null-space projection the module uses), finite
differences of ``metrics.polar_state`` for the polar Jacobian, and Monte Carlo spread on the
``crlb`` scenario for the covariance as an uncertainty: the share of runs whose error lies
inside the 95% ellipse must be consistent with 0.95 (its 99% Clopper-Pearson interval holds it).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import reference_formulas as reference
from catalogue import fixing, one_time, straight_problems
from scipy import stats

import constrained_tma as ctma
from constrained_tma.analysis.consistency import nees
from constrained_tma.model.covariance import covariance, polar_jacobian
from constrained_tma.study.rows import uncertainty_columns

EPS = np.finfo(float).eps


def _scaled(matrix, scale):
    return matrix / np.outer(scale, scale)


def _close(actual, expected, information):
    """``actual == expected`` to the rounding of inverting ``information``: relative to the
    diagonal scale, ``cond * eps`` times a margin of 100 (QR and the explicit inverse each lose
    about cond * eps)."""
    scale = np.sqrt(np.diag(expected))
    correlation = _scaled(information, 1.0 / scale)
    bound = 100.0 * np.linalg.cond(correlation) * EPS
    np.testing.assert_allclose(_scaled(actual, scale), _scaled(expected, scale), rtol=0, atol=bound)


def test_unconstrained_covariance_is_the_inverse_information():
    case, problems = straight_problems("aft-crossing")
    problem = problems["unconstrained"]
    x = case.truth + np.array([0.3, -0.2, 1e-4, -2e-4])      # any point: the formula holds off the optimum too
    jac = reference.jacobian(problem, x)
    information = jac.T @ jac
    _close(covariance(problem, x), np.linalg.inv(information), information)


@pytest.mark.parametrize("mode", ["equality", "speed and course"])
def test_active_constraints_give_the_bordered_inverse(mode):
    """``[[J^T J, A^T], [A, 0]]^-1``'s leading block is the covariance on ``A dx = 0``."""
    case, problems = straight_problems("forward-quarter")
    constraints = fixing(case.truth, course=(mode == "speed and course"))
    problem = problems["unconstrained"].with_constraints(*constraints)
    x = case.truth
    jac = reference.jacobian(problem, x)
    rows = np.array([reference.gradient(c, problem, x) for c in problem.constraints])
    k = rows.shape[0]
    bordered = np.block([[jac.T @ jac, rows.T], [rows, np.zeros((k, k))]])
    expected = np.linalg.inv(bordered)[:4, :4]
    actual = covariance(problem, x)
    scale = np.sqrt(np.diag(np.linalg.inv(jac.T @ jac)))
    bound = 100.0 * np.linalg.cond(bordered) * EPS
    np.testing.assert_allclose(_scaled(actual, scale), _scaled(expected, scale), rtol=0, atol=bound)
    np.testing.assert_allclose(actual @ rows.T, 0.0, atol=bound * float(np.max(np.abs(actual @ np.abs(rows).T))))


def test_an_inactive_bound_leaves_the_covariance_unconstrained():
    case, problems = straight_problems("paper-fig3")
    free, bounded = problems["unconstrained"], problems["inequality"]    # S in [0, 3 S_true]: inactive at the truth
    np.testing.assert_array_equal(covariance(bounded, case.truth), covariance(free, case.truth))


def test_singular_information_gives_nan():
    problem, truth = one_time(samples=20, index=0)     # every sample at t = 0: no velocity information
    assert np.all(np.isnan(covariance(problem, truth)))
    result = ctma.solve(problem, "gauss-newton")
    assert all(math.isnan(v) for v in result.polar_std.values())


@pytest.mark.parametrize("at_index", [0, 17, -1])
def test_polar_jacobian_matches_finite_differences(at_index):
    case, problems = straight_problems("closing")
    problem = problems["unconstrained"]
    at = float(problem.times[at_index])
    x = case.truth
    steps = np.array([1e-4, 1e-4, 1e-7, 1e-7]) * 10.0      # central differences: truncation ~ step^2
    numeric = np.zeros((4, 4))
    for j in range(4):
        h = np.zeros(4)
        h[j] = steps[j]
        plus, minus = ctma.polar_state(x + h, problem, at), ctma.polar_state(x - h, problem, at)
        numeric[:, j] = [(plus[p] - minus[p]) / (2 * steps[j]) for p in ctma.PARAMETERS]
    np.testing.assert_allclose(polar_jacobian(problem, x, at), numeric, rtol=1e-6, atol=1e-9)


def test_result_and_sweep_columns_carry_the_polar_std():
    case, problems = straight_problems("port-side")
    result = ctma.solve(problems["unconstrained"], "ipopt")
    g = polar_jacobian(problems["unconstrained"], result.x)
    expected = np.sqrt(np.diag(g @ covariance(problems["unconstrained"], result.x) @ g.T))
    assert [result.polar_std[p] for p in ctma.PARAMETERS] == pytest.approx(expected, rel=1e-12)
    columns = uncertainty_columns(result)
    assert [columns[f"std_{p}"] for p in ctma.PARAMETERS] == pytest.approx(expected, rel=1e-12)
    assert all(math.isnan(v) for v in uncertainty_columns(None).values())


# -- Monte Carlo coverage on the crlb scenario ------------------------------------------------------
RUNS = 1000


def _crlb_runs(noise: float, mode: str, sigma_of=None):
    """(errors (n, 4), covariances (n, 4, 4)) of gauss-newton's successes on ``RUNS`` seeds."""
    data = ctma.load_scenario("crlb").to_dict()
    scenario = ctma.Scenario.from_dict({**data, "noise": {"delay_std_s": noise}}, source="<crlb>")
    cases = [scenario.realize(frequency=1.0, amplitude=0.0, seed=seed) for seed in range(RUNS)]
    results = ctma.solve_batch([c.modes[mode] for c in cases], "gauss-newton")
    ok = [(r.x - c.truth, r.covariance) for c, r in zip(cases, results) if r.success]
    assert len(ok) >= 0.99 * RUNS
    return np.array([e for e, _ in ok]), np.array([c for _, c in ok])


def _consistent(inside) -> tuple[float, tuple[float, float]]:
    """The share inside and its 99% Clopper-Pearson interval, which must hold 0.95."""
    inside = np.asarray(inside, dtype=bool)
    ci = stats.binomtest(int(inside.sum()), inside.size).proportion_ci(0.99, method="exact")
    return float(inside.mean()), (ci.low, ci.high)


def _ellipse_share(errors, covariances, index) -> tuple[float, tuple[float, float]]:
    index = list(index)
    sub = covariances[:, index][:, :, index]
    distance = np.einsum("ni,nij,nj->n", errors[:, index], np.linalg.inv(sub), errors[:, index])
    return _consistent(distance <= stats.chi2.ppf(0.95, len(index)))


def _ellipsoid_share(errors, covariances, dof) -> tuple[float, tuple[float, float]]:
    """The share of errors inside the 95% ellipsoid of their covariance: ``analysis.consistency.nees``
    (a pseudo-inverse on the correlation matrix: under an equality the covariance has no
    variance along the constraint's gradient, ``dof`` = 3)."""
    distance = np.array([nees(e, np.zeros(4), c) for e, c in zip(errors, covariances)])
    return _consistent(distance <= stats.chi2.ppf(0.95, dof))


@pytest.mark.parametrize("noise, mode", [(1e-6, "unconstrained"), (1e-5, "unconstrained"), (1e-6, "inequality"),
                                         (1e-5, "inequality"), (1e-7, "equality")])
def test_the_95_percent_ellipsoid_covers_95_percent_of_the_runs(noise, mode):
    """In the first-order regime the state's 95% ellipsoid (4 dof; 3 under the equality bound)
    holds 95% of the estimates; an inactive bound (inequality [0, 3 S_true]) leaves it so."""
    errors, covariances = _crlb_runs(noise, mode)
    share, (low, high) = _ellipsoid_share(errors, covariances, 3 if mode == "equality" else 4)
    assert low <= 0.95 <= high, f"{share:.3f} inside, 99% interval [{low:.3f}, {high:.3f}]"


@pytest.mark.parametrize("noise, mode", [(1e-6, "unconstrained"), (1e-5, "unconstrained"), (1e-7, "equality"),
                                         (1e-5, "equality")])
def test_the_range_interval_and_position_ellipse_cover_95_percent(noise, mode):
    """The range's +-1.96 std and (unconstrained) the position ellipse at t = 0 (2 dof)."""
    errors, covariances = _crlb_runs(noise, mode)
    case = ctma.load_scenario("crlb").realize(frequency=1.0, amplitude=0.0, seed=0)
    problem = case.modes[mode]
    g = np.array([polar_jacobian(problem, case.truth + e)[0] for e in errors])    # d range / dx at each estimate
    std = np.sqrt(np.einsum("ni,nij,nj->n", g, covariances, g))
    truth_range = ctma.polar_state(case.truth, problem)["range"]
    error = np.array([ctma.polar_state(case.truth + e, problem)["range"] for e in errors]) - truth_range
    share, (low, high) = _consistent(np.abs(error) <= stats.norm.ppf(0.975) * std)
    assert low <= 0.95 <= high, f"range: {share:.3f} inside, 99% interval [{low:.3f}, {high:.3f}]"
    if mode == "unconstrained":
        share, (low, high) = _ellipse_share(errors, covariances, (0, 1))
        assert low <= 0.95 <= high, f"position: {share:.3f} inside, 99% interval [{low:.3f}, {high:.3f}]"


@pytest.mark.xfail(strict=True, reason="measured shortfall: under the equality bound, past the first-order "
                   "regime, the 3-dof ellipsoid holds 88% at 1e-6 s and 80% at 1e-5 s (95.4% at 1e-7 s), the range "
                   "interval 91% at 1e-6 s (docs/recordings.md, Uncertainty)")
@pytest.mark.parametrize("noise", [1e-6, 1e-5])
def test_the_equality_ellipsoid_covers_95_percent_past_first_order(noise):
    errors, covariances = _crlb_runs(noise, "equality")
    share, (low, high) = _ellipsoid_share(errors, covariances, 3)
    assert low <= 0.95 <= high, f"{share:.3f} inside, 99% interval [{low:.3f}, {high:.3f}]"


@pytest.mark.xfail(strict=True, reason="measured shortfall: the range interval under the equality bound holds 91% "
                   "at 1e-6 s (96% at 1e-5 s, 95% at 1e-7 s)")
def test_the_equality_range_interval_at_1e6():
    test_the_range_interval_and_position_ellipse_cover_95_percent(1e-6, "equality")
