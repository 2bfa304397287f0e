"""The paper's iterated least squares (section IV): Gauss-Newton with Householder QR.

Unconstrained (eqs. 4.5-4.7): at each iterate the weighted Jacobian J and residual f are
factored by Householder QR (LAPACK ``geqrf`` through ``numpy.linalg.qr``), ``J = Q U``; the
search direction solves ``U g = -Q^T f`` by back substitution (``solve_triangular``: no
inverse, no normal equations); the step size z starts at 1 and is halved until the
performance index decreases.

Speed bounds (eqs. 4.9-4.15, A.6-A.8): with ``b(x) = (S_max - S)(S - S_min)``, while the
bound is violated (``b < 0``) the residual vector gets the row ``sqrt(lambda) b(x)`` and the
Jacobian the row ``sqrt(lambda) [0, 0, k v_x/S, k v_y/S]``, ``k = 2((S_max + S_min)/2 - S)``.
The performance index becomes ``PI_c = PI_u + lambda min(b, 0)^2`` (eq. 4.15 with the row
present only while violated). An equality bound ``S_min = S_max = S*`` gives
``b = -(S - S*)^2 <= 0``: the row is present at every iterate off ``S*``.

Lambda schedule
    The first time the bound is violated at an iterate with ``v != 0``, lambda starts at
    ``lambda_init * max(PI_u, 1) / b^2`` so that the penalty and the data term weigh alike
    at that point. After every step that leaves the bound violated by more than
    ``feas_rtol * S_max``, lambda is multiplied by ``lambda_growth`` (default 10), up to
    ``lambda_cap`` times its initial value. Once the bound is realized lambda stops growing
    (values above the realizing one change nothing, as the paper notes).

Zero-velocity start
    The initial fix has ``v = 0``, where ``grad S = v / S`` is undefined. At such an iterate
    no constraint row is appended: the first step is the unconstrained Gauss-Newton step,
    which gives the velocity a direction; the bound enters from the next iterate on. The
    constraint row is placed first in the QR (rows ordered by weight) so that the heavily
    weighted row does not spoil the triangular factor.

Second-order correction (``speed_correction``, on by default; not in the paper)
    The constraint row linearizes S, but a velocity step across the tangent of the speed
    circle raises S by ``|dv_t|^2 / 2S``. Near an equality bound that curvature term, not
    lambda, sets the remaining violation: the plain iteration stalls around
    ``|S - S*| ~ 1e-6 S*`` while lambda runs into its cap. Each trial point of the halving
    therefore has its speed moved to the linearized value ``S + grad S . dv`` (course kept):
    Fletcher's second-order correction, applied only while the constraint row is present.
    ``speed_correction=False`` gives the paper's iteration unchanged. Equality bounds
    missed / failed solves, without -> with the correction (``benchmarks/gauss_newton_study.py``):
    figure 6a grid 1/2 -> 0/0 of 61; figure 7a 35/36 -> 0/36; a figure-8 Monte Carlo
    subset 10/19 -> 0/6 of 36. Inequality grids (6b, 7b) are unaffected: 0 failures.

Known limitation
    With an equality bound on the rotation grid (figure 7a) the bound is realized at every
    point, but at about 36 of 61 frequencies the data part has not converged within 50
    iterations: the fixed-speed problem has large residuals (the rotation misfit cannot be
    absorbed) and a flat, curved valley in (course, range) along which the Gauss-Newton
    direction needs many halvings. The same crawl appears with no penalty at all, in a
    fixed-speed Gauss-Newton over (r_x, r_y, course) (``benchmarks/fixed_speed_gauss_newton.py``):
    it is the step-halving Gauss-Newton, not the slack augmentation. Those points end
    ``MAX_ITERATIONS``; ``ipopt`` and the SQP solvers reach the same constrained optimum there.

Stopping
    Success when the bound (if any) is realized to ``feas_rtol * S_max`` and either the
    relative decrease of PI over a step is below ``rtol`` or the step is below
    ``xtol * (1 + |x|)``, or when no halving decreases PI while the linear model predicts a
    decrease below ``rtol * PI`` (round-off floor of a zero-residual problem). Otherwise
    ``MAX_ITERATIONS`` after ``max_iterations`` (50, as in the paper), ``INFEASIBLE`` when
    lambda has reached its cap with the bound still violated, ``STALLED`` when halving
    fails away from a stationary point.

``iterations`` counts accepted Gauss-Newton steps; ``evaluations`` counts residual
evaluations (each trial point of the halving, plus the start).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular

from constrained_tma.result import Status

from .base import Outcome, Solver


def slack(speed: float, bounds: tuple[float, float]) -> tuple[float, float]:
    """Slack function ``b = (S_max - S)(S - S_min)`` of eq. (4.9) and ``k = db/dS`` of eq. (A.8)."""
    lo, hi = bounds
    return (hi - speed) * (speed - lo), 2.0 * (0.5 * (hi + lo) - speed)


class GaussNewton(Solver):
    name = "gauss-newton"
    defaults = {
        "max_iterations": 50,
        "rtol": 1e-9,
        "xtol": 1e-12,
        "feas_rtol": 1e-7,
        "max_halvings": 40,
        "lambda_init": 1.0,
        "lambda_growth": 10.0,
        "lambda_cap": 1e40,
        "speed_correction": True,
    }

    def run(self, problem, x0, options) -> Outcome:
        bounds = problem.speed_bounds
        feas_tol = options["feas_rtol"] * max(bounds[1], 1e-12) if bounds else np.inf
        x = x0.copy()
        f, jac = problem.residuals_and_jacobian(x)
        evaluations, iterations, halvings = 1, 0, 0
        lam = lam0 = 0.0
        status, detail = Status.MAX_ITERATIONS, ""

        def penalty(x_, lam_):
            if not bounds or lam_ == 0.0:
                return 0.0
            return lam_ * min(slack(problem.speed(x_), bounds)[0], 0.0) ** 2

        while iterations < options["max_iterations"]:
            if not (np.all(np.isfinite(f)) and np.all(np.isfinite(jac))):
                status, detail = Status.NUMERICAL_ERROR, "non-finite residuals or Jacobian"
                break
            rows, rhs = jac, f
            speed = problem.speed(x)
            if bounds and speed > 0.0:
                b, k = slack(speed, bounds)
                if b < 0.0:
                    if lam == 0.0:
                        lam = lam0 = options["lambda_init"] * max(float(f @ f), 1.0) / b**2
                    root = np.sqrt(lam)
                    rows = np.vstack([root * k * problem.speed_gradient(x), jac])
                    rhs = np.concatenate([[root * b], f])
            merit = float(f @ f) + penalty(x, lam)

            q, upper = np.linalg.qr(rows)
            if not np.all(np.diag(upper)):
                status, detail = Status.NUMERICAL_ERROR, "rank-deficient Jacobian"
                break
            projected = q.T @ rhs
            step = solve_triangular(upper, -projected)
            if not np.all(np.isfinite(step)):
                status, detail = Status.NUMERICAL_ERROR, "non-finite step"
                break

            correct = options["speed_correction"] and rows is not jac
            z, accepted = 1.0, False
            for _ in range(options["max_halvings"] + 1):
                trial = x + z * step
                if correct:
                    trial = _speed_correction(x, trial)
                f_trial, jac_trial = problem.residuals_and_jacobian(trial)
                evaluations += 1
                merit_trial = float(f_trial @ f_trial) + penalty(trial, lam)
                if np.isfinite(merit_trial) and merit_trial < merit:
                    accepted = True
                    break
                z *= 0.5
                halvings += 1
            if not accepted:
                predicted = float(projected @ projected)
                feasible = problem.speed_violation(x) <= feas_tol
                if feasible and predicted <= options["rtol"] * merit + 1e-300:
                    status = Status.SUCCESS
                else:
                    status, detail = Status.STALLED, f"no decrease after {options['max_halvings']} halvings"
                break

            iterations += 1
            change = (merit - merit_trial) / merit if merit > 0 else 0.0
            step_norm = z * float(np.linalg.norm(step))
            x, f, jac = trial, f_trial, jac_trial
            if problem.speed_violation(x) > feas_tol:
                if lam > 0.0 and lam >= lam0 * options["lambda_cap"]:
                    status, detail = Status.INFEASIBLE, "lambda reached its cap"
                    break
                if lam > 0.0:
                    lam = min(lam * options["lambda_growth"], lam0 * options["lambda_cap"])
                continue
            if change <= options["rtol"] or step_norm <= options["xtol"] * (1.0 + np.linalg.norm(x)) or merit_trial == 0.0:
                status = Status.SUCCESS
                break

        extras = {"lambda": lam, "lambda_initial": lam0, "halvings": halvings,
                  "bound_active": _on_bound(problem, x)}
        if detail:
            extras["detail"] = detail
        return Outcome(x=x, status=status, iterations=iterations, evaluations=evaluations, extras=extras)


def _speed_correction(x, trial):
    """Second-order correction: move the trial speed to its linearized value, keeping its course.

    The constraint row linearizes S, so a step across the speed circle's tangent raises the
    speed by ``|dv_t|^2 / 2S`` beyond what the row asked for; near the bound that curvature
    term, not lambda, sets the violation and the iteration stalls. Rescaling the trial
    velocity to ``S + grad S . dv`` removes it (Fletcher's second-order correction).
    """
    v, v_trial = x[2:], trial[2:]
    s, s_trial = float(np.hypot(*v)), float(np.hypot(*v_trial))
    s_linear = s + float(v @ (v_trial - v)) / s
    if s_linear <= 0.0 or s_trial == 0.0:
        return trial
    return np.concatenate([trial[:2], v_trial * (s_linear / s_trial)])


def _on_bound(problem, x) -> bool:
    """True when the speed sits on one of its bounds (to 1e-6 S_max)."""
    if not problem.speed_bounds:
        return False
    lo, hi = problem.speed_bounds
    s = problem.speed(x)
    return min(abs(s - lo), abs(s - hi)) <= 1e-6 * max(hi, 1e-12)
