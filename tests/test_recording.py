"""Recordings (docs/recordings.md): a scenario written as a recording and read back gives the
scenario's Problem; the header layers; dead reckoning; every refusal names file, column and row.

Expectations are independent of the code under test: the scenario's own Problem (built by
Scenario.realize from the closed-form Track), closed-form tracks written out here, and the
geometry of a chord polygon on a circle for the tow path sampled every second on a turn.
"""

import math

import numpy as np
import pytest

import constrained_tma as ctma
from constrained_tma.recording import (Recording, RecordingError, example_path, read_recording, write_recording,
                                       write_scenario_recording)

EPS = np.finfo(float).eps
SPACING_M, SOUND_MPS = 250.0, 1500.0
ORIGIN_M = (1234.5, -5678.25)   # a recording frame whose origin is not the observer's first position
S0, C0 = 0.01, 45.0             # fig6's observer (L/s, deg)
TURN_RATE_DEG_S = 1.0           # the leg's default turn rate


def scenario(array="straight", turn=False) -> ctma.Scenario:
    """fig6 with presumed ``array``, and with ``turn`` one starboard turn to 135 deg at 300 s."""
    data = ctma.load_scenario("fig6").to_dict()
    if turn:
        data["observer"]["legs"] = [{"start_s": 300.0, "heading_deg": 135.0}]
    data["estimator"] = {"array": array}
    return ctma.Scenario.from_dict(data, source="<test>")


def frame_atol(rec: Recording, factor: float = 16.0) -> float:
    """Round-off of the recording frame: each position went L -> m (x L + origin) -> L (/ L) and then
    had the window's origin subtracted, a few float64 roundings of numbers of the frame's size
    (the largest |coordinate| in L); ``factor`` roundings' worth."""
    scale = max(np.max(np.abs(rec.sensors)), np.max(np.abs(rec.observer)), 1.0)
    return factor * EPS * scale


def assert_same_problem(got, want, atol_sensors):
    np.testing.assert_array_equal(got.times, want.times)     # written with repr: exact
    np.testing.assert_array_equal(got.delays, want.delays)
    np.testing.assert_allclose(got.sensors, want.sensors, rtol=0, atol=atol_sensors)
    assert got.sound_speed == want.sound_speed and got.side == want.side and got.sigma == want.sigma


# -- round trips ---------------------------------------------------------------------------------
def test_straight_track_straight_array_round_trip_and_truth(tmp_path):
    sc = scenario("straight")
    case = sc.realize()
    paths = write_scenario_recording(sc, tmp_path / "rec.csv", presumed="straight", origin_m=ORIGIN_M)
    assert paths == [tmp_path / "rec.csv"]
    rec = read_recording(paths[0])
    assert rec.samples == case.problem.samples and rec.presumed == "straight" and rec.side == 1
    assert rec.sigma is None                                   # fig6 is noise-free: no sigma column
    np.testing.assert_allclose(rec.origin(), np.array(ORIGIN_M) / SPACING_M, rtol=0, atol=frame_atol(rec))
    assert_same_problem(rec.problem(sigma=case.problem.sigma), case.problem, frame_atol(rec))
    # The truth: the position as the sensors; the velocity of a straight-line fit, its round-off
    # the position's over the window's length (600 s), times sqrt(N) for the sums.
    truth = rec.truth_state()
    np.testing.assert_allclose(truth[:2], case.truth[:2], rtol=0, atol=frame_atol(rec))
    np.testing.assert_allclose(truth[2:], case.truth[2:], rtol=0, atol=frame_atol(rec) * 10 / 600.0)


def test_turn_straight_array_with_heading_column_round_trip(tmp_path):
    sc = scenario("straight", turn=True)
    case = sc.realize()
    rec = read_recording(write_scenario_recording(sc, tmp_path / "rec.csv", presumed="straight", origin_m=ORIGIN_M)[0])
    assert any("heading column" in note for note in rec.notes)
    assert_same_problem(rec.problem(sigma=case.problem.sigma), case.problem, frame_atol(rec))


def test_turn_given_sensors_round_trip(tmp_path):
    sc = scenario("straight", turn=True)
    case = sc.realize()
    rec = read_recording(write_scenario_recording(sc, tmp_path / "rec.csv", presumed="sensors", origin_m=ORIGIN_M)[0])
    assert rec.presumed == "sensors"
    assert_same_problem(rec.problem(sigma=case.problem.sigma), case.problem, frame_atol(rec))


