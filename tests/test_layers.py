"""The package's layers hold: every import runs downward or within its own folder, nothing imports in a
circle, and an import placed inside a function is one of the few deferred on purpose.

The imports are read from the source (the AST of every module of ``constrained_tma/`` and
``solvers/``, imports inside functions included), not from what Python happens to have loaded.
The layers, lowest first (docs/architecture.md)::

    numerics < model < scenario, solvers < front door < analysis, recording < study < claims, figures < report < cli

A module may import a module of its own layer folder or of a lower layer; two folders of one rank
(scenario and solvers, claims and figures) do not import each other. A package ``__init__`` that only
re-exports (a face) counts as its folder; the package's own ``__init__`` is the public API, a face
of every layer, and is not held to an order.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import csr_array
from scipy.sparse.csgraph import connected_components

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "constrained_tma"

# (rank, layer folder): a module's folder is the first part of its name after the package
# (``constrained_tma.figures.data`` -> ``figures``); the front door is the package root's own modules.
RANKS = {
    "numerics": 0, "model": 1, "scenario": 2, "solvers": 2, "front door": 3, "analysis": 4, "recording": 4, "study": 5,
    "claims": 6, "figures": 6, "report": 7, "cli": 8,
}
FRONT_DOOR = {PACKAGE, f"{PACKAGE}.dispatch", f"{PACKAGE}.batch", f"{PACKAGE}.metrics"}
TOP = {f"{PACKAGE}.__main__"}  # ``python -m constrained_tma``: the CLI's layer

# Imports inside a function on purpose, each with its reason: heavy libraries kept off the CLI's
# start-up path (numba's compilation cache, matplotlib). Never to dodge a circle.
DEFERRED = {
    (f"{PACKAGE}.batch", f"{PACKAGE}.solvers.gauss_newton.batch"): "numba: loaded once a batch is solved",
    (f"{PACKAGE}.study.executors", f"{PACKAGE}.solvers.gauss_newton.solver"): "numba: a worker's warm-up",
    (f"{PACKAGE}.cli.inputs", f"{PACKAGE}.figures"): "matplotlib: only the figure commands draw",
    (f"{PACKAGE}.cli.reproduce", f"{PACKAGE}.report.report"): "matplotlib (the report links the figures)",
    (f"{PACKAGE}.cli.main", f"{PACKAGE}.report.report"): "matplotlib (ctma compare's summary is the report's)",
    (f"{PACKAGE}.cli.benchmark", f"{PACKAGE}.report.benchmark"): "matplotlib: only ctma benchmark draws",
    (f"{PACKAGE}.cli.estimate", f"{PACKAGE}.figures.track"): "matplotlib: only ctma estimate draws",
}


def modules() -> dict[str, Path]:
    """Every module of the package by its import name (``solvers/`` installs as ``constrained_tma.solvers``)."""
    found = {}
    for folder, prefix in ((ROOT / PACKAGE, PACKAGE), (ROOT / "solvers", f"{PACKAGE}.solvers")):
        for path in folder.rglob("*.py"):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join([prefix, *parts])] = path
    return found


MODULES = modules()


def _base(name: str, path: Path, level: int) -> str:
    """The package a relative import of ``level`` dots in module ``name`` starts from."""
    parts = name.split(".")
    if path.name != "__init__.py":
        parts = parts[:-1]
    return ".".join(parts[: len(parts) - level + 1])


def imports(name: str) -> list[tuple[str, bool]]:
    """(imported module, inside a function) for every import of the package's own modules in ``name``."""
    path = MODULES[name]
    found = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            nested = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                found.extend((a.name, in_function) for a in child.names if a.name in MODULES)
            elif isinstance(child, ast.ImportFrom):
                base = _base(name, path, child.level) if child.level else ""
                target = ".".join(p for p in (base, child.module or "") if p)
                for alias in child.names:
                    sub = f"{target}.{alias.name}"
                    if sub in MODULES:
                        found.append((sub, in_function))
                    elif target in MODULES:
                        found.append((target, in_function))
            visit(child, nested)

    visit(ast.parse(path.read_text(encoding="utf-8")), False)
    return [(target, deferred) for target, deferred in found if target != name]


