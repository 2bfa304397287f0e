"""Scenario files: built-ins, schema validation with messages naming file and key, realization."""

import numpy as np
import pytest

import constrained_tma as ctma
from constrained_tma.geometry import unit

FIGURES = ["fig4", "fig5", "fig6", "fig7", "fig8"]


@pytest.mark.parametrize("name", FIGURES)
def test_builtin_scenarios_load_with_design_defaults(name):
    s = ctma.load_scenario(name)
    assert s.name == name
    assert s.sound_speed == pytest.approx(6.0)            # 1500 m/s over 250 m
    assert s.window_s == pytest.approx(600.0)
    assert s.contact == {"range": 80.0, "bearing_deg": 135.0, "speed": 0.01, "course_deg": 45.0}
    assert min(s.frequencies) == pytest.approx(0.1) and max(s.frequencies) == pytest.approx(10.0)


def test_builtin_defaults_per_figure():
    assert ctma.load_scenario("fig4").amplitudes == (0.0005, 0.001, -0.001, 0.002)
    assert ctma.load_scenario("fig5").amplitudes == (0.001, 0.005, -0.005, 0.01)
    assert ctma.load_scenario("fig4").mode_names == ["unconstrained"]
    fig6 = ctma.load_scenario("fig6")
    assert fig6.mode_names == ["unconstrained", "equality", "inequality"]
    assert [(c.speed_min, c.speed_max) for c in fig6.constraints] == [(1.0, 1.0), (0.0, 3.0)]
    fig8 = ctma.load_scenario("fig8")
    assert fig8.noise["delay_std_s"] ** 2 == pytest.approx(2.5e-9)
    assert fig8.sweep["runs"] == 30 and fig8.perturbation["random_phase"]
    assert set(FIGURES) <= set(ctma.builtin_scenarios())


def test_truth_is_range_and_bearing_from_the_middle_sensor():
    s = ctma.load_scenario("fig6")
    truth = s.truth()
    middle = -2.0 * unit(45.0)           # observer at the origin; sensor i trails it by i L
    np.testing.assert_allclose(truth[:2], middle + 80.0 * unit(135.0))
    np.testing.assert_allclose(truth[2:], 0.01 * unit(45.0))
    errs = ctma.errors(truth, truth, s.realize().problem)
    assert all(v == 0.0 for v in errs.values())


def test_weight_std_defaults():
    assert ctma.load_scenario("fig6").weight_std_s == 5e-5            # noise-free: 5e-5
    d = ctma.load_scenario("fig6").to_dict()
    d["noise"] = {"delay_std_s": 1e-4}
    assert ctma.Scenario.from_dict(d).weight_std_s == 1e-4
    d["noise"] = {"delay_std_s": 1e-4, "weight_std_s": 2e-4}
    assert ctma.Scenario.from_dict(d).realize().problem.sigma == 2e-4


def test_realize_is_seeded_and_random_phase_is_drawn_per_seed():
    s = ctma.load_scenario("fig8")
    a, b = s.realize(1.0, seed=5), s.realize(1.0, seed=5)
    np.testing.assert_array_equal(a.problem.delays, b.problem.delays)
    assert a.phase_deg == b.phase_deg
    c = s.realize(1.0, seed=6)
    assert c.phase_deg != a.phase_deg
    assert 0.0 <= a.phase_deg < 360.0
    seq = np.random.SeedSequence([0, 3])
    np.testing.assert_array_equal(s.realize(1.0, seed=seq).problem.delays,
                                  s.realize(1.0, seed=np.random.SeedSequence([0, 3])).problem.delays)


def test_lone_constraint_table_is_labelled_constrained(tmp_path):
    f = tmp_path / "one.toml"
    f.write_text("[constraint]\nspeed_min = 0.5\nspeed_max = 2.0\n")
    s = ctma.load_scenario(f)
    assert s.mode_names == ["unconstrained", "constrained"]
    assert s.realize().modes["constrained"].speed_bounds == pytest.approx((0.005, 0.02))


