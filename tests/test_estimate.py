"""Estimating from a recording (``ctma estimate``, ``constrained_tma.study.estimate``): windows,
sigma from the residuals, the unknown side, constraints in absolute units, the CLI's refusals.

Expectations come from elsewhere: the scenario's own Problem solved directly (the recording
must give the same estimate), the single batch solve of the whole recording, white noise of a
known std, the paper's units (m/s over the spacing), and the shipped example regenerated from
its scenario file.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import reference_formulas as reference
from scipy import stats
from test_recording import good_rows, write_csv

import constrained_tma as ctma
from constrained_tma.cli.main import main
from constrained_tma.recording import example_path, read_recording, write_scenario_recording
from constrained_tma.study import estimate as estimate_module
from constrained_tma.study.estimate import estimate_rows, estimate_window, provisional_sigma
from constrained_tma.study.limits_text import parse_limit
from constrained_tma.study.windows import reference_index, windows

SPACING_M = 250.0


def noisy(name="fig6", noise=1e-5, **changes) -> ctma.Scenario:
    data = ctma.load_scenario(name).to_dict()
    data["noise"] = {"delay_std_s": noise}
    data.update(changes)
    return ctma.Scenario.from_dict(data, source=f"<{name} noisy>")


@pytest.fixture(scope="module")
def fig6_recording(tmp_path_factory):
    scenario = noisy(perturbation={"model": "none"}, estimator={"array": "straight"})
    path = tmp_path_factory.mktemp("rec") / "fig6.csv"
    write_scenario_recording(scenario, path, presumed="straight", origin_m=(500.0, -250.0))
    return scenario, read_recording(path)


# -- the recording gives the scenario's estimates --------------------------------------------------
def test_a_recorded_scenario_gives_the_scenarios_estimate(fig6_recording):
    scenario, recording = fig6_recording
    case = scenario.realize()
    direct = ctma.solve(case.problem, "gauss-newton")
    (window,), _ = windows(recording.times)
    row = estimate_window(recording, window, "gauss-newton", at="start")
    polar, std = ctma.polar_state(direct.x, case.problem), direct.polar_std
    # The two Problems agree to round-off (tests/test_recording.py), not bit for bit, so the
    # iterations stop at different points of the flat valley: gauss-newton stops when the cost
    # falls by less than rtol (relative), so each stop is within a cost excess of about
    # rtol * PI of the minimum, i.e. within sqrt(rtol * PI) standard deviations of it
    # (excess = (dx / std)^2 along the flattest direction). Measured: 1.2e-5 std apart.
    rtol = ctma.solvers.get_solver("gauss-newton").defaults["rtol"]
    within = 2.0 * math.sqrt(rtol * direct.cost)
    columns = {"range": "range_L", "bearing": "bearing_deg", "speed": "speed_Lps", "course": "course_deg"}
    for p, column in columns.items():
        assert row[column] == pytest.approx(polar[p], abs=within * std[p]), p
    assert row["range_std_L"] == pytest.approx(std["range"], rel=1e-6)
    assert row["range_m"] == pytest.approx(SPACING_M * row["range_L"], rel=1e-15)
    assert row["err_range_m"] == pytest.approx(SPACING_M * ctma.errors(direct.x, case.truth, case.problem)["range"],
                                               abs=within * SPACING_M * std["range"])


@pytest.mark.parametrize("window_s", ["duration", "longer"])
def test_a_window_of_the_full_length_is_the_single_estimate(fig6_recording, window_s):
    _, recording = fig6_recording
    duration = recording.samples * 6.0          # N T: fig6's 100 samples at 6 s
    chosen, notes = windows(recording.times, duration if window_s == "duration" else 2 * duration, 60.0)
    assert len(chosen) == 1 and chosen[0].samples == recording.samples and "one window" in notes[0]
    single = ctma.solve(recording.problem(), "gauss-newton")
    row = estimate_rows(recording, chosen, ["gauss-newton"], at="start").iloc[0]
    origin = recording.origin() * SPACING_M
    assert row["east_m"] == origin[0] + SPACING_M * single.x[0]
    assert row["north_m"] == origin[1] + SPACING_M * single.x[1]
    assert row["cost"] == single.cost


def test_sliding_windows_cover_the_recording_in_steps():
    times = np.arange(100) * 6.0      # 0 .. 594 s
    chosen, _ = windows(times, 120.0, 60.0)
    assert [(w.first, w.last) for w in chosen] == [(10 * j, 10 * j + 19) for j in range(9)]   # 20 samples of 6 s
    assert reference_index(chosen[1], times, "end") == 29 and reference_index(chosen[1], times, "start") == 10
    assert reference_index(chosen[1], times, "middle") in (19, 20)     # the middle of 60 .. 174 s: 117 s
    default, _ = windows(times, 120.0)                # the step defaults to a quarter of the window
    assert [w.first for w in default[:3]] == [0, 5, 10]


def test_the_end_of_the_recording_gets_a_window_and_a_step_needs_a_window():
    times = np.arange(300) * 6.0      # N T = 1800 s
    chosen, notes = windows(times, 600.0, 250.0)
    assert chosen[-1].last == 299 and chosen[-1].samples == 100 and "last window" in notes[0]
    assert [w.first for w in chosen[:-1]] == [0, 42, 84, 125, 167]     # 0, 250, ... s: the first sample at or after
    with pytest.raises(ValueError, match="--step 60 s needs --window"):
        windows(times, None, 60.0)


def test_a_window_with_too_few_samples_is_skipped_and_said():
    times = np.array([0.0, 6.0, 12.0, 18.0, 300.0, 306.0, 312.0, 318.0, 324.0])
    chosen, notes = windows(times, 24.0, 100.0)     # windows from 0, 100, 200, 300 and (the end) 306 s
    assert [(w.first, w.last) for w in chosen] == [(0, 3), (4, 7), (5, 8)]
    assert sum("skipped" in note for note in notes) == 2 and "last window" in notes[0]


# -- sigma -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("kept", [1.0, 0.5])
def test_the_provisional_sigma_of_white_noise(kept):
    """Even and uneven sampling (half the samples dropped at random): the std of the noise, from
    4000 (2000) values of a smooth track plus white noise (the MAD's std error ~2-3%)."""
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 600.0, 4000)
    t = np.sort(rng.choice(t, size=int(kept * t.size), replace=False)) if kept < 1.0 else t
    delays = np.column_stack([1e-3 * np.sin(t / 300.0), 2e-3 * np.cos(t / 200.0)]) + rng.normal(0, 3e-5, (t.size, 2))
    assert provisional_sigma(delays, t) == pytest.approx(3e-5, rel=0.08)
    assert provisional_sigma(np.zeros((10, 2))) == estimate_module.SIGMA_FLOOR_S


