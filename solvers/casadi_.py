"""The tracking problem as a CasADi nonlinear program solved by IPOPT (``ipopt``).

The NLP is the least-squares problem of eq. (4.2) with the speed bound of eq. (4.8) written
smoothly in the squared speed::

    minimize    PI(x) = sum_n f_n(x)^2    with f = (tau_measured - tau_model(x)) / sigma, eq. (4.3)
    subject to  S_min^2 <= v_x^2 + v_y^2 <= S_max^2          (only when the Problem is bounded)

with the residuals of :meth:`constrained_tma.Problem.residuals` (same ordering, same assumed
sensors). An equality bound ``S_min == S_max`` is passed as ``lbg == ubg``, which IPOPT
treats as an equality constraint.

Zero-velocity start
    ``S^2`` is smooth, so the initial fix (v = 0) needs no special case, but its gradient
    vanishes there: when the start violates a lower bound (``S_min > 0``, including the
    equality), the linearized constraint is inconsistent, IPOPT regularizes its KKT matrix
    heavily for many iterations, and where the speed-constrained problem has several local
    minima it often reaches a different one than gauss-newton and scipy-slsqp (whose first
    step is the unconstrained Gauss-Newton step). Pass ``x0`` (e.g. the unconstrained
    estimate) to avoid the detour.

Build once, solve many
    The symbolic NLP (SX, ``expand``) and its IPOPT instance depend only on the number of
    samples N, on whether there is a speed bound, and on the options baked into the instance
    (``hessian``, ``tol``, ``max_iterations``). Everything else -- measured delays, assumed
    sensor positions (N, 3, 2), sample times, sigma and sound speed -- enters as the parameter
    vector ``p``, and the bounds as ``lbg``/``ubg``, per solve. Instances are cached at module
    level under that key; :func:`build_count` says how many were built, :func:`clear_cache`
    drops them.

Scaling
    IPOPT's tolerances are absolute on its (gradient-scaled) NLP, so the decision variable is
    ``z = [r_x(0), r_y(0), v_x T_w, v_y T_w]`` with ``T_w = max |t_k|`` (the window when
    ``t_0 = 0``): the velocity becomes the displacement over the window (in L, like the
    position), the contact is ``r(t) = r(0) + u t / T_w``, and the bound reads ``(S T_w)^2``.
    Without it the squared speed (~1e-4 L^2/s^2) sits below IPOPT's constraint tolerances,
    and its bound relaxation (``bound_relax_factor`` = 1e-8 on ``S^2``) alone moves ``S`` by
    ~1e-7 L/s, more than the front door's 1e-6 S_max acceptance. Undone on return.

Tolerance (option ``tol``, IPOPT's ``tol``)
    Default 1e-10 rather than IPOPT's 1e-8. IPOPT scales the cost by its gradient at x0,
    which is large far from the optimum; an interior solution is then held off the data
    optimum by the final barrier term, by up to ~1e-6 relative on noise-free straight-array
    problems at 1e-8 (~1e-9 at 1e-10, for a few more iterations). For the same reason a
    zero ``S_min`` is passed as ``lbg = -inf``: ``S^2 >= 0`` always holds.

Hessian (option ``hessian``)
    ``"exact"`` (default): CasADi's exact Hessian of the Lagrangian.
    ``"gauss-newton"``: ``sigma_f 2 J^T J + lambda_g 2 diag(0, 0, 1, 1)`` -- the Gauss-Newton
    Hessian of the cost plus the (exact, constant) Hessian of ``|u|^2`` times its multiplier,
    supplied as nlpsol's ``hess_lag`` Function ``(x, p, lam_f, lam_g) -> triu(H)``.
    Far from the optimum the exact Hessian is indefinite, and IPOPT's inertia-corrected
    steps can cross the array axis to the (equally zero-residual) mirror solution; the
    Gauss-Newton Hessian does not, but IPOPT's non-monotone filter line search can then
    accept cost increases and stop at a stationary point at infinity (range ~1e17 L) that
    it reports as ``Solve_Succeeded``. Both were seen on noise-free straight-array cases
    from the initial fix (see tests/test_scipy_solvers.py, ``KNOWN``).

Status
    ``nlpsol`` does not raise when IPOPT fails; ``stats()["return_status"]`` is mapped through
    :data:`IPOPT_STATUS` (fallback ``SOLVER_ERROR``). ``Solved_To_Acceptable_Level`` (IPOPT met
    its looser ``acceptable_tol`` for 15 consecutive iterations, but not ``tol``) counts as
    SUCCESS, as it does for CasADi (``stats()["success"]`` is true); the front door still
    refuses an infeasible point, and ``extras["detail"]`` says which level was reached.

| quantity      | what it counts                                                                  |
|---------------|------------------------------------------------------------------------------------|
| iterations    | IPOPT iterations ``stats()["iter_count"]``; ``max_iterations`` is ``ipopt.max_iter`` |
| evaluations   | cost evaluations ``stats()["n_call_nlp_f"]``, line-search trials included          |

``extras`` holds ``return_status``, the multiplier ``lam_g`` of ``|u|^2`` (scaled variable), every
``n_call_*`` count, and CasADi's own timing ``t_wall_total`` / ``t_proc_total`` and per-function
``t_wall_nlp_*`` (seconds).
"""

