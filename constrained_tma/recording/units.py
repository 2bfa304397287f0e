"""Units, plausibility limits and the error type of recordings (docs/recordings.md).

Every number of a recording is converted on reading to seconds, metres, metres per second and
degrees, and the positions then to the sensor spacing L (the package's unit of length). The unit
names a header may give, each with its factor to the base unit:

=================  =========================================  ============
header key         names                                      base unit
=================  =========================================  ============
``delays.unit``    ``s``, ``ms``, ``us``                      s
``*.time_unit``    ``s``, ``ms``, ``min``                     s
position_unit      ``m``, ``km``, ``L`` (the sensor spacing)  m
speed_unit         ``m/s``, ``kn``, ``km/h``, ``L/s``         m/s
angle_unit         ``deg``, ``rad``                           deg
=================  =========================================  ============

``L`` and ``L/s`` have no fixed factor: it is ``geometry.sensor_spacing_m`` (:func:`factor`).

The limits below catch a wrong unit or scale before it turns into a silently wrong track: a
delay between adjacent sensors cannot exceed ``L / c`` (the path difference is at most L), and
no towing platform moves faster than :data:`MAX_SPEED_MPS`.
"""

from __future__ import annotations

import math

__all__ = ["ANGLE_UNITS", "DELAY_UNITS", "HEADING_MISMATCH_DEG", "MAX_DELAY_FACTOR", "MAX_SPEED_MPS",
           "MIN_TOW_SPEED_MPS", "POSITION_UNITS", "RecordingError",
           "SPEED_UNITS", "TIME_UNITS", "factor", "rows_text"]

# |tau| above MAX_DELAY_FACTOR * L / c is refused: the physical bound is L / c (a path difference
# of at most one spacing); the margin leaves room for noise and a perturbed array.
MAX_DELAY_FACTOR = 1.5
# An observer speed (from positions or a speed column) above this is refused (m/s, about 97 kn):
# no towing platform is that fast, and a position or speed unit a factor 1000 off is.
MAX_SPEED_MPS = 50.0
# Plausibility notes (not refusals): a median observer speed below MIN_TOW_SPEED_MPS (m/s) cannot
# tow an array straight, and a heading column more than HEADING_MISMATCH_DEG (median) off the
# course over ground of a moving observer: a position, speed or angle unit is likely wrong.
MIN_TOW_SPEED_MPS = 0.2
HEADING_MISMATCH_DEG = 30.0

# Unit name -> factor to the base unit (module docstring); None: the sensor spacing (m).
DELAY_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "min": 60.0}
POSITION_UNITS = {"m": 1.0, "km": 1000.0, "L": None}
SPEED_UNITS = {"m/s": 1.0, "kn": 1852.0 / 3600.0, "km/h": 1000.0 / 3600.0, "L/s": None}
ANGLE_UNITS = {"deg": 1.0, "rad": 180.0 / math.pi}


class RecordingError(ValueError):
    """A recording, its header or its navigation that cannot be read as documented: the one-line
    message names the file, the column or header key and, for data, the 1-based data row."""


def factor(units: dict, name: str, spacing_m: float) -> float:
    """The factor that takes a value in unit ``name`` of table ``units`` to its base unit;
    ``spacing_m`` (L in metres) for the units of the sensor spacing (``L``, ``L/s``)."""
    value = units[name]
    return spacing_m if value is None else value


def rows_text(rows) -> str:
    """1-based row numbers as runs: ``[1, 2, 85, 86, 87]`` -> ``"rows 1-2 and 85-87"``, ``[4]`` ->
    ``"row 4"``; at most three runs are spelled out, the rest counted."""
    rows = sorted(int(r) for r in rows)
    runs: list[list[int]] = []
    for r in rows:
        if runs and r == runs[-1][1] + 1:
            runs[-1][1] = r
        else:
            runs.append([r, r])
    parts = [f"{a}" if a == b else f"{a}-{b}" for a, b in runs[:3]]
    if len(runs) > 3:
        parts.append(f"{len(runs) - 3} more runs")
    word = "row" if len(rows) == 1 else "rows"
    return f"{word} " + (parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1])
