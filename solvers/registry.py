"""Solver registry: names -> solver classes, importable without any optional dependency.

| name          | module                    | iterations count              | evaluations count                       |
|---------------|---------------------------|-------------------------------|-----------------------------------------|
| gauss-newton  | gauss_newton/solver.py    | Gauss-Newton steps taken      | residual evaluations (steps + halvings) |
| gauss-newton-paper | gauss_newton/solver.py | as gauss-newton         | as gauss-newton                         |
| ipopt         | ipopt/solver.py           | IPOPT iterations (iter_count) | cost evaluations (n_call_nlp_f)         |
| sqp-box       | sqp/solver.py             | SQP steps, accepted/rejected  | residual evaluations (start + trials)   |
| sqp-soc       | sqp/solver.py             | SQP steps, accepted/rejected  | residual evaluations (start + trials)   |
| scipy-lsq     | scipy_/solver.py          | Jacobian evaluations (njev)   | residual evaluations (nfev)             |
| scipy-slsqp   | scipy_/solver.py          | SLSQP iterations (nit)        | cost+gradient evaluations (nfev)        |

Each entry names the module and class and the import names the solver needs; listing the
names imports none of them.
"""

from __future__ import annotations

import importlib
import importlib.util
from functools import lru_cache

# name -> (module under constrained_tma.solvers, class name, required import names, pip hint)
REGISTRY: dict[str, tuple[str, str, tuple[str, ...], str]] = {
    "gauss-newton": ("gauss_newton.solver", "GaussNewton", ("numpy", "scipy"), "scipy"),
    # the paper's iteration: gauss-newton with its slack="paper" and no curvature rows, correction
    # or feasibility step as defaults (docs/solvers.md)
    "gauss-newton-paper": ("gauss_newton.solver", "GaussNewtonPaper", ("numpy", "scipy"), "scipy"),
    "ipopt": ("ipopt.solver", "Ipopt", ("casadi",), "casadi"),
    "sqp-box": ("sqp.solver", "SqpBox", ("qpsolvers",), "qpsolvers"),
    "sqp-soc": ("sqp.solver", "SqpSoc", ("clarabel",), "clarabel"),
    "scipy-lsq": ("scipy_.solver", "ScipyLeastSquares", ("scipy",), "scipy"),
    "scipy-slsqp": ("scipy_.solver", "ScipySlsqp", ("scipy",), "scipy"),
}


# A variant is a registered name for a family member with other defaults (the same code): tests of
# a solver's correctness run on the families, a variant's own test checks it equals its family
# with those options.
VARIANTS: dict[str, str] = {"gauss-newton-paper": "gauss-newton"}


def names() -> list[str]:
    """Every registered solver name, installed or not."""
    return list(REGISTRY)


def families() -> list[str]:
    """Every registered solver name but the variants (:data:`VARIANTS`)."""
    return [name for name in REGISTRY if name not in VARIANTS]


def is_installed(name: str) -> bool:
    """True when every import the solver needs can be found (nothing is imported)."""
    return all(importlib.util.find_spec(mod) is not None for mod in REGISTRY[name][2])


def available_solvers() -> list[str]:
    """Installed solver names, in registry order."""
    return [name for name in REGISTRY if is_installed(name)]


@lru_cache(maxsize=None)
def get_solver(name: str):
    """The solver instance registered under ``name`` (one instance per process)."""
    if name not in REGISTRY:
        raise ValueError(f"unknown solver {name!r}; available: {', '.join(available_solvers())}")
    module, cls, requires, hint = REGISTRY[name]
    missing = [mod for mod in requires if importlib.util.find_spec(mod) is None]
    if missing:
        raise ImportError(
            f"solver {name!r} requires that the optional package `{missing[0]}` is installed: "
            f"pip install {hint}"
        )
    return getattr(importlib.import_module(f"{__package__}.{module}"), cls)()
