"""What a user would write with SciPy instead of constrained-tma: the baselines of issue 11.

Written from the paper's equations and SciPy's documentation, not through the solvers of this
package. The residuals and analytic Jacobian (eqs. 4.3 and A.2-A.5) are the user's own NumPy
(:class:`NumpyModel`: the array expressions this package itself used until it compiled them);
``model=problem`` shares the Problem's compiled ones instead, as a user of this package who
calls SciPy on ``problem.residuals_and_jacobian`` would:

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


class NumpyModel:
    """The residuals (eq. 4.3) and their Jacobian (eqs. A.2-A.5) of a Problem's data, in NumPy."""

    def __init__(self, problem):
        self.p = problem

    def _ranges(self, x):
        p = self.p
        track = x[None, :2] + p.times[:, None] * x[None, 2:]      # r(t_k) = r(0) + v t_k
        off = track[:, None, :] - p.sensors
        return off, np.sqrt(off[..., 0] * off[..., 0] + off[..., 1] * off[..., 1])

    def residuals(self, x):
        p = self.p
        rng = self._ranges(x)[1]
        return ((p.delays - (rng[:, 1:] - rng[:, :-1]) / p.sound_speed) / p.sigma).ravel()

    def residuals_and_jacobian(self, x):
        p = self.p
        off, rng = self._ranges(x)
        f = ((p.delays - (rng[:, 1:] - rng[:, :-1]) / p.sound_speed) / p.sigma).ravel()
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = off / rng[..., None]
        d_r = (unit[:, :-1] - unit[:, 1:]) / (p.sound_speed * p.sigma)
        return f, np.concatenate([d_r, d_r * p.times[:, None, None]], axis=2).reshape(-1, 4)

    def jacobian(self, x):
        return self.residuals_and_jacobian(x)[1]


def least_squares_fit(problem, model=None):
    """``least_squares`` (trf) from ``problem.x0``; returns scipy's OptimizeResult. ``model``:
    whose residuals and Jacobian (default the user's NumPy, :class:`NumpyModel`)."""
    model = NumpyModel(problem) if model is None else model
    return least_squares(model.residuals, problem.x0, jac=model.jacobian, method="trf", x_scale="jac",
                         xtol=1e-12, ftol=1e-12, gtol=1e-12)


def slsqp_fit(problem, speed_min: float = 0.0, speed_max: float = np.inf, model=None):
    """SLSQP in whitened variables with ``speed_min <= S <= speed_max`` on ``S^2``; the result's
    ``x`` is the state (not z). ``model``: as for :func:`least_squares_fit`."""
    model = NumpyModel(problem) if model is None else model
    x0 = problem.x0
    upper = np.linalg.qr(model.jacobian(x0), mode="r")

    def state(z):
        return x0 + solve_triangular(upper, z)

    def fun(z):
        f, jac = model.residuals_and_jacobian(state(z))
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
