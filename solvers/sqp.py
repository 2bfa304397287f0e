"""SQP solvers ``sqp-box`` and ``sqp-soc``: one trust-region SQP loop, two step solvers.

The problem is eq. (4.2) with the speed bound of eq. (4.8), ``S = |v|``::

    minimize PI(x) = ||f(x)||^2   subject to   S_min <= S(x) <= S_max.

Step
    At an iterate x with residuals f and Jacobian J (eqs. 4.3, A.2-A.5) the step g minimizes
    the linearized performance index ``||J g + f||^2`` (eq. 4.6) within a box trust region
    ``|D_i g_i| <= Delta`` subject to the speed bound: in ``sqp-box`` linearized,
    ``S_min <= S + grad S . g <= S_max`` (``grad S = [0, 0, v/S]``), a QP solved by any
    ``qpsolvers`` backend (``qp_solver=``); in ``sqp-soc`` the upper bound kept exact as the
    second-order cone ``||v + g_v|| <= S_max`` and the lower one as the half-plane
    ``v_hat . (v + g_v) >= S_min`` (an inner approximation of ``|v + g_v| >= S_min``), solved by
    Clarabel (``via="native"`` or ``"cvxpy"``). An equality ``S_min = S_max`` is linearized in
    both. A lower bound ``S_min = 0`` holds for every state and is left out, and so is a
    bound no step in the box can reach. The subproblems are in :mod:`.qp_steps`; they get
    the least-squares data reduced by QR (``||A u + f||^2 = ||R u + Q^T f||^2 + const``), the
    4 x 4 triangle and the part of the residual a step can change.

Curvature of a linearized bound
    The Gauss-Newton model ignores the curvature of the speed circle, and SQP on a linearized
    equality then converges only linearly (a factor 4 per step on fig6). When the last step's
    multiplier ``lambda`` of the linearized bound is positive (the data pull the speed up
    against an upper bound or an equality), the model gets the Lagrangian's curvature term
    ``(lambda / 2) g^T (d2 S) g``, ``d2 S = (I - v_hat v_hat^T) / S``, as two more
    least-squares rows. A negative ``lambda`` (a lower bound holding the speed up) would make
    the term concave; it is left out, and such a bound converges linearly.

Scaling
    Positions (L) and velocities (L/s) differ by the window length in scale, and so do the
    Jacobian's columns (about 4e2 against 1.5e5 in the paper's scenario). The trust region is
    a box in ``u = D g`` with ``D_i`` the largest norm of Jacobian column i met so far
    (Moré's scaling in MINPACK): ``Delta`` is then a change of the residuals, the same for
    every component. The subproblem is posed in ``w = u / c``, ``c`` the smaller of ``Delta``
    and ``||u_e||_inf``, ``u_e`` the Gauss-Newton step projected onto the linearized bound it
    would cross (closed form), but no less than the step the stopping test calls negligible:
    the subproblem's solution is then of order one whatever the residuals' scale, and the QP
    backends' absolute tolerances mean the same thing at every iterate. The box is capped at
    ``BOX_CAP = 1e3`` in ``w`` (interior-point backends handle a constraint 1e7 times farther
    than the solution badly; no step that large is ever asked for).

Zero-velocity start
    The initial fix has ``v = 0`` (DESIGN section 3), where ``grad S`` is undefined. There the
    linearized bounds are left out: ``sqp-box`` takes the first step within the trust region
    alone (as gauss-newton does), ``sqp-soc`` keeps the cone (exact at ``v = 0``) and drops the
    half-plane. The merit model then uses the exact speed ``|g_v|`` of the trial point.

Infeasible linearization
    The box bounds how far one step can move the linearized speed (``reach = sum_i |a_i|
    Delta_i``) or the velocity (the box corner nearest the origin). A bound the step cannot
    meet is relaxed to ask for ``KAPPA = 0.8`` of the achievable reduction of its violation
    (Byrd-Omojokun's fraction of the trust region): the subproblem then always has a strictly
    feasible point and the step is a restoration step for the bound while it still minimizes
    the residuals. Should Clarabel nevertheless prove the cone step infeasible (the half-plane,
    cone and box together), a phase-1 problem finds the least violation ``t`` over the box and
    the step is solved again with every bound relaxed past ``t``. A backend that fails at its
    tight tolerances is asked again at looser ones (:mod:`.qp_steps`). Should it still fail
    (seen only within 1e-9 of a solution that lies on the cone with a near-zero multiplier,
    where an interior point meets its degenerate case), the step is the closed-form projected
    Gauss-Newton step brought into the box, judged by the merit test like any other.

Gauss-Newton step first
    When the Gauss-Newton step meets every constraint of the subproblem it is its solution,
    and no QP is solved (as a dogleg method takes it inside its region).

Merit function and acceptance
    The l1 exact penalty ``phi(x) = PI(x) + mu * viol(x)``, ``viol = max(0, S_min - S, S -
    S_max)`` (L/s). Its model is ``||J g + f||^2 + mu * viol_model(g)`` with the bound's model
    in the step (linearized speed, or the exact ``|v + g_v|`` for the cone). ``mu`` never
    decreases and is raised to twice the step's speed multiplier (converted from the QP's
    units), and to the least value that makes the predicted reduction at least half the
    penalty's (Nocedal & Wright eq. 18.36 with rho = 1/2), so the predicted reduction is
    positive whenever the step reduces the model violation. A step is accepted when
    ``rho = actual / predicted reduction of phi >= 1e-4``. A step along a linearized bound
    leaves the speed circle by ``|g_v|^2 / 2S``, which a large ``mu`` (as a restoration phase
    leaves it) makes the merit reject however good the step (the Maratos effect): a rejected
    trial point that violates the bound gets the second-order correction, its velocity
    scaled radially to the model's speed (the least correction onto it), and is accepted if
    that passes the same test (``extras["corrections"]`` counts them).

Trust-region update
    ``rho < 0.25``: ``Delta = 0.25 ||u||_inf``; ``rho > 0.75`` with the step on the box
    boundary: ``Delta`` doubles. The first ``Delta`` is ``initial_trust_radius * ||D x0||``
    (MINPACK's ``factor``; ``initial_trust_radius`` itself if ``D x0 = 0``).

Stopping
    ``SUCCESS`` when the iterate meets its bounds to ``feas_rtol * S_max`` and the step is
    negligible, ``||D g|| <= tol * (tol + ||D x||)``, or its predicted reduction of phi is at
    most ``tol * phi``. Checked on the closed-form projected Gauss-Newton step before the QP
    (it is the QP's solution while the box is inactive, exactly for linearized bounds and to
    second order for the cone: the QP is not solved where it would be at its most
    degenerate), on the QP's step before its trial point, and after an accepted step with
    its actual reduction. ``STALLED`` when ``Delta`` shrinks below ``1e-15 ||D x||``;
    ``NUMERICAL_ERROR`` on non-finite residuals, Jacobian or step, or a rank-deficient
    Jacobian; ``MAX_ITERATIONS`` otherwise.

Options (both solvers)
    ``max_iterations`` (100), ``tol`` (1e-10: negligible step and relative predicted
    reduction), ``feas_rtol`` (1e-9: bound violation of a converged iterate, of S_max; the
    front door accepts 1e-6), ``initial_trust_radius`` (1.0, of ``||D x0||``), ``qp_options``
    (``None``; a dict of backend options over the tight defaults of :mod:`.qp_steps`).
    ``sqp-box``: ``qp_solver`` (``None``: the fastest installed by the measured ranking of
    :data:`.qp_steps.QP_PREFERENCE`, daqp first; any name in ``qpsolvers.available_solvers``).
    ``sqp-soc``: ``via`` (``"native"`` or ``"cvxpy"``).

``iterations`` counts SQP iterations: iterates at which a step was computed, whether it was
accepted, rejected, or found negligible (which ends the solve). ``evaluations`` counts
residual evaluations (the start, each trial point and each corrected one). ``extras``:
``qp_solver`` (backend name), ``qp_iterations`` (total over the steps, ``None`` where the
backend does not report them), ``qp_solves`` (Gauss-Newton steps that met the bounds need
none), ``trust_radius`` (final ``Delta``, scaled units), ``penalty`` (final ``mu``),
``rejected_steps``, ``restorations``, ``fallback_steps``, ``corrections`` and, if any,
``last_qp_failure``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from constrained_tma.result import Status

from .base import Outcome, Solver
from .qp_steps import BoxQpStep, ConeStep, Step, StepProblem

KAPPA = 0.8           # fraction of the achievable violation reduction a relaxed bound asks for
ACCEPT = 1e-4         # least actual / predicted merit reduction of an accepted step
BOX_CAP = 1e3         # largest box half-width in the subproblem's normalised variables


@dataclass(frozen=True, eq=False)
class Linearization:
    """One iterate's step subproblem and what the loop needs to read its solution.

    ``scale`` maps the subproblem's ``w`` to the state step, ``g = scale * w``; ``norm`` is the
    subproblem's normalisation ``c`` (its objective is ``||J g + f||^2 / c^2``); ``gradient`` is
    ``grad S`` (``None`` at ``v = 0``); ``lower_linear`` / ``upper_linear`` say which bound the
    step linearizes (the other, if any, is modelled by the exact speed of the trial point);
    ``curvature`` holds the rows ``C`` (in ``g``) of the bound's curvature term ``||C g||^2``;
    ``multiplier_shift`` is what the step's row multiplier lacks (see :func:`linearize`);
    ``expected`` is the closed-form step of :func:`_expected_step` (in ``u = D g``).
    """

    sub: StepProblem
    scale: np.ndarray
    norm: float
    gradient: np.ndarray | None
    lower_linear: bool
    upper_linear: bool
    curvature: np.ndarray | None = None
    multiplier_shift: float = 0.0
    expected: np.ndarray | None = None


def linearize(problem, x, f, jac, diag, delta, exact_upper: bool, multiplier: float = 0.0,
              negligible: float = 0.0) -> Linearization:
    """Build the step subproblem at ``x`` (see the module docstring: scaling, bounds, relaxation,
    curvature); ``multiplier`` is the last step's signed speed multiplier (PI per L/s) and
    ``negligible`` the scaled step the stopping test calls negligible."""
    speed = problem.speed(x)
    moving = speed > 0.0
    gradient = problem.speed_gradient(x) if moving else None
    bounds = problem.speed_bounds
    lower_linear = upper_linear = False
    lower, upper, cone = -np.inf, np.inf, None
    if bounds is not None:
        lo, hi = bounds
        equality = lo == hi
        lower_linear = moving and (equality or lo > 0.0)
        upper_linear = moving and (equality or not exact_upper)
        cone = hi if exact_upper and not equality else None
        lower = lo - speed if lower_linear else -np.inf
        upper = hi - speed if upper_linear else np.inf
    rows, res = jac, f
    curvature = None
    if upper_linear and multiplier > 0.0:
        # (lambda / 2) g^T (d2 S) g with d2 S = (I - v_hat v_hat^T) / S on the velocity, as rows.
        tangent = np.array([-gradient[3], gradient[2]])
        curvature = np.zeros((2, 4))
        curvature[:, 2:] = np.sqrt(multiplier / (2.0 * speed)) * np.outer(tangent, tangent)
        rows, res = np.vstack([jac, curvature]), np.concatenate([f, np.zeros(2)])
    # ||A u + f||^2 = ||R u + Q^T f||^2 + const with A = Q R: the subproblem gets the 4 x 4
    # triangle and the residual's part in the range of A, not the part no step can change
    # (1e7 times larger near a solution of a nonzero-residual problem, and the source of
    # cancellation in A^T f and of a huge constant in an interior point's objective).
    q, triangle = np.linalg.qr(rows / diag)
    res = q.T @ res
    # The bound's linear model in u = D g; the cone's linearization stands in for the cone here.
    bound_row = gradient / diag if moving and bounds is not None else None
    upper_model = hi - speed if cone is not None else upper
    expected = _expected_step(triangle, res, bound_row, lower, upper_model)
    norm = max(min(delta, float(np.max(np.abs(expected)))), negligible, 1e-12 * delta)
    scale = norm / diag
    # An interior-point backend handles a box 1e7 times its solution badly; capped, the box
    # still lies far beyond any step the linearization asks for.
    radius = min(delta / norm, BOX_CAP)
    row = gradient * scale if lower_linear or upper_linear else None
    if row is not None:
        reach = radius * float(np.sum(np.abs(row)))  # largest |a . w| over the box
        if lower == upper:
            lower = upper = float(np.clip(lower, -KAPPA * reach, KAPPA * reach))
        elif lower <= -reach and upper >= reach:
            # No step in the box reaches the bound: left out (an interior point would be
            # handed a constraint 1e6 times farther than its solution).
            row, lower, upper = None, -np.inf, np.inf
        else:
            lower, upper = min(lower, KAPPA * reach), max(upper, -KAPPA * reach)
    if cone is not None:
        half_width = radius * scale[2:]
        nearest = float(np.linalg.norm(x[2:] - np.clip(x[2:], -half_width, half_width)))
        farthest = float(np.linalg.norm(np.abs(x[2:]) + half_width))
        cone = None if farthest <= cone else max(cone, speed - KAPPA * (speed - nearest))
    res = res / norm
    shift = 0.0
    if row is not None and lower == upper:
        # Near a solution on an equality the objective's gradient is almost all along the row
        # and grows as 1/c. Shifting r by R^-T e sigma removes that component from R^T r,
        # which changes the objective by a constant on e . w = rhs and keeps the subproblem's
        # multiplier of order one; the step's multiplier then lacks 2 sigma / |a|.
        length = float(np.linalg.norm(row))
        sigma = float(row @ (triangle.T @ res)) / length
        res = res - np.linalg.solve(triangle.T, row / length) * sigma
        shift = 2.0 * sigma / length
    sub = StepProblem(jac=triangle, res=res, radius=radius, row=row, lower=lower, upper=upper,
                      velocity=x[2:].copy(), velocity_scale=scale[2:], cone_radius=cone)
    return Linearization(sub=sub, scale=scale, norm=norm, gradient=gradient, lower_linear=lower_linear,
                         upper_linear=upper_linear, curvature=curvature, multiplier_shift=shift,
                         expected=expected)


def _expected_step(r, res, bound_row, lower, upper) -> np.ndarray:
    """The Gauss-Newton step ``u`` minimizing ``||R u + res||^2``, projected onto the nearer
    linearized bound ``bound_row . u in [lower, upper]`` if it leaves them (closed form): the
    size the subproblem's solution is expected to have."""
    step = -np.linalg.solve(r, res)
    if bound_row is None:
        return step
    change = float(bound_row @ step)
    target = min(max(change, lower), upper)
    if target == change:
        return step
    direction = np.linalg.solve(r, np.linalg.solve(r.T, bound_row))  # (A^T A)^-1 a
    return step + direction * (target - change) / float(bound_row @ direction)


