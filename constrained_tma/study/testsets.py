"""Benchmark test sets: named, seeded, versioned lists of problems with their truth.

A problem is a grid point of a scenario and one of its modes: the scenario (a dict in the
schema of ``docs/scenarios.md``), ``frequency``, ``amplitude``, ``delay_std_s``, ``turn_deg``,
``run`` and ``seed`` realize it exactly as a sweep does (:meth:`Scenario.realize` with
:func:`~constrained_tma.study.harness.realization_seed`), and ``mode`` picks the Problem. The
truth is the realization's. A set is rebuilt from these numbers alone, so it is the same on
every machine; its :meth:`TestSet.digest` (a hash of its JSON) names the version a reference or
a table was computed for.

Built-in sets (``docs/benchmark.md``):

``paper``
    the problems of figures 4-9: the built-in scenarios ``fig4`` ... ``fig8`` on the coarse grid
    of ``ctma reproduce --quick`` (9 frequencies, at most 5 Monte Carlo runs), every mode;
``tma``
    :data:`~constrained_tma.study.tma_set.TMA_SIZE` problems drawn across range, bearing,
    relative motion, window, noise, perturbation, observer turns and constraint kinds
    (:mod:`constrained_tma.study.tma_set`);
``hard``
    the problems of ``paper`` and ``tma`` where some solver failed or stopped at a worse minimum
    than the reference, collected by ``ctma benchmark --collect-hard`` and shipped as
    ``constrained_tma/scenarios/sets/hard.json``.

A set file (``--set path.json``) holds ``{"name", "version", "description", "scenarios":
{key: scenario dict}, "problems": [{"id", "scenario", "mode", "frequency", "amplitude",
"delay_std_s", "turn_deg", "run", "seed", "tags"}]}`` (:func:`write_set`); reading one checks
every problem and names the file, the problem and the key of what is wrong (:class:`TestSetError`).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path

from ..scenario import Scenario, ScenarioError, load_scenario
from .harness import coarsen, point_seed
from .tma_set import TMA_VERSION, tma_problems

__all__ = ["BUILT_IN_SETS", "BenchProblem", "TestSet", "TestSetError", "load_set", "paper_set", "read_set",
           "write_set"]

PAPER_SCENARIOS = ("fig4", "fig5", "fig6", "fig7", "fig8")
PAPER_VERSION = 1
BUILT_IN_SETS = ("paper", "tma", "hard")
_FIELDS = {"id": str, "scenario": str, "mode": str, "frequency": float, "amplitude": float,
           "delay_std_s": float, "turn_deg": float, "run": int, "seed": int, "tags": list}


class TestSetError(ValueError):
    """A test set that cannot be read or built (one line naming the file, problem and key)."""

    __test__ = False        # not a pytest test class, despite its name


@dataclass(frozen=True)
class BenchProblem:
    """One problem of a test set: a grid point of ``scenario`` (a key of :attr:`TestSet.scenarios`) and a mode."""

    id: str
    scenario: str
    mode: str
    frequency: float
    amplitude: float
    delay_std_s: float
    turn_deg: float
    run: int
    seed: int
    tags: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class TestSet:
    """A named, versioned list of problems and the scenario dicts they are grid points of."""

    __test__ = False        # not a pytest test class, despite its name

    name: str
    version: int
    description: str
    scenarios: dict
    problems: tuple[BenchProblem, ...]
    source: str = ""        # what load_set reads it from again: a built-in's name, a set file's path
    _cache: dict = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict:
        """The set as a set file holds it (a copy: changing it leaves the set alone)."""
        return {"name": self.name, "version": self.version, "description": self.description,
                "scenarios": copy.deepcopy(self.scenarios),
                "problems": [{**asdict(p), "tags": list(p.tags)} for p in self.problems]}

    @cached_property
    def digest(self) -> str:
        """The first 16 hex digits of the SHA-256 of the set's JSON: its exact content."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]

    def scenario(self, key: str) -> Scenario:
        """The validated scenario ``key`` (built once per process)."""
        if key not in self._cache:
            self._cache[key] = Scenario.from_dict(self.scenarios[key], source=f"{self.source}: scenario {key!r}")
        return self._cache[key]

    def realize(self, problem: BenchProblem):
        """``(Problem, truth)`` of ``problem``, as the sweep realizes its grid point."""
        scenario = self.scenario(problem.scenario)
        seed = point_seed(scenario, problem.seed, problem.run, problem.frequency, problem.amplitude)
        case = scenario.realize(problem.frequency, problem.amplitude, seed=seed, delay_std_s=problem.delay_std_s,
                                turn_deg=problem.turn_deg)
        return case.modes[problem.mode], case.truth

    def subset(self, ids) -> "TestSet":
        """The set restricted to the problems ``ids`` (in the set's order)."""
        keep = set(ids)
        problems = tuple(p for p in self.problems if p.id in keep)
        used = {p.scenario for p in problems}
        scenarios = {k: v for k, v in self.scenarios.items() if k in used}
        return TestSet(self.name, self.version, self.description, scenarios, problems, self.source)


def _grid_problems(scenario: Scenario, key: str) -> list[BenchProblem]:
    """Every (grid point, mode) of ``scenario`` as problems named ``key/mode/f../a../s../t../r..``."""
    out = []
    for frequency in scenario.frequencies:
        for amplitude in scenario.amplitudes:
            for level in scenario.delay_stds:
                for turn in scenario.turns:
                    for run in range(scenario.sweep["runs"]):
                        for mode in scenario.mode_names:
                            name = f"{key}/{mode}/f{frequency:.4g}/a{amplitude:.3g}/s{level:.3g}/t{turn:g}/r{run}"
                            out.append(BenchProblem(name, key, mode, float(frequency), float(amplitude), float(level),
                                                    float(turn), run, scenario.sweep["seed"], (key, mode)))
    return out


