"""Scenario files (TOML, DESIGN section 6): load, validate, and realize cases.

A scenario fixes the geometry, sampling, noise, array perturbation, constraint settings and
a sweep. :meth:`Scenario.realize` turns one point of the sweep into a :class:`Case`: the
measured delays from the *true* (perturbed) array, and Problems over the *assumed* straight
array, one per mode: unconstrained, and each constraint setting's bounds relative to the truth
made absolute (:meth:`ConstraintSetting.problem_for`, ``problem.with_constraints(...)``).

The schema lives in two modules: :mod:`constrained_tma.scenario_schema` (the sections and the
checks of their keys) and :mod:`constrained_tma.constraint_settings` (the ``[[constraint]]``
tables); this one holds the validated :class:`Scenario`, its realizations and the loader.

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
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from . import perturbation as pert
from .constraint_settings import ConstraintSetting, parse_constraints
from .geometry import array_sensors, sample_times, starboard_normal, unit
from .measurement import measured_delays
from .problem import Problem
from .scenario_schema import SCHEMA, UNCONSTRAINED, ScenarioError, section, where

__all__ = ["Case", "ConstraintSetting", "DEFAULT_WEIGHT_STD_S", "Scenario", "ScenarioError", "TOP_LEVEL",
           "UNCONSTRAINED", "builtin_scenarios", "load_scenario"]

# Weighting std when the delays are noise-free: the paper's Monte Carlo level (DESIGN section 3).
DEFAULT_WEIGHT_STD_S = 5e-5
TOP_LEVEL = {"name", "title", "constraint", *SCHEMA}


# -- data ---------------------------------------------------------------------------------------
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
    constraints: tuple[ConstraintSetting, ...]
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
        sections = {s: section(data.get(s, {}), s, source) for s in SCHEMA}
        constraints = parse_constraints(data.get("constraint", []), source, sections["sampling"],
                                        sections["contact"])
        p = sections["perturbation"]
        if p["positional_phase"] == "trace" and sections["observer"]["speed"] == 0.0:
            raise ScenarioError(f"{where(source, 'perturbation', 'positional_phase')} = 'trace': "
                                "needs [observer] speed > 0 (p = w / S0)")
        if p["positional_phase"] != 0.0 and p["model"] != "displacement":
            raise ScenarioError(f"{where(source, 'perturbation', 'positional_phase')}: applies to the "
                                f"displacement model only, not {p['model']!r}")
        sweep = sections["sweep"]
        sweep["frequency"] = sweep["frequency"] or (p["frequency"],)
        sweep["amplitude"] = sweep["amplitude"] or (p["amplitude"],)
        if any(f < 0 for f in sweep["frequency"]):
            raise ScenarioError(f"{where(source, 'sweep', 'frequency')}: frequencies must be >= 0")
        if sweep["delay_std_s"] is not None and any(v < 0 for v in sweep["delay_std_s"]):
            raise ScenarioError(f"{where(source, 'sweep', 'delay_std_s')} = {data['sweep']['delay_std_s']!r}: "
                                "noise stds must be >= 0 (s)")
        return cls(name=name, title=data.get("title", ""), constraints=constraints, source=source, **sections)

    def to_dict(self) -> dict:
        """The scenario as a plain dict in the schema's layout (for printing and provenance)."""
        out = {"name": self.name, "title": self.title}
        for name in SCHEMA:
            out[name] = {k: (list(v) if isinstance(v, tuple) else v)
                         for k, v in getattr(self, name).items() if v is not None}
        out["constraint"] = [c.to_dict() for c in self.constraints]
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
        truth.setflags(write=False)
        modes = {UNCONSTRAINED: problem}
        for setting in self.constraints:  # problem.with_constraints(...) (+ .with_known_side())
            modes[setting.label] = setting.problem_for(problem, truth)
        return Case(problem=problem, truth=truth, modes=modes, true_sensors=true_sensors,
                    frequency=frequency, amplitude=amplitude, phase_deg=math.degrees(phase))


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