BAD = [
    ("[contact]\nrange = 80.0\ncolour = 'red'\n", r"\[contact\] colour: unknown key"),
    ("[sampling]\nsamples = 'many'\n", r"\[sampling\] samples = 'many': expected an integer"),
    ("[sampling]\nsamples = 2\n", r"\[sampling\] samples = 2: must be >= 3"),
    ("[geometry]\nsensor_spacing_m = -250.0\n", r"\[geometry\] sensor_spacing_m = -250.0: must be > 0"),
    ("[[constraint]]\nlabel='a'\nspeed_min = 2.0\nspeed_max = 1.0\n", r"\[constraint\] speed_min = 2.0: S_min > S_max"),
    ("[[constraint]]\nlabel='a'\nspeed_min = -1.0\nspeed_max = 1.0\n", r"\[constraint\] speed_min = -1.0: must be >= 0"),
    ("[perturbation]\nmodel = 'wobble'\n", r"\[perturbation\] model = 'wobble': must be one of"),
    ("[perturbation]\nrandom_phase = 1\n", r"\[perturbation\] random_phase = 1: expected true or false"),
    ("[sweep]\nfrequency = { start = 0.1, stop = 10.0 }\n", r"\[sweep\] frequency.num: missing"),
    ("[sweep]\ndelay_std_s = [1e-5, -1e-5]\n", r"\[sweep\] delay_std_s = \[1e-05, -1e-05\]: noise stds must be >= 0"),
    ("[sweep]\ndelay_std_s = -1e-5\n", r"\[sweep\] delay_std_s = -1e-05: noise stds must be >= 0"),
    ("[sweep]\ndelay_std_s = ['loud']\n", r"\[sweep\] delay_std_s\[0\] = 'loud': expected a number"),
    ("[sweep]\ndelay_std_s = true\n", r"\[sweep\] delay_std_s\[0\] = True: expected a number"),
    ("[sweep]\ndelay_std_s = []\n", r"\[sweep\] delay_std_s = \[\]: needs at least one value"),
    ("colour = 1\n", r"colour: unknown key"),
    ("[noise\n", r"malformed TOML"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_bad_scenario_files_name_file_and_key(tmp_path, text, message):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=message) as info:
        ctma.load_scenario(f)
    assert str(f) in str(info.value)
    assert isinstance(info.value, ctma.ScenarioError)


def test_unknown_scenario_name_lists_builtins():
    with pytest.raises(ValueError, match="unknown scenario 'fig99'.*fig6"):
        ctma.load_scenario("fig99")


def test_from_dict_round_trips_through_to_dict():
    s = ctma.load_scenario("fig6")
    again = ctma.Scenario.from_dict(s.to_dict())
    assert again == s


# -- the noise axis -------------------------------------------------------------------------
def test_crlb_scenario_is_a_straight_array_at_several_noise_levels():
    s = ctma.load_scenario("crlb")
    assert s.perturbation["model"] == "none" and "crlb" in ctma.builtin_scenarios()
    assert s.delay_stds == (1e-7, 1e-6, 1e-5, 5e-5, 2e-4)
    assert s.mode_names == ["unconstrained", "equality", "inequality"]
    assert [(c.speed_min, c.speed_max) for c in s.constraints] == [(1.0, 1.0), (0.0, 3.0)]
    assert s.frequencies == (1.0,) and s.sweep["runs"] == 100
    assert s.contact == ctma.load_scenario("fig6").contact


def test_noise_levels_default_to_the_noise_section_and_accept_one_number():
    fig8 = ctma.load_scenario("fig8")
    assert fig8.delay_stds == (5e-5,) and "delay_std_s" not in fig8.to_dict()["sweep"]
    d = fig8.to_dict()
    d["sweep"]["delay_std_s"] = 2e-5
    one = ctma.Scenario.from_dict(d)
    assert one.delay_stds == (2e-5,)
    assert ctma.Scenario.from_dict(one.to_dict()) == one
    d["sweep"]["delay_std_s"] = {"start": 1e-6, "stop": 1e-4, "num": 3, "spacing": "log"}
    assert ctma.Scenario.from_dict(d).delay_stds == pytest.approx((1e-6, 1e-5, 1e-4))


def test_realize_at_a_noise_level():
    """The level replaces [noise] delay_std_s; the weighting std follows it unless weight_std_s is set."""
    s = ctma.load_scenario("crlb")
    seed = np.random.SeedSequence([0, 4])
    clean = s.realize(seed=seed, delay_std_s=0.0)
    assert clean.problem.sigma == 5e-5                     # noise-free: the paper's level
    np.testing.assert_array_equal(clean.problem.delays, clean.problem.model_delays(clean.truth))
    noises = {}
    for level in (1e-6, 2e-4):
        case = s.realize(seed=seed, delay_std_s=level)
        assert case.problem.sigma == level and case.modes["equality"].sigma == level
        noises[level] = case.problem.delays - clean.problem.delays
    # One seed: the same standard-normal draws at every level, scaled by the level.
    np.testing.assert_allclose(noises[2e-4], 200.0 * noises[1e-6], rtol=1e-6, atol=1e-15)
    assert np.std(noises[2e-4]) == pytest.approx(2e-4, rel=0.15)
    assert s.realize(seed=seed).problem.sigma == 5e-5     # default: [noise] delay_std_s
    d = s.to_dict()
    d["noise"]["weight_std_s"] = 1e-3
    assert ctma.Scenario.from_dict(d).realize(delay_std_s=1e-6).problem.sigma == 1e-3
    with pytest.raises(ValueError, match="delay_std_s must be"):
        s.realize(delay_std_s=-1e-6)
