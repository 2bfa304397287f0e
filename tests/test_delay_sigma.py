"""Per-delay sigma (``Problem(sigma=(N, 2) or (N,))``, ``Problem.delay_sigma``): the residuals
divide each delay by its own std, every solver sees it, and its covariance is the spread of the
weighted estimate.

Expectations: the reference formulas (``reference_formulas``, written apart from the model),
the scalar form of the same weights (a uniform array must solve exactly as the scalar does),
``scipy.optimize.least_squares`` on the reference residuals, and Monte Carlo spread.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import reference_formulas as reference
from catalogue import straight_problems
from scipy import optimize, stats

import constrained_tma as ctma
from constrained_tma import solvers

FAMILIES = [name for name in solvers.families() if name in ctma.available_solvers()]


def _weighted(problem, seed: int = 0, ratio: float = 5.0):
    """``problem`` with noise whose std is 5 times larger on the second half of the samples, and
    those stds as its per-sample sigma."""
    n = problem.samples
    std = np.where(np.arange(n) < n // 2, 1e-6, ratio * 1e-6)
    noise = np.random.default_rng(seed).normal(size=(n, 2)) * std[:, None]
    return dataclasses.replace(problem, delays=problem.delays + noise, sigma=std, x0=problem.x0)


def test_the_residuals_divide_each_delay_by_its_own_sigma():
    case, problems = straight_problems("aft-crossing")
    n = case.problem.samples
    sigma = np.linspace(1e-6, 4e-6, 2 * n).reshape(n, 2)
    problem = dataclasses.replace(case.problem, sigma=sigma, x0=case.problem.x0)
    x = case.truth + np.array([0.2, 0.1, 1e-4, 0.0])
    np.testing.assert_allclose(problem.residuals(x), reference.residuals(problem, x), rtol=1e-12)
    np.testing.assert_allclose(problem.jacobian(x), reference.jacobian(problem, x), rtol=1e-10)
    np.testing.assert_array_equal(problem.delay_sigma, sigma)
    assert not problem.uniform_sigma


def test_one_sigma_per_sample_weighs_both_delays():
    case, _ = straight_problems("closing")
    std = np.linspace(1e-6, 2e-6, case.problem.samples)
    problem = dataclasses.replace(case.problem, sigma=std, x0=case.problem.x0)
    np.testing.assert_array_equal(problem.delay_sigma, np.column_stack([std, std]))


@pytest.mark.parametrize("solver", FAMILIES)
def test_a_uniform_array_solves_as_the_scalar(solver):
    """The same weights as one number or as an (N, 2) array: the same estimate, bit for bit."""
    case, problems = straight_problems("forward-quarter")
    noisy = _weighted(problems["unconstrained" if solver == "scipy-lsq" else "equality"], ratio=1.0)
    scalar = dataclasses.replace(noisy, sigma=1e-6, x0=noisy.x0)
    array = dataclasses.replace(noisy, sigma=np.full((noisy.samples, 2), 1e-6), x0=noisy.x0)
    assert scalar.uniform_sigma and not array.uniform_sigma
    np.testing.assert_array_equal(ctma.solve(array, solver).x, ctma.solve(scalar, solver).x)


@pytest.mark.parametrize("solver", FAMILIES)
def test_every_solver_reaches_the_weighted_least_squares_optimum(solver):
    """Unconstrained: ``least_squares`` on the reference residuals (another implementation of the
    weighting) is the optimum; each solver reaches its cost."""
    case, problems = straight_problems("paper-fig3")
    problem = _weighted(problems["unconstrained"])
    expected = optimize.least_squares(lambda x: reference.residuals(problem, x), case.truth,
                                      jac=lambda x: reference.jacobian(problem, x), method="lm",
                                      x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    result = ctma.solve(problem, solver)
    assert result.success
    assert result.cost == pytest.approx(2.0 * expected.cost, rel=1e-9)   # scipy's cost is half the sum of squares


def test_the_weighted_covariance_is_the_weighted_estimate_spread():
    """Monte Carlo: 400 draws of the heteroscedastic noise, each weighted by its std; the range
    variance over the runs against the mean predicted one, within the chi-square interval of a
    variance (99%)."""
    case, problems = straight_problems("aft-crossing")
    runs = 400
    batch = [_weighted(problems["unconstrained"], seed=k) for k in range(runs)]
    results = ctma.solve_batch(batch, "gauss-newton")
    assert all(r.success for r in results)
    ranges = np.array([ctma.polar_state(r.x, p)["range"] for r, p in zip(results, batch)])
    predicted = np.mean([r.polar_std["range"] ** 2 for r in results])
    low, high = (stats.chi2.ppf(q, runs - 1) / (runs - 1) for q in (0.005, 0.995))
    assert low <= ranges.var(ddof=1) / predicted <= high


@pytest.mark.parametrize("bad, match", [(np.zeros(5), "positive"), (np.full((5, 3), 1e-6), "shape"),
                                        (np.array([1e-6, np.nan, 1e-6, 1e-6, 1e-6]), "NaN"),
                                        (-1e-6, "positive")])
def test_a_bad_sigma_is_refused_naming_it(bad, match):
    case, _ = straight_problems("closing")
    p = case.problem
    with pytest.raises(ValueError, match="sigma") as error:
        ctma.Problem(times=p.times[:5], delays=p.delays[:5], sensors=p.sensors[:5], sigma=bad,
                     sound_speed=p.sound_speed, side=p.side)
    assert match in str(error.value)
