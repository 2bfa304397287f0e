"""Scenario files (TOML, DESIGN section 6): load, validate, and realize cases.

A scenario fixes the geometry, sampling, noise, array perturbation, speed-constraint settings
and a sweep. :meth:`Scenario.realize` turns one point of the sweep into a :class:`Case`: the
measured delays from the *true* (perturbed) array, and Problems over the *assumed* straight
array, one per mode (unconstrained and each constraint setting).

The sweep grid is frequency x amplitude x noise level x run. The noise axis is optional::

    [sweep]
    delay_std_s = [1e-6, 1e-5, 5e-5]   # s; a list or one number, each >= 0 (or {start, stop, num, spacing})

Without it the sweep has one noise level, ``[noise] delay_std_s``. With it, each level replaces
``[noise] delay_std_s`` for its tasks (:meth:`Scenario.realize` ``delay_std_s=``), and the
weighting std follows the level unless ``[noise] weight_std_s`` is set (DESIGN section 3), so
the residuals of every level are in units of their own noise and a Cramer-Rao bound at any
level is the Problem's ``(J^T J)^-1``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from . import perturbation as pert
from .geometry import array_sensors, sample_times, starboard_normal, unit
from .measurement import measured_delays
from .problem import Problem

UNCONSTRAINED = "unconstrained"
# Weighting std when the delays are noise-free: the paper's Monte Carlo level (DESIGN section 3).
DEFAULT_WEIGHT_STD_S = 5e-5


class ScenarioError(ValueError):
    """A scenario file or dict that does not follow the schema; the message names file and key."""


# -- schema -------------------------------------------------------------------------------------
# key -> (kind, default, check); kind "float" accepts TOML integers, never booleans.
_REQUIRED = object()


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
    "constraint": {
        "label": ("str", None, (lambda v: v != "" and v != UNCONSTRAINED, f"must be non-empty and not {UNCONSTRAINED!r}")),
        "speed_min": ("float", _REQUIRED, (_nonneg, "must be >= 0 (a multiple of the true speed)")),
        "speed_max": ("float", _REQUIRED, (_nonneg, "must be >= 0 (a multiple of the true speed)")),
    },
    "sweep": {
        "frequency": ("grid", None, None),
        "amplitude": ("grid", None, None),
        "delay_std_s": ("grid", None, None),  # noise levels (s); default ([noise] delay_std_s,)
        "runs": ("int", 1, (lambda v: v >= 1, "must be >= 1")),
        "seed": ("int", 0, (_nonneg, "must be >= 0")),
    },
}
TOP_LEVEL = {"name", "title", *SCHEMA}


def _where(source: str, section: str | None, key: str) -> str:
    return f"{source}: [{section}] {key}" if section else f"{source}: {key}"


def _coerce(kind: str, value, where: str):
    is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind == "float" and is_number:
        if not math.isfinite(value):
            raise ScenarioError(f"{where} = {value!r}: must be finite")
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
        return _coerce("float", value, where)
    if kind == "grid":
        return _grid(value, where)
    expected = {"float": "a number", "int": "an integer", "bool": "true or false", "str": "a string",
                "float|trace": 'a number or "trace"'}.get(kind, kind)
    raise ScenarioError(f"{where} = {value!r}: expected {expected}, got {type(value).__name__}")


def _grid(value, where: str) -> tuple[float, ...]:
    """A sweep axis: a number, a list of numbers, or ``{start, stop, num, spacing}``."""
    if isinstance(value, dict):
        unknown = set(value) - {"start", "stop", "num", "spacing"}
        if unknown:
            raise ScenarioError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; "
                                "expected start, stop, num, spacing")
        for key in ("start", "stop", "num"):
            if key not in value:
                raise ScenarioError(f"{where}.{key}: missing")
        start = _coerce("float", value["start"], f"{where}.start")
        stop = _coerce("float", value["stop"], f"{where}.stop")
        num = _coerce("int", value["num"], f"{where}.num")
        spacing = _coerce("str", value.get("spacing", "linear"), f"{where}.spacing")
        if num < 1:
            raise ScenarioError(f"{where}.num = {num!r}: must be >= 1")
        if spacing == "log":
            if start <= 0 or stop <= 0:
                raise ScenarioError(f"{where}: log spacing needs start and stop > 0, got {start!r}, {stop!r}")
            return tuple(float(v) for v in np.geomspace(start, stop, num))
        if spacing == "linear":
            return tuple(float(v) for v in np.linspace(start, stop, num))
        raise ScenarioError(f"{where}.spacing = {spacing!r}: must be 'log' or 'linear'")
    values = value if isinstance(value, list) else [value]
    if not values:
        raise ScenarioError(f"{where} = []: needs at least one value")
    return tuple(_coerce("float", v, f"{where}[{i}]") for i, v in enumerate(values))


def _section(raw, name: str, source: str) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise ScenarioError(f"{source}: [{name}] must be a table, got {type(raw).__name__}")
    unknown = sorted(set(raw) - set(SCHEMA[name]))
    if unknown:
        raise ScenarioError(f"{_where(source, name, unknown[0])}: unknown key; valid keys: "
                            f"{', '.join(SCHEMA[name])}")
    out = {}
    for key, (kind, default, check) in SCHEMA[name].items():
        where = _where(source, name, key)
        if key not in raw:
            if default is _REQUIRED:
                raise ScenarioError(f"{where}: missing")
            out[key] = default
            continue
        value = _coerce(kind, raw[key], where)
        if check is not None:
            ok, reason = check
            if not ok(value):
                raise ScenarioError(f"{where} = {raw[key]!r}: {reason}")
        out[key] = value
    return out


# -- data ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Constraint:
    """A speed-bound setting, as multiples of the true contact speed."""

    label: str
    speed_min: float
    speed_max: float


@dataclass(frozen=True, eq=False)
class Case:
    """One realization: the unconstrained Problem, the true state, and one Problem per mode."""

    problem: Problem
    truth: np.ndarray
    modes: dict[str, Problem]
    true_sensors: np.ndarray
    frequency: float
    amplitude: float
    phase_deg: float


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; every field once, with its unit (DESIGN section 6)."""

    name: str
    title: str
    geometry: dict
    observer: dict
    contact: dict
    sampling: dict
    noise: dict
    perturbation: dict
    constraints: tuple[Constraint, ...]
    sweep: dict
    source: str = field(default="<dict>", compare=False)

    # -- construction ----------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict, source: str = "<dict>") -> "Scenario":
        """Validate ``data`` (the TOML schema as a dict); errors name ``source`` and the key."""
        if not isinstance(data, dict):
            raise ScenarioError(f"{source}: a scenario must be a table, got {type(data).__name__}")
        unknown = sorted(set(data) - TOP_LEVEL)
        if unknown:
            raise ScenarioError(f"{source}: {unknown[0]}: unknown key; valid keys: {', '.join(sorted(TOP_LEVEL))}")
        for key in ("name", "title"):
            if key in data and not isinstance(data[key], str):
                raise ScenarioError(f"{source}: {key} = {data[key]!r}: expected a string")
        name = data.get("name") or (Path(source).stem if source != "<dict>" else "scenario")
        sections = {s: _section(data.get(s, {}), s, source) for s in SCHEMA if s not in ("constraint",)}
        constraints = _constraints(data.get("constraint", []), source)
        p = sections["perturbation"]
        if p["positional_phase"] == "trace" and sections["observer"]["speed"] == 0.0:
            raise ScenarioError(f"{_where(source, 'perturbation', 'positional_phase')} = 'trace': "
                                "needs [observer] speed > 0 (p = w / S0)")
        if p["positional_phase"] != 0.0 and p["model"] != "displacement":
            raise ScenarioError(f"{_where(source, 'perturbation', 'positional_phase')}: applies to the "
                                f"displacement model only, not {p['model']!r}")
        sweep = sections["sweep"]
        sweep["frequency"] = sweep["frequency"] or (p["frequency"],)
        sweep["amplitude"] = sweep["amplitude"] or (p["amplitude"],)
        if any(f < 0 for f in sweep["frequency"]):
            raise ScenarioError(f"{_where(source, 'sweep', 'frequency')}: frequencies must be >= 0")
        if sweep["delay_std_s"] is not None and any(v < 0 for v in sweep["delay_std_s"]):
            raise ScenarioError(f"{_where(source, 'sweep', 'delay_std_s')} = {data['sweep']['delay_std_s']!r}: "
                                "noise stds must be >= 0 (s)")
        return cls(name=name, title=data.get("title", ""), constraints=constraints, source=source, **sections)

    def to_dict(self) -> dict:
        """The scenario as a plain dict in the schema's layout (for printing and provenance)."""
        out = {"name": self.name, "title": self.title}
        for section in SCHEMA:
            if section == "constraint":
                out["constraint"] = [asdict(c) for c in self.constraints]
            else:
                out[section] = {k: (list(v) if isinstance(v, tuple) else v)
                                for k, v in getattr(self, section).items() if v is not None}
        return out

    # -- derived quantities ----------------------------------------------------------------
    @property
    def sound_speed(self) -> float:
        """c in L/s."""
        return self.geometry["sound_speed_mps"] / self.geometry["sensor_spacing_m"]

    @property
    def window_s(self) -> float:
        """Observation window N T in s."""
        return self.sampling["samples"] * self.sampling["interval_s"]

    @property
    def weight_std_s(self) -> float:
        """Weighting std at the ``[noise] delay_std_s`` level (:meth:`weight_std_for`)."""
        return self.weight_std_for(self.noise["delay_std_s"])

    def weight_std_for(self, delay_std_s: float) -> float:
        """Weighting std at noise level ``delay_std_s``: ``[noise] weight_std_s`` if set, else the
        level itself, else (noise-free) 5e-5 s (DESIGN section 3)."""
        return self.noise["weight_std_s"] or float(delay_std_s) or DEFAULT_WEIGHT_STD_S

    @property
    def mode_names(self) -> list[str]:
        return [UNCONSTRAINED, *(c.label for c in self.constraints)]

    @property
    def frequencies(self) -> tuple[float, ...]:
        return self.sweep["frequency"]

    @property
    def amplitudes(self) -> tuple[float, ...]:
        return self.sweep["amplitude"]

    @property
    def delay_stds(self) -> tuple[float, ...]:
        """The sweep's noise levels (s): ``[sweep] delay_std_s``, default ``([noise] delay_std_s,)``."""
        return self.sweep["delay_std_s"] or (self.noise["delay_std_s"],)

    def truth(self) -> np.ndarray:
        """True state ``[r_x(0), r_y(0), v_x, v_y]``: range and bearing from the middle sensor at t = 0."""
        middle = self._assumed_sensors()[0, 1]
        c = self.contact
        position = middle + c["range"] * unit(c["bearing_deg"])
        return np.concatenate([position, c["speed"] * unit(c["course_deg"])])

    def side(self) -> int:
        """+1 if the contact is to starboard of the array at t = 0, -1 if to port."""
        lateral = (self.contact["range"] * unit(self.contact["bearing_deg"])) @ starboard_normal(
            self.observer["heading_deg"])
        return 1 if lateral >= 0.0 else -1

    def _times(self) -> np.ndarray:
        return sample_times(self.sampling["samples"], self.sampling["interval_s"])

    def _assumed_sensors(self) -> np.ndarray:
        o = self.observer
        return array_sensors(self._times(), o["speed"], o["heading_deg"])

    def lateral(self, frequency: float, amplitude: float, phase: float) -> np.ndarray:
        """True lateral sensor displacements (N, 3) in L for one sweep point; phase in rad."""
        times = self._times()
        p = self.perturbation
        omega = pert.angular_frequency(frequency, self.window_s)
        if p["model"] == "none":
            return pert.straight(times)
        if p["model"] == "distortion":
            return pert.distortion(times, amplitude, omega, phase)
        if p["model"] == "rotation":
            return pert.rotation(times, amplitude, omega, phase)
        positional = omega / self.observer["speed"] if p["positional_phase"] == "trace" else p["positional_phase"]
        return pert.displacement(times, amplitude, omega, phase, positional)

    # -- realization -----------------------------------------------------------------------
    def realize(self, frequency: float | None = None, amplitude: float | None = None, seed=0,
                delay_std_s: float | None = None) -> Case:
        """One case of the sweep: measured delays and a Problem per mode.

        ``seed`` (int, SeedSequence or Generator) feeds ``numpy.random.default_rng``; the
        random phase (if ``random_phase``) is drawn first, then the delay noise, so every
        mode of a run shares one realization. ``delay_std_s`` (s, >= 0) overrides ``[noise]
        delay_std_s``; the Problem's ``sigma`` is then :meth:`weight_std_for` that level. One
        seed gives the same standard-normal draws at every level, scaled by the level.
        """
        frequency = self.perturbation["frequency"] if frequency is None else float(frequency)
        amplitude = self.perturbation["amplitude"] if amplitude is None else float(amplitude)
        delay_std_s = self.noise["delay_std_s"] if delay_std_s is None else float(delay_std_s)
        if not (math.isfinite(delay_std_s) and delay_std_s >= 0.0):
            raise ValueError(f"delay_std_s must be a finite number >= 0 (s), got {delay_std_s!r}")
        rng = np.random.default_rng(seed)
        if self.perturbation["random_phase"]:
            phase = float(rng.uniform(0.0, 2.0 * np.pi))
        else:
            phase = math.radians(self.perturbation["phase_deg"])
        times = self._times()
        o = self.observer
        true_sensors = array_sensors(times, o["speed"], o["heading_deg"], self.lateral(frequency, amplitude, phase))
        truth = self.truth()
        positions = truth[None, :2] + times[:, None] * truth[None, 2:]
        tau = measured_delays(true_sensors, positions, self.sound_speed, delay_std_s, rng)
        problem = Problem(times=times, delays=tau, sensors=self._assumed_sensors(),
                          sigma=self.weight_std_for(delay_std_s),
                          sound_speed=self.sound_speed, side=self.side())
        speed = self.contact["speed"]
        modes = {UNCONSTRAINED: problem}
        for c in self.constraints:
            modes[c.label] = problem.with_speed_bounds(c.speed_min * speed, c.speed_max * speed)
        truth.setflags(write=False)
        return Case(problem=problem, truth=truth, modes=modes, true_sensors=true_sensors,
                    frequency=frequency, amplitude=amplitude, phase_deg=math.degrees(phase))


