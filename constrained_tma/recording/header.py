"""The header of a recording: a TOML document that says how to read the table (docs/recordings.md).

A header is gathered from up to three layers, later ones overriding earlier ones key by key:

1. embedded in the recording: for CSV the leading lines that start with ``#`` before the
   column-name line (the ``#`` and one space stripped, the rest parsed as TOML); for Parquet the
   text under the key ``ctma.header`` of the file's schema metadata;
2. a sidecar header file the caller names (a TOML file);
3. overrides the caller gives as ``KEY=VALUE`` strings with a dotted key
   (``geometry.sensor_spacing_m=250``); the value is parsed as TOML, and a bare word that is not
   valid TOML is taken as a string (``contact.side=port``).

:data:`SCHEMA` is every key the header may hold, by dotted name, with its kind, default and the
values it accepts. A key not in it, a value of the wrong kind or outside its choices is refused
as it is read, naming the layer it came from (the file, or the override) and the dotted key; a
required key missing from every layer is refused at the end (:func:`resolve`). The resolved
header is the nested dict of every section with its defaults filled in (keys without a default
that no layer gave are left out); :func:`header_text` writes one back as TOML.
"""

from __future__ import annotations

import json
import math
import tomllib
from typing import Any

from .units import ANGLE_UNITS, DELAY_UNITS, POSITION_UNITS, SPEED_UNITS, TIME_UNITS, RecordingError

__all__ = ["FORMAT", "PRESUMED", "REQUIRED", "SCHEMA", "SIDES", "header_text", "layer", "override", "parse_toml",
           "resolve"]

FORMAT = "ctma-recording/1"
SIDES = {"starboard": 1, "port": -1, "unknown": None}
PRESUMED = ("straight", "tow-path", "sensors")
REQUIRED = object()
SENSOR_COLUMNS = ["s1_east", "s1_north", "s2_east", "s2_north", "s3_east", "s3_north"]
# Where the message for a missing required key says to give it.
_HOW = "give it in the header's [{0}] table or as --set {0}.{1}=..."

# dotted key -> (kind, default, choices): kinds "choice" (a string of choices), "positive" (a number
# > 0), "column" (a column name), "string", "column|positive" (either), "columns6" (six names).
SCHEMA: dict[str, tuple[str, Any, Any]] = {
    "format": ("choice", FORMAT, (FORMAT,)),
    "geometry.sensor_spacing_m": ("positive", REQUIRED, None),   # L in metres
    "geometry.sound_speed_mps": ("positive", REQUIRED, None),    # c in m/s
    "contact.side": ("choice", "unknown", tuple(SIDES)),
    "delays.time": ("column", "time", None),
    "delays.tau_12": ("column", "tau_12", None),                 # (R_2 - R_1) / c
    "delays.tau_23": ("column", "tau_23", None),                 # (R_3 - R_2) / c
    "delays.sigma": ("column|positive", "sigma", None),          # a column (if present) or one std
    "delays.sigma_12": ("column", None, None),                   # one std per delay: both or neither
    "delays.sigma_23": ("column", None, None),
    "delays.unit": ("choice", "s", tuple(DELAY_UNITS)),          # of tau and sigma
    "delays.time_unit": ("choice", "s", tuple(TIME_UNITS)),
    "navigation.file": ("string", None, None),                   # relative to the recording
    "navigation.time": ("column", "time", None),
    "navigation.east": ("column", "east", None),
    "navigation.north": ("column", "north", None),
    "navigation.speed": ("column", "speed", None),               # with heading: dead reckoning
    "navigation.heading": ("column", "heading", None),
    "navigation.array_heading": ("column", "array_heading", None),
    "navigation.position_unit": ("choice", "m", tuple(POSITION_UNITS)),
    "navigation.speed_unit": ("choice", "m/s", tuple(SPEED_UNITS)),
    "navigation.angle_unit": ("choice", "deg", tuple(ANGLE_UNITS)),
    "navigation.time_unit": ("choice", "s", tuple(TIME_UNITS)),
    "navigation.max_gap_s": ("positive", 60.0, None),
    "array.presumed": ("choice", "straight", PRESUMED),
    "array.sensors": ("columns6", SENSOR_COLUMNS, None),         # with presumed = "sensors"
    "truth.east": ("column", "true_east", None),
    "truth.north": ("column", "true_north", None),
}
SECTIONS = tuple(dict.fromkeys(k.split(".")[0] for k in SCHEMA if "." in k))


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _reason(kind: str, value, choices) -> str | None:
    """Why ``value`` is not of ``kind`` (None when it is)."""
    if kind == "choice":
        return None if value in choices else f"one of {', '.join(choices)}"
    if kind in ("positive", "column|positive") and _is_number(value):
        return None if math.isfinite(value) and value > 0 else "must be a finite number > 0"
    if kind in ("column", "column|positive") and isinstance(value, str):
        return None if value else "a column name must not be empty"
    if kind == "string" and isinstance(value, str):
        return None
    if kind == "columns6" and isinstance(value, list) and len(value) == 6 and all(
            isinstance(v, str) and v for v in value):
        return None
    expected = {"positive": "a number", "column": "a column name (a string)", "string": "a string",
                "column|positive": "a column name or a number", "columns6": "a list of six column names",
                "choice": f"one of {', '.join(choices or ())}"}[kind]
    return f"expected {expected}, got {type(value).__name__}"


