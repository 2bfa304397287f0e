"""Errors against the truth (DESIGN section 3) and the mirror flag."""

import numpy as np
import pytest

import constrained_tma as ctma
from catalogue import straight_scenario
from constrained_tma.geometry import unit


def test_signed_errors_in_range_bearing_speed_course():
    case = straight_scenario("paper-fig3").realize()
    p, t = case.problem, case.truth
    middle = p.sensors[0, 1]
    # 2 L further out, bearing +0.5 deg, speed +10 %, course -3 deg.
    x = np.concatenate([middle + 82.0 * unit(135.5), 0.011 * unit(42.0)])
    e = ctma.errors(x, t, p)
    assert e["range"] == pytest.approx(2.0)
    assert e["bearing"] == pytest.approx(0.5)
    assert e["speed"] == pytest.approx(0.001)
    assert e["course"] == pytest.approx(-3.0)


def test_angle_errors_wrap_across_north():
    case = straight_scenario("port-side").realize()
    p = case.problem
    middle = p.sensors[0, 1]
    truth = np.concatenate([middle + 40.0 * unit(359.0), 0.01 * unit(1.0)])
    x = np.concatenate([middle + 40.0 * unit(1.0), 0.01 * unit(359.0)])
    e = ctma.errors(x, truth, p)
    assert e["bearing"] == pytest.approx(2.0) and e["course"] == pytest.approx(-2.0)


def test_mirror_flag_is_the_other_side_of_the_axis():
    case = straight_scenario("paper-fig3").realize()
    p = case.problem
    middle, axis, normal, _ = p.reference_frame()
    d = case.truth[:2] - middle
    mirror = np.concatenate([middle + d - 2 * (d @ normal) * normal, case.truth[2:]])
    assert not ctma.is_mirror(case.truth, p)
    assert ctma.is_mirror(mirror, p)
    np.testing.assert_allclose(np.hypot(*(mirror[:2] - middle)), np.hypot(*d))