def test_sigma_is_estimated_from_the_residuals_when_the_recording_has_none(fig6_recording, tmp_path):
    scenario, recording = fig6_recording
    bare = read_recording(_without_sigma(recording, tmp_path))
    assert bare.sigma is None
    (window,), _ = windows(bare.times)
    given, estimated = (estimate_window(r, window, "gauss-newton") for r in (recording, bare))
    assert estimated["sigma_source"] == "estimated from residuals" and estimated["consistent"] is None
    dof = 2 * recording.samples - 4
    low, high = (math.sqrt(stats.chi2.ppf(q, dof) / dof) for q in (0.005, 0.995))
    assert low <= estimated["sigma_s"] / 1e-5 <= high
    ratio = estimated["sigma_s"] / given["sigma_s"]
    assert estimated["range_std_m"] == pytest.approx(ratio * given["range_std_m"], rel=1e-6)
    # The minimizer does not move with a common scale, but the iterations stop within the
    # solver's tolerance of it: sqrt(rtol * PI) standard deviations (as in the first test).
    within = 2.0 * math.sqrt(ctma.solvers.get_solver("gauss-newton").defaults["rtol"] * given["cost"])
    assert estimated["range_m"] == pytest.approx(given["range_m"], abs=within * given["range_std_m"])
    assert given["sigma_source"] == "recording" and given["consistent"] is True


