"""Step subproblems of the SQP solvers (``sqp.py``): box QP, native cone step, cvxpy cone step.

Each subproblem is posed in the normalised step variables ``w`` of :class:`StepProblem` (the
SQP loop of ``sqp.py`` maps them back to the state step, ``g = scale * w``)::

    minimize    ||A w + r||^2               linearized residuals, eq. (4.6)
    subject to  |w_i| <= Delta              box trust region
                lower <= a . w <= upper     linearized speed bound(s), eq. (4.8)
                ||v + s * w_v|| <= S_hi     upper speed bound kept exact (cone step only)

with ``w_v = w[2:]`` the velocity part; ``a . w`` is the linearized change of speed and
``v + s * w_v`` the velocity after the step, both in L/s. The loop hands over ``A`` as the
4 x 4 triangle of a QR factorization and ``r`` as the residual's part in its range.

Three solvers of this subproblem:

- :class:`BoxQpStep` (``sqp-box``): no cone; a QP solved by any ``qpsolvers`` backend.
- :class:`ConeStep` (``sqp-soc``): the cone kept, solved by Clarabel's native API
  (``clarabel.DefaultSolver`` with ``ZeroConeT``, ``NonnegativeConeT``, ``SecondOrderConeT``),
  or, with ``via="cvxpy"``, as a DPP-parametrized cvxpy problem solved by Clarabel: the same
  step from cone data cvxpy builds itself, a cross-check of the hand-built data.

Every step reports the speed-bound multipliers in units of the subproblem objective per L/s:
the loop sizes the penalty of its merit function and the bound's curvature term with them.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import sparse

# qpsolvers backends from fastest to slowest on the sqp-box steps of the fig6 grid (median
# wall time per QP through qpsolvers, 413 steps x 5 rounds, 2 shared cores): daqp 173 us,
# quadprog 181, piqp 215, proxqp 219, clarabel 1569, highs 1624, osqp 1661, scs 2091. All
# solved every step; daqp and quadprog (dense active-set methods) to 1e-9 of each other.
# ``qp_solver=None`` takes the first one installed.
QP_PREFERENCE = ("daqp", "quadprog", "piqp", "proxqp", "clarabel", "highs", "osqp", "scs")

# Stopping tolerances handed to each backend unless the caller's ``qp_options`` say otherwise.
# The subproblem is normalised so that its solution is of order one, so these are relative to
# the step; loose defaults (OSQP's 1e-3, DAQP's 1e-6) would leave the SQP loop unable to
# reach its own tolerance. quadprog is a dual active-set method with no tolerance to set.
QP_OPTIONS: dict[str, dict] = {
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
    "daqp": {"primal_tol": 1e-12, "dual_tol": 1e-12},
    # HiGHS regularizes its QP Hessian by 1e-7 by default: steps off by 1e-3 here.
    "highs": {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10,
              "qp_regularization_value": 0.0},
    # OSQP's polish prints to stdout whatever its verbosity; its ADMM reaches 1e-10 without it.
    "osqp": {"eps_abs": 1e-10, "eps_rel": 1e-10, "polish": False, "max_iter": 100_000},
    "piqp": {"eps_abs": 1e-11, "eps_rel": 1e-11},
    "proxqp": {"eps_abs": 1e-11, "eps_rel": 0.0},
    "quadprog": {},
    "scs": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iters": 100_000},
}

# Options of the retry with the backend's defaults (OSQP's polish prints, so stays off).
QP_FALLBACK: dict[str, dict] = {"osqp": {"polish": False}}

# Stopping tolerances of the cone step's Clarabel solves, native and through cvxpy alike: tight
# first (an interior point stops ~tol * cond away from the solution of an inactive bound), and
# looser ones if Clarabel cannot make progress there (a cone whose step part is 1e-9 of its
# constant part, near convergence). The loop's acceptance test guards a looser step.
CLARABEL_TOLERANCES = (1e-12, 1e-10, 1e-8)


@dataclass(frozen=True, eq=False)
class StepProblem:
    """One step subproblem in normalised variables ``w`` (see the module docstring).

    Parameters
    ----------
    jac : (m, 4) scaled Jacobian ``A``.
    res : (m,) scaled residuals ``r``.
    radius : box trust radius ``Delta`` on every ``|w_i|``.
    row : (4,) gradient ``a`` of the linearized speed in ``w``, or ``None`` (no linear bound).
    lower, upper : bounds on ``a . w`` (L/s); ``-inf`` / ``inf`` when absent; equal for an
        equality.
    velocity : (2,) current velocity ``v`` (L/s).
    velocity_scale : (2,) ``s``: the velocity step is ``s * w[2:]``.
    cone_radius : ``S_hi`` of the exact upper bound, or ``None`` (no cone).
    """

    jac: np.ndarray
    res: np.ndarray
    radius: float
    row: np.ndarray | None = None
    lower: float = -np.inf
    upper: float = np.inf
    velocity: np.ndarray | None = None
    velocity_scale: np.ndarray | None = None
    cone_radius: float | None = None

    @property
    def is_equality(self) -> bool:
        return self.row is not None and self.lower == self.upper

    def admits(self, w: np.ndarray, rtol: float = 1e-12) -> bool:
        """True when ``w`` meets every constraint, each to ``rtol`` of its own scale."""
        if np.max(np.abs(w)) > self.radius * (1.0 + rtol):
            return False
        if self.row is not None:
            change, slack = float(self.row @ w), rtol * (self.radius * float(np.sum(np.abs(self.row))))
            if not self.lower - slack <= change <= self.upper + slack:
                return False
        if self.cone_radius is not None:
            speed = float(np.linalg.norm(self.velocity + self.velocity_scale * w[2:]))
            return speed <= self.cone_radius * (1.0 + rtol)
        return True

    def quadratic_form(self) -> tuple[np.ndarray, np.ndarray]:
        """``P = 2 A^T A`` and ``q = 2 A^T r``: the objective ``w^T P w / 2 + q^T w`` differs from
        ``||A w + r||^2`` by the constant ``||r||^2``."""
        hessian = 2.0 * self.jac.T @ self.jac
        return 0.5 * (hessian + hessian.T), 2.0 * self.jac.T @ self.res

    def linear_rows(self) -> tuple[np.ndarray, float | None, list[tuple[float, float]], float]:
        """The speed row divided by its length ``n``: the unit row ``e``, the right-hand side of
        ``e . w = rhs`` (``None`` unless an equality), the inequalities ``[(sign, h)]`` meaning
        ``sign * e . w <= h``, and ``n`` (a divided row's multiplier over ``n`` is per L/s)."""
        if self.row is None:
            return np.zeros(4), None, [], 1.0
        norm = float(np.linalg.norm(self.row))
        unit = self.row / norm
        if self.is_equality:
            return unit, self.lower / norm, [], norm
        rows = []
        if np.isfinite(self.upper):
            rows.append((1.0, self.upper / norm))
        if np.isfinite(self.lower):
            rows.append((-1.0, -self.lower / norm))
        return unit, None, rows, norm

    def row_multiplier(self, equality_dual, inequality_duals) -> float:
        """Signed multiplier of ``a . w`` (per L/s) from the duals of :meth:`linear_rows`' rows."""
        _, rhs, inequalities, norm = self.linear_rows()
        if rhs is not None:
            return float(np.ravel(equality_dual)[0]) / norm
        duals = np.ravel(inequality_duals)[:len(inequalities)] if inequalities else np.zeros(0)
        return float(sum(sign * z for (sign, _), z in zip(inequalities, duals))) / norm


@dataclass(frozen=True, eq=False)
class Step:
    """A solved (or failed) subproblem.

    Multipliers are in units of the subproblem objective per L/s, with the sign convention of
    qpsolvers and Clarabel (stationarity ``P w + q + lambda a + ... = 0``): ``row_multiplier``
    is that of the linearized speed ``a . w`` (positive when the objective would have the
    speed higher, as at an active upper bound), ``cone_multiplier`` (>= 0) that of the exact
    upper bound. ``infeasible`` is set when the backend proved the subproblem infeasible;
    ``iterations`` is the backend's iteration count where it reports one.
    """

    w: np.ndarray | None
    solved: bool
    row_multiplier: float = 0.0
    cone_multiplier: float = 0.0
    iterations: int | None = None
    infeasible: bool = False
    detail: str = ""


def _first_solved(attempt, rungs: int) -> Step:
    """``attempt(0)``, ``attempt(1)``, ... until one solves or proves infeasibility; the step
    carries the iterations of every attempt (``None`` if the backend reports none)."""
    iterations = 0
    for rung in range(rungs):
        step = attempt(rung)
        iterations = None if iterations is None or step.iterations is None else iterations + step.iterations
        if step.solved or step.infeasible:
            break
    return dataclasses.replace(step, iterations=iterations)


def _failed(detail: str, infeasible: bool = False, iterations: int | None = None) -> Step:
    return Step(w=None, solved=False, infeasible=infeasible, iterations=iterations, detail=detail)


def _finite_step(w) -> np.ndarray | None:
    w = None if w is None else np.asarray(w, dtype=float).ravel()
    return w if w is not None and w.size == 4 and np.all(np.isfinite(w)) else None


@lru_cache(maxsize=1)
def _print_highs_banner_to_nowhere() -> None:
    """HiGHS prints a banner (at C level) the first time a solver is made in a process; make
    that first one with stdout closed, since solvers never print."""
    import highspy

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)


