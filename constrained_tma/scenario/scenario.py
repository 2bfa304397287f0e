"""Scenarios (TOML, DESIGN section 6): the validated scenario and its realized cases.

A scenario fixes the geometry, sampling, noise, array perturbation, constraint settings and
a sweep. :meth:`Scenario.realize` turns one point of the sweep into a :class:`Case`: the
measured delays from the *true* (perturbed) array, and Problems over the *assumed* straight
array, one per mode: unconstrained, and each constraint setting's bounds relative to the truth
made absolute (:meth:`ConstraintSetting.problem_for`, ``problem.with_constraints(...)``).

The schema lives in two modules: :mod:`constrained_tma.scenario.schema` (the sections and the
checks of their keys) and :mod:`constrained_tma.scenario.constraint_settings` (the ``[[constraint]]``
tables), and :mod:`constrained_tma.scenario.loader` reads the files; this one holds the validated
:class:`Scenario` and its realizations.

The sweep grid is frequency x amplitude x noise level x run. The noise axis is optional::

    [sweep]
    delay_std_s = [1e-6, 1e-5, 5e-5]   # s; a list or one number, each >= 0 (or {start, stop, num, spacing})

Without it the sweep has one noise level, ``[noise] delay_std_s``. With it, each level replaces
``[noise] delay_std_s`` for its tasks (:meth:`Scenario.realize` ``delay_std_s=``), and the
weighting std follows the level unless ``[noise] weight_std_s`` is set (DESIGN section 3), so
the residuals of every level are in units of their own noise and a Cramer-Rao bound at any
level is the Problem's ``(J^T J)^-1``.

Maneuvers and presumed arrays (DESIGN section 3.1)
    With ``[observer] legs`` the observer turns (:class:`~constrained_tma.model.observer.Track`) and
    the true array follows its tow path, ``o(t - i L / S0)`` plus the perturbation along the
    current heading's starboard normal; without legs the true array is eq. (2.4) as before.
    The Problems' sensors are the *presumed* array, ``[estimator] array``: ``"straight"``
    (default: ``o(t) - i L unit(C(t))``), ``"tow-path"``, ``"true"`` (an oracle) or
    ``"perturbed"`` (the tow path with the fixed shape of ``[estimator.perturbation]``). The
    initial fix and the known side (:meth:`Scenario.side`) come from the presumed array at
    t = 0; the true state is placed by range and bearing from the middle sensor of the first
    presumption at t = 0.

    A list of presumptions, ``array = ["straight", "tow-path"]``, multiplies the modes: the
    first keeps the plain mode names (``unconstrained``, each ``[[constraint]]`` label), each
    further one adds ``"<label>, <presumption>"`` (``"unconstrained, tow-path"``); all modes of
    a run share the delays. :attr:`Scenario.mode_arrays` maps a mode to (label, presumption).

    The turn axis::

        [sweep]
        turn_deg = [0.0, 10.0, 30.0, 90.0]   # deg, > 0 to starboard; or {start, stop, num, spacing}

    sets the signed heading change of the first leg (its ``heading_deg`` and ``turn`` are then
    the default only): :meth:`Scenario.realize` ``turn_deg=``, :attr:`Scenario.turns` (default:
    the first leg's own change, or 0 without legs). It is a sweep axis and belongs in the task
    key beside the frequency; :meth:`Scenario.at_turn` gives the scenario at one turn.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..model import perturbation as pert
from ..model.geometry import array_frame, array_sensors, sample_times, unit
from ..model.measurement import measured_delays
from ..model.observer import Leg, Track
from ..model.problem import Problem
from ..model.starts import starts_reason
from .constraint_settings import ConstraintSetting, parse_constraints
from .geometry_checks import geometry_checks
from .limits import angle_checks, frequency_checks, noise_checks, realization_checks, sound_speed_check
from .schema import (PRESUMPTIONS, SCHEMA, UNCONSTRAINED, ScenarioError, estimator_section, maneuver_checks, section,
                     size_checks, where)

__all__ = ["Case", "ConstraintSetting", "DEFAULT_WEIGHT_STD_S", "PRESUMPTIONS", "Scenario", "ScenarioError",
           "TOP_LEVEL", "UNCONSTRAINED"]

# Weighting std when the delays are noise-free: the paper's Monte Carlo level (DESIGN section 3).
DEFAULT_WEIGHT_STD_S = 5e-5
TOP_LEVEL = {"name", "title", "constraint", "estimator", *SCHEMA}
_STRAIGHT_ESTIMATOR = {"array": ("straight",), "perturbation": None, "starts": 1}


# -- data ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Case:
    """One realization: the unconstrained Problem (first presumption), the true state, and one
    Problem per mode; ``turn_deg`` is the first leg's heading change (0 without legs)."""

    problem: Problem
    truth: np.ndarray
    modes: dict[str, Problem]
    true_sensors: np.ndarray
    frequency: float
    amplitude: float
    phase_deg: float
    turn_deg: float = 0.0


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
    estimator: dict = field(default_factory=lambda: dict(_STRAIGHT_ESTIMATOR))
    source: str = field(default="<dict>", compare=False)

    # -- construction ----------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict, source: str = "<dict>") -> "Scenario":
        """Validate ``data`` (the TOML schema as a dict), its sizes (:func:`.schema.size_checks`)
        and geometry (:mod:`.geometry_checks`); errors name ``source`` and the key."""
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
        size_checks(sections, source)
        raw_sweep = data.get("sweep", {}) if isinstance(data.get("sweep", {}), dict) else {}
        from_sweep = {key: key in raw_sweep for key in ("frequency", "amplitude")}
        frequency_checks(sweep["frequency"], sections["sampling"]["samples"],
                         where(source, "sweep" if from_sweep["frequency"] else "perturbation", "frequency"))
        frequency_checks((p["frequency"],), sections["sampling"]["samples"], where(source, "perturbation", "frequency"))
        sound_speed_check(sections["geometry"], source)
        noise_checks(sections, source)
        estimator = estimator_section(data.get("estimator", {}), source)
        if estimator["perturbation"]:
            frequency_checks((estimator["perturbation"]["frequency"],), sections["sampling"]["samples"],
                             where(source, "estimator.perturbation", "frequency"))
        angle_checks(sections, source, estimator)
        maneuver_checks(sections, estimator, source)
        scenario = cls(name=name, title=data.get("title", ""), constraints=constraints, source=source,
                       estimator=estimator, **sections)
        labels = [c.label for c in constraints]
        further = {f"{label}, {array}" for array in estimator["array"][1:] for label in [UNCONSTRAINED, *labels]}
        clash = sorted(set(labels) & further)
        if clash:
            raise ScenarioError(f"{source}: [constraint] label = {clash[0]!r}: the name of a mode of another "
                                "presumed array ([estimator] array)")
        geometry_checks(scenario)
        realization_checks(scenario, where(source, "sweep" if from_sweep["amplitude"] else "perturbation", "amplitude"))
        return scenario

    def with_starts(self, count: int) -> "Scenario":
        """This scenario with ``[estimator] starts = count`` (``ScenarioError`` for a bad count)."""
        reason = starts_reason(count)
        if reason:
            raise ScenarioError(f"{self.source}: [estimator] starts = {count!r}: {reason}")
        return dataclasses.replace(self, estimator={**self.estimator, "starts": int(count)})

    def to_dict(self) -> dict:
        """The scenario as a plain dict in the schema's layout (for printing and provenance)."""
        out = {"name": self.name, "title": self.title}
        for name in SCHEMA:
            out[name] = {k: (list(v) if isinstance(v, tuple) else v)
                         for k, v in getattr(self, name).items() if v is not None}
        out["constraint"] = [c.to_dict() for c in self.constraints]
        array = self.estimator["array"]
        if array != ("straight",) or self.estimator["perturbation"] is not None:
            out["estimator"] = {"array": array[0] if len(array) == 1 else list(array)}
            if self.estimator["perturbation"] is not None:
                out["estimator"]["perturbation"] = dict(self.estimator["perturbation"])
        if self.estimator.get("starts", 1) != 1:
            out.setdefault("estimator", {})["starts"] = self.estimator["starts"]
        if not self.observer["legs"]:
            out["observer"].pop("legs")
        else:
            out["observer"]["legs"] = [dict(leg) for leg in self.observer["legs"]]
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
    def arrays(self) -> tuple[str, ...]:
        """The presumed arrays of ``[estimator] array``, first the one of the plain mode names."""
        return self.estimator["array"]

    @property
    def mode_arrays(self) -> dict[str, tuple[str, str]]:
        """Mode name -> (constraint label or ``unconstrained``, presumed array), in mode order."""
        labels = [UNCONSTRAINED, *(c.label for c in self.constraints)]
        return {(label if i == 0 else f"{label}, {array}"): (label, array)
                for i, array in enumerate(self.arrays) for label in labels}

    @property
    def mode_names(self) -> list[str]:
        return list(self.mode_arrays)

    @property
    def turns(self) -> tuple[float, ...]:
        """The sweep's first-leg heading changes (deg, > 0 starboard): ``[sweep] turn_deg``, default
        the first leg's own change, or ``(0.0,)`` without legs."""
        if self.sweep["turn_deg"]:
            return self.sweep["turn_deg"]
        legs = self.observer["legs"]
        return (Leg(**legs[0]).change_from(self.observer["heading_deg"]) if legs else 0.0,)

    def at_turn(self, turn_deg: float) -> "Scenario":
        """This scenario at one turn: the first leg turned through ``turn_deg`` (deg, > 0
        starboard), the ``[sweep] turn_deg`` axis removed (a sweep without the turn in its key)."""
        data = self.to_dict()
        legs = data["observer"].get("legs")
        if not legs:
            raise ValueError(f"scenario {self.name!r} has no [observer] legs to turn")
        legs[0] = {k: v for k, v in legs[0].items() if k != "turn"}
        legs[0]["heading_deg"] = self.observer["heading_deg"] + float(turn_deg)
        if turn_deg != 0.0:  # the sign says which way, whatever the size
            legs[0]["turn"] = "starboard" if turn_deg > 0.0 else "port"
        data["sweep"].pop("turn_deg", None)
        return Scenario.from_dict(data, source=self.source)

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

    def truth(self, turn_deg: float | None = None) -> np.ndarray:
        """True state ``[r_x(0), r_y(0), v_x, v_y]``: range and bearing from the middle sensor of
        the (first) presumed array at t = 0 (for ``"true"``: of the unperturbed true array)."""
        middle = self.presumed_sensors(self.arrays[0], turn_deg)[0, 1]
        c = self.contact
        position = middle + c["range"] * unit(c["bearing_deg"])
        return np.concatenate([position, c["speed"] * unit(c["course_deg"])])

    def side(self, turn_deg: float | None = None, array: str | None = None, sensors=None) -> int:
        """+1 if the contact is to starboard of the presumed array's axis at t = 0 (``array``,
        default the first presumption; or the given ``sensors``), -1 if to port."""
        sensors = self.presumed_sensors(array or self.arrays[0], turn_deg) if sensors is None else sensors
        middle, _, normal, _ = array_frame(sensors[0])
        return 1 if (self.truth(turn_deg)[:2] - middle) @ normal >= 0.0 else -1

    def _times(self) -> np.ndarray:
        return sample_times(self.sampling["samples"], self.sampling["interval_s"])

    def track(self, turn_deg: float | None = None) -> Track:
        """The observer's track; ``turn_deg`` (deg) replaces the first leg's heading change."""
        o = self.observer
        legs = [Leg(**leg) for leg in o["legs"]]
        if turn_deg is not None and legs:
            legs[0] = Leg(**{**o["legs"][0], "change_deg": float(turn_deg)})
        return Track(o["speed"], o["heading_deg"], legs)

    def true_sensors(self, lateral=None, turn_deg: float | None = None) -> np.ndarray:
        """The true array (N, 3, 2): the tow path with ``lateral`` (N, 3) to starboard of the
        current heading; without legs eq. (2.4) exactly (``array_sensors``)."""
        o = self.observer
        if not o["legs"]:
            return array_sensors(self._times(), o["speed"], o["heading_deg"], lateral)
        return self.track(turn_deg).tow_path_sensors(self._times(), lateral)

    def presumed_sensors(self, array: str, turn_deg: float | None = None, true_sensors=None) -> np.ndarray:
        """The estimator's presumed array (N, 3, 2) ``array`` (one of :data:`PRESUMPTIONS`).

        ``"true"`` is the realization's ``true_sensors``; without them (as :meth:`truth` asks,
        which must not depend on a draw) the unperturbed true array.
        """
        times = self._times()
        if array == "straight":
            o = self.observer
            if not o["legs"]:  # eq. (2.4) exactly, as before legs existed
                return array_sensors(times, o["speed"], o["heading_deg"])
            return self.track(turn_deg).straight_sensors(times)
        if array == "tow-path":
            return self.track(turn_deg).tow_path_sensors(times)
        if array == "true":
            return self.true_sensors(None, turn_deg) if true_sensors is None else np.asarray(true_sensors, dtype=float)
        if array == "perturbed":
            shape = self.estimator["perturbation"]
            lateral = self._lateral(shape, shape["frequency"], shape["amplitude"], math.radians(shape["phase_deg"]))
            return self.track(turn_deg).tow_path_sensors(times, lateral)
        raise ValueError(f"unknown presumed array {array!r}; one of {', '.join(PRESUMPTIONS)}")

    def lateral(self, frequency: float, amplitude: float, phase: float) -> np.ndarray:
        """True lateral sensor displacements (N, 3) in L for one sweep point; phase in rad."""
        return self._lateral(self.perturbation, frequency, amplitude, phase)

    def _lateral(self, p: dict, frequency: float, amplitude: float, phase: float) -> np.ndarray:
        """Lateral displacements (N, 3) of perturbation table ``p`` at one frequency and amplitude."""
        times = self._times()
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
                delay_std_s: float | None = None, turn_deg: float | None = None) -> Case:
        """One case of the sweep: measured delays and a Problem per mode.

        ``seed`` (int, SeedSequence or Generator) feeds ``numpy.random.default_rng``; the
        random phase (if ``random_phase``) is drawn first, then the delay noise, so every
        mode of a run shares one realization. ``delay_std_s`` (s, >= 0) overrides ``[noise]
        delay_std_s``; the Problem's ``sigma`` is then :meth:`weight_std_for` that level. One
        seed gives the same standard-normal draws at every level, scaled by the level.
        ``turn_deg`` (deg, > 0 starboard) replaces the first leg's heading change (the turn
        axis, module docstring; 0 for a scenario without legs); the draws do not depend on it.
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
        if turn_deg is not None and not self.observer["legs"]:
            if float(turn_deg) != 0.0:
                raise ValueError(f"turn_deg = {turn_deg!r}: scenario {self.name!r} has no [observer] legs")
            turn_deg = None  # no legs, no turn: the one point of the turn axis
        turn = self.turns[0] if turn_deg is None else float(turn_deg)
        times = self._times()
        true_sensors = self.true_sensors(self.lateral(frequency, amplitude, phase), turn_deg)
        truth = self.truth(turn_deg)
        positions = truth[None, :2] + times[:, None] * truth[None, 2:]
        tau = measured_delays(true_sensors, positions, self.sound_speed, delay_std_s, rng)
        truth.setflags(write=False)
        settings = {UNCONSTRAINED: None, **{c.label: c for c in self.constraints}}
        problems, modes = {}, {}
        for mode, (label, array) in self.mode_arrays.items():
            if array not in problems:  # the initial fix and the known side from this presumed array
                sensors = self.presumed_sensors(array, turn_deg, true_sensors)
                problems[array] = Problem(times=times, delays=tau, sensors=sensors,
                                          sigma=self.weight_std_for(delay_std_s), sound_speed=self.sound_speed,
                                          side=self.side(turn_deg, sensors=sensors))
            setting = settings[label]  # problem.with_constraints(...) (+ .with_known_side())
            modes[mode] = problems[array] if setting is None else setting.problem_for(problems[array], truth)
        return Case(problem=problems[self.arrays[0]], truth=truth, modes=modes, true_sensors=true_sensors,
                    frequency=frequency, amplitude=amplitude, phase_deg=math.degrees(phase), turn_deg=turn)
