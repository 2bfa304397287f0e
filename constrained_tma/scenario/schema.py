"""The scenario schema (DESIGN section 6): sections, keys, kinds, defaults, and their checks.

Every refusal is a :class:`ScenarioError` whose message names the file (or ``<dict>``), the
table and the key, with the value: ``fig6.toml: [sampling] samples = 2: must be >= 3``. The
``[[constraint]]`` tables have a schema of their own (:mod:`constrained_tma.scenario.constraint_settings`).

Maneuvers and presumed arrays (DESIGN section 3.1)
    ``[observer] legs`` is a list of tables ``{ start_s, heading_deg, turn_rate_deg_s = 1.0,
    turn = "port" | "starboard" }`` (:class:`~constrained_tma.model.observer.Leg`), in time order,
    each starting after the previous turn has ended and before the end of the window N T
    (a leg may start before t = 0: the turn is then under way at the first sample); headings
    finite, rates finite and > 0; legs need ``[observer] speed > 0`` (the true array follows
    the tow path). ``[estimator] array`` is one presumption or a list of them
    (:data:`PRESUMPTIONS`); ``[estimator.perturbation]`` (the keys of ``[perturbation]``, a
    fixed phase) is the shape of the ``"perturbed"`` presumption. ``[sweep] turn_deg`` is the
    signed heading change of the first leg (deg, > 0 to starboard): a sweep axis (see
    :mod:`constrained_tma.scenario.scenario`). :func:`maneuver_checks` holds the checks across sections.

Size limits (checked before anything of that size is built)
    A sweep has ``tasks = frequencies x amplitudes x noise levels x turns x runs``; at most
    :data:`MAX_TASKS` (1e6) unless ``[sweep] max_tasks`` raises the limit, and no grid axis
    ``{start, stop, num}`` has more points than that limit. ``[sampling] samples`` is at most
    :data:`MAX_SAMPLES` (1e5) unless ``[sampling] max_samples`` raises it. The limits keep a typo
    (``runs = 1000000000``) from running for minutes into a ``MemoryError``; raising them is the
    explicit statement that the size is meant. :func:`size_checks` holds them.

Degenerate geometry (:mod:`constrained_tma.scenario.geometry_checks`)
    The contact's track is checked against the observer and the array at every sample.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..model import perturbation as pert
from ..model.observer import Leg
from ..model.starts import starts_reason

__all__ = ["LEG_KEYS", "MAX_SAMPLES", "MAX_TASKS", "PRESUMPTIONS", "REQUIRED", "SCHEMA", "ScenarioError",
           "UNCONSTRAINED", "coerce", "estimator_section", "grid", "legs", "maneuver_checks", "section",
           "size_checks", "where"]

UNCONSTRAINED = "unconstrained"
# The estimator's presumed arrays (DESIGN 3.1): the paper's collinear array along the current
# heading, the unperturbed tow path, the true sensors (an oracle), the tow path with the shape
# of [estimator.perturbation].
PRESUMPTIONS = ("straight", "tow-path", "true", "perturbed")
LEG_KEYS = ("start_s", "heading_deg", "turn_rate_deg_s", "turn")
DRAWS = ("per-run", "per-point")   # [sweep] draws (docs/scenarios.md)
# Default size limits (module docstring); [sweep] max_tasks and [sampling] max_samples raise them.
MAX_TASKS = 1_000_000
MAX_SAMPLES = 100_000


class ScenarioError(ValueError):
    """A scenario file or dict that does not follow the schema; the message names file and key."""


# key -> (kind, default, check); kind "float" accepts TOML integers, never booleans.
REQUIRED = object()
INT64 = (-(2**63), 2**63 - 1)  # the range of every integer key (scenario/limits.py)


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
        "legs": ("legs", (), None),  # after the initial heading; module docstring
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
        "max_samples": ("int", None, (lambda v: v >= 3, "must be >= 3")),  # default MAX_SAMPLES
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
        "turn_deg": ("grid", None, None),  # first leg's heading change (deg); default: the leg's own
        "runs": ("int", 1, (lambda v: v >= 1, "must be >= 1")),
        "seed": ("int", 0, (_nonneg, "must be >= 0")),
        # Monte Carlo draws: "per-run" (every grid point of a run shares them) or "per-point"
        "draws": ("str", "per-run", (lambda v: v in DRAWS, f"must be one of {', '.join(DRAWS)}")),
        "max_tasks": ("int", None, (lambda v: v >= 1, "must be >= 1")),  # default MAX_TASKS
    },
}


def where(source: str, section: str | None, key: str) -> str:
    """``source: [section] key``: how a message names a key."""
    return f"{source}: [{section}] {key}" if section else f"{source}: {key}"


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def coerce(kind: str, value, at: str, limit: int = MAX_TASKS):
    """``value`` as ``kind`` ("float", "int", "bool", "str", "float|trace", "grid"), or a
    :class:`ScenarioError` naming ``at``; ``limit``: the most points of a grid."""
    if kind == "float" and is_number(value):
        if not math.isfinite(value):
            raise ScenarioError(f"{at} = {value!r}: must be finite")
        return float(value)
    if kind == "int" and isinstance(value, int) and not isinstance(value, bool):
        if not INT64[0] <= value <= INT64[1]:
            raise ScenarioError(f"{at} = {value!r}: must fit a 64-bit integer (|value| < 2^63): the sweep "
                                "tables store it as int64")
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
        return grid(value, at, limit)
    if kind == "legs":
        return legs(value, at)
    expected = {"float": "a number", "int": "an integer", "bool": "true or false", "str": "a string",
                "float|trace": 'a number or "trace"'}.get(kind, kind)
    raise ScenarioError(f"{at} = {value!r}: expected {expected}, got {type(value).__name__}")


def grid(value, at: str, limit: int = MAX_TASKS) -> tuple[float, ...]:
    """A sweep axis: a number, a list of numbers, or ``{start, stop, num, spacing}`` with
    ``1 <= num <= limit`` (checked before the grid is built)."""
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
        if num > limit:
            raise ScenarioError(f"{at}.num = {num!r}: more grid points than the task limit {limit:g} "
                                "(raise it with [sweep] max_tasks)")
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


def section(raw, name: str, source: str, table: str | None = None) -> dict[str, Any]:
    """The keys of section ``name`` of ``SCHEMA`` from ``raw``: checked, defaults filled in.
    ``table`` names the table in messages when it is not ``[name]`` (``estimator.perturbation``)."""
    table = table or name
    if not isinstance(raw, dict):
        raise ScenarioError(f"{source}: [{table}] must be a table, got {type(raw).__name__}")
    unknown = sorted(set(raw) - set(SCHEMA[name]))
    if unknown:
        raise ScenarioError(f"{where(source, table, unknown[0])}: unknown key; valid keys: "
                            f"{', '.join(SCHEMA[name])}")
    limit = raw.get("max_tasks") if name == "sweep" else None
    limit = limit if isinstance(limit, int) and not isinstance(limit, bool) and limit >= 1 else MAX_TASKS
    out = {}
    for key, (kind, default, check) in SCHEMA[name].items():
        at = where(source, table, key)
        if key not in raw:
            if default is REQUIRED:
                raise ScenarioError(f"{at}: missing")
            out[key] = default
            continue
        value = coerce(kind, raw[key], at, limit)
        if check is not None:
            ok, reason = check
            if not ok(value):
                raise ScenarioError(f"{at} = {raw[key]!r}: {reason}")
        out[key] = value
    return out


# -- maneuvers and presumed arrays (DESIGN section 3.1) ----------------------------------------------
def legs(value, at: str) -> tuple[dict, ...]:
    """``[observer] legs``: a list of tables with :data:`LEG_KEYS` (``start_s`` and ``heading_deg``
    required), each checked on its own; the order and the window are :func:`maneuver_checks`'."""
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ScenarioError(f"{at} = {value!r}: expected a list of tables "
                            "[{ start_s = ..., heading_deg = ... }, ...]")
    out = []
    for i, table in enumerate(value):
        here = f"{at}[{i}]"
        unknown = sorted(set(table) - set(LEG_KEYS))
        if unknown:
            raise ScenarioError(f"{here}.{unknown[0]}: unknown key; valid keys: {', '.join(LEG_KEYS)}")
        leg = {}
        for key in ("start_s", "heading_deg"):
            if key not in table:
                raise ScenarioError(f"{here}.{key}: missing")
            leg[key] = coerce("float", table[key], f"{here}.{key}")
        leg["turn_rate_deg_s"] = coerce("float", table.get("turn_rate_deg_s", 1.0), f"{here}.turn_rate_deg_s")
        if not leg["turn_rate_deg_s"] > 0.0:
            raise ScenarioError(f"{here}.turn_rate_deg_s = {table['turn_rate_deg_s']!r}: must be > 0 (deg/s)")
        if "turn" in table:
            if table["turn"] not in ("port", "starboard"):
                raise ScenarioError(f"{here}.turn = {table['turn']!r}: must be 'port' or 'starboard' "
                                    "(omit it for the shorter way round)")
            leg["turn"] = table["turn"]
        out.append(leg)
    return tuple(out)