def test_straight_track_tow_path_from_a_navigation_file(tmp_path):
    sc = scenario("tow-path")
    case = sc.realize()
    paths = write_scenario_recording(sc, tmp_path / "rec.csv", nav_path=tmp_path / "nav.csv", origin_m=ORIGIN_M)
    assert paths == [tmp_path / "rec.csv", tmp_path / "nav.csv"]
    rec = read_recording(paths[0])
    nav_start = float(np.loadtxt(paths[1], delimiter=",", skiprows=1, max_rows=1)[0])
    assert nav_start <= case.problem.times[0] - 3.0 / S0 - 1.0    # the whole array is on the recorded track
    assert rec.nav_source == str(tmp_path / "nav.csv") and rec.presumed == "tow-path"
    # Round-off: the arc length is a cumulative sum over M navigation steps (each |dp| of the
    # frame's size rounds once), so it may drift by M roundings of the frame's size.
    steps = int(round((case.problem.times[-1] - nav_start) / 1.0))
    assert_same_problem(rec.problem(sigma=case.problem.sigma), case.problem, frame_atol(rec, factor=steps))


def test_turn_tow_path_from_a_1_s_navigation_file_is_within_the_chord_error(tmp_path):
    sc = scenario("tow-path", turn=True)
    case = sc.realize()
    dt = 1.0
    rec = read_recording(write_scenario_recording(sc, tmp_path / "rec.parquet", nav_path=tmp_path / "nav.csv",
                                                  nav_interval_s=dt, origin_m=ORIGIN_M)[0])
    got = rec.problem(sigma=case.problem.sigma)
    np.testing.assert_array_equal(got.delays, case.problem.delays)
    # The recorded track is the chord polygon through the arc (radius R = S0 / rate) every dt.
    # Off the arc by at most the sagitta (S0 dt)^2 / (8 R); along it, each chord is shorter than
    # its arc by R theta^3 / 24 = (S0 dt)^3 / (24 R^2), which accumulates over the turn's
    # (90 deg at 1 deg/s) 90 s / dt chords between a sensor and the tow point.
    radius = S0 / math.radians(TURN_RATE_DEG_S)
    sagitta = (S0 * dt) ** 2 / (8.0 * radius)
    shortfall = (90.0 / dt) * (S0 * dt) ** 3 / (24.0 * radius**2)
    bound = sagitta + shortfall
    error = np.max(np.abs(got.sensors - case.problem.sensors))
    assert error <= 1.5 * bound
    assert error > 0.05 * bound > 1e6 * frame_atol(rec)   # a chord error, far above round-off
    np.testing.assert_allclose(got.sensors[:45], case.problem.sensors[:45], rtol=0, atol=frame_atol(rec, 1000))


def test_parquet_and_csv_give_the_same_recording(tmp_path):
    sc = scenario("straight", turn=True)
    one = read_recording(write_scenario_recording(sc, tmp_path / "rec.csv", presumed="straight")[0])
    two = read_recording(write_scenario_recording(sc, tmp_path / "rec.parquet", presumed="straight")[0])
    for name in ("times", "delays", "observer", "heading_deg", "sensors", "truth"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name), err_msg=name)
    assert one.header == two.header and one.side == two.side and one.sigma is None and two.sigma is None


def test_noisy_scenario_writes_its_delay_std(tmp_path):
    data = scenario("straight").to_dict()
    data["noise"] = {"delay_std_s": 2e-5}
    sc = ctma.Scenario.from_dict(data, source="<test>")
    rec = read_recording(write_scenario_recording(sc, tmp_path / "rec.csv", presumed="straight", seed=3)[0])
    np.testing.assert_array_equal(rec.sigma, np.full((rec.samples, 2), 2e-5))
    np.testing.assert_array_equal(rec.delays, sc.realize(seed=3).problem.delays)
    assert rec.problem().sigma == 2e-5


def test_a_window_is_in_its_own_frame(tmp_path):
    rec = read_recording(write_scenario_recording(scenario("straight"), tmp_path / "rec.csv", presumed="straight",
                                                  origin_m=ORIGIN_M)[0])
    window = rec.problem(slice(10, 40), sigma=1e-5)
    np.testing.assert_array_equal(window.times, rec.times[10:40] - rec.times[10])
    np.testing.assert_array_equal(window.sensors, rec.sensors[10:40] - rec.observer[10])
    picked = np.arange(0, 100, 3)
    np.testing.assert_array_equal(rec.problem(picked, sigma=1e-5).delays, rec.delays[picked])
    with pytest.raises(ValueError, match="sigma"):
        rec.problem()
    with pytest.raises(ValueError, match="increase"):
        rec.problem(np.array([5, 3, 8]), sigma=1e-5)


