"""The SQP solvers' model of one iterate: linearization, relaxation, curvature.

:func:`linearize` builds the step subproblem of :mod:`.qp_steps` at an iterate from the
residuals, the Jacobian and every Bound of ``problem.bounds`` (the method is described in the
docstring of :mod:`.solver`: which bounds become rows and which cones, the normalised variables,
the KAPPA relaxation of unreachable bounds, the multiplier shift of equalities, the curvature
rows). :class:`BoundSet` is what a solve reads of the bounds at every iterate, computed once
(kinds, sides, scales, labels), :func:`relax` the restoration's relaxation; the Lagrangian's
curvature as least-squares rows is :func:`.curvature.curvature_rows`. The merit side (the
model's violations, penalties, trial points, the second-order correction) is in
:mod:`.merit`, the 4 x 4 linear algebra in :mod:`.linalg4`.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from constrained_tma.model.functionals import PlanarKind, kind_of

from .curvature import curvature_rows, curvature_rows_of  # noqa: F401 (curvature_rows: the model's API)
from .linalg4 import inv4, qr4
from .step_problem import Cone, StepProblem

KAPPA = 0.8           # fraction of the achievable violation reduction a relaxed bound asks for
BOX_CAP = 1e3         # largest box half-width in the subproblem's normalised variables
_CORNERS = np.array(list(itertools.product((-1.0, 1.0), repeat=4)))  # the box's 16 vertices
_NO_ROWS, _NONE = np.zeros((0, 4)), np.zeros(0)  # a subproblem without rows (read-only, shared)
_NO_ROWS.setflags(write=False)
_NONE.setflags(write=False)


@dataclass(frozen=True, eq=False)
class Linearization:
    """One iterate's step subproblem and what the loop needs to read its solution.

    ``scale`` maps the subproblem's ``w`` to the state step, ``g = scale * w``; ``norm`` is the
    normalisation ``c`` (the subproblem's objective is ``||J g + f||^2 / c^2``); ``values`` and
    ``gradients`` are ``q_i(x)`` and ``grad q_i(x)`` of every bound (NaN rows where singular);
    ``linear_lower`` / ``linear_upper`` say which sides the model takes as linearized (the
    others by the exact value at the trial point: the cone, a left-out singular bound, a norm's
    trivial lower bound); ``curvature`` holds the rows ``C`` (in ``g``) of the Lagrangian's
    curvature term ``||C g||^2``; ``shift`` what each row's multiplier lacks (the equality
    shift, see :func:`linearize`); ``plain_res`` the subproblem's residual before that shift;
    ``expected`` the closed-form step of :func:`expected_step` (in ``u = D g``) and
    ``expected_exact`` whether it solves the subproblem without its box.
    """

    sub: StepProblem
    scale: np.ndarray
    norm: float
    values: np.ndarray
    gradients: np.ndarray
    linear_lower: np.ndarray
    linear_upper: np.ndarray
    curvature: np.ndarray | None
    shift: np.ndarray
    plain_res: np.ndarray
    expected: np.ndarray
    expected_exact: bool

    @property
    def linearized(self) -> np.ndarray:
        """Bounds with a side modelled by their linearization (rows or left out as unreachable)."""
        return self.linear_lower | self.linear_upper


def is_singular(q, x) -> bool:
    """``q.singular(x)`` where the functional has it, else a non-finite gradient."""
    singular = getattr(q, "singular", None)
    if callable(singular):
        return bool(singular(x))
    return not np.all(np.isfinite(q.gradient(x)))


class BoundSet:
    """What the loop reads of ``problem.bounds`` at every iterate, computed once per solve.

    Per bound (lists, read by index): the functional ``q``, ``lower``, ``upper``, ``scale``,
    ``label``; ``cone`` (a norm upper bound kept exact by a step solver with ``exact_norms``);
    ``lower_linear`` / ``upper_linear``, the sides its row carries where the gradient exists (a
    norm's lower bound ``<= 0`` holds for every state and is left out: each kind says which,
    ``kind.cone`` and ``kind.vacuous_lower``); ``user`` (a functional that is not a built-in
    planar kind, which may say itself where it is singular). ``scales`` as an array; ``curved``:
    some functional has a Hessian (else no curvature rows). :meth:`values` and
    :meth:`violations` are ``Bound.value`` and ``Bound.violation`` of every bound with each
    value computed once (the loop reuses a trial point's values at the next iterate).
    """

    def __init__(self, bounds, exact_norms: bool):
        self.bounds = tuple(bounds)
        self.m = len(self.bounds)
        kinds = [kind_of(b.q) for b in self.bounds]
        self.q = [b.q for b in self.bounds]
        self.lower = [b.lower for b in self.bounds]
        self.upper = [b.upper for b in self.bounds]
        self.scale = [b.scale for b in self.bounds]
        self.scales = np.array(self.scale, dtype=float)
        self.labels = [b.label for b in self.bounds]
        self.user = [not isinstance(kind, PlanarKind) for kind in kinds]
        self.cone = [exact_norms and kind.cone(b) for b, kind in zip(self.bounds, kinds)]
        self.lower_linear = [b.has_lower and not kind.vacuous_lower(b) for b, kind in zip(self.bounds, kinds)]
        self.upper_linear = [b.has_upper and not cone for b, cone in zip(self.bounds, self.cone)]
        self.curved = any(getattr(q, "hessian", None) is not None for q in self.q)

    def values(self, x) -> list[float]:
        """``q_i(x)`` of every bound (``Bound.value``)."""
        return [float(q.value(x)) for q in self.q]

    def violations(self, values) -> np.ndarray:
        """``max(0, lower_i - q_i, q_i - upper_i)`` from the values (``Bound.violation``: NaN
        where q is not finite)."""
        return np.array([max(0.0, lo - q, q - hi) if math.isfinite(q) else math.nan
                         for q, lo, hi in zip(values, self.lower, self.upper)], dtype=float)

    def scaled_max(self, violations: np.ndarray) -> float:
        """``max_i viol_i / scale_i`` (0 without bounds; NaN counts as infeasible)."""
        if not self.m:
            return 0.0
        worst = (violations / self.scales).tolist()  # numpy's division: a zero scale gives inf, not an error
        return max(worst) if all(map(math.isfinite, worst)) else math.inf


def linearize(problem, x, f, jac, diag, delta, exact_norms: bool, multipliers=None,
              negligible: float = 0.0, bound_set: BoundSet | None = None, values=None) -> Linearization:
    """Build the step subproblem at ``x`` (see the :mod:`.solver` docstring: scaling, bounds,
    relaxation, curvature); ``multipliers`` are the last step's signed multipliers of the
    linearized rows (PI per unit of each constraint, one per bound) and ``negligible`` the
    scaled step the stopping test calls negligible. The loop passes the solve's
    :class:`BoundSet` and the bounds' ``values`` at ``x`` where it has them."""
    bs = BoundSet(problem.bounds, exact_norms) if bound_set is None else bound_set
    m = bs.m
    if values is None:
        values = bs.values(x)
    gradients, linear_lower, linear_upper, has_gradient = _gradients(bs, x)
    used = [lo or hi for lo, hi in zip(linear_lower, linear_upper)]
    curvature = None
    if bs.curved and m and multipliers is not None and np.asarray(multipliers).any():
        terms = [(b, mu) for b, mu, on in zip(bs.bounds, np.asarray(multipliers, dtype=float).tolist(), used)
                 if on and mu != 0.0]
        if terms:
            curvature = curvature_rows_of(terms, x)
    triangle, inverse, res = _reduced(jac, f, curvature, diag)
    index = [i for i in range(m) if used[i]]
    lower = [bs.lower[i] - values[i] if linear_lower[i] else -np.inf for i in index]
    upper = [bs.upper[i] - values[i] if linear_upper[i] else np.inf for i in index]
    expected, exact = _expected(bs, values, gradients, has_gradient, diag, inverse, res, index, lower, upper)
    largest = float(np.abs(expected).max())
    norm = max(min(delta, largest), negligible, 1e-12 * delta)
    scale = norm / diag
    # An interior-point backend handles a box 1e7 times its solution badly; capped, the box
    # still lies far beyond any step the linearization asks for.
    radius = min(delta / norm, BOX_CAP)
    kept, sub_rows, sub_lower, sub_upper = _rows_in_reach(gradients, index, lower, upper, scale, radius)
    cones = tuple(c for c in (_cone(bs.bounds[i], i, x, values[i], scale, radius) for i in range(m) if bs.cone[i])
                  if c is not None)
    res = res / norm
    sub, shift = _subproblem(bs, triangle, inverse, res, radius, kept, sub_rows, sub_lower, sub_upper, cones)
    return Linearization(sub=sub, scale=scale, norm=norm, values=np.array(values, dtype=float), gradients=gradients,
                         linear_lower=np.array(linear_lower, dtype=bool), linear_upper=np.array(linear_upper, dtype=bool),
                         curvature=curvature, shift=shift, plain_res=res, expected=expected, expected_exact=exact)


def _gradients(bs: BoundSet, x) -> tuple[np.ndarray, list, list, list]:
    """Each bound's gradient at ``x`` (a NaN row where it is left out at this iterate), the sides
    its row carries (``linear_lower``, ``linear_upper``) and whether it has a gradient."""
    m = bs.m
    gradients = np.full((m, 4), np.nan)
    linear_lower, linear_upper, has_gradient = [False] * m, [False] * m, [False] * m
    for i in range(m):
        # A built-in functional's gradient is NaN exactly where it is singular; a user one may
        # say so itself.
        gradient = np.asarray(bs.q[i].gradient(x), dtype=float)
        entries = gradient.ravel().tolist()
        total = 0.0
        for entry in entries:  # gradient.sum() of 4 entries: summed in order, finite or not
            total += entry
        if not (math.isfinite(total) and entries.count(0.0) < len(entries)) \
                or (bs.user[i] and is_singular(bs.q[i], x)):
            continue  # left out at this iterate (a cone stays: it is exact where u = 0)
        gradients[i] = gradient
        has_gradient[i] = True
        linear_lower[i] = bs.lower_linear[i]
        linear_upper[i] = bs.upper_linear[i]
    return gradients, linear_lower, linear_upper, has_gradient


def _reduced(jac, f, curvature, diag) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The least-squares rows (the Jacobian and any curvature rows) in ``u = D g`` reduced by QR:
    the triangle R, ``R^-1`` and ``Q^T f``; ``LinAlgError`` where R is singular."""
    rows, res = jac, f
    if curvature is not None:
        rows, res = np.vstack([jac, curvature]), np.concatenate([f, np.zeros(curvature.shape[0])])
    # ||A u + f||^2 = ||R u + Q^T f||^2 + const with A = Q R: the subproblem gets the 4 x 4
    # triangle and the residual's part in the range of A, not the part no step can change
    # (1e7 times larger near a solution of a nonzero-residual problem, and the source of
    # cancellation in A^T f and of a huge constant in an interior point's objective).
    q, triangle = qr4(rows / diag)
    if 0.0 in triangle.diagonal().tolist():
        raise np.linalg.LinAlgError("rank-deficient Jacobian")
    inverse = inv4(triangle)  # R^-1, reused by the closed-form steps
    return triangle, inverse, q.T @ res


def _expected(bs: BoundSet, values, gradients, has_gradient, diag, inverse, res, index, lower,
              upper) -> tuple[np.ndarray, bool]:
    """:func:`expected_step` on the rows of the bounds ``index`` (sides ``lower``, ``upper``) and
    on each cone's linearization (where it has one), in ``u``."""
    cone_lin = [i for i in range(bs.m) if bs.cone[i] and has_gradient[i]]
    if len(index) + len(cone_lin) == 1:  # one row: expected_step's closed form reads lower[0], upper[0]
        i = (index + cone_lin)[0]
        return expected_step(inverse, res, (gradients[i] / diag)[None, :],
                             lower if index else [-np.inf], upper if index else [bs.upper[i] - values[i]])
    if index or cone_lin:
        return expected_step(inverse, res, gradients[index + cone_lin] / diag,
                             np.array(lower + [-np.inf] * len(cone_lin)),
                             np.array(upper + [bs.upper[i] - values[i] for i in cone_lin]))
    return -inverse @ res, True  # the Gauss-Newton step (expected_step without rows)


def _rows_in_reach(gradients, index, lower, upper, scale, radius) -> tuple[list, list, list, list]:
    """The rows in ``w`` of the bounds ``index`` and their sides: relaxed (KAPPA) where no step in
    the box meets a side, left out where no step in the box reaches the bound."""
    kept, sub_rows, sub_lower, sub_upper = [], [], [], []
    for i, lo, hi in zip(index, lower, upper):
        row = gradients[i] * scale
        reach = 0.0
        for entry in row.tolist():  # np.abs(row).sum(): summed in order
            reach += abs(entry)
        reach *= radius  # largest |a . w| over the box
        if lo == hi:
            lo = hi = min(max(lo, -KAPPA * reach), KAPPA * reach)
        elif lo <= -reach and hi >= reach:
            continue  # no step in the box reaches the bound: left out (an interior point would
            # be handed a constraint 1e6 times farther than its solution)
        else:
            lo, hi = min(lo, KAPPA * reach), max(hi, -KAPPA * reach)
        kept.append(i)
        sub_rows.append(row)
        sub_lower.append(lo)
        sub_upper.append(hi)
    return kept, sub_rows, sub_lower, sub_upper


def _subproblem(bs: BoundSet, triangle, inverse, res, radius, kept, rows, lower, upper,
                cones) -> tuple[StepProblem, np.ndarray]:
    """The StepProblem of the kept rows and the cones, its residual shifted on the equalities
    (:func:`_shift_equalities`), and each row's shift."""
    if kept:
        rows = np.array(rows).reshape(-1, 4)
        lower, upper = np.array(lower, dtype=float), np.array(upper, dtype=float)
        shifted, shift = _shift_equalities(triangle, inverse, res, rows, lower == upper)
        scales = np.array([bs.scale[i] for i in kept], dtype=float)
    else:
        rows, lower, upper, scales = _NO_ROWS, _NONE, _NONE, _NONE
        shifted, shift = res, _NONE
    sub = StepProblem.trusted(jac=triangle, res=shifted, radius=radius, rows=rows, lower=lower, upper=upper,
                              scales=scales, index=tuple(kept), labels=tuple(bs.labels[i] for i in kept), cones=cones)
    return sub, shift


def _cone(bound, i, x, value, scale, radius) -> Cone | None:
    """``||M (x + g) - c|| <= upper`` in ``w``; left out when no step in the box can leave it,
    relaxed (KAPPA) when no step in the box can reach it."""
    q = bound.q
    center = q.affine(x)
    matrix = q.matrix * scale
    corners = center[None, :] + radius * _CORNERS @ matrix.T
    farthest = float(np.sqrt(np.add.reduce(corners * corners, axis=1)).max())  # np.linalg.norm(axis=1)
    if farthest <= bound.upper:
        return None
    cone_radius = bound.upper
    if value > cone_radius:
        from scipy.optimize import lsq_linear

        nearest = lsq_linear(matrix, -center, bounds=(-radius, radius), method="bvls").fun
        cone_radius = max(cone_radius, value - KAPPA * (value - float(np.linalg.norm(nearest))))
    return Cone(center=center, matrix=matrix, radius=float(cone_radius), scale=bound.scale, index=i,
                label=bound.label)


def _shift_equalities(triangle, inverse, res, rows, equalities) -> tuple[np.ndarray, np.ndarray]:
    """Near a solution on equalities the objective's gradient ``2 R^T r`` is almost all in the
    span of the equality rows and grows as 1/c. Shifting ``r`` by ``R^-T E^T sigma`` (E the unit
    equality rows, sigma the least-squares fit of ``R^T r`` by ``E^T``) removes that part, which
    changes the objective by a constant on ``E w = rhs`` and keeps the subproblem's multipliers
    of order one; row k's multiplier then lacks ``2 sigma_k / |a_k|``. Returns the shifted
    residual and each row's shift."""
    shift = np.zeros(rows.shape[0])
    if not equalities.any():
        return res, shift
    gradient = triangle.T @ res
    if rows.shape[0] == 1:  # one equality row, closed form
        length = math.sqrt(rows[0] @ rows[0])
        unit = rows[0] / length
        sigma = float(unit @ gradient)
        shift[0] = 2.0 * sigma / length
        return res - inverse.T @ (unit * sigma), shift
    lengths = np.linalg.norm(rows[equalities], axis=1)
    units = rows[equalities] / lengths[:, None]
    sigma = np.linalg.lstsq(units.T, gradient, rcond=None)[0]
    shift[equalities] = 2.0 * sigma / lengths
    return res - inverse.T @ (units.T @ sigma), shift


def expected_step(inverse, res, rows, lower, upper) -> tuple[np.ndarray, bool]:
    """The step ``u`` minimizing ``||R u + res||^2`` subject to ``lower <= rows u <= upper``
    (no box), by a primal active-set method from the Gauss-Newton step (``inverse`` is
    ``R^-1``): the size the subproblem's solution is expected to have. The flag says whether
    it ended at a KKT point (it then solves the subproblem whenever the box is inactive)."""
    gauss_newton = -inverse @ res
    k_rows = rows.shape[0]
    if k_rows == 0:
        return gauss_newton, True
    if k_rows == 1:  # the projection onto the nearer side, closed form
        change = float(rows[0] @ gauss_newton)
        target = min(max(change, lower[0]), upper[0])
        if target == change:
            return gauss_newton, True
        whitened = rows[0] @ inverse
        return gauss_newton + inverse @ whitened * ((target - change) / float(whitened @ whitened)), True
    lengths = np.sum(np.abs(rows), axis=1)
    sides = np.abs(np.where(np.isfinite(lower), lower, 0.0)) + np.abs(np.where(np.isfinite(upper), upper, 0.0))
    whitened = rows @ inverse  # a R^-1: (R^T R)^-1 a^T = R^-1 (a R^-1)^T
    active: dict[int, float] = {}
    step = gauss_newton
    for _ in range(2 * k_rows + 2):
        if active:
            keys = list(active)
            w = whitened[keys]
            gap = np.array([active[k] for k in keys]) - rows[keys] @ gauss_newton
            try:
                lam = np.linalg.solve(w @ w.T, gap)
            except np.linalg.LinAlgError:
                return step, False
            step = gauss_newton + inverse @ (w.T @ lam)
            # lam > 0 pushes the row up (a lower bound holding), lam < 0 down (an upper one).
            wrong = [(abs(value), k) for k, value in zip(keys, lam) if lower[k] != upper[k]
                     and ((active[k] == upper[k] and value > 0.0) or (active[k] == lower[k] and value < 0.0))]
            if wrong:
                del active[max(wrong)[1]]
                continue
        change = rows @ step
        excess = np.maximum(lower - change, change - upper) - 1e-12 * (lengths * np.max(np.abs(step)) + sides)
        if active:
            excess[list(active)] = -np.inf
        k = int(np.argmax(excess / np.maximum(lengths, 1e-300)))
        if not excess[k] > 0.0:
            return step, True
        active[k] = lower[k] if change[k] < lower[k] else upper[k]
    return step, False


def relax_step(sub: StepProblem, least: float) -> StepProblem:
    """``sub`` with every row and cone relaxed past the least violation ``least`` (over each
    constraint's scale) by ``1 - KAPPA`` of the largest remaining violation at ``w = 0``."""
    at_zero = np.maximum.reduce([np.zeros(sub.row_count), sub.lower, -sub.upper]) / sub.scales \
        if sub.row_count else np.zeros(0)
    worst = max([0.0, *at_zero, *((float(np.linalg.norm(c.center)) - c.radius) / c.scale for c in sub.cones)])
    slack = least + (1.0 - KAPPA) * max(worst - least, 0.0) + 1e-12 * (1.0 + least)
    cones = tuple(dataclasses.replace(c, radius=c.radius + slack * c.scale) for c in sub.cones)
    return dataclasses.replace(sub, lower=sub.lower - slack * sub.scales, upper=sub.upper + slack * sub.scales,
                               cones=cones)


def relax(lin: Linearization, least: float) -> Linearization:
    """``lin`` with its subproblem relaxed by :func:`relax_step`; the equality shift is undone
    (the rows are no longer equalities, and the shift is a constant only on them)."""
    sub = relax_step(dataclasses.replace(lin.sub, res=lin.plain_res), least)
    return dataclasses.replace(lin, sub=sub, shift=np.zeros(sub.row_count))