def _constraints(raw, source: str) -> tuple[Constraint, ...]:
    tables = [raw] if isinstance(raw, dict) else raw
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise ScenarioError(f"{source}: [constraint] must be a table or an array of tables ([[constraint]])")
    out = []
    for i, table in enumerate(tables):
        where = source if len(tables) == 1 else f"{source} (constraint #{i + 1})"
        values = _section(table, "constraint", where)
        if values["label"] is None:
            if len(tables) > 1:
                raise ScenarioError(f"{_where(where, 'constraint', 'label')}: missing (needed when there are "
                                    "several constraint settings)")
            values["label"] = "constrained"
        if values["speed_min"] > values["speed_max"]:
            raise ScenarioError(f"{_where(where, 'constraint', 'speed_min')} = {values['speed_min']!r}: "
                                f"S_min > S_max = {values['speed_max']!r}")
        out.append(Constraint(**values))
    labels = [c.label for c in out]
    if len(set(labels)) != len(labels):
        raise ScenarioError(f"{source}: [constraint] label: duplicate labels {labels}")
    return tuple(out)


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped in ``constrained_tma.scenarios``."""
    files = resources.files("constrained_tma.scenarios").iterdir()
    return sorted(f.name[:-5] for f in files if f.name.endswith(".toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name (``"fig6"``) or a TOML file by path."""
    text_path = str(name_or_path)
    path = Path(text_path)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ScenarioError(f"{text_path}: no such scenario file")
        source, text = str(path), path.read_text()
    else:
        entry = resources.files("constrained_tma.scenarios") / f"{text_path}.toml"
        if not entry.is_file():
            raise ScenarioError(f"unknown scenario {text_path!r}: not a file, and not a built-in "
                                f"({', '.join(builtin_scenarios())})")
        source, text = f"{text_path}.toml", entry.read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: malformed TOML: {exc}") from None
    return Scenario.from_dict(data, source=source)