from __future__ import annotations

import threading

import casadi as ca
import numpy as np

from constrained_tma.result import Status

from .base import Outcome, Solver

HESSIANS = ("exact", "gauss-newton")

# IPOPT's ApplicationReturnStatus as CasADi reports it -> Status; anything else is SOLVER_ERROR.
IPOPT_STATUS: dict[str, Status] = {
    "Solve_Succeeded": Status.SUCCESS,
    "Solved_To_Acceptable_Level": Status.SUCCESS,
    "Maximum_Iterations_Exceeded": Status.MAX_ITERATIONS,
    "Infeasible_Problem_Detected": Status.INFEASIBLE,
    # Restoration could not find a less infeasible point, or the step vanished: no progress.
    "Restoration_Failed": Status.STALLED,
    "Search_Direction_Becomes_Too_Small": Status.STALLED,
    "Feasible_Point_Found": Status.STALLED,
    "Error_In_Step_Computation": Status.NUMERICAL_ERROR,
    "Invalid_Number_Detected": Status.NUMERICAL_ERROR,
    "Diverging_Iterates": Status.NUMERICAL_ERROR,
}

_CACHE: dict[tuple, tuple[ca.Function, threading.Lock]] = {}
_CACHE_LOCK = threading.Lock()
_BUILDS = 0


def build_count() -> int:
    """How many IPOPT instances this process has built (one per shape and option set)."""
    return _BUILDS


def clear_cache() -> None:
    """Forget every built instance (the build count keeps counting)."""
    with _CACHE_LOCK:
        _CACHE.clear()


def parameters(problem, window: float) -> np.ndarray:
    """The parameter vector ``p`` of one Problem, in the layout :func:`_build` expects.

    ``[delays (N*2, row-major), sensors (N*3*2, row-major), t / T_w (N), sigma, c]``.
    """
    return np.concatenate([problem.delays.ravel(), problem.sensors.ravel(), problem.times / window,
                           [problem.sigma, problem.sound_speed]])


def _residuals(z, p, samples: int):
    """Symbolic residuals of eq. (4.3) at the scaled state z, ordered as Problem.residuals."""
    n = samples
    delays = ca.reshape(p[: 2 * n], 2, n).T               # (N, 2); casadi reshapes column-major
    sensors = ca.reshape(p[2 * n: 8 * n], 6, n).T          # (N, 6): [a1x, a1y, a2x, a2y, a3x, a3y]
    times = p[8 * n: 9 * n]
    sigma, sound_speed = p[9 * n], p[9 * n + 1]
    rx = z[0] + times * z[2]
    ry = z[1] + times * z[3]
    dist = [ca.sqrt((rx - sensors[:, 2 * i]) ** 2 + (ry - sensors[:, 2 * i + 1]) ** 2) for i in range(3)]
    f1 = (delays[:, 0] - (dist[1] - dist[0]) / sound_speed) / sigma
    f2 = (delays[:, 1] - (dist[2] - dist[1]) / sound_speed) / sigma
    return ca.vec(ca.horzcat(f1, f2).T)                    # interleave: [f1(t0), f2(t0), f1(t1), ...]


