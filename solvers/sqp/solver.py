"""SQP solvers ``sqp-box`` and ``sqp-soc``: one trust-region SQP loop, two step solvers.

The problem is eq. (4.2) with the general bounds of eq. (4.8), one per ``problem.bounds``::

    minimize PI(x) = ||f(x)||^2   subject to   lower_i <= q_i(x) <= upper_i,  i = 1..m.

Step
    At an iterate x with residuals f and Jacobian J (eqs. 4.3, A.2-A.5) the step g minimizes
    the linearized performance index ``||J g + f||^2`` (eq. 4.6) within a box trust region
    ``|D_i g_i| <= Delta`` subject to the bounds. In ``sqp-box`` every bound is linearized,
    ``lower_i - q_i(x) <= grad q_i . g <= upper_i - q_i(x)`` (one row; an equality when
    ``lower_i == upper_i``), a QP solved by any ``qpsolvers`` backend (``qp_solver=``). In
    ``sqp-soc`` every bound that is a second-order cone stays exact: a norm functional (speed
    ``|v|``, ``range_at(t) = |r(0) + t v - a_2(t)|``) with a finite upper bound that is not an
    equality gives ``||M (x + g) - c|| <= upper`` (M, c of the functional; for a range M = [I tI]
    mixes position and velocity, so the cone is over all four step components); everything
    else (norms' lower bounds, equalities, angles, linear functionals, user functionals) is
    linearized as in ``sqp-box``, solved by Clarabel (``via="native"`` or ``"cvxpy"``). For
    speed the linearized lower bound ``v_hat . (v + g_v) >= S_min`` is the half-plane inner to
    ``|v + g_v| >= S_min``. A norm's lower bound ``<= 0`` holds for every state and is left
    out, and so is any bound no step in the box can reach (a row) or leave (a cone). Angular
    bounds (course, bearing) come unwrapped about their arc's centre, and ``q_i`` is the branch
    value there, so their row is linear in it even for an arc across north. The subproblem is
    built by :mod:`.model` from the least-squares data reduced by QR (``||A u + f||^2 =
    ||R u + Q^T f||^2 + const``: the 4 x 4 triangle and the part of the residual a step can
    change); its solvers are in :mod:`.qp_steps` (box QP) and :mod:`.cone_step` (cones), the
    merit function's pieces in :mod:`.merit`, the step's solution, merit model and trial
    point in :mod:`.step`. What the loop reads of the bounds (kinds,
    sides, scales, labels) is gathered once per solve (:class:`.model.BoundSet`), and a
    trial point's values of the bounds serve the model and, if it is accepted, the next iterate.

Curvature of the linearized bounds
    The Gauss-Newton model ignores the bounds' curvature, and SQP on a linearized curved
    equality then converges only linearly (a factor 4 per step on fig6). From the last step's
    signed multipliers ``mu_i`` of the linearized rows (``L = PI + sum_i mu_i q_i``; ``mu_i >
    0`` where the data pull ``q_i`` up against an upper bound or an equality) the model gets
    the Lagrangian's curvature term ``(1/2) g^T M_+ g`` as least-squares rows (the subproblem
    stays a QR problem): ``M = sum_i mu_i Hess q_i(x)`` projected onto the null space of the
    active bounds' gradients (only that reduced Hessian matters to SQP, and an angle's
    indefinite Hessian vanishes there), then its positive-semidefinite part ``M_+``
    (eigen-decomposition, positive eigenvalues only; :func:`.curvature.curvature_rows`). For
    one speed bound it is ``(mu / 2S) (t . g_v)^2``, t the unit tangent of v, as before. A lower
    bound holding a norm up (``mu < 0``) makes the term concave and is left out; such a bound
    converges linearly. A user functional without a Hessian contributes nothing. Cones carry
    their own curvature.

Scaling
    Positions (L) and velocities (L/s) differ by the window length in scale, and so do the
    Jacobian's columns (about 4e2 against 1.5e5 in the paper's scenario). The trust region is
    a box in ``u = D g`` with ``D_i`` the largest norm of Jacobian column i met so far
    (Moré's scaling in MINPACK): ``Delta`` is then a change of the residuals, the same for
    every component. The subproblem is posed in ``w = u / c``, ``c`` the smaller of ``Delta``
    and ``||u_e||_inf``, ``u_e`` the Gauss-Newton step projected onto the linearized bounds
    (a small active-set method without the box; cones by their linearization), but no less
    than the step the stopping test calls negligible: the subproblem's solution is then of
    order one whatever the residuals' scale. Rows are handed to the backends divided by their
    length, so that the backends' tolerances mean the same thing for every row. The box is
    capped at ``BOX_CAP = 1e3`` in ``w``.

Singular points
    Where a functional has no gradient (``q.singular(x)``: speed and course at ``v = 0``,
    which the initial fix always has, DESIGN section 3; range and bearing with the contact on
    the middle sensor), that bound's row is left out of the step at that iterate; its model
    then uses the exact value at the trial point. A cone stays (it is exact at ``u = 0``). So
    on a speed bound ``sqp-box`` takes the first step within the trust region alone (as
    gauss-newton does), and ``sqp-soc`` keeps the cone and drops the half-plane.

Infeasible linearization
    The box bounds how far one step can move a linearized value (``reach = Delta sum_j
    |a_j|``) or a cone's map (its nearest and farthest points over the box). A bound the step
    cannot meet is relaxed to ask for ``KAPPA = 0.8`` of the achievable reduction of its
    violation (Byrd-Omojokun's fraction of the trust region). Should the backend nevertheless
    prove the step infeasible (several bounds together with the box), a phase-1 problem finds
    the least violation ``t`` (over each bound's scale) and the step is solved again with
    every bound relaxed past ``t``. A backend that fails at its tight tolerances is asked again
    at looser ones; should it still fail, the step is the closed-form expected step brought
    into the box, judged by the merit test like any other.

Gauss-Newton step first
    When the Gauss-Newton step meets every constraint of the subproblem it is its solution,
    and no QP is solved (as a dogleg method takes it inside its region).

Multiplier shift of equalities
    Near a solution on equalities the subproblem's gradient lies almost all in the span of the
    equality rows and grows as ``1/c``; the residual is shifted to remove that part (a constant
    on the equalities), and each equality's multiplier gets it back (:mod:`.model`).

Merit function and acceptance
    The l1 exact penalty ``phi(x) = PI(x) + sum_i mu_i viol_i(x)``, ``viol_i = max(0, lower_i -
    q_i, q_i - upper_i)`` in constraint i's unit and ``mu_i`` in PI per that unit. Its model
    is ``||J g + f||^2 (+ the curvature rows) + sum_i mu_i viol_model_i(g)`` with each bound's
    model in the step (linearized, or exact for a cone or a left-out bound). The penalties never
    decrease; each is raised to twice its bound's multiplier in the step (row or cone, converted
    from the subproblem's units), and, if the predicted reduction is less than half the
    penalty's (Nocedal & Wright eq. 18.36 with rho = 1/2), the penalties of the bounds whose
    model violation drops are raised together, by the same amount over each bound's scale
    (``mu_i += t / scale_i``: one rate per unit of scaled violation), to the least values that
    meet that test. A step is accepted when ``rho = actual / predicted reduction of phi >=
    1e-4``. A step along a linearized curved bound leaves its surface by a second-order amount
    (``|g_v|^2 / 2S`` for speed), which a large penalty makes the merit reject however good the
    step (the Maratos effect): a rejected trial point that violates a linearized bound gets the
    second-order correction of :func:`.merit.second_order_correction` (for speed, its
    velocity scaled radially to the model's speed) and is accepted if that passes the same test
    (``extras["corrections"]`` counts them).

Trust-region update
    ``rho < 0.25``: ``Delta = 0.25 ||u||_inf``; ``rho > 0.75`` with the step on the box
    boundary: ``Delta`` doubles. The first ``Delta`` is ``initial_trust_radius * ||D x0||``
    (MINPACK's ``factor``; ``initial_trust_radius`` itself if ``D x0 = 0``).

Stopping
    ``SUCCESS`` when the iterate is feasible, ``max_i viol_i / scale_i <= feas_rtol`` (the
    Bound's feasibility scale: S_max for speed, 1 degree for angles, ...), and the step is
    negligible, ``||D g|| <= tol * (tol + ||D x||)``, or its predicted reduction of phi is at
    most ``tol * phi``. Checked on the expected step before the QP when the active-set method
    solved it exactly (it is the QP's solution while the box is inactive, exactly for
    linearized bounds and to second order for a cone: the QP is not solved where it would be
    at its most degenerate), on the QP's step before its trial point, and after an accepted
    step with its actual reduction. ``STALLED`` when ``Delta`` shrinks below ``1e-15 ||D x||``;
    ``NUMERICAL_ERROR`` on non-finite residuals, Jacobian or step, or a rank-deficient
    Jacobian; ``MAX_ITERATIONS`` otherwise.

Options (both solvers)
    ``max_iterations`` (100), ``tol`` (1e-12: negligible step and relative predicted
    reduction; at 1e-10, 128 of 811 successes on samples of fig8, crlb and fig5 stopped with the
    certificate's stationarity above 1e-6, up to 1.8e-5, against 22 at 1e-12 for one more
    iteration on average, 6.4 -> 7.3; 1e-13 gained nothing more), ``feas_rtol`` (1e-9: largest
    violation over scale of a converged iterate; the front door accepts
    ``tolerances.FEASIBILITY_RTOL``), ``initial_trust_radius`` (1.0, of ``||D x0||``),
    ``qp_options`` (``None``; a dict of backend options over the tight defaults), ``record``
    (False; True: ``extras["history"]``, the start and the iterate after each iteration, the
    same x after a rejected step, with the seconds since ``run`` began: docs/solvers.md).
    ``sqp-box``: ``qp_solver`` (``None``: the fastest installed by the measured ranking of
    :data:`.qp_steps.QP_PREFERENCE`, daqp first; any name in ``qpsolvers.available_solvers``).
    ``sqp-soc``: ``via`` (``"native"`` or ``"cvxpy"``).

``iterations`` counts SQP iterations: iterates at which a step was computed, whether it was
accepted, rejected, or found negligible (which ends the solve). ``evaluations`` counts
residual evaluations (the start, each trial point and each corrected one). ``extras``:
``qp_solver`` (backend name), ``qp_iterations`` (total over the steps, ``None`` where the
backend does not report them), ``qp_solves`` (Gauss-Newton steps that met the bounds need
none), ``trust_radius`` (final ``Delta``, scaled units), ``penalties`` (final ``mu_i`` by
label, PI per unit of the constraint), ``penalty`` (the largest ``mu_i * scale_i``, PI per
unit of scaled violation), ``rejected_steps``, ``restorations``, ``fallback_steps``,
``corrections``, ``curvature_rows`` (iterations whose model had them) and, if any,
``last_qp_failure``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from constrained_tma.model.result import Status

from ..base import History, Outcome, Solver, check_record
from .cone_step import ConeStep
from .merit import Tally, Trial
from .model import (BOX_CAP, KAPPA, BoundSet,  # noqa: F401 (BOX_CAP, KAPPA, relax_step: the method's constants and API)
                    linearize, relax_step)
from .qp_steps import BoxQpStep
from .step import ACCEPT, propose, solve_step, try_step, vector_norm


class _Sqp(Solver):
    """The shared SQP loop; subclasses choose the step solver (:meth:`stepper`)."""

    common_defaults: dict[str, Any] = {
        "max_iterations": 100,
        "tol": 1e-12,    # 1e-10 until issue 21 (certificates): see ``tol`` in the module docstring
        "feas_rtol": 1e-9,
        "initial_trust_radius": 1.0,
        "qp_options": None,
        "record": False,   # extras["history"]: the start and the iterate after each iteration (docs/solvers.md)
    }

    def stepper(self, options):
        raise NotImplementedError

    def kernel(self, options) -> str:
        """The step solver's kernel (``run`` records it too; this serves a run that raised)."""
        return self.stepper(options).kernel

    def check(self, problem, options) -> None:
        limit = options["max_iterations"]
        if isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or limit < 1:
            raise ValueError(f"solver {self.name!r}: option max_iterations must be an integer >= 1, got {limit!r}")
        for key in ("tol", "feas_rtol", "initial_trust_radius"):
            value = options[key]
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                    or not np.isfinite(value) or not value > 0.0:
                raise ValueError(f"solver {self.name!r}: option {key} must be a positive number, got {value!r}")
        check_record(f"solver {self.name!r}", options["record"], "option ")
        if options["qp_options"] is not None and not isinstance(options["qp_options"], dict):
            raise ValueError(f"solver {self.name!r}: option qp_options must be a dict or None, "
                             f"got {options['qp_options']!r}")
        try:
            # an unknown backend or via, or qp_options the backend refuses: ValueError, before solving
            self.stepper(options).check_options()
        except ValueError as exc:  # name the solver; the step classes name the option and value
            raise ValueError(f"solver {self.name!r}: option {exc}") from None

    def run(self, problem, x0, options) -> Outcome:
        history = History(x0) if options["record"] else None   # the clock starts here
        # Non-finite residuals, trial points and steps are tested for, not warned about.
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            return self.iterate(problem, x0, options, history)

    def iterate(self, problem, x0, options, history: History | None = None) -> Outcome:
        """The SQP loop of the module docstring; with ``history``, the iterate after each
        iteration (the trial if accepted, the same x if not) into its rows."""
        stepper = self.stepper(options)
        bound_set = BoundSet(problem.bounds, stepper.exact_norms)  # per-bound data, once per solve
        feas_rtol, tol = options["feas_rtol"], options["tol"]
        mu = np.zeros(bound_set.m)           # merit penalties, PI per unit of each constraint
        multipliers = np.zeros(bound_set.m)  # last step's row multipliers (curvature term)
        here = Trial.at(problem, np.array(x0, dtype=float), mu, bound_set)  # the iterate
        worst = bound_set.scaled_max(here.violations)
        evaluations, iterations = 1, 0
        diag, delta = np.zeros(4), None
        tally = Tally()
        status, detail = Status.MAX_ITERATIONS, ""

        while iterations < options["max_iterations"]:
            if history is not None and iterations:
                history.add(here.x)   # the iterate after iteration number `iterations`
            if not (np.isfinite(here.f).all() and np.isfinite(here.jac).all()):
                status, detail = Status.NUMERICAL_ERROR, "non-finite residuals or Jacobian"
                break
            diag, scaled_x = _column_scaling(diag, here)
            if delta is None:
                delta = options["initial_trust_radius"] * (scaled_x if scaled_x > 0.0 else 1.0)
            iterations += 1
            negligible = tol * (tol + scaled_x)
            lin, failure = _linearization(problem, here, diag, delta, stepper.exact_norms, multipliers, negligible,
                                          bound_set)
            if failure:
                status, detail = Status.NUMERICAL_ERROR, failure
                break
            tally.curvature_rows += lin.curvature is not None
            feasible = worst <= feas_rtol
            if feasible and lin.expected_exact and vector_norm(lin.expected) <= negligible:
                # The closed-form step solves the subproblem whenever the box is inactive
                # (exactly for linearized bounds, to second order in the step for a cone):
                # negligible, it certifies convergence without a QP that would be degenerate.
                status = Status.SUCCESS
                break
            lin, step = solve_step(stepper, lin, tally)
            proposal = propose(problem, here, diag, lin, step, bound_set, mu, multipliers)
            mu, multipliers, step_norm = proposal.mu, proposal.multipliers, proposal.step_norm
            if feasible and (proposal.predicted <= tol * proposal.merit or step_norm <= negligible):
                status = Status.SUCCESS
                break

            trial, ratio, spent = try_step(problem, here, lin, proposal, bound_set, tally)
            evaluations += spent
            scaled_x = None  # ||D x|| of the new iterate, computed once when needed
            if ratio >= ACCEPT:
                here, worst = trial, bound_set.scaled_max(trial.violations)
                if worst <= feas_rtol and (proposal.merit - trial.merit <= tol * proposal.merit and ratio > 0.25):
                    status = Status.SUCCESS
                    break
                scaled_x = vector_norm(diag * here.x)
                if worst <= feas_rtol and step_norm <= tol * (tol + scaled_x):
                    status = Status.SUCCESS
                    break
            else:
                tally.rejected_steps += 1
            delta = _updated_radius(delta, ratio, proposal.step_inf)
            if not delta > 1e-15 * (vector_norm(diag * here.x) if scaled_x is None else scaled_x):  # NaN too
                status, detail = Status.STALLED, "trust region collapsed"
                break
        if history is not None and len(history) <= iterations:
            history.add(here.x)       # the last iteration's, which ended the loop
        outcome = _outcome(here, status, detail, iterations, evaluations, stepper, bound_set, mu, delta, tally)
        if history is not None:
            outcome.extras["history"] = history.arrays(outcome.x)
        return outcome


