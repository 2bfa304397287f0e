"""Constraints written in absolute units, as a user states them for a recording:
``"speed <= 4 m/s"``, ``"1 kn <= speed <= 8 kn"``, ``"course in [30, 60] deg"``,
``"range >= 2 km"``, ``"known side"``.

Grammar (one constraint per string, case-insensitive, spaces free)
    ``NAME OP VALUE UNIT``            OP one of ``<=``, ``>=``, ``==`` (``<``, ``>``, ``=`` read alike)
    ``VALUE UNIT <= NAME <= VALUE UNIT``
    ``NAME in [VALUE, VALUE] UNIT``
    ``known side``                    the contact's known side of the array at the window's start

Names and units: ``speed`` (m/s, kn, km/h, L/s), ``course`` (deg; an arc, both ends needed,
which may cross north), ``range`` (m, km, L) and ``bearing`` (deg, both ends) of the contact
from the middle sensor at the time the window's state refers to. A speed or range with one
end is bounded on that side only (a speed's lower end defaults to 0). Values are converted to
the Problem's units (L, L/s) with the recording's sensor spacing.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from ..model.constraints import Constraint, bearing_at, course, range_at, speed
from ..recording.units import POSITION_UNITS, SPEED_UNITS

__all__ = ["LimitSpec", "parse_limit", "parse_limits"]

NAMES = ("speed", "course", "range", "bearing")
# unit (lower case) -> (quantity, factor to m/s, deg or m; None: L/s or L, over the spacing): a recording's units
_UNITS = {**{u.lower(): ("speed", f) for u, f in SPEED_UNITS.items()},
          **{u.lower(): ("length", f) for u, f in POSITION_UNITS.items()}, "deg": ("angle", 1.0)}
_QUANTITY = {"speed": "speed", "course": "angle", "range": "length", "bearing": "angle"}
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?"
_OPS = {"<=": "<=", "<": "<=", ">=": ">=", ">": ">=", "==": "==", "=": "=="}
_ONE = re.compile(rf"^(?P<name>[a-z]+)\s*(?P<op><=|>=|==|<|>|=)\s*(?P<v>{_NUMBER})\s*(?P<u>[a-z/]+)$")
_TWO = re.compile(rf"^(?P<v1>{_NUMBER})\s*(?P<u1>[a-z/]+)\s*<=?\s*(?P<name>[a-z]+)\s*<=?\s*(?P<v2>{_NUMBER})\s*"
                  r"(?P<u2>[a-z/]+)$")
_IN = re.compile(rf"^(?P<name>[a-z]+)\s+in\s*\[\s*(?P<v1>{_NUMBER})\s*,\s*(?P<v2>{_NUMBER})\s*\]\s*(?P<u>[a-z/]+)$")


@dataclass(frozen=True)
class LimitSpec:
    """One parsed constraint in the Problem's units: ``name`` (or ``"known side"``), ``lo`` and
    ``hi`` (None: unbounded on that side), and the text it came from."""

    name: str
    lo: float | None
    hi: float | None
    text: str

    def constraint(self, at: float) -> Constraint | None:
        """The :class:`Constraint` for a window whose state refers to sample time ``at`` (s, of
        the window's Problem); None for ``known side`` (``Problem.with_known_side``)."""
        if self.name == "known side":
            return None
        functional = {"speed": speed, "course": course}.get(self.name)
        q = functional() if functional else (range_at if self.name == "range" else bearing_at)(at)
        return Constraint(q, self.lo, self.hi, label=self.text)


def _value(text: str, value: str, unit: str, name: str, spacing_m: float) -> float:
    if unit not in _UNITS:
        raise ValueError(f"constraint {text!r}: unknown unit {unit!r} (one of {', '.join(_UNITS)})")
    quantity, factor = _UNITS[unit]
    if quantity != _QUANTITY[name]:
        units = ", ".join(u for u, (q, _) in _UNITS.items() if q == _QUANTITY[name])
        raise ValueError(f"constraint {text!r}: {name} takes {units}, not {unit!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"constraint {text!r}: {value!r} is not a finite number")
    if quantity == "angle":
        return number
    return number if factor is None else number * factor / spacing_m    # to L or L/s


def _checked(spec: LimitSpec) -> LimitSpec:
    if spec.name in ("course", "bearing") and (spec.lo is None or spec.hi is None):
        raise ValueError(f"constraint {spec.text!r}: {spec.name} is an arc and needs both ends, "
                         f"e.g. '{spec.name} in [30, 60] deg'")
    lo = 0.0 if spec.name == "speed" and spec.lo is None else spec.lo
    if spec.name in ("speed", "range") and ((lo is not None and lo < 0.0) or (spec.hi is not None and spec.hi < 0.0)):
        raise ValueError(f"constraint {spec.text!r}: a {spec.name} bound must be >= 0")
    if spec.name in ("speed", "range") and lo is not None and spec.hi is not None and lo > spec.hi:
        raise ValueError(f"constraint {spec.text!r}: the lower end exceeds the upper")
    return LimitSpec(spec.name, lo, spec.hi, spec.text)


def parse_limit(text: str, spacing_m: float) -> LimitSpec:
    """One constraint string (module docstring) as a :class:`LimitSpec`; ``ValueError`` naming
    the string and what is wrong."""
    raw = str(text).strip()
    body = " ".join(raw.lower().split())
    if body == "known side":
        return LimitSpec("known side", None, None, raw)
    match = _ONE.match(body) or _TWO.match(body) or _IN.match(body)
    if match is None and re.search(rf"{_NUMBER}\s*(\]|$)", body):
        raise ValueError(f"constraint {raw!r}: a number without a unit; write e.g. 'speed <= 4 m/s', "
                         "'course in [30, 60] deg' (units: m/s, kn, km/h, L/s; m, km, L; deg)")
    if match is None:
        raise ValueError(f"constraint {raw!r}: not understood; write e.g. 'speed <= 4 m/s', "
                         "'1 kn <= speed <= 8 kn', 'course in [30, 60] deg', 'range >= 2 km' or 'known side'")
    name = match["name"]
    if name not in NAMES:
        raise ValueError(f"constraint {raw!r}: unknown quantity {name!r} (one of {', '.join(NAMES)}, or 'known side')")
    groups = match.groupdict()
    if "op" in groups:
        value = _value(raw, match["v"], match["u"], name, spacing_m)
        op = _OPS[match["op"]]
        lo, hi = {"<=": (None, value), ">=": (value, None), "==": (value, value)}[op]
    else:
        u1, u2 = groups.get("u1") or groups["u"], groups.get("u2") or groups["u"]
        lo, hi = _value(raw, match["v1"], u1, name, spacing_m), _value(raw, match["v2"], u2, name, spacing_m)
    return _checked(LimitSpec(name, lo, hi, raw))


def parse_limits(texts, spacing_m: float) -> tuple[LimitSpec, ...]:
    """Every constraint string of ``texts`` parsed (:func:`parse_limit`)."""
    return tuple(parse_limit(text, spacing_m) for text in texts or ())
