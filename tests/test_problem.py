"""Problem: residuals, analytic Jacobian (eqs. A.2-A.5) against finite differences, validation."""

import dataclasses

import numpy as np
import pytest

import constrained_tma as ctma
from catalogue import JACOBIAN_RTOL, STRAIGHT, figure_scenario, straight_scenario


def central_differences(fun, x, steps):
    cols = []
    for i, h in enumerate(steps):
        e = np.zeros_like(x); e[i] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("name", list(STRAIGHT))
def test_jacobian_matches_central_differences_at_random_states(name):
    problem = straight_scenario(name).realize().problem
    rng = np.random.default_rng(7)
    truth = straight_scenario(name).truth()
    for _ in range(3):
        x = truth + rng.normal(size=4) * np.array([2.0, 2.0, 0.005, 0.005])
        analytic = problem.jacobian(x)
        numeric = central_differences(problem.residuals, x, steps=[1e-4, 1e-4, 1e-7, 1e-7])
        scale = np.max(np.abs(analytic), axis=0)
        assert np.max(np.abs(analytic - numeric) / scale) < JACOBIAN_RTOL


def test_residuals_vanish_at_the_truth_for_a_straight_array_and_cost_is_their_square_sum():
    case = straight_scenario("paper-fig3").realize()
    assert np.max(np.abs(case.problem.residuals(case.truth))) < 1e-8
    x = case.truth + np.array([0.5, -0.5, 0.001, 0.0])
    f = case.problem.residuals(x)
    assert case.problem.cost(x) == pytest.approx(float(np.sum(f**2)))
    # eq. 4.3 ordering: [tau_1(t0), tau_2(t0), tau_1(t1), ...], sign measured - model.
    model = case.problem.model_delays(x)
    assert f[1] == pytest.approx((case.problem.delays[0, 1] - model[0, 1]) / case.problem.sigma)
    assert f[2] == pytest.approx((case.problem.delays[1, 0] - model[1, 0]) / case.problem.sigma)


def test_problem_is_frozen_and_rejects_non_finite_input():
    p = straight_scenario("paper-fig3").realize().problem
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.sigma = 1.0
    with pytest.raises(ValueError):
        p.delays[0, 0] = 1.0
    bad = np.array(p.delays); bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="delays"):
        dataclasses.replace(p, delays=bad)
    bad = np.array(p.sensors); bad[0, 0, 0] = np.inf
    with pytest.raises(ValueError, match="sensors"):
        dataclasses.replace(p, sensors=bad)
    with pytest.raises(ValueError, match="sigma"):
        dataclasses.replace(p, sigma=float("nan"))
    with pytest.raises(ValueError, match="at least 3 samples"):
        ctma.Problem(times=p.times[:2], delays=p.delays[:2], sensors=p.sensors[:2], sigma=1e-4, sound_speed=6.0)


def test_speed_bounds_are_validated_and_replaced():
    p = straight_scenario("paper-fig3").realize().problem
    q = p.with_speed_bounds(0.0, 0.03)
    assert q.speed_bounds == (0.0, 0.03) and q.is_bounded and not any(b.is_equality for b in q.bounds)
    assert q.with_speed_bounds(None).speed_bounds is None and not q.with_speed_bounds(None).is_bounded
    equality = p.with_speed_bounds(0.01, 0.01)
    assert [b.label for b in equality.bounds] == ["speed"] and equality.bounds[0].is_equality
    with pytest.raises(ValueError, match="S_min <= S_max"):
        p.with_speed_bounds(0.02, 0.01)
    with pytest.raises(ValueError, match=">= 0"):
        p.with_speed_bounds(-0.01, 0.01)
    x = np.array([0.0, 0.0, 0.03, 0.04])     # speed 0.05
    assert q.speed_violation(x) == pytest.approx(0.02)
    assert p.with_speed_bounds(0.06, 0.07).speed_violation(x) == pytest.approx(0.01)
    np.testing.assert_allclose(p.speed_gradient(x), [0, 0, 0.6, 0.8])


def test_modes_share_one_realization():
    case = figure_scenario("distortion", 1e-3).realize(frequency=1.0)
    delays = [m.delays for m in case.modes.values()]
    for d in delays[1:]:
        np.testing.assert_array_equal(d, delays[0])
    assert case.modes["equality"].speed_bounds == pytest.approx((0.01, 0.01))
    assert case.modes["inequality"].speed_bounds == pytest.approx((0.0, 0.03))


def numpy_residuals_and_jacobian(problem, x):
    """Eqs. (4.3) and (A.2)-(A.5) as NumPy array expressions (what Problem computed before its
    compiled kernel): the residuals the kernel must equal bit for bit, the Jacobian to round-off,
    with the bound of each entry: ``|rho_j| + |rho_{j+1}|`` over ``c sigma`` (times |t| for the
    velocity columns), the size whose rounding the kernel's reciprocals change."""
    positions = x[None, :2] + problem.times[:, None] * x[None, 2:]
    offsets = positions[:, None, :] - problem.sensors
    dist = np.sqrt(offsets[..., 0] * offsets[..., 0] + offsets[..., 1] * offsets[..., 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = offsets / dist[..., None]
    f = ((problem.delays - np.diff(dist, axis=1) / problem.sound_speed) / problem.sigma).ravel()
    weight = problem.sound_speed * problem.sigma
    d_r = (rho[:, :-1] - rho[:, 1:]) / weight
    size = (np.abs(rho[:, :-1]) + np.abs(rho[:, 1:])) / weight
    times = problem.times[:, None, None]
    return (f, np.concatenate([d_r, d_r * times], axis=2).reshape(-1, 4),
            np.concatenate([size, size * np.abs(times)], axis=2).reshape(-1, 4))


@pytest.mark.parametrize("name", list(STRAIGHT))
def test_compiled_residuals_equal_the_array_expressions(name):
    # The residuals bit for bit; each Jacobian entry within a few roundings of its size: the
    # reciprocals cost two roundings where a division has one, on rho, on the difference and
    # on 1 / (c sigma); 8 eps of the size bounds them with room.
    problem = figure_scenario("rotation", 0.005).realize(frequency=0.9).problem if name == "paper-fig3" \
        else straight_scenario(name).realize().problem
    rng = np.random.default_rng(11)
    eps = np.finfo(float).eps
    for _ in range(5):
        x = problem.x0 + rng.normal(size=4) * np.array([5.0, 5.0, 0.01, 0.01])
        f, jac, size = numpy_residuals_and_jacobian(problem, x)
        got_f, got_jac = problem.residuals_and_jacobian(x)
        assert np.array_equal(got_f, f)
        assert np.all(np.abs(got_jac - jac) <= 8 * eps * size)
        assert np.array_equal(problem.residuals(x), f)
        assert problem.cost(x) == float(f @ f)


def test_contact_on_a_sensor_gives_nan_not_an_error():
    problem = straight_scenario("closing").realize().problem
    on_sensor = np.concatenate([problem.sensors[0, 1], [0.0, 0.0]])
    f, jac = problem.residuals_and_jacobian(on_sensor)
    assert np.isfinite(f).all() and np.isnan(jac[:2]).any()
    with pytest.raises(ValueError, match="4 entries"):
        problem.residuals([1.0, 2.0, 3.0])
