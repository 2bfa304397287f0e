"""What a user would write with SciPy instead of constrained-tma: the baselines of issue 11.

Written from the paper's equations and SciPy's documentation, not through the solvers of this
package (only the Problem's residuals and analytic Jacobian, eqs. 4.3 and A.2-A.5, are shared):

- :func:`least_squares_fit`: ``scipy.optimize.least_squares(method="trf")`` on the residuals
  with the analytic Jacobian, ``x_scale="jac"`` and tolerances 1e-12;
- :func:`slsqp_fit`: ``scipy.optimize.minimize(method="SLSQP")`` on ``PI/2`` with gradient
  ``J^T f``, in whitened variables ``z = U (x - x0)`` (``J(x0) = Q U``: the Gauss-Newton Hessian
  is the identity at the start, without which SLSQP's identity start Hessian makes useless
  velocity steps), and the speed bounds on ``S^2``: ``S_min^2 <= vx^2 + vy^2 <= S_max^2`` as two
  smooth inequalities (an equality ``S = S*`` as the pair; SLSQP's ``"eq"`` fails at the
  zero-velocity start, where the gradient of ``S^2`` vanishes).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular
from scipy.optimize import least_squares, minimize


def least_squares_fit(problem):
    """``least_squares`` (trf) from ``problem.x0``; returns scipy's OptimizeResult."""
    return least_squares(problem.residuals, problem.x0, jac=problem.jacobian, method="trf", x_scale="jac",
                         xtol=1e-12, ftol=1e-12, gtol=1e-12)


def slsqp_fit(problem, speed_min: float = 0.0, speed_max: float = np.inf):
    """SLSQP in whitened variables with ``speed_min <= S <= speed_max`` on ``S^2``; the result's
    ``x`` is the state (not z)."""
    x0 = problem.x0
    upper = np.linalg.qr(problem.jacobian(x0), mode="r")

    def state(z):
        return x0 + solve_triangular(upper, z)

    def fun(z):
        f, jac = problem.residuals_and_jacobian(state(z))
        return 0.5 * float(f @ f), solve_triangular(upper, jac.T @ f, trans="T")

    def speed_jacobian(z):                      # d S^2 / d z = [0, 0, 2 vx, 2 vy] U^-1
        x = state(z)
        return solve_triangular(upper, np.array([0.0, 0.0, 2 * x[2], 2 * x[3]]), trans="T")

    constraints = []
    if np.isfinite(speed_max):
        constraints.append({"type": "ineq", "fun": lambda z: speed_max**2 - float(state(z)[2:] @ state(z)[2:]),
                            "jac": lambda z: -speed_jacobian(z)})
    if speed_min > 0.0:
        constraints.append({"type": "ineq", "fun": lambda z: float(state(z)[2:] @ state(z)[2:]) - speed_min**2,
                            "jac": speed_jacobian})
    res = minimize(fun, np.zeros(4), jac=True, method="SLSQP", constraints=constraints,
                   options={"maxiter": 200, "ftol": 1e-12})
    res.x = state(res.x)
    return res