def estimator_section(raw, source: str) -> dict[str, Any]:
    """``[estimator]``: ``array`` (a name of :data:`PRESUMPTIONS` or a list of distinct ones;
    default ``"perturbed"`` with a ``[estimator.perturbation]`` table, else ``"straight"``) and
    ``perturbation`` (None, or the keys of ``[perturbation]`` with defaults, a fixed phase) and
    ``starts`` (how many starts each solve takes, :mod:`constrained_tma.model.starts`; default 1)."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"{source}: [estimator] must be a table, got {type(raw).__name__}")
    unknown = sorted(set(raw) - {"array", "perturbation", "starts"})
    if unknown:
        raise ScenarioError(f"{where(source, 'estimator', unknown[0])}: unknown key; valid keys: array, "
                            "perturbation, starts")
    starts = raw.get("starts", 1)
    reason = starts_reason(starts)
    if reason:
        raise ScenarioError(f"{where(source, 'estimator', 'starts')} = {starts!r}: {reason}")
    shape = None
    if "perturbation" in raw:
        shape = section(raw["perturbation"], "perturbation", source, table="estimator.perturbation")
        if shape["random_phase"]:
            raise ScenarioError(f"{where(source, 'estimator.perturbation', 'random_phase')} = true: a presumed "
                                "shape has a fixed phase (phase_deg)")
        if shape["positional_phase"] != 0.0 and shape["model"] != "displacement":
            raise ScenarioError(f"{where(source, 'estimator.perturbation', 'positional_phase')}: applies to the "
                                f"displacement model only, not {shape['model']!r}")
    at = where(source, "estimator", "array")
    value = raw.get("array", "perturbed" if shape is not None else "straight")
    names = value if isinstance(value, list) else [value]
    if not names or not all(isinstance(n, str) for n in names):
        raise ScenarioError(f"{at} = {value!r}: expected one of {', '.join(PRESUMPTIONS)} or a list of them")
    for name in names:
        if name not in PRESUMPTIONS:
            raise ScenarioError(f"{at} = {value!r}: {name!r} is not one of {', '.join(PRESUMPTIONS)}")
    if len(set(names)) != len(names):
        raise ScenarioError(f"{at} = {value!r}: a presumption is listed twice")
    if ("perturbed" in names) != (shape is not None):
        raise ScenarioError(f"{at} = {value!r}: " + ("'perturbed' needs a [estimator.perturbation] table"
                                                      if shape is None else
                                                      "[estimator.perturbation] is the shape of 'perturbed', "
                                                      "which the list leaves out"))
    return {"array": tuple(names), "perturbation": shape, "starts": int(starts)}


def maneuver_checks(sections: dict, estimator: dict, source: str) -> None:
    """The checks across sections: legs in time order, each after the previous turn and before
    the end of the window, for every ``[sweep] turn_deg``; the tow path needs S0 > 0."""
    observer, sampling, sweep = sections["observer"], sections["sampling"], sections["sweep"]
    legs_, speed = observer["legs"], observer["speed"]
    at = where(source, "observer", "legs")
    if legs_ and speed == 0.0:
        raise ScenarioError(f"{at}: needs [observer] speed > 0 (the array follows the tow path)")
    towed = [n for n in estimator["array"] if n in ("tow-path", "perturbed")]
    if towed and speed == 0.0:
        raise ScenarioError(f"{where(source, 'estimator', 'array')} = {towed[0]!r}: a tow-path array needs "
                            "[observer] speed > 0")
    shape = estimator["perturbation"]
    if shape is not None and shape["positional_phase"] == "trace" and speed == 0.0:
        raise ScenarioError(f"{where(source, 'estimator.perturbation', 'positional_phase')} = 'trace': "
                            "needs [observer] speed > 0 (p = w / S0)")
    window = sampling["samples"] * sampling["interval_s"]
    for i, leg in enumerate(legs_):
        if leg["start_s"] >= window:
            raise ScenarioError(f"{at}[{i}].start_s = {leg['start_s']!r}: must be before the end of the window "
                                f"N T = {window:g} s")
    turns = sweep["turn_deg"]
    if turns is not None:
        if not legs_:
            raise ScenarioError(f"{where(source, 'sweep', 'turn_deg')}: applies to the first of [observer] legs, "
                                "and there are none")
        for value in turns:
            if not abs(value) < 360.0:
                raise ScenarioError(f"{where(source, 'sweep', 'turn_deg')}: {value!r}: must be less than 360 deg "
                                    "either way")
    for change in (turns or (None,)):
        built = [Leg(**leg) for leg in legs_]
        if built and change is not None:
            built[0] = Leg(**{**legs_[0], "change_deg": change})
        heading, end = observer["heading_deg"], -math.inf
        for i, leg in enumerate(built):
            if leg.start_s < end:
                also = "" if change is None else f" (with [sweep] turn_deg = {change!r})"
                raise ScenarioError(f"{at}[{i}].start_s = {leg.start_s!r}: before the previous turn ends at "
                                    f"{end:g} s{also}; legs go in time order, one turn at a time")
            end = leg.start_s + leg.duration_s(heading)
            heading += leg.change_from(heading)


def size_checks(sections: dict, source: str) -> None:
    """The size limits (module docstring): samples, then the number of tasks of the sweep."""
    sampling, sweep = sections["sampling"], sections["sweep"]
    most = sampling["max_samples"] or MAX_SAMPLES
    if sampling["samples"] > most:
        raise ScenarioError(f"{where(source, 'sampling', 'samples')} = {sampling['samples']!r}: more than the limit "
                            f"of {most:g} samples (raise it with [sampling] max_samples)")
    axes = {"frequencies": sweep["frequency"], "amplitudes": sweep["amplitude"],
            "noise levels": sweep["delay_std_s"] or (None,), "turns": sweep["turn_deg"] or (None,)}
    tasks = math.prod(len(v) for v in axes.values()) * sweep["runs"]
    most = sweep["max_tasks"] or MAX_TASKS
    if tasks > most:
        sizes = " x ".join(f"{len(v)} {k}" for k, v in axes.items()) + f" x {sweep['runs']} runs"
        raise ScenarioError(f"{where(source, 'sweep', 'runs')} = {sweep['runs']!r}: the sweep has {tasks:g} tasks "
                            f"({sizes}), more than the limit of {most:g} (raise it with [sweep] max_tasks)")
