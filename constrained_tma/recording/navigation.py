"""The observer's navigation onto the delay times, and the presumed arrays it implies (docs/recordings.md).

Navigation is a table of samples ``t_j`` (the recording table itself, or a file of its own) with
either the observer's (tow point's) positions, columns ``east``/``north``, or its speed over
ground and heading, columns ``speed``/``heading``; optionally a measured array heading. Every
length is converted to L, every angle to degrees.

Positions at the navigation samples ``p_j``
    the ``east``/``north`` columns when the table has both; else *dead reckoning*: the heading
    unwrapped (``np.unwrap``, period 360 deg), the velocity ``v_j = S_j unit(H_j)``, and the
    trapezoid rule ``p_0 = 0``, ``p_j = p_{j-1} + (v_{j-1} + v_j) (t_j - t_{j-1}) / 2`` (the
    origin at the first navigation sample; exact on a straight track at constant speed).

Positions at the delay times ``o(t)``
    linear interpolation in time, ``np.interp`` per coordinate, between navigation samples.

Heading at the delay times ``C(t)``
    the measured array heading if the table has it, else the heading column if it has one, else
    the course over ground: ``np.gradient`` of ``p_j`` over ``t_j`` at the navigation samples,
    its direction; each unwrapped at the navigation samples, then interpolated linearly in time.

Presumed arrays (sensor i = 1, 2, 3), in L
    - ``straight``: ``a_i(t) = o(t) - i L unit(C(t))``;
    - ``tow-path``: sensor i on the observer's own past track, at arc length ``s(t) - i L`` along
      the piecewise-linear track through ``p_j`` (``s``: the arc length from ``p_0``, ``s(t)``
      interpolated linearly in time like ``o(t)``). Where ``s(t) - i L < 0`` the track is
      extended backwards in a straight line from ``p_0`` along the first navigation sample's
      heading (the heading column, else the course over ground): DESIGN 3.1's "before t = 0 the
      observer was on its initial heading". A varying speed is right by construction.

Checks (each a :class:`~.units.RecordingError`): times increase; the navigation covers every
delay time (to :data:`TIME_SLACK`); no interval inside the delays' span is longer than ``navigation.max_gap_s``; the
positions imply, and a speed column holds, no speed above :data:`~.units.MAX_SPEED_MPS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import N_SENSORS, bearing_deg, unit, wrap_deg
from .tables import Table, increasing
from .units import (ANGLE_UNITS, HEADING_MISMATCH_DEG, MAX_SPEED_MPS, MIN_TOW_SPEED_MPS, POSITION_UNITS, SPEED_UNITS,
                    TIME_UNITS, RecordingError, factor, rows_text)

__all__ = ["TIME_SLACK", "Navigation", "plausibility_notes", "read_navigation"]

# A delay time this far (relative to the largest |time|) outside the navigation still counts as
# covered: the round-off of a time unit's conversion (600000 ms * 1e-3), not a missing sample.
TIME_SLACK = 1e-12


@dataclass(frozen=True, eq=False)
class Navigation:
    """Navigation samples in the recording frame (L, s, deg) and what was assumed to get them.

    ``headings``: the heading of the straight array at the samples (unwrapped, deg);
    ``track_heading_deg``: the direction the track extends backwards from its first sample.
    """

    source: str
    times: np.ndarray
    positions: np.ndarray
    headings: np.ndarray
    track_heading_deg: float
    notes: tuple[str, ...]
    dead_reckoned: bool = False
    given_heading: bool = False     # the headings come from a column, not the course over ground

    def observer(self, times) -> np.ndarray:
        """Observer positions ``o(t)`` (N, 2) in L: linear interpolation in time."""
        return np.stack([np.interp(times, self.times, self.positions[:, k]) for k in range(2)], axis=-1)

    def heading(self, times) -> np.ndarray:
        """Heading ``C(t)`` (N,) in deg (not wrapped): linear interpolation in time."""
        return np.interp(times, self.times, self.headings)

    def straight_sensors(self, times) -> np.ndarray:
        """The straight array ``o(t) - i L unit(C(t))``, (N, 3, 2) in L."""
        along = np.arange(1, N_SENSORS + 1, dtype=float)
        return self.observer(times)[:, None, :] - along[None, :, None] * unit(self.heading(times))[:, None, :]

    def tow_path_sensors(self, times) -> np.ndarray:
        """The tow-path array (module docstring), (N, 3, 2) in L."""
        steps = np.sqrt(np.sum(np.diff(self.positions, axis=0) ** 2, axis=1))
        arc = np.concatenate([[0.0], np.cumsum(steps)])
        behind = np.interp(times, self.times, arc)[:, None] - np.arange(1, N_SENSORS + 1, dtype=float)[None, :]
        on_track = np.stack([np.interp(behind, arc, self.positions[:, k]) for k in range(2)], axis=-1)
        before = np.minimum(behind, 0.0)[..., None] * unit(self.track_heading_deg)
        return on_track + before


def _coverage(times_s: np.ndarray, delay_times: np.ndarray, source: str, delay_source: str) -> None:
    slack = TIME_SLACK * max(1.0, float(np.max(np.abs(delay_times))))
    outside = np.flatnonzero((delay_times < times_s[0] - slack) | (delay_times > times_s[-1] + slack)) + 1
    if outside.size:
        verb = "is" if outside.size == 1 else "are"
        raise RecordingError(f"{source}: navigation covers {times_s[0]:g} to {times_s[-1]:g} s, the delays "
                             f"{delay_times[0]:g} to {delay_times[-1]:g} s ({delay_source} {rows_text(outside)} "
                             f"{verb} outside it)")


def _gaps(times_s: np.ndarray, delay_times: np.ndarray, source: str, column: str, max_gap_s: float) -> None:
    steps = np.diff(times_s)
    inside = (times_s[1:] > delay_times[0]) & (times_s[:-1] < delay_times[-1])
    bad = np.flatnonzero(inside & (steps > max_gap_s))
    if bad.size:
        j = int(bad[0])
        raise RecordingError(f"{source}: column {column!r}, rows {j + 1}-{j + 2}: a {steps[j]:g} s gap inside the "
                             f"delays' span (navigation.max_gap_s = {max_gap_s:g})")


def _column(table: Table, nav: dict, key: str, given: set[str]) -> bool:
    """Whether the navigation uses column ``nav[key]``: present, or refused if the header named it."""
    if table.has(nav[key]):
        return True
    if f"navigation.{key}" in given:
        raise table.missing(nav[key], f"navigation.{key}")
    return False


def _angles(table: Table, nav: dict, key: str) -> np.ndarray:
    """Column ``navigation.<key>`` in deg, unwrapped (period 360)."""
    values = table.numbers(nav[key], f"navigation.{key}") * ANGLE_UNITS[nav["angle_unit"]]
    return np.unwrap(values, period=360.0)


def _positions(table: Table, nav: dict, times_s: np.ndarray, spacing_m: float, given: set[str]):
    """Positions (M, 2) in m at the navigation samples, the heading column (deg) or None, and a note."""
    source = table.source
    has_east, has_north = _column(table, nav, "east", given), _column(table, nav, "north", given)
    heading = _angles(table, nav, "heading") if _column(table, nav, "heading", given) else None
    if has_east or has_north:
        if not (has_east and has_north):
            key = "north" if has_east else "east"
            raise table.missing(nav[key], f"navigation.{key}")
        scale = factor(POSITION_UNITS, nav["position_unit"], spacing_m)
        positions = np.stack([table.numbers(nav[k], f"navigation.{k}") for k in ("east", "north")], axis=-1) * scale
        speeds = np.sqrt(np.sum(np.diff(positions, axis=0) ** 2, axis=1)) / np.diff(times_s)
        fast = np.flatnonzero(speeds > MAX_SPEED_MPS)
        if fast.size:
            j = int(fast[0])
            raise RecordingError(f"{source}: rows {j + 1}-{j + 2}: the positions imply {speeds[j]:.4g} m/s (more than "
                                 f"{MAX_SPEED_MPS:g} m/s): check navigation.position_unit ({nav['position_unit']})")
        return positions, heading, f"columns {nav['east']!r}, {nav['north']!r}"
    if heading is None or not _column(table, nav, "speed", given):
        raise table.missing(nav["east"], "navigation.east/north (or navigation.speed and navigation.heading)")
    speed = table.numbers(nav["speed"], "navigation.speed") * factor(SPEED_UNITS, nav["speed_unit"], spacing_m)
    bad = np.flatnonzero((speed < 0.0) | (speed > MAX_SPEED_MPS))
    if bad.size:
        k = int(bad[0])
        why = ("a speed over ground must be >= 0" if speed[k] < 0.0 else
               f"exceeds {MAX_SPEED_MPS:g} m/s: check navigation.speed_unit ({nav['speed_unit']})")
        raise RecordingError(f"{source}: column {nav['speed']!r}, row {k + 1}: {speed[k]:.4g} m/s {why}")
    velocity = speed[:, None] * unit(heading)
    steps = 0.5 * (velocity[1:] + velocity[:-1]) * np.diff(times_s)[:, None]
    positions = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    return positions, heading, (f"dead reckoning from columns {nav['speed']!r}, {nav['heading']!r} (trapezoidal "
                                "integration of speed * unit(heading), origin at the first navigation sample)")


def read_navigation(table: Table, nav: dict, spacing_m: float, given: set[str], delay_times: np.ndarray,
                    delay_source: str) -> Navigation:
    """The navigation of ``table`` (header section ``nav``, dotted keys ``given`` by the header)
    checked against the delay times (s) of ``delay_source``; lengths to L with ``spacing_m``."""
    source = table.source
    times_s = table.numbers(nav["time"], "navigation.time") * TIME_UNITS[nav["time_unit"]]
    if times_s.size < 2:
        raise RecordingError(f"{source}: navigation needs at least 2 rows, got {times_s.size}")
    increasing(times_s, source, nav["time"])
    _coverage(times_s, delay_times, source, delay_source)
    _gaps(times_s, delay_times, source, nav["time"], nav["max_gap_s"])
    positions_m, heading, how = _positions(table, nav, times_s, spacing_m, given)
    positions = positions_m / spacing_m
    velocity = np.gradient(positions, times_s, axis=0)
    course = np.unwrap(bearing_deg(velocity), period=360.0)
    notes = []
    same = times_s.size == delay_times.size and np.array_equal(times_s, delay_times)
    notes.append(f"observer positions: {how} of {source}, " + ("at the delay times" if same else
                 f"{times_s.size} navigation samples interpolated linearly in time onto the delay times"))
    if _column(table, nav, "array_heading", given):
        headings = _angles(table, nav, "array_heading")
        what = f"the measured array heading, column {nav['array_heading']!r}"
    elif heading is not None:
        headings, what = heading, f"the heading column {nav['heading']!r}"
    else:
        headings, what = course, "the course over ground (np.gradient of the positions)"
        if np.any(np.all(velocity == 0.0, axis=1)):
            notes.append("the observer is stationary at some navigation samples: its course over ground there is "
                         "undefined (taken as north)")
    notes.append(f"heading of the straight array: {what}, unwrapped and interpolated linearly in time")
    track_heading = float(heading[0] if heading is not None else course[0])
    return Navigation(source=source, times=times_s, positions=positions, headings=headings,
                      track_heading_deg=track_heading, notes=tuple(notes), dead_reckoned=how.startswith("dead"),
                      given_heading=what != "the course over ground (np.gradient of the positions)")


def plausibility_notes(navigation: Navigation, delay_times, spacing_m: float, truth: bool) -> list[str]:
    """Notes on navigation that reads but looks wrong (:mod:`.units`' plausibility limits): an
    observer too slow to tow an array, a heading column far off the course over ground, and a
    truth beside dead-reckoned positions (whose origin is the first navigation sample)."""
    notes = []
    inside = (navigation.times >= delay_times[0]) & (navigation.times <= delay_times[-1])
    velocity = np.gradient(navigation.positions, navigation.times, axis=0) * spacing_m
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    median = float(np.median(speed[inside] if inside.any() else speed))
    if median < MIN_TOW_SPEED_MPS:
        notes.append(f"the observer moves at a median {median:.3g} m/s, too slow to tow an array: check "
                     "navigation.position_unit (or speed_unit)")
    moving = inside & (speed >= MIN_TOW_SPEED_MPS)
    if navigation.given_heading and moving.any():
        course = bearing_deg(velocity[moving])
        off = float(np.median(np.abs(wrap_deg(navigation.headings[moving] - course))))
        if off > HEADING_MISMATCH_DEG:
            notes.append(f"the heading column is a median {off:.3g} deg off the course over ground: check "
                         "navigation.angle_unit and that headings are clockwise from north")
    if truth and navigation.dead_reckoned:
        notes.append("the positions are dead-reckoned from the first navigation sample (the origin there): the "
                     "truth columns are read in that frame")
    return notes