def test_per_delay_sigma_columns(tmp_path):
    sc = scenario("straight")
    case = sc.realize()
    n = case.problem.samples
    sigma = np.stack([np.linspace(1e-5, 2e-5, n), np.linspace(3e-5, 1e-5, n)], axis=-1)
    path = tmp_path / "rec.csv"
    write_recording(path, times=case.problem.times, delays=case.problem.delays,
                    observer_m=sc.track().position(case.problem.times) * SPACING_M, spacing_m=SPACING_M,
                    sound_speed_mps=SOUND_MPS, side=1, sigma=sigma, heading_deg=np.full(n, C0))
    rec = read_recording(path)
    np.testing.assert_array_equal(rec.sigma, sigma)
    problem = rec.problem()                         # the recording's own stds, one per delay
    np.testing.assert_array_equal(problem.sigma, sigma)
    x = case.truth
    np.testing.assert_allclose(problem.residuals(x), ((problem.delays - problem.model_delays(x)) / sigma).ravel(),
                               rtol=1e-12, atol=0)
    window = rec.problem(slice(5, 20), sigma=sigma[5:20] * 2.0)   # a caller's stds instead
    np.testing.assert_array_equal(window.sigma, sigma[5:20] * 2.0)
    assert rec.problem(sigma=3e-5).sigma == 3e-5


# -- header layers ---------------------------------------------------------------------------------
def _bare_copy(src, dst):
    """The CSV at ``src`` without its embedded header (the leading # lines)."""
    lines = src.read_text().splitlines(keepends=True)
    dst.write_text("".join(line for line in lines if not line.startswith("#")))
    return dst


def test_header_from_a_sidecar_file_and_overrides(tmp_path):
    written = write_scenario_recording(scenario("straight"), tmp_path / "rec.csv", presumed="straight")[0]
    bare = _bare_copy(written, tmp_path / "bare.csv")
    with pytest.raises(RecordingError, match=r"bare\.csv: header key geometry\.sensor_spacing_m: missing"):
        read_recording(bare)
    sidecar = tmp_path / "rec.toml"
    sidecar.write_text('[geometry]\nsensor_spacing_m = 250.0\nsound_speed_mps = 1500.0\n[contact]\nside = "port"\n')
    rec = read_recording(bare, header=sidecar)
    original = read_recording(written)
    np.testing.assert_array_equal(rec.sensors, original.sensors)
    assert rec.side == -1 and original.side == 1                    # the sidecar's side
    # Overrides beat the embedded header (and the sidecar); a bare word is a string.
    over = read_recording(written, overrides=["geometry.sensor_spacing_m=500", "contact.side=port"])
    assert over.spacing_m == 500.0 and over.sound_speed == 3.0 and over.side == -1
    np.testing.assert_allclose(over.observer, original.observer / 2.0, rtol=1e-15)
    beats = read_recording(bare, header=sidecar, overrides=['contact.side="starboard"'])
    assert beats.side == 1


def test_dead_reckoning_on_a_straight_track_reproduces_the_positions(tmp_path):
    heading, speed_kn = 60.0, 4.0
    speed_mps = speed_kn * 1852.0 / 3600.0
    nav_t = np.arange(-20.0, 121.0, 2.0)
    nav = tmp_path / "nav.csv"
    nav.write_text("t,sog,hdg\n" + "".join(f"{t},{speed_kn},{heading}\n" for t in nav_t.tolist()))
    times = np.arange(0.0, 120.0, 6.0)
    rec_path = tmp_path / "rec.csv"
    rec_path.write_text("# [geometry]\n# sensor_spacing_m = 250.0\n# sound_speed_mps = 1500.0\n"
                        '# [navigation]\n# file = "nav.csv"\n# time = "t"\n# speed = "sog"\n# heading = "hdg"\n'
                        '# speed_unit = "kn"\n'
                        "time,tau_12,tau_23\n" + "".join(f"{t},0.001,-0.001\n" for t in times.tolist()))
    rec = read_recording(rec_path)
    # Origin at the first navigation sample (t = -20 s); the track o(t) = S (t + 20) unit(H), in L.
    direction = np.array([math.sin(math.radians(heading)), math.cos(math.radians(heading))])
    expected = (speed_mps * (times + 20.0))[:, None] * direction / SPACING_M
    np.testing.assert_allclose(rec.observer, expected, rtol=0, atol=1e-13)
    np.testing.assert_allclose(rec.heading_deg, heading, rtol=0, atol=1e-12)
    assert any("dead reckoning" in note for note in rec.notes)
    assert rec.side is None and rec.sigma is None
    with pytest.raises(ValueError, match="side"):
        rec.problem(sigma=1e-5)