def layer(name: str) -> str:
    if name in FRONT_DOOR:
        return "front door"
    if name in TOP:
        return "cli"
    part = name.split(".")[1]
    assert part in RANKS, f"module {name} is in no layer: add its folder to RANKS (and docs/architecture.md)"
    return part


def test_every_module_is_found_and_in_a_layer():
    assert f"{PACKAGE}.model.problem" in MODULES and f"{PACKAGE}.solvers.gauss_newton.loop" in MODULES
    for name in MODULES:
        layer(name)


def test_imports_run_downward_or_within_their_folder():
    upward = [f"{name} ({layer(name)}) imports {target} ({layer(target)})"
              for name in MODULES if name != PACKAGE for target, _ in imports(name)
              if layer(target) != layer(name) and RANKS[layer(target)] >= RANKS[layer(name)]]
    assert not upward, "\n".join(upward)


def test_no_import_circle():
    graph = {name: {target for target, _ in imports(name)} for name in MODULES}
    circles = [component for component in _strongly_connected(graph) if len(component) > 1]
    assert not circles, "import circles: " + "; ".join(" <-> ".join(sorted(c)) for c in circles)


def test_an_import_inside_a_function_is_deferred_on_purpose():
    stray = [f"{name} imports {target} inside a function"
             for name in MODULES for target, deferred in imports(name) if deferred and (name, target) not in DEFERRED]
    assert not stray, "\n".join(stray) + "\n(move it to the module's top, or list it in DEFERRED with its reason)"
    listed = {(name, target) for name in MODULES for target, deferred in imports(name) if deferred}
    assert set(DEFERRED) <= listed, f"DEFERRED lists imports that are gone: {set(DEFERRED) - listed}"


@pytest.mark.parametrize("name", sorted(n for n, p in MODULES.items() if p.name == "__init__.py" and n != PACKAGE))
def test_a_package_init_only_re_exports(name):
    body = ast.parse(MODULES[name].read_text(encoding="utf-8")).body
    allowed = (ast.Import, ast.ImportFrom)
    for node in body:
        docstring = isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
        names = isinstance(node, ast.Assign) and [getattr(t, "id", None) for t in node.targets] == ["__all__"]
        assert isinstance(node, allowed) or docstring or names, (
            f"{MODULES[name]} line {node.lineno}: a package __init__ is a face (imports and __all__ only)")


def test_the_checks_see_a_planted_upward_import_and_circle():
    """The walker finds what it is meant to find: an upward import and a circle made up here."""
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert [sorted(c) for c in _strongly_connected(graph) if len(c) > 1] == [["a", "b", "c"]]
    report = f"{PACKAGE}.report.report"
    assert (f"{PACKAGE}.figures.registry", False) in imports(report)   # a real downward edge is read
    assert RANKS[layer(report)] > RANKS[layer(f"{PACKAGE}.figures.registry")]
    assert f"{PACKAGE}.cli.main" in {t for t, deferred in imports(f"{PACKAGE}.__main__")}


def _strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of ``graph`` (scipy's csgraph)."""
    nodes = sorted(set(graph) | {t for targets in graph.values() for t in targets})
    at = {node: i for i, node in enumerate(nodes)}
    edges = [(at[a], at[b]) for a, targets in graph.items() for b in targets]
    rows, cols = zip(*edges) if edges else ((), ())
    matrix = csr_array((np.ones(len(edges)), (rows, cols)), shape=(len(nodes), len(nodes)))
    _, labels = connected_components(matrix, directed=True, connection="strong")
    return [[nodes[i] for i in np.flatnonzero(labels == label)] for label in np.unique(labels)]


def test_every_package_folder_is_installed():
    """pyproject.toml lists the packages by name (solvers/ and scenarios/ are mapped): a folder left
    out would be missing from ``pip install .`` though the checkout imports it."""
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]["packages"])
    folders = {name for name, path in MODULES.items() if path.name == "__init__.py"}
    assert folders <= listed, f"packages missing from pyproject.toml: {sorted(folders - listed)}"
