"""General bounds of eq. (4.8): functionals ``q(x)`` and constraints ``lo <= q(x) <= hi``.

The paper bounds a vector of functionals of the state ``x = [r_x(0), r_y(0), v_x, v_y]``;
speed is the one its figures use. Every built-in functional is one of three *kinds*, each a
function of an affine map ``u = M x - c`` of the state (M is 2 x 4, or 1 x 4 for a linear one);
a kind owns, in one module, everything solvers need of it (:mod:`constrained_tma.model.functionals`,
and ``docs/constraints.md`` for writing a new one):

============  =============================================  ===================  ==============
functional    value                                          ``M``                ``c``
============  =============================================  ===================  ==============
speed()       ``|v|`` (L/s), kind ``norm``                   ``[0 I]``            0
course()      ``atan2(v_x, v_y)`` (deg), kind ``angle``      ``[0 I]``            0
range_at(t)   ``|r(t) - a_2(t)|`` (L), kind ``norm``         ``[I tI]``           ``a_2(t)``
bearing_at(t) direction of ``r(t) - a_2(t)`` (deg), angle    ``[I tI]``           ``a_2(t)``
offset_at(t)  ``n(t) . (r(t) - m(t))`` (L), kind ``linear``  ``n(t)^T [I tI]``    ``n . m(t)``
============  =============================================  ===================  ==============

with ``a_2(t)`` the middle sensor's *assumed* position at sample time t, ``m(t)`` the midpoint
of sensors 1 and 3 (a point of the array axis) and ``n(t)`` the starboard normal of the axis
from sensor 3 to sensor 1 (:func:`constrained_tma.model.geometry.array_frame`). A user writes
:class:`Constraint` with an *unbound* functional (``speed()``, ``range_at(0.0)``); the
Problem binds it to its own sample times and assumed sensors (:meth:`Functional.bind`) and
solvers see only the bound :class:`Bound` records of ``problem.bounds`` (their functional:
:class:`~constrained_tma.model.functionals.BoundFunctional`, re-exported here).

Angular functionals
    An arc ``[lo, hi]`` in degrees may cross north (``[350, 20]``). It is evaluated on the
    branch centred on the arc's middle ``m``: ``q = m + wrap(angle - m)`` in ``(m - 180, m +
    180]`` (computed as ``m + atan2(sin(angle - m), cos(angle - m))``), so the constraint is
    smooth inside and around the arc, and its bounds become ``m -+ width / 2``. An arc needs
    both ends and is at most 360 degrees wide.

Singular points
    ``norm`` and ``angle`` functionals have no gradient where ``u = 0`` (speed and course at
    ``v = 0``, range and bearing with the contact on the middle sensor): ``gradient`` is NaN
    there and :meth:`BoundFunctional.singular` is true. Each solver documents what it does
    there (most leave the constraint out of the step at that iterate).

User-written functionals
    Anything with a ``name``, and ``value(x) -> float``, ``gradient(x) -> (4,)`` and
    ``hessian(x) -> (4, 4)`` callables works with every solver that can take it
    (:class:`UserFunctional` wraps three callables). A solver that needs more (``ipopt``
    needs a symbolic form) refuses such a Problem with ``ValueError`` before solving. An
    optional ``bind(problem, center)`` method is called with the Problem when one is given;
    an optional ``scale`` (default 1) sets the feasibility scale below.

Feasibility scale
    Violations of constraints in different units are compared through each constraint's
    *scale*: the largest finite ``|lo|, |hi|`` of a norm or linear functional, floored at the
    functional's ``scale_floor`` (speed 1e-12 L/s, range and offset 1 L), and 1 degree for an
    angular one. ``Problem.max_violation(x)`` is the largest violation over scale; the front
    door accepts a Result when it is at most :data:`constrained_tma.numerics.tolerances.FEASIBILITY_RTOL`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .functionals import ANGLE, LINEAR, NORM, USER, BoundFunctional, Kind
from .geometry import array_frame

__all__ = [
    "Bound", "BoundFunctional", "Constraint", "Functional", "UserFunctional",
    "axis_offset", "bearing_at", "course", "offset_at", "range_at", "relative_position", "speed", "velocity",
]


# -- unbound functionals: what users write --------------------------------------------------------
def velocity(problem, k) -> tuple[np.ndarray, np.ndarray]:
    """``u = v``: ``M = [0 I]``, ``c = 0`` (speed, course)."""
    return np.hstack([np.zeros((2, 2)), np.eye(2)]), np.zeros(2)


def relative_position(problem, k) -> tuple[np.ndarray, np.ndarray]:
    """``u = r(t_k) - a_2(t_k)``: ``M = [I t_k I]``, ``c = a_2(t_k)`` (range, bearing)."""
    position = np.hstack([np.eye(2), float(problem.times[k]) * np.eye(2)])   # r(t) = r(0) + t v
    return position, problem.sensors[k][1].copy()


def axis_offset(problem, k) -> tuple[np.ndarray, np.ndarray]:
    """``u = n . (r(t_k) - m(t_k))``: ``M = n^T [I t_k I]``, ``c = n . m`` (offset)."""
    sensors = problem.sensors[k]
    _, _, normal, _ = array_frame(sensors)
    position = np.hstack([np.eye(2), float(problem.times[k]) * np.eye(2)])
    midpoint = 0.5 * (sensors[0] + sensors[2])
    return (normal @ position)[None, :], np.array([float(normal @ midpoint)])


@dataclass(frozen=True)
class Functional:
    """A functional before it is bound to a Problem (:func:`speed`, :func:`range_at`...): its kind
    (:mod:`constrained_tma.model.functionals`) of the affine map ``u = M x - c`` that ``affine(problem,
    k)`` gives, ``k`` the index of the sample time ``time`` (s; ``None`` for speed and course, and
    then k is None).
    """

    name: str
    kind: Kind
    unit: str
    time: float | None = None
    scale_floor: float = 1.0
    affine: Callable[[Any, int | None], tuple[np.ndarray, np.ndarray]] = field(default=velocity, repr=False)

    def __str__(self) -> str:
        return self.name

    @property
    def angular(self) -> bool:
        return self.kind.angular

    def bind(self, problem, center: float = 0.0) -> BoundFunctional:
        """This functional on ``problem``'s assumed array; ``center`` (deg) is an angular
        functional's branch centre. A ``time`` that is not a sample time raises ``ValueError``."""
        k = None
        if self.time is not None:
            try:
                k = problem.sample_index(self.time)
            except ValueError as exc:
                raise ValueError(f"{self.name}: {exc}") from None
        matrix, offset = (np.array(a, dtype=float) for a in self.affine(problem, k))
        matrix.setflags(write=False)
        offset.setflags(write=False)
        return BoundFunctional(name=self.name, kind=self.kind, matrix=matrix, offset=offset, unit=self.unit,
                               center=float(center), scale_floor=self.scale_floor)


