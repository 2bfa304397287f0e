"""The problem every solver sees: measured delays, assumed array, weights, constraints, x0."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from . import residuals as residual_kernel
from .constraints import Bound, Constraint, offset_at, speed as speed_functional
from .geometry import array_frame
from .initializer import initial_state
from .measurement import delays as model_delays

STATE_SIZE = 4


def _frozen_array(name: str, value, shape: tuple) -> np.ndarray:
    array = np.array(value, dtype=float)
    if array.ndim != len(shape) or any(s is not None and a != s for a, s in zip(array.shape, shape)):
        raise ValueError(f"Problem.{name}: expected shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"Problem.{name}: contains NaN or inf")
    array.setflags(write=False)
    return array


def _positive(name: str, value) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"Problem.{name} must be positive and finite, got {value!r}")
    return value


def _sigma(value, samples: int) -> tuple[float | np.ndarray, np.ndarray]:
    """``(sigma, per delay)``: a scalar stays a float; (N,) (one std per sample, both delays) or
    (N, 2) (one per delay) become a read-only (N, 2) array. The second is always (N, 2)."""
    array = np.array(value, dtype=float)
    if array.ndim == 0:
        scalar = _positive("sigma", array)
        full = np.full((samples, 2), scalar)
        full.setflags(write=False)
        return scalar, full
    if array.shape == (samples,):
        array = np.repeat(array[:, None], 2, axis=1)
    full = _frozen_array("sigma", array, (samples, 2))
    if not np.all(full > 0.0):
        k = int(np.flatnonzero(np.any(full <= 0.0, axis=1))[0])
        raise ValueError(f"Problem.sigma must be positive, got {full[k].tolist()!r} at sample {k}")
    return full, full


def check_speed_bounds(speed_min, speed_max=None) -> tuple[float, float] | None:
    """Validate speed bounds (L/s): ``None`` or ``0 <= S_min <= S_max < inf``."""
    if speed_min is None and speed_max is None:
        return None
    if speed_min is None or speed_max is None:
        raise ValueError(
            f"speed bounds need both S_min and S_max (got {speed_min!r}, {speed_max!r}); "
            "use with_speed_bounds(None) for no bound"
        )
    lo, hi = float(speed_min), float(speed_max)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise ValueError(f"speed bounds must be finite, got ({lo!r}, {hi!r})")
    if lo < 0.0:
        raise ValueError(f"speed bound S_min must be >= 0, got {lo!r}")
    if lo > hi:
        raise ValueError(f"speed bounds need S_min <= S_max, got S_min={lo!r} > S_max={hi!r}")
    return lo, hi


def _is_speed(constraint: Constraint) -> bool:
    return getattr(constraint.q, "name", None) == "speed" and getattr(constraint.q, "kind", None) == "norm"


def _unique_labels(constraints: tuple[Constraint, ...]) -> tuple[Constraint, ...]:
    """Constraints with distinct labels: a repeated label gets ``#2``, ``#3``..."""
    seen: dict[str, int] = {}
    out = []
    for c in constraints:
        count = seen.get(c.label, 0) + 1
        seen[c.label] = count
        out.append(c if count == 1 else dataclasses.replace(c, label=f"{c.label}#{count}"))
    return tuple(out)