def relax(sub: StepProblem, least: float) -> StepProblem:
    """``sub`` with every speed bound relaxed past the least violation ``least`` (L/s) by
    ``1 - KAPPA`` of the remaining violation at ``w = 0``."""
    at_zero = max(0.0, sub.lower, -sub.upper)
    if sub.cone_radius is not None:
        at_zero = max(at_zero, float(np.linalg.norm(sub.velocity)) - sub.cone_radius)
    slack = least + (1.0 - KAPPA) * max(at_zero - least, 0.0) + 1e-12 * (1.0 + least)
    cone = None if sub.cone_radius is None else sub.cone_radius + slack
    return dataclasses.replace(sub, lower=sub.lower - slack, upper=sub.upper + slack, cone_radius=cone)


def model_violation(problem, x, g, lin: Linearization) -> float:
    """Speed-bound violation the step's model predicts at ``x + g`` (L/s)."""
    if problem.speed_bounds is None:
        return 0.0
    lo, hi = problem.speed_bounds
    exact = float(np.hypot(x[2] + g[2], x[3] + g[3]))
    linear = problem.speed(x) + float(lin.gradient @ g) if lin.gradient is not None else exact
    low = linear if lin.lower_linear else exact
    high = linear if lin.upper_linear else exact
    return max(0.0, lo - low, high - hi)