def _time(t, name: str) -> float:
    if isinstance(t, bool) or not isinstance(t, (int, float, np.floating, np.integer)) or not math.isfinite(t):
        raise ValueError(f"{name}: t must be a finite number of seconds, got {t!r}")
    return float(t)


def speed() -> Functional:
    """Contact speed ``|v|`` in L/s."""
    return Functional("speed", NORM, "L/s", scale_floor=1e-12)


def course() -> Functional:
    """Contact course in degrees clockwise from north."""
    return Functional("course", ANGLE, "deg")


def range_at(t: float = 0.0) -> Functional:
    """Distance (L) of the contact ``r(t)`` from the middle sensor's assumed position at sample time t (s)."""
    t = _time(t, "range_at")
    return Functional(f"range_at({t:g})", NORM, "L", time=t, affine=relative_position)


def bearing_at(t: float = 0.0) -> Functional:
    """True bearing (deg) of ``r(t)`` from the middle sensor's assumed position at sample time t (s)."""
    t = _time(t, "bearing_at")
    return Functional(f"bearing_at({t:g})", ANGLE, "deg", time=t, affine=relative_position)


def offset_at(t: float = 0.0) -> Functional:
    """Signed distance (L) of ``r(t)`` from the assumed array axis at t (through sensors 1 and 3),
    positive to starboard of the observer's heading."""
    t = _time(t, "offset_at")
    return Functional(f"offset_at({t:g})", LINEAR, "L", time=t, affine=axis_offset)


@dataclass(frozen=True, eq=False)
class UserFunctional:
    """A user-written functional from three callables of the state x (4,).

    ``hessian`` may be ``None`` (solvers that use curvature then leave it out). ``scale`` is the
    feasibility scale floor in the functional's unit. ``ipopt`` refuses a Problem with one.
    """

    name: str
    value: Callable[[np.ndarray], float]
    gradient: Callable[[np.ndarray], np.ndarray]
    hessian: Callable[[np.ndarray], np.ndarray] | None = None
    unit: str = ""
    scale: float = 1.0
    kind: Kind = field(default=USER, init=False)

    angular = False

    def __str__(self) -> str:
        return self.name

    @property
    def scale_floor(self) -> float:
        return self.scale

    def singular(self, x) -> bool:
        return not np.all(np.isfinite(self.gradient(x)))


def _is_functional(q) -> bool:
    return isinstance(q, (Functional, BoundFunctional)) or all(
        callable(getattr(q, attr, None)) for attr in ("value", "gradient")) and isinstance(getattr(q, "name", None), str)