def _column_scaling(diag: np.ndarray, here: Trial) -> tuple[np.ndarray, float]:
    """Moré's scaling raised to the iterate's Jacobian (``D_i``: the largest norm of column i
    so far, 1 for a zero column), and ``||D x||``."""
    columns = np.sqrt(np.add.reduce(here.jac * here.jac, axis=0))  # np.linalg.norm(jac, axis=0)
    diag = np.maximum(diag, np.where(columns > 0.0, columns, 1.0))
    return diag, vector_norm(diag * here.x)


def _linearization(problem, here: Trial, diag, delta, exact_norms, multipliers, negligible, bound_set):
    """The iterate's :func:`.model.linearize` and ``""``, or ``None`` and why there is none."""
    try:
        lin = linearize(problem, here.x, here.f, here.jac, diag, delta, exact_norms, multipliers, negligible,
                        bound_set=bound_set, values=here.values)
    except np.linalg.LinAlgError:
        return None, "rank-deficient Jacobian"
    if not np.isfinite(lin.expected).all():
        return None, "non-finite Gauss-Newton step"
    return lin, ""


def _updated_radius(delta: float, ratio: float, step_inf: float) -> float:
    """The trust-region update of the module docstring (``step_inf``: ``||D g||_inf``)."""
    if ratio < 0.25:
        return 0.25 * step_inf
    if ratio > 0.75 and step_inf >= 0.99 * delta:
        return delta * 2.0
    return delta


