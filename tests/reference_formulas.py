"""The model and the built-in functionals of eq. (4.8), written again for the reference.

Independent of ``constrained_tma.model.problem`` and ``constrained_tma.model.constraints``: from DESIGN
sections 3 and 5.1 and the scale rule of the constraints module docstring; see
:mod:`reference`. Functionals are identified by their *name* (``speed``, ``course``,
``range_at(t)``, ``bearing_at(t)``, ``offset_at(t)``) and sample time; angles are degrees
clockwise from north, in [0, 360) from :func:`value`, and relative to the arc's middle in
[-180, 180) from :func:`branch_value`.
"""

from __future__ import annotations

import math

import numpy as np

DEG = 180.0 / math.pi
SCALE_FLOOR = {"speed": 1e-12, "range": 1.0, "offset": 1.0}   # constraints module docstring


# -- model, from scratch ---------------------------------------------------------------------------
def positions(problem, x) -> np.ndarray:
    """``r(t_k) = r(0) + v t_k`` (N, 2)."""
    x = np.asarray(x, dtype=float)
    return np.outer(np.ones_like(problem.times), x[:2]) + np.outer(problem.times, x[2:])


def _to_sensors(problem, x):
    """Offsets ``r(t) - a_i(t)`` (N, 3, 2) and ranges ``R_i`` (N, 3)."""
    d = positions(problem, x)[:, None, :] - problem.sensors
    return d, np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)


def residuals(problem, x) -> np.ndarray:
    """``f = (tau_measured - tau_model(x)) / sigma``, eq. (4.3), interleaved per sample."""
    _, R = _to_sensors(problem, x)
    model = np.stack([R[:, 1] - R[:, 0], R[:, 2] - R[:, 1]], axis=1) / problem.sound_speed
    return ((problem.delays - model) / _sigma(problem)).reshape(-1)


def _sigma(problem) -> np.ndarray:
    """Each delay's std (N, 2) from ``problem.sigma``: one number, or (N,) per sample, or (N, 2)."""
    sigma = np.asarray(problem.sigma, dtype=float)
    n = problem.times.size
    return np.broadcast_to(sigma[:, None] if sigma.shape == (n,) else sigma, (n, 2))


def jacobian(problem, x) -> np.ndarray:
    """``df/dx`` (2N, 4) from ``dR_i/dr(0) = (r - a_i) / R_i``, ``dR_i/dv = t dR_i/dr(0)``."""
    d, R = _to_sensors(problem, x)
    unit = d / R[..., None]
    dtau = np.stack([unit[:, 1] - unit[:, 0], unit[:, 2] - unit[:, 1]], axis=1) / problem.sound_speed  # (N,2,2)
    t = problem.times[:, None, None]
    return -(np.concatenate([dtau, t * dtau], axis=2) / _sigma(problem)[..., None]).reshape(-1, 4)


def cost(problem, x) -> float:
    f = residuals(problem, x)
    return float(f @ f)


def cost_gradient(problem, x) -> np.ndarray:
    return 2.0 * jacobian(problem, x).T @ residuals(problem, x)


def straight_sensors(times, observer_speed, heading_deg, spacing=1.0) -> np.ndarray:
    """``a_i(t) = S0 t unit(C0) - i L unit(C0)``, DESIGN section 3 (a straight array)."""
    u = np.array([math.sin(math.radians(heading_deg)), math.cos(math.radians(heading_deg))])
    return np.array([[observer_speed * t * u - i * spacing * u for i in (1, 2, 3)] for t in times])


# -- functionals, from scratch ----------------------------------------------------------------------
def _family(constraint) -> str:
    if getattr(constraint.q, "kind", None) == "user":
        return "user"
    name = str(constraint.q.name)
    for family in ("speed", "course", "range", "bearing", "offset"):
        if name.startswith(family):
            return family
    raise ValueError(f"reference: no independent formula for {name!r}")


def _sample(problem, t) -> int:
    return int(np.argmin(np.abs(problem.times - t)))


def _user(constraint, what, x):
    """A user-written functional through its own callables (a missing Hessian: zero)."""
    fun = getattr(constraint.q, what)
    if fun is None:
        return np.zeros((4, 4))
    out = fun(np.asarray(x, dtype=float))
    return float(out) if what == "value" else np.asarray(out, dtype=float)