# -- constraints ----------------------------------------------------------------------------------
def _limit(value, which: str, where: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{where}: {which} must be a number or None, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{where}: {which} = {value!r} must be finite (use None for no bound)")
    return value


@dataclass(frozen=True)
class Constraint:
    """``lo <= q(x) <= hi``, eq. (4.8); ``lo == hi``: an equality; ``lo`` or ``hi`` may be ``None``.

    ``q`` is a functional (:func:`speed`, :func:`course`, :func:`range_at`, :func:`bearing_at`,
    :func:`offset_at`, or a user-written one), ``lo``/``hi`` are in its unit. For an angular
    functional ``[lo, hi]`` is an arc in degrees that may cross north (``lo > hi``); it needs
    both ends and is at most 360 degrees wide. ``label`` names the constraint in violations and
    tables (default: the functional's name). Every refusal is a ``ValueError`` naming the
    constraint and the value.
    """

    q: Any
    lo: float | None = None
    hi: float | None = None
    label: str | None = None

    def __post_init__(self):
        if not _is_functional(self.q):
            raise ValueError(f"Constraint: q must be a functional (speed(), course(), range_at(t), ...) or an "
                             f"object with name, value, gradient and hessian; got {self.q!r}")
        name = self.label if self.label is not None else str(self.q.name)
        if not isinstance(name, str) or not name:
            raise ValueError(f"Constraint({self.q.name}): label must be a non-empty string, got {self.label!r}")
        where = f"Constraint {name!r}"
        lo, hi = _limit(self.lo, "lo", where), _limit(self.hi, "hi", where)
        if lo is None and hi is None:
            raise ValueError(f"{where}: needs lo or hi (both are None)")
        if getattr(self.q, "angular", False):
            if lo is None or hi is None:
                raise ValueError(f"{where}: an angular arc needs both ends, got lo={lo!r}, hi={hi!r}")
            if self.width_of(lo, hi) > 360.0:
                raise ValueError(f"{where}: the arc [{lo!r}, {hi!r}] deg is {self.width_of(lo, hi):g} deg wide; "
                                 "at most 360")
        elif lo is not None and hi is not None and lo > hi:
            raise ValueError(f"{where}: needs lo <= hi, got lo={lo!r} > hi={hi!r}")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)
        object.__setattr__(self, "label", name)

    @staticmethod
    def width_of(lo: float, hi: float) -> float:
        """Width (deg) of the arc from ``lo`` clockwise to ``hi`` (crossing north when ``hi < lo``)."""
        return hi - lo if hi >= lo else hi - lo + 360.0

    @property
    def is_equality(self) -> bool:
        return self.lo is not None and self.lo == self.hi

    def describe(self) -> str:
        """``"speed in [0.01, 0.03] L/s"``, ``"offset_at(0) >= 0 L"``: for tables and reports."""
        unit = getattr(self.q, "unit", "")
        unit = f" {unit}" if unit else ""
        name = str(self.q.name) if self.label == str(self.q.name) else f"{self.label}: {self.q.name}"
        if self.is_equality:
            return f"{name} = {self.lo:.6g}{unit}"
        if self.lo is None:
            return f"{name} <= {self.hi:.6g}{unit}"
        if self.hi is None:
            return f"{name} >= {self.lo:.6g}{unit}"
        return f"{name} in [{self.lo:.6g}, {self.hi:.6g}]{unit}"

    def bind(self, problem) -> "Bound":
        """This constraint on ``problem``: the bound functional and numeric bounds solvers use."""
        lo = -math.inf if self.lo is None else self.lo
        hi = math.inf if self.hi is None else self.hi
        center = 0.0
        angular = bool(getattr(self.q, "angular", False))
        if angular:
            width = self.width_of(lo, hi)
            center = lo + 0.5 * width
            lo, hi = center - 0.5 * width, center + 0.5 * width
        try:
            q = self.q.bind(problem, center) if callable(getattr(self.q, "bind", None)) else self.q
        except ValueError as exc:
            raise ValueError(f"Constraint {self.label!r}: {exc}") from None
        if angular:
            scale = 1.0
        else:
            finite = [abs(b) for b in (lo, hi) if math.isfinite(b)]
            scale = max([float(getattr(q, "scale_floor", 1.0)), *finite])
        return Bound(constraint=self, q=q, lower=lo, upper=hi, scale=scale)


@dataclass(frozen=True, eq=False)
class Bound:
    """A constraint bound to a Problem: ``lower <= q(x) <= upper`` with ``-inf``/``inf`` for a
    missing side and an angular arc unwrapped about its centre; ``scale`` is the feasibility
    scale of the module docstring. This is what solvers read (``problem.bounds``)."""

    constraint: Constraint
    q: Any
    lower: float
    upper: float
    scale: float

    @property
    def label(self) -> str:
        return self.constraint.label

    @property
    def is_equality(self) -> bool:
        return self.lower == self.upper

    @property
    def has_lower(self) -> bool:
        return math.isfinite(self.lower)

    @property
    def has_upper(self) -> bool:
        return math.isfinite(self.upper)

    def value(self, x) -> float:
        return float(self.q.value(x))

    def violation(self, x) -> float:
        """``max(0, lower - q, q - upper)`` in the functional's unit (NaN if q is not finite)."""
        return self.violation_of(self.value(x))

    def violation_of(self, q: float) -> float:
        """:meth:`violation` where the functional's value is ``q``."""
        if not math.isfinite(q):
            return math.nan
        return max(0.0, self.lower - q, q - self.upper)