def _outcome(here: Trial, status, detail, iterations, evaluations, stepper, bound_set, mu, delta,
             tally: Tally) -> Outcome:
    """The solve's Outcome at the iterate ``here``, with the extras of the module docstring."""
    extras = {"qp_solver": stepper.name, "kernel": stepper.kernel, "trust_radius": delta,
              "penalties": {label: float(p) for label, p in zip(bound_set.labels, mu.tolist())},
              "penalty": float(np.max(mu * bound_set.scales)) if bound_set.m else 0.0, **tally.report()}
    if detail:
        extras["detail"] = detail
    # here.f is the residuals at here.x (the start or an accepted trial): PI for the front door.
    return Outcome(x=here.x, status=status, iterations=iterations, evaluations=evaluations, extras=extras,
                   cost=float(here.f @ here.f))


class SqpBox(_Sqp):
    """``sqp-box``: every bound linearized, a box trust region, a QP for ``qpsolvers``."""

    name = "sqp-box"
    defaults = {**_Sqp.common_defaults, "qp_solver": None}  # None: the fastest installed (daqp)

    def stepper(self, options) -> BoxQpStep:
        return BoxQpStep(options["qp_solver"], options["qp_options"])


class SqpSoc(_Sqp):
    """``sqp-soc``: norm upper bounds kept exact as second-order cones (Clarabel)."""

    name = "sqp-soc"
    defaults = {**_Sqp.common_defaults, "via": "native"}

    def stepper(self, options) -> ConeStep:
        return ConeStep(options["via"], options["qp_options"])