def _without_sigma(recording, tmp_path):
    source = open(recording.source).read().splitlines()
    header = [line for line in source if line.startswith("#")]
    frame = pd.read_csv(recording.source, comment="#").drop(columns=["sigma"])
    path = tmp_path / "bare.csv"
    path.write_text("\n".join(header) + "\n" + frame.to_csv(index=False, float_format="%.17g"))
    return path


# -- side and constraints --------------------------------------------------------------------------
def test_an_unknown_side_solves_both_and_flags_a_mirror(fig6_recording):
    _, recording = fig6_recording
    unknown = type(recording)(**{**recording.__dict__, "side": None})
    (window,), _ = windows(recording.times)
    known, both = (estimate_window(r, window, "gauss-newton") for r in (recording, unknown))
    assert both["side_source"] == "best of both" and both["mirror_ambiguous"]   # a straight array on a straight track
    assert known["side_source"] == "recording" and not known["mirror_ambiguous"]
    assert both["cost"] == pytest.approx(known["cost"], rel=1e-6)


def test_an_unknown_side_over_windows_keeps_the_known_sides_track():
    """The example with its side forgotten: every window on the starboard side, as with the side
    known. The windows before the turn bends the tow path (0-600 s, 300-900 s; the turn begins at
    900 s) have a collinear array, so a mirror is exact there and they are ambiguous; a tie keeps
    the side tried first (the carried estimate's). From the turn on the array is bent: no mirror."""
    known = read_recording(example_path())
    unknown = type(known)(**{**known.__dict__, "side": None})
    chosen, _ = windows(known.times, 600.0, 300.0)
    a, b = (estimate_rows(r, chosen, ["gauss-newton"]) for r in (known, unknown))
    assert (b["side"] == "starboard").all()
    assert b["mirror_ambiguous"].tolist() == [True, True, False, False, False]
    np.testing.assert_allclose(b["range_m"], a["range_m"], rtol=1e-6)


def test_a_window_without_a_fix_is_a_failed_row_not_an_error(tmp_path):
    """Constant delays with tau_2 < tau_1: no sample has a wavefront-curvature fix."""
    recording = read_recording(write_csv(tmp_path / "rec.csv", good_rows()))
    (window,), _ = windows(recording.times)
    row = estimate_window(recording, window, "gauss-newton")
    assert not row["success"] and row["status"] == "SOLVER_ERROR" and row["message"]


def test_the_stds_at_the_windows_end_propagate_the_covariance(fig6_recording):
    """range and course stds at the last sample: the reference information's inverse carried by
    central differences of polar_state at that time (independent of polar_jacobian and transport)."""
    _, recording = fig6_recording
    (window,), _ = windows(recording.times)
    row = estimate_window(recording, window, "gauss-newton", at="end")
    problem = recording.problem()
    result = ctma.solve(problem, "gauss-newton")
    jac = reference.jacobian(problem, result.x)
    cov = np.linalg.inv(jac.T @ jac)
    at = float(problem.times[-1])
    steps = np.array([1e-4, 1e-4, 1e-7, 1e-7])
    g = np.zeros((4, 4))
    for j in range(4):
        h = np.zeros(4)
        h[j] = steps[j]
        plus, minus = ctma.polar_state(result.x + h, problem, at), ctma.polar_state(result.x - h, problem, at)
        g[:, j] = [(plus[q] - minus[q]) / (2 * steps[j]) for q in ctma.PARAMETERS]
    std = np.sqrt(np.diag(g @ cov @ g.T))
    assert row["range_std_m"] == pytest.approx(SPACING_M * std[0], rel=1e-5)
    assert row["bearing_std_deg"] == pytest.approx(std[1], rel=1e-5)
    assert row["course_std_deg"] == pytest.approx(std[3], rel=1e-5)
    position = ctma.polar_state(result.x, problem, at)
    assert row["range_m"] == pytest.approx(SPACING_M * position["range"], rel=1e-9)


