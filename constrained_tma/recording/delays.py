"""The columns of the recording table itself: times, delays, their stds, given sensors, the truth.

Times are in ``delays.time_unit``, delays and stds in ``delays.unit`` (:mod:`.units`), sensor and
truth positions in ``navigation.position_unit``; each is returned in s or L. A column the header
names explicitly must exist; an optional column under its default name (``sigma``,
``true_east``/``true_north``) is used only if the table has it.

Checks (each a :class:`~.units.RecordingError` naming the file, the column and the row): times
strictly increase; every cell is a finite number; ``|tau| <= MAX_DELAY_FACTOR L / c`` (a larger
delay means a wrong unit or geometry: :data:`~.units.MAX_DELAY_FACTOR`); every std is > 0. Gaps
between delay samples longer than :data:`GAP_FACTOR` times the median interval are kept and
reported (:func:`gap_notes`).
"""

from __future__ import annotations

import numpy as np

from .tables import Table, increasing
from .units import DELAY_UNITS, MAX_DELAY_FACTOR, POSITION_UNITS, TIME_UNITS, RecordingError, factor, rows_text

__all__ = ["GAP_FACTOR", "delay_columns", "gap_notes", "sensor_columns", "sigma_columns", "truth_columns"]

# A delay interval longer than GAP_FACTOR times the median interval is reported as a gap (not refused).
GAP_FACTOR = 5.0


def delay_columns(table: Table, header: dict) -> tuple[np.ndarray, np.ndarray]:
    """Times (N,) in s, increasing, and delays (N, 2) ``[tau_12, tau_23]`` in s, checked."""
    d, g = header["delays"], header["geometry"]
    times = table.numbers(d["time"], "delays.time") * TIME_UNITS[d["time_unit"]]
    increasing(times, table.source, d["time"])
    limit = MAX_DELAY_FACTOR * g["sensor_spacing_m"] / g["sound_speed_mps"]
    scale = DELAY_UNITS[d["unit"]]
    delays = []
    for key in ("tau_12", "tau_23"):
        tau = table.numbers(d[key], f"delays.{key}") * scale
        big = np.flatnonzero(np.abs(tau) > limit)
        if big.size:
            k = int(big[0])
            raise RecordingError(
                f"{table.source}: column {d[key]!r}, row {k + 1}: |tau| = {abs(tau[k]):.4g} s exceeds "
                f"{MAX_DELAY_FACTOR:g} L/c = {limit:.4g} s: check delays.unit ({d['unit']}), "
                "geometry.sensor_spacing_m and geometry.sound_speed_mps")
        delays.append(tau)
    return times, np.stack(delays, axis=-1)


def _positive(table: Table, name: str, key: str, unit: str) -> np.ndarray:
    values = table.numbers(name, key)
    bad = np.flatnonzero(values <= 0.0)
    if bad.size:
        raise RecordingError(f"{table.source}: column {name!r}, row {bad[0] + 1}: {values[bad[0]]:g} {unit}: "
                             "a delay std (sigma) must be > 0")
    return values * DELAY_UNITS[unit]


def sigma_columns(table: Table, header: dict, given: set[str]) -> tuple[np.ndarray | None, str]:
    """The stds (N, 2) in s, or None, and a note saying where they came from."""
    d = header["delays"]
    pair = [key for key in ("sigma_12", "sigma_23") if key in d]
    if pair:
        if len(pair) == 1:
            other = "sigma_23" if pair[0] == "sigma_12" else "sigma_12"
            raise RecordingError(f"{table.source}: header key delays.{other}: missing (delays.{pair[0]} is given: "
                                 "one std column per delay needs both)")
        sigma = np.stack([_positive(table, d[k], f"delays.{k}", d["unit"]) for k in pair], axis=-1)
        return sigma, f"sigma: columns {d['sigma_12']!r}, {d['sigma_23']!r}, one std per delay"
    value = d["sigma"]
    if isinstance(value, float):
        return np.full((table.rows, 2), value * DELAY_UNITS[d["unit"]]), f"sigma: {value:g} {d['unit']} for every delay"
    if table.has(value) or "delays.sigma" in given:
        return (np.repeat(_positive(table, value, "delays.sigma", d["unit"])[:, None], 2, axis=1),
                f"sigma: column {value!r}, one std for both delays of a sample")
    return None, "sigma: the recording gives no delay std (no sigma column or number)"


def _lengths(table: Table, header: dict, names, keys) -> np.ndarray:
    """Columns ``names`` (in navigation.position_unit) in L, stacked on the last axis."""
    spacing = header["geometry"]["sensor_spacing_m"]
    scale = factor(POSITION_UNITS, header["navigation"]["position_unit"], spacing) / spacing
    return np.stack([table.numbers(n, k) for n, k in zip(names, keys)], axis=-1) * scale


def sensor_columns(table: Table, header: dict) -> np.ndarray:
    """The given sensors (N, 3, 2) in L: ``array.sensors`` = [s1_east, s1_north, ..., s3_north]."""
    names = header["array"]["sensors"]
    keys = [f"array.sensors[{i}]" for i in range(len(names))]
    return _lengths(table, header, names, keys).reshape(table.rows, 3, 2)


def truth_columns(table: Table, header: dict, given: set[str]) -> np.ndarray | None:
    """The contact's true positions (N, 2) in L, or None when the table has no truth columns."""
    t = header["truth"]
    present = [table.has(t[k]) or f"truth.{k}" in given for k in ("east", "north")]
    if not any(present):
        return None
    for k, name in (("east", t["east"]), ("north", t["north"])):
        if not table.has(name):
            raise table.missing(name, f"truth.{k}")
    return _lengths(table, header, [t["east"], t["north"]], ["truth.east", "truth.north"])


def gap_notes(times: np.ndarray, source: str) -> list[str]:
    """Notes on delay intervals longer than :data:`GAP_FACTOR` times the median interval."""
    if times.size < 3:
        return []
    steps = np.diff(times)
    median = float(np.median(steps))
    long = np.flatnonzero(steps > GAP_FACTOR * median)
    if not long.size:
        return []
    rows = sorted({int(j) + r for j in long for r in (1, 2)})
    return [f"delay gaps: {long.size} interval(s) of {source} longer than {GAP_FACTOR:g} x the median "
            f"{median:g} s, the longest {steps[long].max():g} s ({rows_text(rows)}); kept"]
