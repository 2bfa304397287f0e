"""The ``tma`` test set: problems drawn across the space a passive-TMA user meets.

Problem ``k`` is drawn from ``numpy.random.default_rng([TMA_SEED, TMA_VERSION, k])`` (its own
stream: a problem does not change when the set grows), with the categorical factors crossed
by index so that each level appears about equally often:

- constraint setting (:data:`SETTINGS`, by ``k mod 16``): none, each kind alone (speed
  equality and inequality, course, range, bearing, the known side), combinations, and a
  wrong speed prior (an equality at 0.9 or 1.1 S_true; an upper bound at 0.9 S_true, which
  excludes the truth);
- relative motion (by ``k // 16 mod 4``): ``zero`` (the contact keeps the observer's velocity,
  the paper's geometry), ``closing`` and ``opening`` (the relative velocity along the line
  of sight, 0.3-1 S0), ``crossing`` (across it);
- bearing off the array axis uniform in 10-90 deg (broadside to 10 deg from endfire), ahead
  or astern, port or starboard; range log-uniform in 10-200 L; observer heading uniform;
- window: N in {50, 100, 200} samples at T in {3, 6, 12} s;
- noise: delay std in {0, 1e-6, 1e-5, 5e-5} s (0: noise-free, weights at 5e-5 s);
- perturbation: none, distortion (d0/L log-uniform 1e-4 to 2e-3), rotation (theta0 1e-3 to
  1e-2 rad) or displacement (h/L 1e-4 to 2e-3), f_n log-uniform 0.1-10 (at most N/2), phase
  uniform;
- an observer turn in one problem of four (20-90 deg either way at 1 deg/s, inside the
  window), the presumed array straight or the tow path.

A draw whose contact comes within 5 L of the observer during the window, or that the scenario
loader refuses (:mod:`constrained_tma.scenario.geometry_checks`), is drawn again from the same
stream. The scenario dicts follow ``docs/scenarios.md``; each holds one grid point.
"""

from __future__ import annotations

import math

import numpy as np

from ..scenario import Scenario, ScenarioError

__all__ = ["SETTINGS", "TMA_SEED", "TMA_SIZE", "TMA_VERSION", "tma_problems"]

TMA_SEED = 20261224
TMA_VERSION = 1
TMA_SIZE = 512
S0 = 0.01       # observer speed, L/s (the paper's)
MIN_DISTANCE = 5.0      # L: the contact's closest approach to the observer over the window
NOISE_LEVELS = (0.0, 1e-6, 1e-5, 5e-5)
SAMPLES, INTERVALS = (50, 100, 200), (3.0, 6.0, 12.0)
MOTIONS = ("zero", "closing", "opening", "crossing")
# label -> the [[constraint]] keys (multiples of the truth, docs/scenarios.md); None: unconstrained
SETTINGS: dict[str, dict | None] = {
    "unconstrained": None,
    "speed=": {"speed": [1.0, 1.0]},
    "speed<=3": {"speed": [0.0, 3.0]},
    "course": {"course_deg": [-10.0, 10.0]},
    "range": {"range": [0.5, 2.0]},
    "bearing": {"bearing_deg": [-1.0, 1.0]},
    "side": {"known_side": True},
    "speed=,side": {"speed": [1.0, 1.0], "known_side": True},
    "speed<=3,course": {"speed": [0.0, 3.0], "course_deg": [-10.0, 10.0]},
    "speed=,range": {"speed": [1.0, 1.0], "range": [0.5, 2.0]},
    "course,bearing": {"course_deg": [-10.0, 10.0], "bearing_deg": [-1.0, 1.0]},
    "speed<=3,course,side": {"speed": [0.0, 3.0], "course_deg": [-10.0, 10.0], "known_side": True},
    "speed,range,bearing": {"speed": [0.5, 2.0], "range": [0.8, 1.25], "bearing_deg": [-2.0, 2.0]},
    "wrong speed=0.9": {"speed": [0.9, 0.9]},
    "wrong speed=1.1": {"speed": [1.1, 1.1]},
    "wrong speed<=0.9": {"speed": [0.0, 0.9]},
}
PERTURBATIONS = {"none": None, "distortion": (1e-4, 2e-3), "rotation": (1e-3, 1e-2), "displacement": (1e-4, 2e-3)}


def _unit(deg: float) -> np.ndarray:
    return np.array([math.sin(math.radians(deg)), math.cos(math.radians(deg))])


def _compass(vector) -> float:
    return math.degrees(math.atan2(vector[0], vector[1])) % 360.0


