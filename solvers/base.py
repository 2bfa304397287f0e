"""What a solver implements; the front door (:func:`constrained_tma.solve`) does the rest."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from constrained_tma.model.problem import Problem
from constrained_tma.model.result import Status


@dataclass
class Outcome:
    """What a solver returns to the front door, which turns it into a :class:`Result`."""

    x: np.ndarray
    status: Status
    iterations: int
    evaluations: int
    extras: dict = field(default_factory=dict)
    # ``problem.cost(x)`` when the solver has it from the Problem's own residuals at x (bit for
    # bit the same number), so the front door need not evaluate them again; None otherwise.
    cost: float | None = None


class History:
    """The iterates of one run, for ``Outcome.extras["history"]`` with ``record=True``
    (docs/solvers.md, "Recording the iterates"): row 0 the start at time 0, then one row per
    :meth:`add`, each with the seconds since this History was made (at the start of ``run``)."""

    __slots__ = ("start", "rows", "times")

    def __init__(self, x0):
        self.start = time.perf_counter()
        self.rows = [np.array(x0, dtype=float)]
        self.times = [0.0]

    def add(self, x) -> None:
        """One more row: a copy of ``x`` and the clock now."""
        self.times.append(time.perf_counter() - self.start)
        self.rows.append(np.array(x, dtype=float))

    def add_new(self, x) -> None:
        """A row for ``x`` unless the last row is ``x`` already (the same numbers, NaN equal to NaN)."""
        if not np.array_equal(self.rows[-1], x, equal_nan=True):
            self.add(x)

    def __len__(self) -> int:
        return len(self.rows)

    def arrays(self, x) -> dict[str, np.ndarray]:
        """``{"x": (n, 4), "time": (n,)}`` ending at the returned ``x`` (a row for it unless the
        last row is ``x``)."""
        self.add_new(x)
        return {"x": np.array(self.rows, dtype=float).reshape(len(self.rows), -1),
                "time": np.array(self.times, dtype=float)}


def check_record(solver: str, value, prefix: str = "") -> None:
    """``record`` must be a bool: ``ValueError`` naming the solver and the value otherwise
    (``prefix`` is the solver's own way of naming an option, e.g. ``"option "``)."""
    if not isinstance(value, bool):
        raise ValueError(f"{solver}: {prefix}record must be True or False, got {value!r}")


class Solver:
    """Base class of a solver family member.

    Subclasses set ``name`` and ``defaults`` (every option with its default, including
    ``max_iterations``) and implement :meth:`run`. :meth:`check` refuses a Problem the solver
    cannot honour with a ``ValueError`` before any work is done. The front door validates
    option names, resolves ``x0``, times the run and turns numerical failures
    (:data:`constrained_tma.numerics.failures.NUMERICAL_FAILURES`) into failed Results.
    ``solve_batch`` calls :meth:`check` on the first Problem of a batch and
    :meth:`check_problem` on the others: a solver whose option checks do not depend on the
    Problem leaves them out there.
    """

    name: ClassVar[str]
    defaults: ClassVar[dict[str, Any]] = {"max_iterations": 50}

    def check(self, problem: Problem, options: dict[str, Any]) -> None:
        """Raise ``ValueError`` if this solver cannot honour ``problem`` with ``options``."""

    def check_problem(self, problem: Problem, options: dict[str, Any]) -> None:
        """The checks of one more Problem of a batch whose first Problem passed :meth:`check`
        with these ``options``; by default :meth:`check` itself."""
        self.check(problem, options)

    def kernel(self, options: dict[str, Any]) -> str:
        """The implementation that runs with ``options`` (recorded as ``Result.extras["kernel"]``
        unless :meth:`run` records which ran itself): by default the solver's ``name``."""
        return self.name

    def run(self, problem: Problem, x0: np.ndarray, options: dict[str, Any]) -> Outcome:
        raise NotImplementedError
