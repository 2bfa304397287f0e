"""One frozen Result for every solver, with a Status enum whose members carry their message."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .certificate import Certificate, certify
from .covariance import covariance, polar_std


class Status(enum.Enum):
    """Why a solver stopped. The value is the message; ``success`` is derived from the member."""

    SUCCESS = "Converged."
    MAX_ITERATIONS = "Iteration limit reached before convergence."
    INFEASIBLE = "Constraint not realized: the estimate violates a bound beyond tolerance."
    STALLED = "Stalled: no decrease of the cost along the search direction before convergence."
    DIVERGED = "Diverged: the estimate ran away, its range beyond 1000 times the initial fix's."
    RANK_DEFICIENT = "Rank-deficient: the data and the active constraints do not determine the state."
    NUMERICAL_ERROR = "Numerical failure: non-finite residuals, Jacobian or step."
    SOLVER_ERROR = "The solver reported an error."

    @property
    def success(self) -> bool:
        return self is Status.SUCCESS

    @property
    def message(self) -> str:
        return self.value


@dataclass(frozen=True, eq=False)
class Result:
    """Outcome of one solve.

    ``cost`` and ``max_violation`` are recomputed from the Problem at ``x``, not taken from
    the solver. ``max_violation`` is dimensionless: the largest constraint violation over that
    constraint's feasibility scale (:mod:`constrained_tma.model.constraints`; for speed, of S_max);
    ``extras["violations"]`` maps each constraint's label to its violation in its own unit.
    ``iterations`` and ``evaluations`` follow each solver's documented sense (see
    ``constrained_tma.solvers``). ``solve_time`` is wall time in seconds measured by
    :func:`constrained_tma.solve` around the solver. ``extras`` holds solver-specific
    diagnostics (e.g. the final Lagrange multiplier of ``gauss-newton``; ``extras["multipliers"]``:
    the solver's own KKT multipliers, where it reports them, in the convention of
    :mod:`constrained_tma.model.certificate`). ``kkt`` is the point's optimality certificate
    (:class:`~constrained_tma.model.certificate.Certificate`, the same formulas for every solver),
    computed from ``problem`` when first read (about 0.25 ms: a solve does not pay for it unless
    it is asked); ``None`` where it cannot be judged. ``covariance`` and ``polar_std``: the
    estimate's uncertainty (:mod:`constrained_tma.model.covariance`: the inverse Gauss-Newton
    information at ``x`` on the tangent space of the active constraints, and the standard
    deviations of range, bearing, speed and course at t = 0), computed when first read; they are
    the covariance of the estimate when the Problem's sigma is the delays' noise std.
    """

    x: np.ndarray
    status: Status
    iterations: int
    evaluations: int
    cost: float
    max_violation: float
    solve_time: float
    solver: str
    extras: dict = field(default_factory=dict)
    problem: object = field(default=None, repr=False)

    @cached_property
    def kkt(self) -> Certificate | None:
        """The KKT certificate at ``x`` (:func:`~constrained_tma.model.certificate.certify`)."""
        if self.problem is None:
            return None
        own = self.extras.get("multipliers")
        return certify(self.problem, self.x, own, self.solver if own is not None else "least squares")

    @cached_property
    def covariance(self) -> np.ndarray | None:
        """The estimate's covariance (4, 4) in L and L/s (:func:`~constrained_tma.model.covariance.covariance`);
        NaN where the information is singular, ``None`` without a Problem."""
        if self.problem is None:
            return None
        out = covariance(self.problem, self.x)
        out.setflags(write=False)
        return out

    @cached_property
    def polar_std(self) -> dict[str, float] | None:
        """Standard deviations of range (L), bearing (deg), speed (L/s) and course (deg) at t = 0
        from :attr:`covariance` (first order, :func:`~constrained_tma.model.covariance.polar_std`)."""
        if self.problem is None:
            return None
        return polar_std(self.problem, self.x, self.covariance)

    @property
    def success(self) -> bool:
        return self.status.success

    @property
    def message(self) -> str:
        """The status message, with the solver's own detail where it gave one."""
        detail = self.extras.get("detail")
        return f"{self.status.message} ({detail})" if detail else self.status.message