def _log_uniform(rng, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _contact(rng, heading: float, motion: str):
    """(range, bearing, speed, course, tags) of the contact, relative to an observer on ``heading``."""
    off_axis = rng.uniform(10.0, 90.0)
    relative = off_axis if rng.random() < 0.5 else 180.0 - off_axis
    side = "starboard" if rng.random() < 0.5 else "port"
    bearing = (heading + (relative if side == "starboard" else -relative)) % 360.0
    observer = S0 * _unit(heading)
    line = _unit(bearing)
    size = rng.uniform(0.3, 1.0) * S0
    across = np.array([line[1], -line[0]]) * (1.0 if rng.random() < 0.5 else -1.0)
    relative_velocity = {"zero": 0.0 * line, "closing": -size * line, "opening": size * line,
                         "crossing": size * across}[motion]
    velocity = observer + relative_velocity
    tags = (motion, side, f"off-axis {10 * int(off_axis // 10)}-{10 * int(off_axis // 10) + 10} deg")
    return _log_uniform(rng, 10.0, 200.0), bearing, float(np.hypot(*velocity)), _compass(velocity), velocity, tags


def _closest(range_, bearing, velocity, heading, window: float) -> float:
    """The contact's least distance from the observer over the window (straight tracks; L)."""
    times = np.linspace(0.0, window, 201)
    offset = range_ * _unit(bearing)
    relative = velocity - S0 * _unit(heading)
    return float(np.min(np.hypot(*(offset[:, None] + relative[:, None] * times[None, :]))))


def _draw(rng, k: int) -> tuple[dict, dict] | None:
    """One drawn problem (scenario dict, problem fields), or None where it must be drawn again."""
    setting = list(SETTINGS)[k % len(SETTINGS)]
    motion = MOTIONS[(k // len(SETTINGS)) % len(MOTIONS)]
    heading = float(rng.uniform(0.0, 360.0))
    range_, bearing, speed, course, velocity, tags = _contact(rng, heading, motion)
    samples, interval = int(rng.choice(SAMPLES)), float(rng.choice(INTERVALS))
    window = samples * interval
    if speed < 0.2 * S0 or _closest(range_, bearing, velocity, heading, window) < MIN_DISTANCE:
        return None
    level = float(rng.choice(NOISE_LEVELS))
    model = list(PERTURBATIONS)[int(rng.integers(len(PERTURBATIONS)))]
    amplitude = _log_uniform(rng, *PERTURBATIONS[model]) if PERTURBATIONS[model] else 0.0
    frequency = _log_uniform(rng, 0.1, min(10.0, samples / 2.0))
    data = {"name": f"tma-{k:04d}", "title": f"tma set v{TMA_VERSION}, problem {k}",
            "observer": {"speed": S0, "heading_deg": heading},
            "contact": {"range": range_, "bearing_deg": bearing, "speed": speed, "course_deg": course},
            "sampling": {"samples": samples, "interval_s": interval}, "noise": {"delay_std_s": level},
            "perturbation": {"model": model, "amplitude": amplitude, "frequency": frequency,
                             "phase_deg": float(rng.uniform(0.0, 360.0))},
            "sweep": {"frequency": [frequency], "amplitude": [amplitude], "runs": 1, "seed": k}}
    turn = 0.0
    if k % 4 == 3:
        turn = float(rng.uniform(20.0, 90.0)) * (1.0 if rng.random() < 0.5 else -1.0)
        start = float(rng.uniform(0.1, 0.9)) * max(window - abs(turn) - 10.0, 0.0)
        data["observer"]["legs"] = [{"start_s": start, "heading_deg": (heading + turn) % 360.0}]
        data["estimator"] = {"array": "tow-path" if rng.random() < 0.5 else "straight"}
        tags += (f"turn, {data['estimator']['array']} presumed",)
    if SETTINGS[setting] is not None:
        data["constraint"] = [{"label": setting, **SETTINGS[setting]}]
    tags += (setting, f"noise {level:g} s", model)
    try:
        Scenario.from_dict(data, source=data["name"])
    except ScenarioError:
        return None
    fields = {"id": f"tma/{k:04d}", "scenario": data["name"], "mode": setting, "frequency": frequency,
              "amplitude": amplitude, "delay_std_s": level, "turn_deg": turn, "run": 0, "seed": k, "tags": tags}
    return data, fields


def tma_problems(size: int = TMA_SIZE) -> tuple[dict, list[dict]]:
    """``(scenarios, problems)`` of the set: scenario dicts by name, and the problems' fields."""
    scenarios, problems = {}, []
    for k in range(size):
        rng = np.random.default_rng([TMA_SEED, TMA_VERSION, k])
        drawn = None
        while drawn is None:
            drawn = _draw(rng, k)
        scenarios[drawn[0]["name"]] = drawn[0]
        problems.append(drawn[1])
    return scenarios, problems