# -- box QP through qpsolvers ---------------------------------------------------------------------
def _qp_iterations(extras: dict) -> int | None:
    """Iteration count from ``qpsolvers.Solution.extras``, for the backends that report one."""
    if "iterations" in extras:  # quadprog: (iterations, constraints dropped)
        return int(np.ravel(extras["iterations"])[0])
    if "iter" in extras:  # scs: extras is its info dict
        return int(extras["iter"])
    info = extras.get("info")
    for name in ("iter", "iterations"):  # osqp, piqp, proxqp
        if hasattr(info, name):
            return int(getattr(info, name))
    return None


class BoxQpStep:
    """The ``sqp-box`` step: linearized bounds and a box trust region, a QP for ``qpsolvers``.

    Parameters
    ----------
    qp_solver : a name in ``qpsolvers.available_solvers``; ``None``: the first installed of
        :data:`QP_PREFERENCE` (the fastest measured).
    qp_options : backend options, merged over :data:`QP_OPTIONS`.
    """

    exact_upper = False

    def __init__(self, qp_solver: str | None = None, qp_options: dict | None = None):
        import qpsolvers

        if qp_solver is None:
            installed = [name for name in QP_PREFERENCE if name in qpsolvers.available_solvers]
            qp_solver = (installed or list(qpsolvers.available_solvers) or [None])[0]
        if qp_solver not in qpsolvers.available_solvers:
            raise ValueError(f"qp_solver {qp_solver!r} is not installed; available: "
                             f"{', '.join(qpsolvers.available_solvers)}")
        self.qp_solver = qp_solver
        self.name = qp_solver
        # Tight tolerances first; should the backend fail there (near convergence, where the
        # subproblem is at its most degenerate), its own defaults.
        self.options = [{**QP_OPTIONS.get(qp_solver, {}), **(qp_options or {})},
                        {**QP_FALLBACK.get(qp_solver, {}), **(qp_options or {})}]
        # Backends that take sparse matrices get them (qpsolvers would convert, with a warning).
        self.sparse = qp_solver in qpsolvers.sparse_solvers and qp_solver not in qpsolvers.dense_solvers
        if qp_solver == "highs":
            _print_highs_banner_to_nowhere()

    def solve(self, sub: StepProblem) -> Step:
        """Solve with the tight :data:`QP_OPTIONS`, else with the backend's defaults."""
        qp = self.qp_problem(sub)
        return _first_solved(lambda rung: self.solve_qp(sub, qp, rung), len(self.options))

    def qp_problem(self, sub: StepProblem):
        """The subproblem as a ``qpsolvers.Problem``: box as bounds, speed row(s) as rows."""
        import qpsolvers

        hessian, gradient = sub.quadratic_form()
        unit, rhs, inequalities, _ = sub.linear_rows()
        eq_a = eq_b = ineq_g = ineq_h = None
        if rhs is not None:
            eq_a, eq_b = unit[None, :], np.array([rhs])
        if inequalities:
            ineq_g = np.array([sign * unit for sign, _ in inequalities])
            ineq_h = np.array([h for _, h in inequalities])
        if self.sparse:
            hessian, eq_a, ineq_g = (None if m is None else sparse.csc_matrix(m) for m in (hessian, eq_a, ineq_g))
        bound = np.full(4, sub.radius)
        return qpsolvers.Problem(hessian, gradient, ineq_g, ineq_h, eq_a, eq_b, -bound, bound)

    def solve_qp(self, sub: StepProblem, qp, rung: int = 0) -> Step:
        import qpsolvers

        try:
            with warnings.catch_warnings():  # backends warn on failure; the loop reports it
                warnings.simplefilter("ignore")
                solution = qpsolvers.solve_problem(qp, solver=self.qp_solver, **self.options[rung])
        except Exception as exc:  # a backend refusing the problem is a failed step, not a crash
            return _failed(f"{self.qp_solver}: {type(exc).__name__}: {exc}")
        iterations = _qp_iterations(solution.extras or {})
        w = _finite_step(solution.x)
        if not solution.found or w is None:
            return _failed(f"{self.qp_solver} found no solution", iterations=iterations)
        return Step(w=w, solved=True, row_multiplier=sub.row_multiplier(solution.y, solution.z),
                    iterations=iterations)