@pytest.mark.parametrize("text, name, lo, hi", [
    ("speed <= 4 m/s", "speed", 0.0, 4.0 / SPACING_M),
    ("1 kn <= speed <= 8 kn", "speed", 1852.0 / 3600.0 / SPACING_M, 8 * 1852.0 / 3600.0 / SPACING_M),
    ("Speed == 2.5 m/s", "speed", 0.01, 0.01),
    ("course in [350, 20] deg", "course", 350.0, 20.0),
    ("range >= 2 km", "range", 8.0, None),
    ("known side", "known side", None, None),
])
def test_constraints_in_absolute_units(text, name, lo, hi):
    spec = parse_limit(text, SPACING_M)
    assert (spec.name, spec.lo, spec.hi) == (name, pytest.approx(lo) if lo else lo, pytest.approx(hi) if hi else hi)


@pytest.mark.parametrize("text, part", [("speed <= 4 furlongs", "unknown unit"), ("course <= 30 deg", "both ends"),
                                        ("altitude <= 3 m", "unknown quantity"), ("speed <= 4 deg", "takes"),
                                        ("speed", "not understood"), ("8 m/s <= speed <= 4 m/s", "exceeds"),
                                        ("speed <= 4", "without a unit"), ("course in [30, 60]", "without a unit")])
def test_a_bad_constraint_is_refused_naming_it(text, part):
    with pytest.raises(ValueError) as error:
        parse_limit(text, SPACING_M)
    assert text in str(error.value) and part in str(error.value)


def test_a_speed_bound_binds_in_the_window(fig6_recording):
    _, recording = fig6_recording
    (window,), _ = windows(recording.times)
    row = estimate_window(recording, window, "gauss-newton", limits=(parse_limit("speed <= 2 m/s", SPACING_M),))
    assert row["success"] and row["speed_mps"] == pytest.approx(2.0, rel=1e-6)   # the truth's 2.5 m/s is above
    assert row["speed_std_mps"] == pytest.approx(0.0, abs=1e-9)      # on the bound: no spread along it


# -- the example and the command -------------------------------------------------------------------
def test_the_shipped_example_is_its_scenario_recorded(tmp_path):
    """The documented command regenerates the shipped files byte for byte."""
    target = tmp_path / "example.csv"
    assert main(["record", "recording_example", "--out", str(target), "--nav", str(tmp_path / "example_nav.csv"),
                 "--origin", "2000,3000"]) == 0
    for name in ("example.csv", "example_nav.csv"):
        assert (tmp_path / name).read_bytes() == (example_path().parent / name).read_bytes(), name


def test_ctma_estimate_on_the_example(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["estimate", "--example", "--window", "600", "--step", "300", "--out", str(out), "--quiet"]) == 0
    table = pd.read_csv(out / "estimates.csv")
    assert len(table) == 5 and table["success"].all()
    assert (out / "track.png").stat().st_size > 0 and (out / "estimates.parquet").is_file()
    assert {"range_m", "range_std_m", "bearing_std_deg", "speed_std_mps", "course_std_deg", "chi2_p_value",
            "consistent", "kkt_stationarity", "true_range_m", "err_range_m"} <= set(table.columns)
    assert "estimates" in capsys.readouterr().out


def _one_line_exit_2(capsys, argv, *parts):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for part in parts:
        assert part in err, err


@pytest.mark.parametrize("damage, parts", [
    ("missing column", ("rec.csv", "no column 'tau_23'")),
    ("unsorted", ("rec.csv", "column 'time'", "row 6")),
    ("duplicate", ("rec.csv", "column 'time'", "row 8")),
    ("nan", ("rec.csv", "column 'tau_12'", "row 3", "NaN")),
    ("wrong units", ("rec.csv", "column 'tau_12'", "delays.unit")),
    ("empty", ("rec.csv", "no data rows")),
    ("navigation short", ("nav.csv", "covers")),
])
def test_ctma_estimate_refuses_a_malformed_recording_in_one_line(tmp_path, capsys, damage, parts):
    rows = good_rows()
    nav = None
    if damage == "missing column":
        rows.pop("tau_23")
    elif damage == "unsorted":
        rows["time"][[4, 5]] = rows["time"][[5, 4]]
    elif damage == "duplicate":
        rows["time"][7] = rows["time"][6]
    elif damage == "nan":
        rows["tau_12"][2] = np.nan
    elif damage == "wrong units":
        rows["tau_12"] = rows["tau_12"] * 1e3          # milliseconds in a column declared in seconds
    elif damage == "empty":
        rows = {k: v[:0] for k, v in rows.items()}
    elif damage == "navigation short":
        nav = write_csv(tmp_path / "nav.csv", {k: rows[k][:6] for k in ("time", "east", "north", "heading")}, header="")
        rows = {k: rows[k] for k in ("time", "tau_12", "tau_23", "sigma")}
    argv = ["estimate", str(write_csv(tmp_path / "rec.csv", rows)), "--out", str(tmp_path / "out"), "--quiet"]
    _one_line_exit_2(capsys, argv + (["--nav", str(nav)] if nav else []), *parts)


