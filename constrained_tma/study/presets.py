"""Settings presets of the benchmark: each solver's own tolerances at three accuracies.

qpbenchmark's idea (``default`` / ``high_accuracy`` / ``low_accuracy``) for our solvers. Each
solver stops on its own tests, so "the same tolerance" would not mean the same accuracy; the
presets aim at comparable *relative accuracy of the cost and the state*:

==============  =======================================  ===========  ===========  =============
solver          options                                  low          default      high
==============  =======================================  ===========  ===========  =============
gauss-newton    rtol; xtol; feas_rtol                    1e-5; 1e-8;  1e-9; 1e-12; 1e-12; 1e-15;
                                                         1e-5         1e-7         1e-9
ipopt           tol                                      1e-6         1e-10        1e-12
sqp-box/-soc    tol; feas_rtol                           1e-6; 1e-6   1e-12; 1e-9  1e-14; 1e-11
scipy-lsq       ftol = xtol = gtol                       1e-5         1e-8         1e-14
scipy-slsqp     ftol (absolute, on PI / 2)               1e-6         1e-12        1e-14
==============  =======================================  ===========  ===========  =============

A variant takes its family's row (``gauss-newton-paper`` gauss-newton's). ``default`` is each
solver's own defaults (``Solver.defaults``: what ``ctma.solve`` runs); ``low_accuracy`` about
4-6 digits of the cost, ``high_accuracy`` as far as round-off allows (the cost of the paper's
problems is known to about 1e-12 relative: a tolerance below that only runs into round-off:
gauss-newton at ``rtol = 1e-13`` stalls on 7 of the 261 ``paper`` problems, its model predicting
a decrease that no halving can realize, and succeeds on all of them at 1e-12). ``scipy-lsq`` and
SLSQP's ``ftol`` are as close to the others' meaning as their tests allow: least_squares'
``ftol`` is a relative cost change, SLSQP's ``acc`` an absolute one on ``PI / 2`` (whose minimum
is about N on noisy problems).
``ctma benchmark --option KEY=VALUE`` overrides a preset's value (for every selected solver that has KEY).
"""

from __future__ import annotations

from ..solvers import VARIANTS

__all__ = ["PRESETS", "preset_options"]

_GAUSS_NEWTON = {"low_accuracy": {"rtol": 1e-5, "xtol": 1e-8, "feas_rtol": 1e-5},
                 "high_accuracy": {"rtol": 1e-12, "xtol": 1e-15, "feas_rtol": 1e-9}}
_SQP = {"low_accuracy": {"tol": 1e-6, "feas_rtol": 1e-6}, "high_accuracy": {"tol": 1e-14, "feas_rtol": 1e-11}}
_LSQ_LOW, _LSQ_HIGH = 1e-5, 1e-14
# preset -> solver -> options over the solver's defaults ("default": none)
PRESETS: dict[str, dict[str, dict]] = {
    "default": {},
    "low_accuracy": {
        "gauss-newton": _GAUSS_NEWTON["low_accuracy"], "ipopt": {"tol": 1e-6},
        "sqp-box": _SQP["low_accuracy"], "sqp-soc": _SQP["low_accuracy"],
        "scipy-lsq": {"ftol": _LSQ_LOW, "xtol": _LSQ_LOW, "gtol": _LSQ_LOW}, "scipy-slsqp": {"ftol": 1e-6},
    },
    "high_accuracy": {
        "gauss-newton": _GAUSS_NEWTON["high_accuracy"], "ipopt": {"tol": 1e-12},
        "sqp-box": _SQP["high_accuracy"], "sqp-soc": _SQP["high_accuracy"],
        "scipy-lsq": {"ftol": _LSQ_HIGH, "xtol": _LSQ_HIGH, "gtol": _LSQ_HIGH}, "scipy-slsqp": {"ftol": 1e-14},
    },
}


def preset_options(preset: str, solvers, overrides: dict | None = None) -> dict[str, dict]:
    """solver -> options: the preset's for each of ``solvers``, then ``overrides`` (solver -> options).
    An unknown preset is a ``ValueError`` naming the presets."""
    if preset not in PRESETS:
        raise ValueError(f"unknown settings preset {preset!r}; presets: {', '.join(PRESETS)}")
    overrides = overrides or {}
    table = PRESETS[preset]
    # a variant (gauss-newton-paper) takes its family's tolerances: the same options, other defaults
    return {s: {**table.get(s, table.get(VARIANTS.get(s, s), {})), **overrides.get(s, {})} for s in solvers}
