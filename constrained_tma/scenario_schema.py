"""The scenario schema (DESIGN section 6): sections, keys, kinds, defaults, and their checks.

Every refusal is a :class:`ScenarioError` whose message names the file (or ``<dict>``), the
table and the key, with the value: ``fig6.toml: [sampling] samples = 2: must be >= 3``. The
``[[constraint]]`` tables have a schema of their own (:mod:`constrained_tma.constraint_settings`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import perturbation as pert

__all__ = ["REQUIRED", "SCHEMA", "ScenarioError", "UNCONSTRAINED", "coerce", "grid", "section", "where"]

UNCONSTRAINED = "unconstrained"


class ScenarioError(ValueError):
    """A scenario file or dict that does not follow the schema; the message names file and key."""


# key -> (kind, default, check); kind "float" accepts TOML integers, never booleans.
REQUIRED = object()


def _nonneg(v):
    return v >= 0.0


def _pos(v):
    return v > 0.0


SCHEMA: dict[str, dict[str, tuple[str, Any, Any]]] = {
    "geometry": {
        "sensor_spacing_m": ("float", 250.0, (_pos, "must be > 0")),
        "sound_speed_mps": ("float", 1500.0, (_pos, "must be > 0")),
    },
    "observer": {
        "speed": ("float", 0.01, (_nonneg, "must be >= 0")),
        "heading_deg": ("float", 45.0, None),
    },
    "contact": {
        "range": ("float", 80.0, (_pos, "must be > 0")),
        "bearing_deg": ("float", 135.0, None),
        "speed": ("float", 0.01, (_nonneg, "must be >= 0")),
        "course_deg": ("float", 45.0, None),
    },
    "sampling": {
        "samples": ("int", 100, (lambda v: v >= 3, "must be >= 3 (eq. 4.2 needs more than 4 delays)")),
        "interval_s": ("float", 6.0, (_pos, "must be > 0")),
    },
    "noise": {
        "delay_std_s": ("float", 0.0, (_nonneg, "must be >= 0")),
        "weight_std_s": ("float", None, (_pos, "must be > 0")),
    },
    "perturbation": {
        "model": ("str", "none", (lambda v: v in pert.MODELS, f"must be one of {', '.join(pert.MODELS)}")),
        "amplitude": ("float", 0.0, None),
        "frequency": ("float", 1.0, (_nonneg, "must be >= 0")),
        "phase_deg": ("float", 0.0, None),
        "random_phase": ("bool", False, None),
        "positional_phase": ("float|trace", 0.0, None),
    },
    "sweep": {
        "frequency": ("grid", None, None),
        "amplitude": ("grid", None, None),
        "delay_std_s": ("grid", None, None),  # noise levels (s); default ([noise] delay_std_s,)
        "runs": ("int", 1, (lambda v: v >= 1, "must be >= 1")),
        "seed": ("int", 0, (_nonneg, "must be >= 0")),
    },
}


def where(source: str, section: str | None, key: str) -> str:
    """``source: [section] key``: how a message names a key."""
    return f"{source}: [{section}] {key}" if section else f"{source}: {key}"


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def coerce(kind: str, value, at: str):
    """``value`` as ``kind`` ("float", "int", "bool", "str", "float|trace", "grid"), or a
    :class:`ScenarioError` naming ``at``."""
    if kind == "float" and is_number(value):
        if not math.isfinite(value):
            raise ScenarioError(f"{at} = {value!r}: must be finite")
        return float(value)
    if kind == "int" and isinstance(value, int) and not isinstance(value, bool):
        return value
    if kind == "bool" and isinstance(value, bool):
        return value
    if kind == "str" and isinstance(value, str):
        return value
    if kind == "float|trace":
        if value == "trace":
            return value
        return coerce("float", value, at)
    if kind == "grid":
        return grid(value, at)
    expected = {"float": "a number", "int": "an integer", "bool": "true or false", "str": "a string",
                "float|trace": 'a number or "trace"'}.get(kind, kind)
    raise ScenarioError(f"{at} = {value!r}: expected {expected}, got {type(value).__name__}")


def grid(value, at: str) -> tuple[float, ...]:
    """A sweep axis: a number, a list of numbers, or ``{start, stop, num, spacing}``."""
    if isinstance(value, dict):
        unknown = set(value) - {"start", "stop", "num", "spacing"}
        if unknown:
            raise ScenarioError(f"{at}: unknown key(s) {', '.join(sorted(unknown))}; "
                                "expected start, stop, num, spacing")
        for key in ("start", "stop", "num"):
            if key not in value:
                raise ScenarioError(f"{at}.{key}: missing")
        start = coerce("float", value["start"], f"{at}.start")
        stop = coerce("float", value["stop"], f"{at}.stop")
        num = coerce("int", value["num"], f"{at}.num")
        spacing = coerce("str", value.get("spacing", "linear"), f"{at}.spacing")
        if num < 1:
            raise ScenarioError(f"{at}.num = {num!r}: must be >= 1")
        if spacing == "log":
            if start <= 0 or stop <= 0:
                raise ScenarioError(f"{at}: log spacing needs start and stop > 0, got {start!r}, {stop!r}")
            return tuple(float(v) for v in np.geomspace(start, stop, num))
        if spacing == "linear":
            return tuple(float(v) for v in np.linspace(start, stop, num))
        raise ScenarioError(f"{at}.spacing = {spacing!r}: must be 'log' or 'linear'")
    values = value if isinstance(value, list) else [value]
    if not values:
        raise ScenarioError(f"{at} = []: needs at least one value")
    return tuple(coerce("float", v, f"{at}[{i}]") for i, v in enumerate(values))


def section(raw, name: str, source: str) -> dict[str, Any]:
    """The keys of section ``name`` of ``SCHEMA`` from ``raw``: checked, defaults filled in."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"{source}: [{name}] must be a table, got {type(raw).__name__}")
    unknown = sorted(set(raw) - set(SCHEMA[name]))
    if unknown:
        raise ScenarioError(f"{where(source, name, unknown[0])}: unknown key; valid keys: "
                            f"{', '.join(SCHEMA[name])}")
    out = {}
    for key, (kind, default, check) in SCHEMA[name].items():
        at = where(source, name, key)
        if key not in raw:
            if default is REQUIRED:
                raise ScenarioError(f"{at}: missing")
            out[key] = default
            continue
        value = coerce(kind, raw[key], at)
        if check is not None:
            ok, reason = check
            if not ok(value):
                raise ScenarioError(f"{at} = {raw[key]!r}: {reason}")
        out[key] = value
    return out