def paper_set() -> TestSet:
    """The ``paper`` set (module docstring)."""
    scenarios, problems = {}, []
    for key in PAPER_SCENARIOS:
        scenario = coarsen(load_scenario(key))
        scenarios[key] = scenario.to_dict()
        problems += _grid_problems(scenario, key)
    return TestSet("paper", PAPER_VERSION, "figures 4-9 (fig4 ... fig8) on the coarse grid of reproduce --quick",
                   scenarios, tuple(problems), "paper")


def tma_set() -> TestSet:
    """The ``tma`` set (:mod:`constrained_tma.study.tma_set`)."""
    scenarios, problems = tma_problems()
    return TestSet("tma", TMA_VERSION, "problems drawn across the passive-TMA space (docs/benchmark.md)", scenarios,
                   tuple(BenchProblem(**p) for p in problems), "tma")


def load_set(name_or_path) -> TestSet:
    """A built-in set by name (:data:`BUILT_IN_SETS`) or a set file by path (:func:`read_set`)."""
    text = str(name_or_path)
    if text == "paper":
        return paper_set()
    if text == "tma":
        return tma_set()
    if text == "hard":
        return read_set(resources.files("constrained_tma.scenarios") / "sets" / "hard.json", "hard")
    if not text.endswith(".json") or not Path(text).is_file():
        raise TestSetError(f"unknown test set {text!r}: give one of {', '.join(BUILT_IN_SETS)} or the path of a "
                           "set file (.json)")
    return read_set(Path(text), text)


def read_set(path, source: str | None = None) -> TestSet:
    """Read and check a set file (module docstring): ``path`` a path or a package resource;
    ``source`` names it in messages and is what :func:`load_set` reads it from again."""
    source = source or str(path)
    try:
        data = json.loads((Path(path) if isinstance(path, str) else path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise TestSetError(f"{source}: not a readable set file ({exc})") from None
    if not isinstance(data, dict):
        raise TestSetError(f"{source}: a set file holds a JSON object, got {type(data).__name__}")
    for key, kind in (("name", str), ("version", int), ("scenarios", dict), ("problems", list)):
        if not isinstance(data.get(key), kind) or isinstance(data.get(key), bool):
            raise TestSetError(f"{source}: key {key!r} must be a {kind.__name__}, got {data.get(key)!r}")
    if not data["problems"]:
        raise TestSetError(f"{source}: the set has no problems")
    problems = tuple(_problem(source, k, entry, data["scenarios"]) for k, entry in enumerate(data["problems"]))
    ids = [p.id for p in problems]
    if len(set(ids)) != len(ids):
        repeated = next(i for i in ids if ids.count(i) > 1)
        raise TestSetError(f"{source}: problem id {repeated!r} appears more than once")
    testset = TestSet(data["name"], data["version"], str(data.get("description", "")), data["scenarios"], problems,
                      source)
    for key in sorted({p.scenario for p in problems}):
        try:
            scenario = testset.scenario(key)
        except ScenarioError as exc:
            raise TestSetError(str(exc)) from None
        for p in problems:
            if p.scenario == key and p.mode not in scenario.mode_names:
                raise TestSetError(f"{source}: problem {p.id!r}: mode {p.mode!r} is not one of scenario {key!r}'s "
                                   f"modes ({', '.join(scenario.mode_names)})")
    return testset


def _problem(source: str, index: int, entry, scenarios: dict) -> BenchProblem:
    """One problem entry, checked: every key present with its type, finite numbers, a known scenario."""
    where = f"{source}: problems[{index}]"
    if not isinstance(entry, dict):
        raise TestSetError(f"{where}: a problem is a JSON object, got {type(entry).__name__}")
    where = f"{source}: problem {entry.get('id', index)!r}"
    unknown = sorted(set(entry) - set(_FIELDS))
    if unknown:
        raise TestSetError(f"{where}: unknown key {unknown[0]!r}; keys: {', '.join(_FIELDS)}")
    values = {}
    for key, kind in _FIELDS.items():
        value = entry.get(key, [] if key == "tags" else None)
        number = kind in (int, float) and isinstance(value, (int, float)) and not isinstance(value, bool)
        if kind is float and number and math.isfinite(value):
            value = float(value)
        elif kind is int and number and float(value).is_integer() and value >= 0:
            value = int(value)
        elif kind is list and isinstance(value, list) and all(isinstance(t, str) for t in value):
            value = tuple(value)
        elif not (kind is str and isinstance(value, str) and value):
            raise TestSetError(f"{where}: key {key!r} = {value!r}: must be {_WANTED[kind]}")
        values[key] = value
    if values["scenario"] not in scenarios:
        raise TestSetError(f"{where}: key 'scenario' = {values['scenario']!r}: not a key of the file's 'scenarios'")
    return BenchProblem(**values)


_WANTED = {str: "a non-empty string", float: "a finite number", int: "an integer >= 0", list: "a list of strings"}


def write_set(testset: TestSet, path) -> Path:
    """Write ``testset`` as a set file (JSON, ``inf`` as ``Infinity``), readable by :func:`read_set`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(testset.to_dict(), indent=1) + "\n", encoding="utf-8")
    return path