def check(label: str, dotted: str, value) -> Any:
    """``value`` for header key ``dotted``, or a :class:`RecordingError` naming ``label`` and the key."""
    if dotted not in SCHEMA:
        section = dotted.split(".")[0]
        known = [k for k in SCHEMA if k.startswith(section + ".")] or [*SECTIONS, "format"]
        raise RecordingError(f"{label}: header key {dotted}: unknown key; valid keys: {', '.join(known)}")
    kind, _, choices = SCHEMA[dotted]
    reason = _reason(kind, value, choices)
    if reason:
        raise RecordingError(f"{label}: header key {dotted} = {value!r}: {reason}")
    return float(value) if kind == "positive" or (kind == "column|positive" and _is_number(value)) else value


def parse_toml(text: str, label: str, what: str = "header") -> dict:
    """A TOML document, or a one-line :class:`RecordingError` naming ``label`` and what it is."""
    try:
        return tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise RecordingError(f"{label}: the {what} is not valid TOML: {' '.join(str(exc).split())}") from None


def layer(doc: dict, label: str) -> dict[str, Any]:
    """A header document as checked values by dotted key (each refusal names ``label``)."""
    flat = {}
    for key, value in doc.items():
        if key in SECTIONS:
            if not isinstance(value, dict):
                raise RecordingError(f"{label}: header key {key} = {value!r}: expected a table [{key}]")
            for sub, item in value.items():
                flat[f"{key}.{sub}"] = check(label, f"{key}.{sub}", item)
        else:
            flat[key] = check(label, key, value)
    return flat


def override(text: str, label: str) -> tuple[str, Any]:
    """One ``KEY=VALUE`` override as (dotted key, checked value); ``label`` names the recording."""
    where = f"{label} (override {text!r})"
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key:
        raise RecordingError(f"{where}: expected KEY=VALUE with a dotted key, e.g. geometry.sensor_spacing_m=250")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # a bare word: a string
    return key, check(where, key, value)


def resolve(layers: list[tuple[str, dict]], source: str) -> tuple[dict, set[str]]:
    """The resolved header of ``layers`` ((label, flat values) in order, later ones winning) and
    the set of dotted keys some layer gave; a required key none gave is refused naming ``source``."""
    flat: dict[str, Any] = {}
    for _, values in layers:
        flat.update(values)
    header: dict[str, Any] = {section: {} for section in SECTIONS}
    for dotted, (_, default, _) in SCHEMA.items():
        value = flat.get(dotted, default)
        if value is REQUIRED:
            section, key = dotted.split(".")
            raise RecordingError(f"{source}: header key {dotted}: missing (required; {_HOW.format(section, key)})")
        if value is None:
            continue
        if "." in dotted:
            section, key = dotted.split(".")
            header[section][key] = list(value) if isinstance(value, list) else value
        else:
            header[dotted] = value
    return header, set(flat)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} to a TOML header")


def header_text(header: dict) -> str:
    """A header (nested dict: top-level keys, then one table per section) as TOML text."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in header.items() if not isinstance(v, dict)]
    for section, table in header.items():
        if isinstance(table, dict) and table:
            lines += [f"[{section}]", *(f"{k} = {_toml_value(v)}" for k, v in table.items())]
    return "\n".join(lines) + "\n"
