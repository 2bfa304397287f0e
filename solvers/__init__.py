"""The solvers, chosen by name (a face: the registry is :mod:`.registry`; each family has its folder,
``gauss_newton/``, ``sqp/``, ``ipopt/``, ``scipy_/``, on the interface of :mod:`.base`)."""

from .registry import REGISTRY, VARIANTS, available_solvers, families, get_solver, is_installed, names

__all__ = ["REGISTRY", "VARIANTS", "available_solvers", "families", "get_solver", "is_installed", "names"]
