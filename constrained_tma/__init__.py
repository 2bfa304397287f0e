"""constrained-tma: constrained passive contact tracking from time delays on a towed array.

>>> import constrained_tma as ctma
>>> case = ctma.load_scenario("fig6").realize(frequency=1.0, amplitude=1e-3)
>>> res = ctma.solve(case.modes["equality"], solver="gauss-newton")
>>> ctma.errors(res.x, case.truth, case.problem)  # doctest: +SKIP
"""

from . import analysis
from .analysis import crlb, crlb_std, linearized_bias, predicted_speed_error
from .constraints import Bound, Constraint, UserFunctional, bearing_at, course, offset_at, range_at, speed
from .dispatch import available_solvers, solve
from .metrics import PARAMETERS, errors, is_mirror, polar_state
from .problem import Problem
from .result import Result, Status
from .scenario import Case, Scenario, ScenarioError, builtin_scenarios, load_scenario

__version__ = "0.1.0"

__all__ = [
    "Bound", "Constraint", "UserFunctional", "bearing_at", "course", "offset_at", "range_at", "speed",
    "Case", "PARAMETERS", "analysis", "crlb", "crlb_std", "linearized_bias", "predicted_speed_error", "Problem", "Result", "Scenario", "ScenarioError", "Status",
    "available_solvers", "builtin_scenarios", "errors", "is_mirror", "load_scenario",
    "polar_state", "solve", "__version__",
]