class _Sqp(Solver):
    """The shared SQP loop; subclasses choose the step solver (:meth:`stepper`)."""

    common_defaults: dict[str, Any] = {
        "max_iterations": 100,
        "tol": 1e-10,
        "feas_rtol": 1e-9,
        "initial_trust_radius": 1.0,
        "qp_options": None,
    }

    def stepper(self, options):
        raise NotImplementedError

    def check(self, problem, options) -> None:
        for key in ("tol", "feas_rtol", "initial_trust_radius"):
            value = options[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0.0 \
                    or not np.isfinite(value):
                raise ValueError(f"solver {self.name!r}: option {key} must be a positive number, got {value!r}")
        if options["qp_options"] is not None and not isinstance(options["qp_options"], dict):
            raise ValueError(f"solver {self.name!r}: qp_options must be a dict, got {options['qp_options']!r}")
        self.stepper(options)  # an unknown backend or via raises ValueError here, before solving

    def run(self, problem, x0, options) -> Outcome:
        # Non-finite residuals, trial points and steps are tested for, not warned about.
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            return self.iterate(problem, x0, options)

    def iterate(self, problem, x0, options) -> Outcome:
        """The SQP loop of the module docstring."""
        stepper = self.stepper(options)
        bounds = problem.speed_bounds
        feas_tol = options["feas_rtol"] * max(bounds[1], 1e-12) if bounds else np.inf
        tol = options["tol"]
        x = np.array(x0, dtype=float)
        f, jac = problem.residuals_and_jacobian(x)
        evaluations, iterations = 1, 0
        diag = np.zeros(4)
        delta = None
        mu = multiplier = 0.0
        tally = Tally()
        status, detail = Status.MAX_ITERATIONS, ""

        while iterations < options["max_iterations"]:
            if not (np.all(np.isfinite(f)) and np.all(np.isfinite(jac))):
                status, detail = Status.NUMERICAL_ERROR, "non-finite residuals or Jacobian"
                break
            columns = np.linalg.norm(jac, axis=0)
            diag = np.maximum(diag, np.where(columns > 0.0, columns, 1.0))
            scaled_x = float(np.linalg.norm(diag * x))
            if delta is None:
                delta = options["initial_trust_radius"] * (scaled_x if scaled_x > 0.0 else 1.0)
            iterations += 1
            negligible = tol * (tol + scaled_x)
            try:
                lin = linearize(problem, x, f, jac, diag, delta, stepper.exact_upper, multiplier, negligible)
            except np.linalg.LinAlgError:
                status, detail = Status.NUMERICAL_ERROR, "rank-deficient Jacobian"
                break
            if not np.all(np.isfinite(lin.expected)):
                status, detail = Status.NUMERICAL_ERROR, "non-finite Gauss-Newton step"
                break
            violation = problem.speed_violation(x)
            feasible = violation <= feas_tol
            if feasible and float(np.linalg.norm(lin.expected)) <= negligible:
                # The closed-form step solves the subproblem whenever the box is inactive
                # (exactly for linearized bounds, to second order in the step for the cone):
                # negligible, it certifies convergence without a QP that would be degenerate.
                status = Status.SUCCESS
                break
            lin, step = solve_step(stepper, lin, tally)

            g = lin.scale * step.w
            u = diag * g
            step_inf, step_norm = float(np.max(np.abs(u))), float(np.linalg.norm(u))
            cost = float(f @ f)
            model_f = jac @ g + f
            predicted_cost = cost - float(model_f @ model_f)
            if lin.curvature is not None:
                predicted_cost -= float(np.sum((lin.curvature @ g) ** 2))
            violation_drop = violation - model_violation(problem, x, g, lin)
            multiplier = lin.norm**2 * (step.row_multiplier - lin.multiplier_shift)  # PI per L/s
            mu = max(mu, 2.0 * abs(multiplier), 2.0 * lin.norm**2 * step.cone_multiplier)
            if violation_drop > 0.0 and predicted_cost < 0.0:
                mu = max(mu, -2.0 * predicted_cost / violation_drop)
            merit = cost + mu * violation
            predicted = predicted_cost + mu * violation_drop
            if feasible and (predicted <= tol * merit or step_norm <= negligible):
                status = Status.SUCCESS
                break

            trial = Trial.at(problem, x + g, mu)
            evaluations += 1
            ratio = trial.ratio(merit, predicted)
            if ratio < ACCEPT and trial.violation > 0.0 and lin.gradient is not None \
                    and (lin.lower_linear or lin.upper_linear):
                # Second-order correction (Maratos effect): a step along a linearized bound
                # leaves the speed circle by |g_v|^2 / 2S, which a large penalty can make the
                # merit reject however good the step. The least correction onto the model's
                # speed scales the velocity radially.
                target = float(np.clip(problem.speed(x) + lin.gradient @ g, *bounds))
                corrected = Trial.at(problem, _onto_speed(trial.x, target), mu)
                evaluations += 1
                if corrected.ratio(merit, predicted) >= ACCEPT:
                    tally.corrections += 1
                    trial, ratio = corrected, corrected.ratio(merit, predicted)
            if ratio >= ACCEPT:
                x, f, jac = trial.x, trial.f, trial.jac
                if trial.violation <= feas_tol and (
                        (merit - trial.merit <= tol * merit and ratio > 0.25)
                        or step_norm <= tol * (tol + float(np.linalg.norm(diag * x)))):
                    status = Status.SUCCESS
                    break
            else:
                tally.rejected_steps += 1
            if ratio < 0.25:
                delta = 0.25 * step_inf
            elif ratio > 0.75 and step_inf >= 0.99 * delta:
                delta *= 2.0
            if not delta > 1e-15 * float(np.linalg.norm(diag * x)):  # NaN too
                status, detail = Status.STALLED, "trust region collapsed"
                break

        extras = {"qp_solver": stepper.name, "trust_radius": delta, "penalty": mu, **tally.report()}
        if detail:
            extras["detail"] = detail
        return Outcome(x=x, status=status, iterations=iterations, evaluations=evaluations, extras=extras)


@dataclass
class Tally:
    """What the loop counts besides iterations and evaluations (reported in ``extras``)."""

    qp_iterations: int | None = 0
    qp_solves: int = 0
    rejected_steps: int = 0
    restorations: int = 0
    fallback_steps: int = 0
    corrections: int = 0
    last_qp_failure: str = ""

    def add_iterations(self, step: Step) -> None:
        """Running total of QP iterations; ``None`` once a solved step does not report them."""
        if step.iterations is None:
            if step.solved:
                self.qp_iterations = None
        elif self.qp_iterations is not None:
            self.qp_iterations += step.iterations

    def report(self) -> dict:
        out = dataclasses.asdict(self)
        if not self.last_qp_failure:
            del out["last_qp_failure"]
        return out


@dataclass(frozen=True, eq=False)
class Trial:
    """A trial point with its residuals, Jacobian, speed violation and merit ``PI + mu viol``."""

    x: np.ndarray
    f: np.ndarray
    jac: np.ndarray
    violation: float
    merit: float

    @classmethod
    def at(cls, problem, x, mu: float) -> "Trial":
        f, jac = problem.residuals_and_jacobian(x)
        violation = problem.speed_violation(x)
        return cls(x=x, f=f, jac=jac, violation=violation, merit=float(f @ f) + mu * violation)

    def ratio(self, merit: float, predicted: float) -> float:
        """Actual over predicted reduction of the merit (``-inf`` if either is unusable)."""
        if not (np.isfinite(self.merit) and predicted > 0.0):
            return -np.inf
        return (merit - self.merit) / predicted


def solve_step(stepper, lin: Linearization, tally: Tally) -> tuple[Linearization, Step]:
    """The step of ``lin``'s subproblem: the Gauss-Newton step if it meets the bounds, else the
    step solver's, after a restoration if it proves the subproblem infeasible, else (if it
    fails) the closed-form step brought into the box (see the module docstring)."""
    gauss_newton = np.linalg.solve(lin.sub.jac, -lin.sub.res)
    if lin.sub.admits(gauss_newton):
        # It solves the subproblem (as a dogleg takes it inside its region), where an interior
        # point would only meet a bound active with a zero multiplier, its degenerate case.
        return lin, Step(w=gauss_newton, solved=True, iterations=0)
    step = stepper.solve(lin.sub)
    tally.qp_solves += 1
    least = stepper.least_violation(lin.sub) if step.infeasible and hasattr(stepper, "least_violation") else None
    if least is not None:
        tally.restorations += 1
        tally.add_iterations(step)
        lin = dataclasses.replace(lin, sub=relax(lin.sub, least))
        step = stepper.solve(lin.sub)
        tally.qp_solves += 1
    tally.add_iterations(step)
    if not step.solved:
        tally.fallback_steps += 1
        tally.last_qp_failure = step.detail
        expected = lin.expected / lin.norm
        largest = float(np.max(np.abs(expected)))
        step = Step(w=expected * (min(1.0, lin.sub.radius / largest) if largest > 0.0 else 1.0), solved=True)
    return lin, step


def _onto_speed(x: np.ndarray, speed: float) -> np.ndarray:
    """``x`` with its velocity scaled to ``speed`` (the nearest such state)."""
    out = x.copy()
    out[2:] *= speed / float(np.hypot(x[2], x[3]))
    return out


class SqpBox(_Sqp):
    """``sqp-box``: linearized speed bounds and a box trust region, a QP for ``qpsolvers``."""

    name = "sqp-box"
    defaults = {**_Sqp.common_defaults, "qp_solver": None}  # None: the fastest installed (daqp)

    def stepper(self, options) -> BoxQpStep:
        return BoxQpStep(options["qp_solver"], options["qp_options"])


class SqpSoc(_Sqp):
    """``sqp-soc``: the upper speed bound kept exact as a second-order cone (Clarabel)."""

    name = "sqp-soc"
    defaults = {**_Sqp.common_defaults, "via": "native"}

    def stepper(self, options) -> ConeStep:
        return ConeStep(options["via"], options["qp_options"])
