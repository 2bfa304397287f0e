"""The figure of ``ctma estimate`` (constrained_tma.figures.track) on estimate tables built by hand:
a contact on a straight track, two solvers, five windows with known covariances."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from matplotlib.patches import Ellipse

from constrained_tma.figures.track import ELLIPSE_SCALE, save_track_figure, track_figure, unwrapped

SOLVERS = ("gauss-newton", "sqp")
TIMES = np.array([100.0, 250.0, 400.0, 550.0, 700.0])
COVS = [(4.0e4, 1.0e4, 1.0e4), (9.0e4, -2.0e4, 2.5e4), (2.5e4, 0.0, 1.0e4), (1.6e5, 3.0e4, 4.0e4),
        (3.6e4, 1.2e4, 6.4e4)]


def _truth(t):
    """The contact: from (3000, 8000) m at t = 0, 4 m/s on course 150 deg."""
    course = math.radians(150.0)
    return 3000.0 + 4.0 * math.sin(course) * t, 8000.0 + 4.0 * math.cos(course) * t


def _table(truth: bool = True, failed=(), solvers=SOLVERS) -> pd.DataFrame:
    rows = []
    for s, solver in enumerate(solvers):
        for w, t in enumerate(TIMES):
            east, north = _truth(t)
            ee, en, nn = COVS[w]
            row = dict(solver=solver, window=w, start_s=t - 100.0, end_s=t + 100.0, at_s=t,
                       success=(solver, w) not in failed, status="ok", east_m=east + 50.0 * (s + 1) + 10.0 * w,
                       north_m=north - 30.0 * (s + 1), cov_ee_m2=ee * (1 + s), cov_en_m2=en * (1 + s),
                       cov_nn_m2=nn * (1 + s), range_m=math.hypot(east, north) + 20.0 * s, range_std_m=150.0,
                       bearing_deg=math.degrees(math.atan2(east, north)) % 360.0, bearing_std_deg=0.5,
                       speed_mps=4.0 + 0.1 * s, speed_std_mps=0.3, course_deg=150.0 + s, course_std_deg=3.0,
                       consistent=None if w == 0 else w != 3)
            if truth:
                row.update(true_east_m=east, true_north_m=north, true_range_m=math.hypot(east, north),
                           true_bearing_deg=math.degrees(math.atan2(east, north)) % 360.0, true_speed_mps=4.0,
                           true_course_deg=150.0)
            rows.append(row)
    return pd.DataFrame(rows)


def _tracks():
    times = np.linspace(0.0, 800.0, 81)
    observer = np.column_stack([np.zeros_like(times), 2.5 * times])
    truth = np.array([_truth(t) for t in times])
    return dict(observer_m=observer, truth_m=truth, times_s=times)


def _lines(ax, gid: str) -> list:
    return [line for line in ax.get_lines() if line.get_gid() == gid]


def _legend_text(fig) -> list[str]:
    return [t.get_text() for legend in fig.legends for t in legend.get_texts()]


def test_axes_and_estimated_positions():
    table = _table()
    fig = track_figure(table, **_tracks())
    assert len(fig.axes) == 5
    plan = fig.axes[0]
    assert plan.get_xlabel() == "east (m)" and plan.get_ylabel() == "north (m)"
    for solver in SOLVERS:
        rows = table[table["solver"] == solver]
        (line,) = _lines(plan, f"estimate:{solver}")
        np.testing.assert_allclose(line.get_xdata(), rows["east_m"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(line.get_ydata(), rows["north_m"], rtol=0, atol=1e-9)
        (speed,) = _lines(fig.axes[3], f"speed:{solver}")
        np.testing.assert_allclose(speed.get_ydata(), rows["speed_mps"])
        np.testing.assert_allclose(speed.get_xdata(), TIMES)
    assert "Estimated track (5 windows" in fig._suptitle.get_text()
    assert len(_lines(plan, "observer")) == 1 and len(_lines(plan, "observer-end")) == 1
    # window 3 is inconsistent for both solvers, window 0 untested: one red x per solver and panel
    for ax in fig.axes:
        marks = _lines(ax, "inconsistent")
        assert len(marks) == 2 and all(len(m.get_xdata()) == 1 for m in marks)


def test_ellipses_match_the_covariances():
    table = _table()
    plan = track_figure(table).axes[0]
    for s, solver in enumerate(SOLVERS):
        patches = [p for p in plan.patches if isinstance(p, Ellipse) and p.get_gid() == f"ellipse:{solver}"]
        assert len(patches) == len(TIMES)
        rows = table[table["solver"] == solver].reset_index(drop=True)
        for k, patch in enumerate(patches):
            cov = np.array([[rows.cov_ee_m2[k], rows.cov_en_m2[k]], [rows.cov_en_m2[k], rows.cov_nn_m2[k]]])
            lam, vec = np.linalg.eigh(cov)
            assert patch.width == pytest.approx(2 * 2.4477 * math.sqrt(lam[1]), rel=1e-4)
            assert patch.height == pytest.approx(2 * 2.4477 * math.sqrt(lam[0]), rel=1e-4)
            angle = math.degrees(math.atan2(vec[1, 1], vec[0, 1]))
            assert (patch.angle - angle + 90.0) % 180.0 == pytest.approx(90.0)  # an axis, not a direction
            assert patch.center == pytest.approx((rows.east_m[k], rows.north_m[k]))
    assert ELLIPSE_SCALE == pytest.approx(2.4477, abs=1e-4)


def test_truth_only_when_known():
    with_truth = track_figure(_table(truth=True))
    assert all(len(_lines(ax, "truth")) == 1 for ax in with_truth.axes)
    np.testing.assert_allclose(_lines(with_truth.axes[3], "truth")[0].get_ydata(), 4.0)
    without = track_figure(_table(truth=False))
    assert all(not _lines(ax, "truth") for ax in without.axes)
    given = track_figure(_table(truth=False), **_tracks())  # the true track from truth_m alone
    assert len(_lines(given.axes[0], "truth")) == 1 and not _lines(given.axes[1], "truth")


def test_failed_windows_counted_and_hollow():
    fig = track_figure(_table(failed={("sqp", 1), ("sqp", 4)}))
    text = _legend_text(fig)
    assert "sqp (2 failed)" in text and "gauss-newton" in text
    (hollow,) = _lines(fig.axes[0], "failed:sqp")
    assert len(hollow.get_xdata()) == 2 and hollow.get_markerfacecolor() == "none"
    assert len(_lines(fig.axes[0], "estimate:sqp")[0].get_xdata()) == 3


def test_all_failed_one_window_one_solver_nan_stds():
    table = _table(failed={("sqp", w) for w in range(5)}, solvers=("sqp",)).iloc[:1].copy()
    for column in ("range_std_m", "bearing_std_deg", "speed_std_mps", "course_std_deg", "cov_ee_m2"):
        table[column] = np.nan
    fig = track_figure(table, title="my title")
    assert fig._suptitle.get_text() == "my title (no successful window)"
    assert "sqp (1 failed)" in _legend_text(fig)
    assert not [p for p in fig.axes[0].patches if isinstance(p, Ellipse)]


def test_angles_unwrapped_about_the_median():
    table = _table(solvers=("sqp",)).iloc[:2].copy()
    table["course_deg"] = [359.0, 1.0]
    table["true_course_deg"] = [0.0, 0.0]
    ax = track_figure(table).axes[4]
    (course,) = _lines(ax, "course:sqp")
    assert np.diff(course.get_ydata())[0] == pytest.approx(2.0)
    assert abs(_lines(ax, "truth")[0].get_ydata()[0] - np.mean(course.get_ydata())) < 1e-9
    assert [list(a) for a in unwrapped([np.array([350.0, 10.0, np.nan])])][0][:2] == pytest.approx([-10.0, 10.0])


def test_km_and_minutes_beyond_their_thresholds():
    table = _table()
    table[["east_m", "north_m", "at_s"]] *= [10.0, 10.0, 10.0]
    fig = track_figure(table)
    assert fig.axes[0].get_xlabel() == "east (km)" and fig.axes[1].get_ylabel() == "range (m)"
    assert fig.axes[4].get_xlabel().endswith("(min)")
    (line,) = _lines(fig.axes[0], "estimate:sqp")
    np.testing.assert_allclose(line.get_xdata(), table.loc[table.solver == "sqp", "east_m"] / 1e3)


def test_save_writes_a_png(tmp_path):
    path = save_track_figure(_table(), tmp_path / "out" / "track.png", **_tracks())
    assert path == tmp_path / "out" / "track.png"
    assert path.stat().st_size > 1000 and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_empty_table_raises():
    with pytest.raises(ValueError, match="no estimates to draw"):
        track_figure(_table().iloc[0:0])
    with pytest.raises(ValueError, match="lacks the columns"):
        track_figure(_table().drop(columns=["east_m"]))