@dataclass(frozen=True, eq=False)
class Problem:
    """Time-delay tracking problem, eqs. (4.1)-(4.4), seen by every solver.

    Parameters
    ----------
    times : (N,) sample times in s, ``t_0 = 0``.
    delays : (N, 2) measured delays ``[tau_1, tau_2]`` in s.
    sensors : (N, 3, 2) *assumed* sensor positions in units of L.
    sigma : weighting std of the delays in s (residuals are divided by it): one number for
        every delay, or per sample, (N,) for both delays of a sample or (N, 2) for each delay
        (a recording's per-sample stds). A scalar stays a float; an array is kept as a read-only
        (N, 2) array. :attr:`delay_sigma` is always the (N, 2) array.
    sound_speed : c in L/s.
    speed_bounds : ``None`` or ``(S_min, S_max)`` in L/s: a shorthand that adds (or replaces)
        ``Constraint(speed(), S_min, S_max)``; afterwards it reads the speed constraint's bounds.
    side : +1 if the contact is known to be to starboard of the array axis, -1 to port.
    x0 : initial state ``[r_x(0), r_y(0), v_x, v_y]``; default: the wavefront-curvature fix
        (eqs. 3.1-3.2) of the first sample on the known side, velocity zero.
    constraints : ``Constraint`` s, ``lo <= q(x) <= hi`` (eq. 4.8); see
        :mod:`constrained_tma.model.constraints`. Bound to this Problem as :attr:`bounds`.

    The state is ``x = [r_x(0), r_y(0), v_x, v_y]`` and the contact ``r(t) = r(0) + v t``.
    """

    times: np.ndarray
    delays: np.ndarray
    sensors: np.ndarray
    sigma: float | np.ndarray
    sound_speed: float
    speed_bounds: tuple[float, float] | None = None
    side: int = 1
    x0: np.ndarray | None = field(default=None)
    constraints: tuple[Constraint, ...] = ()

    def __post_init__(self):
        times = _frozen_array("times", self.times, (None,))
        n = times.size
        if n < 3:
            raise ValueError(f"Problem needs at least 3 samples (eq. 4.2 needs more than 4 delays), got {n}")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("times", times)
        set_("delays", _frozen_array("delays", self.delays, (n, 2)))
        set_("sensors", _frozen_array("sensors", self.sensors, (n, 3, 2)))
        sigma, per_delay = _sigma(self.sigma, n)
        set_("sigma", sigma)
        set_("_delay_sigma", per_delay)
        set_("sound_speed", _positive("sound_speed", self.sound_speed))
        constraints = tuple(self.constraints)
        if not all(isinstance(c, Constraint) for c in constraints):
            raise ValueError(f"Problem.constraints: expected Constraint objects, got {constraints!r}")
        given = None if self.speed_bounds is None else tuple(float(b) for b in self.speed_bounds)
        if given is not None and given != _speed_bounds_of(constraints):
            speed_bounds = check_speed_bounds(*given)
            constraints = (*[c for c in constraints if not _is_speed(c)],
                           Constraint(speed_functional(), *speed_bounds))
        set_("constraints", _unique_labels(constraints))
        set_("speed_bounds", _speed_bounds_of(self.constraints))
        if self.side not in (1, -1):
            raise ValueError(f"Problem.side must be +1 (starboard) or -1 (port), got {self.side!r}")
        x0 = self.x0
        if x0 is None:
            x0 = initial_state(self.sensors, self.delays, self.sound_speed, self.side)
        set_("x0", _frozen_array("x0", x0, (STATE_SIZE,)))
        set_("_bounds", tuple(c.bind(self) for c in self.constraints))
        set_("_scales", np.array([b.scale for b in self._bounds], dtype=float))

    # -- shape ------------------------------------------------------------------
    @property
    def samples(self) -> int:
        """Number of samples N."""
        return self.times.size

    @property
    def delay_sigma(self) -> np.ndarray:
        """The weighting std of every delay, (N, 2) in s: what :meth:`residuals` divides by."""
        return self._delay_sigma

    @property
    def uniform_sigma(self) -> bool:
        """True when ``sigma`` is one number for every delay (a float)."""
        return isinstance(self.sigma, float)

    @property
    def bounds(self) -> tuple[Bound, ...]:
        """The constraints bound to this Problem (numeric bounds, bound functionals): what solvers read."""
        return self._bounds

    @property
    def is_bounded(self) -> bool:
        """True when the Problem has any constraint."""
        return bool(self.constraints)

    def with_constraints(self, *constraints: Constraint) -> "Problem":
        """The same problem with exactly these constraints (none: unconstrained)."""
        return dataclasses.replace(self, constraints=tuple(constraints), speed_bounds=None)

    def with_speed_bounds(self, speed_min, speed_max=None) -> "Problem":
        """The same problem with speed bounds ``(S_min, S_max)`` in L/s, replacing any speed
        constraint and keeping the others; ``(None)``: no speed constraint."""
        bounds = check_speed_bounds(speed_min, speed_max)
        others = tuple(c for c in self.constraints if not _is_speed(c))
        if bounds is not None:
            others = (*others, Constraint(speed_functional(), *bounds))
        return self.with_constraints(*others)

    def with_known_side(self) -> "Problem":
        """Adds ``offset_at(0) >= 0`` (starboard, ``side = +1``) or ``<= 0`` (port): the contact's
        known side of the assumed array axis at t = 0 as a constraint (DESIGN section 5.2)."""
        side = (0.0, None) if self.side > 0 else (None, 0.0)
        known = Constraint(offset_at(0.0), *side, label="known side")
        return self.with_constraints(*[c for c in self.constraints if c.label != "known side"], known)

    # -- constraints ------------------------------------------------------------
    def constraint_values(self, x) -> np.ndarray:
        """``q_i(x)`` of every constraint, in its unit (angles on their arc's branch)."""
        return np.array([b.value(x) for b in self._bounds], dtype=float)

    def violations(self, x, values=None) -> np.ndarray:
        """``max(0, lo_i - q_i, q_i - hi_i)`` of every constraint, in its own unit. ``values``:
        :meth:`constraint_values` at x, if known."""
        if values is not None:
            return np.array([b.violation_of(q) for b, q in zip(self._bounds, np.asarray(values, dtype=float).tolist())],
                            dtype=float)
        return np.array([b.violation(x) for b in self._bounds], dtype=float)

    def max_violation(self, x, violations=None) -> float:
        """Largest violation over the constraint's feasibility scale (dimensionless, 0 if none);
        see :mod:`constrained_tma.model.constraints`. ``violations``: :meth:`violations` at x, if known."""
        if not self._bounds:
            return 0.0
        violations = self.violations(x) if violations is None else violations
        ratios = [v / s for v, s in zip(np.asarray(violations, dtype=float).tolist(), self._scales.tolist())]
        return math.nan if any(r != r for r in ratios) else max(ratios)   # NaN propagates, as np.max

    def sample_index(self, t, what: str = "t") -> int:
        """Index k of the sample time ``t_k = t`` (s, to 1e-9 of the window); ``ValueError``
        naming ``what`` when ``t`` is not a sample time."""
        times = self.times
        hits = np.flatnonzero(np.abs(times - float(t)) <= 1e-9 * max(1.0, float(np.max(np.abs(times)))))
        if hits.size == 0:
            raise ValueError(f"{what} = {t!r} s is not a sample time of the Problem "
                             f"(t_k = k T: {times[0]:g}, {times[1]:g}, ..., {times[-1]:g} s)")
        return int(hits[0])

    # -- model ------------------------------------------------------------------
    def contact_positions(self, x) -> np.ndarray:
        """Contact track ``r(t_k) = r(0) + v t_k``, eq. (4.4), shape (N, 2)."""
        x = np.asarray(x, dtype=float)
        return x[None, :2] + self.times[:, None] * x[None, 2:]

    def model_delays(self, x) -> np.ndarray:
        """Delays the model predicts at state x with the assumed sensors, shape (N, 2)."""
        return model_delays(self.sensors, self.contact_positions(x), self.sound_speed)

    def residuals(self, x) -> np.ndarray:
        """Weighted residuals ``f = (tau_measured - tau_model(x)) / sigma``, eq. (4.3), each delay
        over its own std (:attr:`delay_sigma`).

        Ordered ``[tau_1(t_0), tau_2(t_0), tau_1(t_1), ...]``, shape (2N,). Computed by the
        compiled kernel of :mod:`constrained_tma.model.residuals`: ``(delays -
        model_delays(x)) / sigma`` bit for bit.
        """
        return residual_kernel.residuals(self, x)

    def residuals_and_jacobian(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Residuals and their analytic Jacobian, eqs. (A.2)-(A.5), in one pass.

        With ``rho_j`` the unit vector from sensor j toward the contact, ``d tau_j / d r =
        (rho_{j+1} - rho_j) / c`` and ``d tau_j / d v = t_k d tau_j / d r``; the residual
        Jacobian is ``-d tau / d x / sigma``, shape (2N, 4): rows ``(rho_j - rho_{j+1}) / (c
        sigma)`` and their products with t_k. By the compiled kernel of
        :mod:`constrained_tma.model.residuals` (NumPy's array expressions of these formulas, bit
        for bit, in a seventh of the time); a contact on a sensor gives NaN, caught by solvers.
        """
        return residual_kernel.residuals_and_jacobian(self, x)

    def jacobian(self, x) -> np.ndarray:
        """Analytic Jacobian of :meth:`residuals`, shape (2N, 4)."""
        return self.residuals_and_jacobian(x)[1]

    def cost(self, x) -> float:
        """Performance index ``PI = sum f^2``, eq. (4.2)."""
        f = self.residuals(x)
        return float(f @ f)

    # -- speed ------------------------------------------------------------------
    @staticmethod
    def speed(x) -> float:
        """Contact speed ``S = |v|`` in L/s."""
        return float(np.hypot(x[2], x[3]))

    @staticmethod
    def speed_gradient(x) -> np.ndarray:
        """``dS/dx = [0, 0, v_x/S, v_y/S]``; undefined (NaN) at v = 0."""
        s = float(np.hypot(x[2], x[3]))
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.array([0.0, 0.0, x[2] / s, x[3] / s])

    def speed_violation(self, x) -> float:
        """Violation of the speed constraint in L/s (0 without one)."""
        return float(sum(b.violation(x) for b, c in zip(self._bounds, self.constraints) if _is_speed(c)))

    # -- frame ------------------------------------------------------------------
    def reference_frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Middle sensor, forward axis, starboard normal and spacing of the assumed array at t = 0."""
        return array_frame(self.sensors[0])


def _speed_bounds_of(constraints) -> tuple[float, float] | None:
    """``(S_min, S_max)`` of the (first) speed constraint, ``None`` -> 0 / inf; ``None`` without one."""
    for c in constraints:
        if _is_speed(c):
            return (0.0 if c.lo is None else c.lo, np.inf if c.hi is None else c.hi)
    return None
