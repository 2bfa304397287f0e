"""The problem every solver sees: measured delays, assumed array, weights, speed bounds, x0."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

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


@dataclass(frozen=True, eq=False)
class Problem:
    """Time-delay tracking problem, eqs. (4.1)-(4.4), seen by every solver.

    Parameters
    ----------
    times : (N,) sample times in s, ``t_0 = 0``.
    delays : (N, 2) measured delays ``[tau_1, tau_2]`` in s.
    sensors : (N, 3, 2) *assumed* sensor positions in units of L.
    sigma : weighting std of the delays in s (residuals are divided by it).
    sound_speed : c in L/s.
    speed_bounds : ``None`` or ``(S_min, S_max)`` in L/s.
    side : +1 if the contact is known to be to starboard of the array axis, -1 to port.
    x0 : initial state ``[r_x(0), r_y(0), v_x, v_y]``; default: the wavefront-curvature fix
        (eqs. 3.1-3.2) of the first sample on the known side, velocity zero.

    The state is ``x = [r_x(0), r_y(0), v_x, v_y]`` and the contact ``r(t) = r(0) + v t``.
    """

    times: np.ndarray
    delays: np.ndarray
    sensors: np.ndarray
    sigma: float
    sound_speed: float
    speed_bounds: tuple[float, float] | None = None
    side: int = 1
    x0: np.ndarray | None = field(default=None)

    def __post_init__(self):
        times = _frozen_array("times", self.times, (None,))
        n = times.size
        if n < 3:
            raise ValueError(f"Problem needs at least 3 samples (eq. 4.2 needs more than 4 delays), got {n}")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("times", times)
        set_("delays", _frozen_array("delays", self.delays, (n, 2)))
        set_("sensors", _frozen_array("sensors", self.sensors, (n, 3, 2)))
        set_("sigma", _positive("sigma", self.sigma))
        set_("sound_speed", _positive("sound_speed", self.sound_speed))
        set_("speed_bounds", check_speed_bounds(*(self.speed_bounds or (None, None))))
        if self.side not in (1, -1):
            raise ValueError(f"Problem.side must be +1 (starboard) or -1 (port), got {self.side!r}")
        x0 = self.x0
        if x0 is None:
            x0 = initial_state(self.sensors, self.delays, self.sound_speed, self.side)
        set_("x0", _frozen_array("x0", x0, (STATE_SIZE,)))

    # -- shape ------------------------------------------------------------------
    @property
    def samples(self) -> int:
        """Number of samples N."""
        return self.times.size

    @property
    def is_bounded(self) -> bool:
        return self.speed_bounds is not None

    @property
    def is_equality(self) -> bool:
        """True when ``S_min == S_max``: the speed is fixed."""
        return self.speed_bounds is not None and self.speed_bounds[0] == self.speed_bounds[1]

    def with_speed_bounds(self, speed_min, speed_max=None) -> "Problem":
        """The same problem with speed bounds ``(S_min, S_max)`` in L/s; ``(None)``: unbounded."""
        bounds = check_speed_bounds(speed_min, speed_max)
        return dataclasses.replace(self, speed_bounds=bounds)

    # -- model ------------------------------------------------------------------
    def contact_positions(self, x) -> np.ndarray:
        """Contact track ``r(t_k) = r(0) + v t_k``, eq. (4.4), shape (N, 2)."""
        x = np.asarray(x, dtype=float)
        return x[None, :2] + self.times[:, None] * x[None, 2:]

    def model_delays(self, x) -> np.ndarray:
        """Delays the model predicts at state x with the assumed sensors, shape (N, 2)."""
        return model_delays(self.sensors, self.contact_positions(x), self.sound_speed)

    def residuals(self, x) -> np.ndarray:
        """Weighted residuals ``f = (tau_measured - tau_model(x)) / sigma``, eq. (4.3).

        Ordered ``[tau_1(t_0), tau_2(t_0), tau_1(t_1), ...]``, shape (2N,).
        """
        return ((self.delays - self.model_delays(x)) / self.sigma).ravel()

    def residuals_and_jacobian(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Residuals and their analytic Jacobian, eqs. (A.2)-(A.5), in one pass.

        With ``rho_j`` the unit vector from sensor j toward the contact, ``d tau_j / d r =
        (rho_{j+1} - rho_j) / c`` and ``d tau_j / d v = t_k d tau_j / d r``; the residual
        Jacobian is ``-d tau / d x / sigma``, shape (2N, 4).
        """
        offsets = self.contact_positions(x)[:, None, :] - self.sensors
        dist = np.hypot(offsets[..., 0], offsets[..., 1])
        with np.errstate(invalid="ignore", divide="ignore"):  # a contact on a sensor: NaN, caught by solvers
            rho = offsets / dist[..., None]
        f = ((self.delays - np.diff(dist, axis=1) / self.sound_speed) / self.sigma).ravel()
        d_r = -np.diff(rho, axis=1) / (self.sound_speed * self.sigma)  # (N, 2, 2)
        jac = np.concatenate([d_r, d_r * self.times[:, None, None]], axis=2)
        return f, jac.reshape(-1, STATE_SIZE)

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
        """Violation of the speed bounds, ``max(0, S_min - S, S - S_max)`` in L/s (0 if unbounded)."""
        if self.speed_bounds is None:
            return 0.0
        lo, hi = self.speed_bounds
        s = self.speed(x)
        return max(0.0, lo - s, s - hi)

    # -- frame ------------------------------------------------------------------
    def reference_frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Middle sensor, forward axis, starboard normal and spacing of the assumed array at t = 0."""
        return array_frame(self.sensors[0])