def test_course_over_ground_without_a_heading_column(tmp_path):
    """Positions only, the time column renamed and in ms: the navigation in the same table uses it."""
    times = np.arange(0.0, 60.0, 6.0)
    east, north = 2.0 * times * math.sin(math.radians(200.0)), 2.0 * times * math.cos(math.radians(200.0))
    path = tmp_path / "rec.csv"
    path.write_text("# [geometry]\n# sensor_spacing_m = 250\n# sound_speed_mps = 1500\n"
                    '# [delays]\n# time = "t_ms"\n# time_unit = "ms"\nt_ms,tau_12,tau_23,east,north\n'
                    + "".join(f"{t * 1000},0.001,0.001,{e},{n}\n" for t, e, n in zip(*map(list, (times, east, north)))))
    rec = read_recording(path)
    np.testing.assert_allclose(rec.times, times, rtol=1e-15)
    np.testing.assert_allclose(np.mod(rec.heading_deg, 360.0), 200.0, rtol=0, atol=1e-9)
    assert any("course over ground" in note for note in rec.notes)


def test_example_path_points_into_the_package():
    path = example_path()
    assert path.name == "example.csv" and path.parent.name == "recordings"


# -- refusals ----------------------------------------------------------------------------------------
HEADER = ("# [geometry]\n# sensor_spacing_m = 250.0\n# sound_speed_mps = 1500.0\n"
          '# [contact]\n# side = "starboard"\n')


def good_rows(n=10) -> dict:
    """A valid small recording: 2.5 m/s along 45 deg, delays of a millisecond, sigma 1e-5 s."""
    t = np.arange(n) * 6.0
    along = 2.5 * t / math.sqrt(2.0)
    return {"time": t, "tau_12": np.full(n, 1e-3), "tau_23": np.full(n, -1e-3), "sigma": np.full(n, 1e-5),
            "east": along, "north": along, "heading": np.full(n, 45.0)}


def write_csv(path, columns: dict, header: str = HEADER):
    names = list(columns)
    rows = zip(*(columns[k] for k in names))
    path.write_text(header + ",".join(names) + "\n" + "".join(",".join(str(v) for v in row) + "\n" for row in rows))
    return path


def refused(path, *parts, **kwargs) -> str:
    """read_recording refuses with one line naming ``parts`` (each a substring of the message)."""
    with pytest.raises(RecordingError) as info:
        read_recording(path, **kwargs)
    message = str(info.value)
    assert "\n" not in message, message
    for part in parts:
        assert part in message, f"{part!r} not in {message!r}"
    return message


def test_missing_column(tmp_path):
    rec = read_recording(write_csv(tmp_path / "good.csv", good_rows()))   # the good table reads
    assert rec.samples == 10 and rec.side == 1 and rec.sigma[0, 0] == 1e-5
    rows = good_rows()
    rows.pop("tau_23")
    refused(write_csv(tmp_path / "rec.csv", rows), "rec.csv", "no column 'tau_23'", "columns: time, tau_12")


def test_unsorted_times(tmp_path):
    rows = good_rows()
    rows["time"][[4, 5]] = rows["time"][[5, 4]]
    refused(write_csv(tmp_path / "rec.csv", rows), "rec.csv", "column 'time'", "row 6", "not after row 5")


def test_duplicate_times(tmp_path):
    rows = good_rows()
    rows["time"][7] = rows["time"][6]
    refused(write_csv(tmp_path / "rec.csv", rows), "rec.csv", "column 'time'", "row 8", "duplicate or unsorted")


def test_nan_in_a_delay(tmp_path):
    rows = good_rows()
    rows["tau_12"][2] = np.nan
    refused(write_csv(tmp_path / "rec.csv", rows), "rec.csv: column 'tau_12', row 3: NaN")


def test_non_numeric_cell(tmp_path):
    rows = {k: list(v) for k, v in good_rows().items()}
    rows["tau_23"][4] = "abc"
    refused(write_csv(tmp_path / "rec.csv", rows), "rec.csv", "column 'tau_23'", "row 5", "'abc' is not a number")


def test_delays_in_ms_declared_as_s(tmp_path):
    rows = good_rows()
    rows["tau_12"] = rows["tau_12"] * 1000.0   # 1 ms written as 1, the header saying s
    refused(write_csv(tmp_path / "rec.csv", rows), "rec.csv", "column 'tau_12'", "row 1", "1.5 L/c = 0.25 s",
            "delays.unit (s)")