@pytest.mark.parametrize("extra, part", [(["--constraint", "speed <= 4 parsecs"], "unknown unit"),
                                         (["--set", "delays.unit=fortnights"], "delays.unit"),
                                         (["--window", "1"], "--window"),
                                         (["--solver", "scipy-lsq", "--constraint", "speed <= 4 m/s"], "scipy-lsq"),
                                         (["--option", "rtol=-1"], "rtol"),
                                         (["--step", "60"], "needs --window")])
def test_ctma_estimate_refuses_bad_settings_in_one_line(tmp_path, capsys, extra, part):
    path = write_csv(tmp_path / "rec.csv", good_rows())
    _one_line_exit_2(capsys, ["estimate", str(path), "--out", str(tmp_path / "out"), "--quiet", *extra], part)


def test_ctma_record_refuses_to_overwrite_the_recording_with_its_navigation(tmp_path, capsys):
    path = str(tmp_path / "y.csv")
    _one_line_exit_2(capsys, ["record", "fig6", "--out", path, "--nav", path], "would overwrite the recording")


def test_a_recording_no_window_can_solve_gives_its_rows_and_no_figure(tmp_path, capsys):
    """Constant delays with tau_23 < tau_12 (a flipped sign convention looks like this): every
    window fails, with the reason; no figure (a stale one is removed); exit 0."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "track.png").write_bytes(b"stale")
    assert main(["estimate", str(write_csv(tmp_path / "rec.csv", good_rows())), "--out", str(out), "--quiet"]) == 0
    captured = capsys.readouterr()
    table = pd.read_csv(out / "estimates.csv")
    assert not table["success"].any() and table["message"].str.contains("sign convention").all()
    assert not (out / "track.png").exists() and "no figure" in captured.err
    assert "1 of 1 estimates failed" in captured.out


@pytest.mark.parametrize("change, part", [("km", "too slow to tow"), ("rad", "off the course over ground")])
def test_implausible_navigation_is_noted(tmp_path, change, part):
    rows = good_rows()
    if change == "km":
        rows["east"], rows["north"] = rows["east"] / 1000.0, rows["north"] / 1000.0    # km, read as m
    else:
        rows["heading"] = np.radians(rows["heading"])                                   # rad, read as deg
    notes = read_recording(write_csv(tmp_path / "rec.csv", rows)).notes
    assert any(part in note for note in notes), notes


def test_window_notes():
    times = np.arange(100) * 6.0
    assert "one window" in windows(times, 900.0)[1][0]
    assert any("not estimated" in note for note in windows(times, 60.0, 120.0)[1])
    with pytest.raises(ValueError, match="at least 3"):
        windows(times[:2])


def test_an_interrupted_estimate_keeps_its_rows(tmp_path, monkeypatch, capsys):
    calls = []
    real = estimate_module.estimate_window

    def interrupted(*args, **kwargs):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(estimate_module, "estimate_window", interrupted)
    out = tmp_path / "out"
    assert main(["estimate", "--example", "--window", "600", "--step", "300", "--out", str(out), "--quiet"]) == 130
    assert len(pd.read_csv(out / "estimates.partial.csv")) == 2
    monkeypatch.setattr(estimate_module, "estimate_window", real)
    assert main(["estimate", "--example", "--window", "600", "--step", "300", "--out", str(out), "--quiet"]) == 0
    assert not (out / "estimates.partial.csv").exists() and len(pd.read_csv(out / "estimates.csv")) == 5
