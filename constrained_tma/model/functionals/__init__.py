"""Functionals of the state and their kinds: the bound functional solvers evaluate
(:mod:`.bound`), the interface they ask of it (:mod:`.kind`) and one module per built-in kind
(:mod:`.norm`, :mod:`.angle`, :mod:`.linear`). A face: it only re-exports."""

from .angle import ANGLE
from .bound import BoundFunctional
from .kind import DEG, USER, Form, Kind, PlanarKind, ValueForm, kind_of
from .linear import LINEAR
from .norm import NORM

__all__ = ["ANGLE", "BoundFunctional", "DEG", "Form", "Kind", "LINEAR", "NORM", "PlanarKind", "USER",
           "ValueForm", "kind_of"]