# -- cone step: Clarabel native -------------------------------------------------------------------
def _cone_block(sub: StepProblem, radius_slack: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``A w + s = b, s in SOC(3)`` for ``||v + s*w_v|| <= S_hi``, divided by ``S_hi``:
    ``s = [1, (v + s*w_v)/S_hi]``. With ``radius_slack`` a fifth column carries ``t`` in
    ``||v + s*w_v|| <= S_hi + t`` (the restoration problem; no division)."""
    hi = sub.cone_radius
    block = np.zeros((3, 5 if radius_slack else 4))
    block[1, 2], block[2, 3] = -sub.velocity_scale
    rhs = np.concatenate([[hi], sub.velocity])
    if radius_slack:
        block[0, 4] = -1.0
        return block, rhs
    return block / hi, rhs / hi


def _clarabel_options(tol: float, overrides: dict | None) -> dict:
    return {"tol_gap_abs": tol, "tol_gap_rel": tol, "tol_feas": tol, **(overrides or {})}


def _clarabel_settings(options: dict):
    import clarabel

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for key, value in options.items():
        setattr(settings, key, value)
    return settings


def _clarabel_solve(hessian, gradient, blocks, settings):
    """Stack ``blocks`` [(cone, rows, rhs)] in Clarabel's order and solve; P upper-triangular CSC."""
    import clarabel

    rows = np.vstack([r for _, r, _ in blocks])
    rhs = np.concatenate([b for _, _, b in blocks])
    cones = [cone for cone, _, _ in blocks]
    solver = clarabel.DefaultSolver(sparse.triu(sparse.csc_matrix(hessian), format="csc"), gradient,
                                    sparse.csc_matrix(rows), rhs, cones, settings)
    return solver.solve()


_INFEASIBLE = ("PrimalInfeasible", "AlmostPrimalInfeasible")


class ConeStep:
    """The ``sqp-soc`` step: the upper speed bound kept exact as a second-order cone.

    Parameters
    ----------
    via : ``"native"`` (Clarabel's own API, cone data built here) or ``"cvxpy"`` (the same
        step as a DPP-parametrized cvxpy problem, solved by Clarabel).
    qp_options : Clarabel settings (``tol_gap_abs`` ...), applied over each of the
        :data:`CLARABEL_TOLERANCES` tried in turn.
    """

    exact_upper = True

    def __init__(self, via: str = "native", qp_options: dict | None = None):
        import clarabel  # noqa: F401 (fail here, with the registry's hint, if missing)

        if via not in ("native", "cvxpy"):
            raise ValueError(f"via must be 'native' or 'cvxpy', got {via!r}")
        if via == "cvxpy":
            import cvxpy  # noqa: F401
        self.via = via
        self.name = "clarabel" if via == "native" else "clarabel (cvxpy)"
        self.options = [_clarabel_options(tol, qp_options) for tol in CLARABEL_TOLERANCES]
        self.settings = [_clarabel_settings(options) for options in self.options]

    def solve(self, sub: StepProblem) -> Step:
        """Solve at the tightest of :data:`CLARABEL_TOLERANCES` Clarabel can meet."""
        solve = self.solve_native if self.via == "native" else self.solve_cvxpy
        return _first_solved(lambda rung: solve(sub, rung), len(self.options))

    def solve_native(self, sub: StepProblem, rung: int = 0) -> Step:
        """Clarabel native, ``A x + s = b`` with ``s`` in zero, nonnegative and SOC cones in that
        order, over ``x = [w, t]``: ``t = R w + Q^T r`` (zero cone, with ``A = Q R``) carries the
        objective ``||t||^2`` (P = 2 I on t), then the equality speed row; the box rows and the
        inequality speed rows; the speed cone. Lifting the residual this way leaves the
        interior-point iteration the conditioning of ``R``, not that of ``R^T R``."""
        import clarabel

        factor, projected = np.linalg.qr(sub.jac)
        factor, projected = projected, factor.T @ sub.res  # R (4, 4) and Q^T r
        unit, rhs, inequalities, _ = sub.linear_rows()
        lift = lambda rows: np.hstack([rows, np.zeros((rows.shape[0], 4))])  # noqa: E731
        zero_rows = [np.hstack([factor, -np.eye(4)])]
        zero_rhs = [-projected]
        if rhs is not None:
            zero_rows.append(lift(unit[None, :]))
            zero_rhs.append([rhs])
        box = np.vstack([np.eye(4), -np.eye(4)] + [sign * unit[None, :] for sign, _ in inequalities])
        box_rhs = np.concatenate([np.full(8, sub.radius), [h for _, h in inequalities]])
        blocks = [(clarabel.ZeroConeT(sum(len(b) for b in zero_rhs)), np.vstack(zero_rows), np.concatenate(zero_rhs)),
                  (clarabel.NonnegativeConeT(box.shape[0]), lift(box), box_rhs)]
        if sub.cone_radius is not None:
            cone_rows, cone_rhs = _cone_block(sub)
            blocks.append((clarabel.SecondOrderConeT(3), lift(cone_rows), cone_rhs))
        hessian = np.diag(np.r_[np.zeros(4), np.full(4, 2.0)])
        try:
            result = _clarabel_solve(hessian, np.zeros(8), blocks, self.settings[rung])
        except BaseException as exc:  # Clarabel raises a pyo3 PanicException on bad data
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            return _failed(f"clarabel: {type(exc).__name__}: {exc}")
        status = str(result.status)
        if status in _INFEASIBLE:
            return _failed(f"clarabel: {status}", infeasible=True, iterations=result.iterations)
        w = _finite_step(np.asarray(result.x)[:4])
        if status != "Solved" or w is None:
            return _failed(f"clarabel: {status}", iterations=result.iterations)
        z = np.asarray(result.z)
        row = sub.row_multiplier(z[4:5], z[zero_rows[0].shape[0] + (rhs is not None) + 8:][:len(inequalities)])
        # z_0 of the cone is the multiplier of ||v + s*w_v|| / S_hi <= 1.
        cone = float(z[-3]) / sub.cone_radius if sub.cone_radius is not None else 0.0
        return Step(w=w, solved=True, row_multiplier=row, cone_multiplier=cone, iterations=int(result.iterations))

    def solve_cvxpy(self, sub: StepProblem, rung: int = 0) -> Step:
        """The same subproblem as a DPP-parametrized cvxpy problem (one per shape, reused)."""
        import cvxpy as cp

        # The speed row divided by its length, as natively (Clarabel's equilibration cannot
        # rescale a row of 1e-11); the cone is left in L/s, a check of the native division.
        unit, rhs, inequalities, norm = sub.linear_rows()
        sides = {"upper" if sign > 0 else "lower": sign * h for sign, h in inequalities}
        kind = (sub.row is not None, rhs is not None, "lower" in sides, "upper" in sides, sub.cone_radius is not None)
        problem, w_var, params, speed_constraints = _cvxpy_template(sub.jac.shape[0], kind)
        params["jac"].value, params["res"].value, params["radius"].value = sub.jac, sub.res, sub.radius
        if sub.row is not None:
            params["row"].value = unit
            for side, value in ({"lower": rhs} if rhs is not None else sides).items():
                params[side].value = value
        if sub.cone_radius is not None:
            params["velocity"].value = sub.velocity
            params["velocity_scale"].value = sub.velocity_scale
            params["cone_radius"].value = sub.cone_radius
        try:
            with warnings.catch_warnings():  # "Solution may be inaccurate": the status says so
                warnings.simplefilter("ignore")
                problem.solve(solver=cp.CLARABEL, **self.options[rung])
        except cp.error.SolverError as exc:
            return _failed(f"cvxpy/clarabel: {exc}")
        iterations = problem.solver_stats.num_iters if problem.solver_stats else None
        if problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return _failed(f"cvxpy/clarabel: {problem.status}", infeasible=True, iterations=iterations)
        w = _finite_step(w_var.value)
        if problem.status != cp.OPTIMAL or w is None:
            return _failed(f"cvxpy/clarabel: {problem.status}", iterations=iterations)
        # cvxpy's duals: >= 0 for "<=" and ">=" alike, and for "==" the sign of the native one.
        row = 0.0
        for name, constraint in speed_constraints.items():
            dual = float(np.ravel(constraint.dual_value)[0])
            row += {"equality": dual, "upper": dual, "lower": -dual}.get(name, 0.0) / norm
        cone = float(np.ravel(speed_constraints["cone"].dual_value)[0]) if "cone" in speed_constraints else 0.0
        return Step(w=w, solved=True, row_multiplier=row, cone_multiplier=cone, iterations=iterations)

    def least_violation(self, sub: StepProblem) -> float | None:
        """Restoration (phase 1): the least ``t >= 0`` with which the subproblem's speed bounds,
        each relaxed by ``t`` L/s, meet the box; a linear cone program for Clarabel native
        (``None`` if Clarabel does not solve it)."""
        import clarabel

        blocks = []
        rows = [np.concatenate([np.eye(4), np.zeros((4, 1))], axis=1),
                np.concatenate([-np.eye(4), np.zeros((4, 1))], axis=1), -np.eye(5)[4:]]
        rhs = [np.full(4, sub.radius), np.full(4, sub.radius), [0.0]]
        if sub.row is not None:  # lower - t <= a.w <= upper + t
            for sign, bound in ((1.0, sub.upper), (-1.0, -sub.lower)):
                if np.isfinite(bound):
                    rows.append(np.concatenate([sign * sub.row, [-1.0]])[None, :])
                    rhs.append([bound])
        blocks.append((clarabel.NonnegativeConeT(sum(len(r) for r in rhs)), np.vstack(rows), np.concatenate(rhs)))
        if sub.cone_radius is not None:
            blocks.append((clarabel.SecondOrderConeT(3), *_cone_block(sub, radius_slack=True)))
        result = _clarabel_solve(np.zeros((5, 5)), np.eye(5)[4], blocks, self.settings[-1])
        return max(float(result.x[4]), 0.0) if str(result.status) == "Solved" else None


@lru_cache(maxsize=64)
def _cvxpy_template(rows: int, kind: tuple[bool, bool, bool, bool, bool]):
    """A DPP cvxpy problem for subproblems with ``rows`` residuals and constraint ``kind`` =
    (has row, equality, finite lower, finite upper, cone); built once and reused."""
    import cvxpy as cp

    has_row, equality, lower, upper, cone = kind
    w = cp.Variable(4, name="w")
    params = {"jac": cp.Parameter((rows, 4), name="jac"), "res": cp.Parameter(rows, name="res"),
              "radius": cp.Parameter(nonneg=True, name="radius")}
    constraints = [w <= params["radius"], -w <= params["radius"]]
    speed = {}
    if has_row:
        params["row"] = row = cp.Parameter(4, name="row")
        if equality:
            params["lower"] = cp.Parameter(name="lower")
            speed["equality"] = row @ w == params["lower"]
        else:
            if lower:
                params["lower"] = cp.Parameter(name="lower")
                speed["lower"] = row @ w >= params["lower"]
            if upper:
                params["upper"] = cp.Parameter(name="upper")
                speed["upper"] = row @ w <= params["upper"]
    if cone:
        params["velocity"] = cp.Parameter(2, name="velocity")
        params["velocity_scale"] = cp.Parameter(2, name="velocity_scale")
        params["cone_radius"] = cp.Parameter(nonneg=True, name="cone_radius")
        velocity_after = params["velocity"] + cp.multiply(params["velocity_scale"], w[2:])
        speed["cone"] = cp.norm(velocity_after, 2) <= params["cone_radius"]
    problem = cp.Problem(cp.Minimize(cp.sum_squares(params["jac"] @ w + params["res"])),
                         constraints + list(speed.values()))
    if not problem.is_dpp():  # a template that re-canonicalizes on every solve defeats its purpose
        raise AssertionError("cone step template is not DPP")
    return problem, w, params, speed