def test_positions_in_m_declared_as_km(tmp_path):
    header = HEADER + '# [navigation]\n# position_unit = "km"\n'   # 2.5 m/s read as 2500 m/s
    refused(write_csv(tmp_path / "rec.csv", good_rows(), header), "rec.csv", "rows 1-2", "2500 m/s",
            "navigation.position_unit (km)")


def test_empty_table(tmp_path):
    path = tmp_path / "rec.csv"
    path.write_text(HEADER + "time,tau_12,tau_23,east,north\n")
    refused(path, "rec.csv", "no data rows")


def test_navigation_not_covering_the_delays(tmp_path):
    rows = good_rows()
    navigation = {k: rows.pop(k) for k in ("east", "north", "heading")}
    navigation["time"] = rows["time"][2:8]
    for key in ("east", "north", "heading"):
        navigation[key] = navigation[key][2:8]
    write_csv(tmp_path / "nav.csv", navigation, header="")
    message = refused(write_csv(tmp_path / "rec.csv", rows), "nav.csv", "navigation covers 12 to 42 s",
                      "the delays 0 to 54 s", "rows 1-2 and 9-10", nav=tmp_path / "nav.csv")
    assert "rec.csv" in message.split("navigation covers")[1]


def test_navigation_gap(tmp_path):
    rows = good_rows(20)
    for key in ("time", "east", "north", "heading"):
        rows[key] = rows[key].copy()
    rows["time"][12:] += 100.0                 # rows 12-13 are 106 s apart
    refused(write_csv(tmp_path / "rec.csv", rows), "rec.csv", "column 'time'", "rows 12-13", "106 s gap",
            "navigation.max_gap_s = 60")
    rec = read_recording(tmp_path / "rec.csv", overrides=["navigation.max_gap_s=200"])   # allowed when raised
    assert any("delay gaps" in note and "rows 12-13" in note for note in rec.notes)      # and reported


def test_unknown_unit_name(tmp_path):
    header = HEADER + '# [delays]\n# unit = "sec"\n'
    refused(write_csv(tmp_path / "rec.csv", good_rows(), header), "rec.csv: header key delays.unit = 'sec': one of s, "
            "ms, us")


def test_unknown_header_key(tmp_path):
    header = HEADER.replace("[contact]", "[contact]\n# range = 80")
    refused(write_csv(tmp_path / "rec.csv", good_rows(), header), "rec.csv", "header key contact.range",
            "unknown key", "valid keys: contact.side")
    header = HEADER + "# [geometry_extra]\n# x = 1\n"
    refused(write_csv(tmp_path / "rec1.csv", good_rows(), header), "rec1.csv", "header key geometry_extra",
            "unknown key")
    refused(write_csv(tmp_path / "rec2.csv", good_rows()), "rec2.csv", "header key delays.tau_13", "unknown key",
            overrides=["delays.tau_13=x"])


def test_wrong_header_type(tmp_path):
    header = HEADER.replace("250.0", '"250 m"')
    refused(write_csv(tmp_path / "rec.csv", good_rows(), header), "rec.csv", "header key geometry.sensor_spacing_m",
            "expected a number")


def test_missing_required_geometry_key(tmp_path):
    header = HEADER.replace("# sound_speed_mps = 1500.0\n", "")
    refused(write_csv(tmp_path / "rec.csv", good_rows(), header), "rec.csv", "header key geometry.sound_speed_mps",
            "missing", "--set geometry.sound_speed_mps=")


def test_sigma_not_positive(tmp_path):
    rows = good_rows()
    rows["sigma"][3] = 0.0
    refused(write_csv(tmp_path / "rec.csv", rows), "rec.csv", "column 'sigma'", "row 4", "must be > 0")
    refused(write_csv(tmp_path / "rec2.csv", good_rows()), "rec2.csv", "header key delays.sigma", "> 0",
            overrides=["delays.sigma=-1e-5"])


def test_nonexistent_file_and_unsupported_suffix(tmp_path):
    refused(tmp_path / "nothing.csv", "nothing.csv", "no such file")
    refused(write_csv(tmp_path / "rec.txt", good_rows()), "rec.txt", "unsupported suffix '.txt'")


def test_csv_that_cannot_be_parsed(tmp_path):
    path = tmp_path / "rec.csv"
    path.write_text(HEADER + "time,tau_12,tau_23\n0,1e-3,1e-3\n6,1e-3,1e-3,5,6,7\n")
    refused(path, "rec.csv", "cannot be parsed as CSV")


def test_file_that_is_not_parquet(tmp_path):
    path = tmp_path / "rec.parquet"
    path.write_text("time,tau_12\n")
    refused(path, "rec.parquet", "cannot be read as Parquet")