def _build(samples: int, bounded: bool, hessian: str, tol: float, max_iterations: int) -> ca.Function:
    z = ca.SX.sym("z", 4)
    p = ca.SX.sym("p", 9 * samples + 2)
    f = _residuals(z, p, samples)
    nlp = {"x": z, "p": p, "f": ca.sumsqr(f)}
    if bounded:
        nlp["g"] = z[2] ** 2 + z[3] ** 2
    options = {
        "expand": True,
        "error_on_fail": False,
        "show_eval_warnings": False,  # a NaN at a trial point is IPOPT's to handle: stay silent
        "calc_lam_p": False,          # parameter sensitivities are not needed (and warn on NaN)
        "record_time": True,
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.tol": tol,
        "ipopt.max_iter": max_iterations,
    }
    if hessian == "gauss-newton":
        lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", 1 if bounded else 0)
        jac = ca.jacobian(f, z)
        hess = lam_f * 2.0 * (jac.T @ jac)
        if bounded:
            hess += lam_g * ca.diag(ca.DM([0.0, 0.0, 2.0, 2.0]))
        options["hess_lag"] = ca.Function("nlp_hess_l", [z, p, lam_f, lam_g], [ca.triu(hess)],
                                          ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    return ca.nlpsol(f"ctma_ipopt_{samples}_{'b' if bounded else 'u'}", "ipopt", nlp, options)


def _instance(samples: int, bounded: bool, options: dict) -> tuple[ca.Function, threading.Lock]:
    global _BUILDS
    key = (samples, bounded, options["hessian"], float(options["tol"]), int(options["max_iterations"]))
    with _CACHE_LOCK:
        if key not in _CACHE:
            _CACHE[key] = (_build(*key), threading.Lock())
            _BUILDS += 1
        return _CACHE[key]


class Ipopt(Solver):
    """IPOPT through CasADi ``nlpsol``; see the module docstring."""

    name = "ipopt"
    defaults = {
        "max_iterations": 200,  # ipopt.max_iter (IPOPT's own default is 3000); converges in ~20-30 here
        "tol": 1e-10,           # ipopt.tol (IPOPT: 1e-8); see "Tolerance" in the module docstring
        "hessian": "exact",     # or "gauss-newton"
    }

    def check(self, problem, options) -> None:
        if options["hessian"] not in HESSIANS:
            raise ValueError(f"ipopt: hessian must be one of {', '.join(map(repr, HESSIANS))}, "
                             f"got {options['hessian']!r}")
        tol = options["tol"]
        if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not (np.isfinite(tol) and tol > 0):
            raise ValueError(f"ipopt: tol must be a positive number, got {tol!r}")

    def run(self, problem, x0, options) -> Outcome:
        solver, lock = _instance(problem.samples, problem.is_bounded, options)
        window = float(np.max(np.abs(problem.times))) or 1.0
        scale = np.array([1.0, 1.0, window, window])
        bounds = {}
        if problem.is_bounded:
            lo, hi = problem.speed_bounds
            # S >= 0 always holds: a zero S_min is no constraint, and leaving it out spares
            # IPOPT a barrier term that would hold an interior solution off the data optimum.
            lower = (lo * window) ** 2 if lo > 0.0 or problem.is_equality else -np.inf
            bounds = {"lbg": lower, "ubg": (hi * window) ** 2}
        with lock:  # one nlpsol memory: keep a solve and its stats together across threads
            solution = solver(x0=x0 * scale, p=parameters(problem, window), **bounds)
            stats = solver.stats()
        x = np.array(solution["x"], dtype=float).ravel() / scale
        return_status = stats.get("return_status", "unknown")
        status = IPOPT_STATUS.get(return_status, Status.SOLVER_ERROR)
        extras = {"return_status": return_status}
        if return_status != "Solve_Succeeded":
            extras["detail"] = f"IPOPT: {return_status}"
        if problem.is_bounded:
            extras["lam_g"] = float(np.array(solution["lam_g"]).ravel()[0])
        extras.update({k: v for k, v in stats.items() if k.startswith(("n_call_", "t_wall_", "t_proc_"))})
        return Outcome(x=x, status=status, iterations=int(stats.get("iter_count", 0)),
                       evaluations=int(stats.get("n_call_nlp_f", 0)), extras=extras)
