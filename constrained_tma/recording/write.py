"""Writing recordings: from arrays (:func:`write_recording`) or a scenario's realization
(:func:`write_scenario_recording`), in the format :func:`~.recording.read_recording` reads.

The recording table has the columns ``time``, ``tau_12``, ``tau_23`` (s), the stds ``sigma`` (or
``sigma_12``, ``sigma_23`` when they differ between the delays), the navigation ``east``,
``north`` (m) and ``heading`` (deg) when it is in the same table, the sensors ``s1_east`` ...
``s3_north`` (m) when given, and the truth ``true_east``, ``true_north`` (m) when given. The header
(embedded: CSV ``#`` lines, Parquet metadata) states the geometry, the side, the units and the
presumed array, and ``navigation.file`` (relative to the recording) when the navigation is in a
table of its own (columns ``time``, ``east``, ``north``, ``heading``; no header of its own). Every
float is written exactly (CSV: ``repr``), so reading back is exact to the round-off of the
conversions between metres and L.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..scenario import Scenario
from .header import FORMAT, PRESUMED, SENSOR_COLUMNS, header_text
from .tables import write_table

__all__ = ["write_recording", "write_scenario_recording"]

_SIDE_NAMES = {1: "starboard", -1: "port", None: "unknown"}


def _shaped(name: str, value, shape: tuple) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape != shape:
        raise ValueError(f"write_recording: {name}: expected shape {shape}, got {array.shape}")
    return array


def _sigma_columns(sigma, n: int) -> tuple[dict, dict]:
    """The std columns of ``sigma`` (a number, (N,) or (N, 2) in s) and the header keys they need."""
    if sigma is None:
        return {}, {}
    sigma = np.asarray(sigma, dtype=float)
    if sigma.ndim == 0:
        return {"sigma": np.full(n, float(sigma))}, {}
    if sigma.shape == (n,):
        return {"sigma": sigma}, {}
    sigma = _shaped("sigma", sigma, (n, 2))
    if np.array_equal(sigma[:, 0], sigma[:, 1]):
        return {"sigma": sigma[:, 0]}, {}
    return {"sigma_12": sigma[:, 0], "sigma_23": sigma[:, 1]}, {"sigma_12": "sigma_12", "sigma_23": "sigma_23"}


def write_recording(path, *, times, delays, observer_m, spacing_m, sound_speed_mps, side=None, sigma=None,
                    heading_deg=None, presumed="straight", sensors_m=None, truth_m=None, nav_path=None,
                    nav_times=None, nav_m=None, nav_heading_deg=None) -> list[Path]:
    """Write a recording at ``path`` (the suffix, ``.csv`` or ``.parquet``, decides the format).

    Parameters
    ----------
    times : (N,) s; delays : (N, 2) s, ``[tau_12, tau_23]``.
    observer_m : (N, 2) m, the observer at the delay times: the navigation, in the recording
        table (``east``, ``north``). None when ``nav_path`` is given (the navigation table
        carries the track; giving both, or ``heading_deg`` with it, is refused).
    spacing_m, sound_speed_mps : L in m, c in m/s. side : +1, -1 or None (unknown).
    sigma : None, a number, (N,) or (N, 2) stds in s. heading_deg : (N,) deg, in the table.
    presumed : ``"straight"``, ``"tow-path"`` or ``"sensors"`` (needs ``sensors_m``, (N, 3, 2) m).
    truth_m : (N, 2) m, the contact's true positions.
    nav_path, nav_times, nav_m, nav_heading_deg : a navigation table of its own: (M,) s, (M, 2) m,
        (M,) deg (optional), referenced from the header by its path relative to ``path``.

    Returns the paths written, the recording first.
    """
    path = Path(path)
    times = np.asarray(times, dtype=float)
    n = times.size
    if side not in _SIDE_NAMES:
        raise ValueError(f"write_recording: side must be +1, -1 or None, got {side!r}")
    if presumed not in PRESUMED:
        raise ValueError(f"write_recording: presumed must be one of {', '.join(PRESUMED)}, got {presumed!r}")
    if presumed == "sensors" and sensors_m is None:
        raise ValueError("write_recording: presumed = 'sensors' needs sensors_m")
    delays = _shaped("delays", delays, (n, 2))
    columns = {"time": _shaped("times", times, (n,)), "tau_12": delays[:, 0], "tau_23": delays[:, 1]}
    sigma_columns, sigma_keys = _sigma_columns(sigma, n)
    columns.update(sigma_columns)
    navigation = {"position_unit": "m", "angle_unit": "deg", "time_unit": "s"}
    written = [path]
    if nav_path is None:
        if observer_m is None:
            raise ValueError("write_recording: observer_m is needed when the navigation is in the recording table")
        observer_m = _shaped("observer_m", observer_m, (n, 2))
        columns.update(east=observer_m[:, 0], north=observer_m[:, 1])
        if heading_deg is not None:
            columns["heading"] = _shaped("heading_deg", heading_deg, (n,))
    else:
        if observer_m is not None or heading_deg is not None:
            raise ValueError("write_recording: observer_m or heading_deg with nav_path: give the navigation once "
                             "(nav_times, nav_m, nav_heading_deg)")
        nav_path = Path(nav_path)
        nav_times = np.asarray(nav_times, dtype=float)
        nav_m = _shaped("nav_m", nav_m, (nav_times.size, 2))
        nav_columns = {"time": nav_times, "east": nav_m[:, 0], "north": nav_m[:, 1]}
        if nav_heading_deg is not None:
            nav_columns["heading"] = _shaped("nav_heading_deg", nav_heading_deg, (nav_times.size,))
        navigation["file"] = Path(os.path.relpath(nav_path.resolve(), path.resolve().parent)).as_posix()
        written.append(write_table(nav_path, nav_columns))
    if sensors_m is not None:
        flat = _shaped("sensors_m", sensors_m, (n, 3, 2)).reshape(n, 6)
        columns.update({name: flat[:, k] for k, name in enumerate(SENSOR_COLUMNS)})
    if truth_m is not None:
        truth_m = _shaped("truth_m", truth_m, (n, 2))
        columns.update(true_east=truth_m[:, 0], true_north=truth_m[:, 1])
    header = {"format": FORMAT,
              "geometry": {"sensor_spacing_m": float(spacing_m), "sound_speed_mps": float(sound_speed_mps)},
              "contact": {"side": _SIDE_NAMES[side]}, "delays": {"unit": "s", "time_unit": "s", **sigma_keys},
              "navigation": navigation, "array": {"presumed": presumed}}
    write_table(path, columns, header_text(header))
    return written


def write_scenario_recording(scenario: Scenario, path, *, frequency=None, amplitude=None, seed=0, presumed="tow-path",
                             nav_path=None, nav_interval_s=1.0, origin_m=(0.0, 0.0)) -> list[Path]:
    """Realize ``scenario`` (:meth:`~constrained_tma.scenario.Scenario.realize` with ``frequency``,
    ``amplitude``, ``seed``) and write it as a recording at ``path``; returns the paths written.

    Written: the case's (noisy) delays; a ``sigma`` column only when the scenario has delay noise
    (``[noise] delay_std_s`` > 0, that value); the observer track (``scenario.track()``, L -> m,
    plus ``origin_m``) and its heading as navigation: in the recording table at the delay times
    when ``nav_path`` is None, else in ``nav_path`` every ``nav_interval_s`` seconds, back from the
    last delay time to at least ``3 L / S0 + nav_interval_s`` before the first (the whole array's
    tow path); the contact's truth ``r(t) = truth[:2] + t truth[2:]`` (Problem frame, ``o(0) = 0``)
    as ``true_east``/``true_north``; ``contact.side`` from ``scenario.side`` for the matching
    presumed array (the scenario's first for ``"sensors"``, whose columns are then the case's
    presumed sensors); ``array.presumed = presumed``.
    """
    case = scenario.realize(frequency, amplitude, seed)
    problem, spacing = case.problem, scenario.geometry["sensor_spacing_m"]
    origin = np.asarray(origin_m, dtype=float)
    times = problem.times
    track = scenario.track()
    std = scenario.noise["delay_std_s"]
    truth = case.truth[None, :2] + times[:, None] * case.truth[None, 2:]
    sensors = problem.sensors * spacing + origin if presumed == "sensors" else None
    side = scenario.side(array=presumed) if presumed in ("straight", "tow-path") else scenario.side()
    common = dict(times=times, delays=problem.delays, spacing_m=spacing, sound_speed_mps=scenario.geometry[
        "sound_speed_mps"], side=side, sigma=std if std > 0.0 else None, presumed=presumed, sensors_m=sensors,
        truth_m=truth * spacing + origin)
    if nav_path is None:
        return write_recording(path, observer_m=track.position(times) * spacing + origin,
                               heading_deg=track.heading(times), **common)
    lead = 3.0 / track.speed if track.speed > 0.0 else 0.0
    steps = int(np.ceil((times[-1] - times[0] + lead + nav_interval_s) / nav_interval_s - 1e-9))
    nav_times = times[-1] - nav_interval_s * np.arange(steps, -1, -1, dtype=float)
    return write_recording(path, observer_m=None, nav_path=nav_path, nav_times=nav_times,
                           nav_m=track.position(nav_times) * spacing + origin,
                           nav_heading_deg=track.heading(nav_times), **common)