def affine(constraint, problem):
    """``(M, c)`` with the functional a function of ``u = M x - c``: velocity, or ``r(t) - p``."""
    family = _family(constraint)
    if family in ("speed", "course"):
        return np.array([[0, 0, 1.0, 0], [0, 0, 0, 1.0]]), np.zeros(2)
    k = _sample(problem, constraint.q.time)
    t = problem.times[k]
    M = np.array([[1.0, 0, t, 0], [0, 1.0, 0, t]])
    a1, a2, a3 = problem.sensors[k]
    if family == "offset":
        axis = (a1 - a3) / np.linalg.norm(a1 - a3)          # forward, sensor 3 -> sensor 1
        normal = np.array([axis[1], -axis[0]])               # starboard: n(C) = (cos C, -sin C)
        return (normal @ M)[None, :], np.array([normal @ (0.5 * (a1 + a3))])
    return M, a2.copy()


def _mapped(constraint, problem, x) -> tuple[np.ndarray, np.ndarray]:
    """``M`` and ``u = M x - c`` of a built-in functional at x."""
    M, c = affine(constraint, problem)
    return M, M @ np.asarray(x, dtype=float) - c


def angular(constraint) -> bool:
    return _family(constraint) in ("course", "bearing")


def value(constraint, problem, x) -> float:
    """The functional's value; angles in [0, 360)."""
    if _family(constraint) == "user":
        return _user(constraint, "value", x)
    M, u = _mapped(constraint, problem, x)
    if _family(constraint) == "offset":
        return float(u[0])
    if angular(constraint):
        return math.degrees(math.atan2(u[0], u[1])) % 360.0
    return math.hypot(u[0], u[1])


def arc(constraint) -> tuple[float, float]:
    """Centre and half-width (deg) of an angular constraint's arc from lo clockwise to hi."""
    lo, hi = constraint.lo, constraint.hi
    width = (hi - lo) % 360.0 if hi - lo != 360.0 else 360.0
    return (lo + 0.5 * width) % 360.0, 0.5 * width


def branch_value(constraint, problem, x) -> float:
    """Angles as ``a - centre`` wrapped to [-180, 180); others as their value."""
    q = value(constraint, problem, x)
    if not angular(constraint):
        return q
    centre, _ = arc(constraint)
    return (q - centre + 180.0) % 360.0 - 180.0


def limits(constraint) -> tuple[float, float]:
    """Bounds on :func:`branch_value` (-inf/inf for a missing side)."""
    if angular(constraint):
        _, half = arc(constraint)
        return -half, half
    return (-math.inf if constraint.lo is None else constraint.lo,
            math.inf if constraint.hi is None else constraint.hi)


def gradient(constraint, problem, x) -> np.ndarray:
    if _family(constraint) == "user":
        return _user(constraint, "gradient", x)
    M, u = _mapped(constraint, problem, x)
    if _family(constraint) == "offset":
        return M[0].copy()
    r2 = u @ u
    if angular(constraint):          # d atan2(u_x, u_y) = (u_y, -u_x) / |u|^2
        return DEG * np.array([u[1], -u[0]]) / r2 @ M
    return u / math.sqrt(r2) @ M


def hessian(constraint, problem, x) -> np.ndarray:
    if _family(constraint) == "user":
        return _user(constraint, "hessian", x)
    M, u = _mapped(constraint, problem, x)
    if _family(constraint) == "offset":
        return np.zeros((4, 4))
    r2 = u @ u
    if angular(constraint):
        a, b = u
        h = DEG * np.array([[-2 * a * b, a * a - b * b], [a * a - b * b, 2 * a * b]]) / r2**2
    else:
        h = (np.eye(2) - np.outer(u, u) / r2) / math.sqrt(r2)
    return M.T @ h @ M


def violation(constraint, problem, x) -> float:
    """Distance outside the bounds in the functional's unit; an arc by going round the circle."""
    q = value(constraint, problem, x)
    if angular(constraint):
        lo = constraint.lo
        width = 2.0 * arc(constraint)[1]
        d = (q - lo) % 360.0                    # clockwise from lo
        return 0.0 if d <= width else min(d - width, 360.0 - d)
    lo, hi = limits(constraint)
    return max(0.0, lo - q, q - hi)


def scale(constraint) -> float:
    """Feasibility scale: 1 deg for an angle; else max(floor, |finite bounds|), a user
    functional's floor its ``scale``."""
    if angular(constraint):
        return 1.0
    family = _family(constraint)
    floor = float(constraint.q.scale) if family == "user" else SCALE_FLOOR[family]
    return max([floor, *(abs(b) for b in (constraint.lo, constraint.hi) if b is not None)])


def max_violation(problem, x) -> float:
    """Largest violation over its scale, 0 without constraints."""
    return max([0.0, *(violation(c, problem, x) / scale(c) for c in problem.constraints)])
