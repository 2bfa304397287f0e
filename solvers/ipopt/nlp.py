"""The CasADi NLP behind ``ipopt`` (:mod:`constrained_tma.solvers.ipopt.solver`): symbols, parameters, cache.

The cost of eq. (4.2) with the residuals of eq. (4.3) (same ordering and assumed sensors as
:meth:`constrained_tma.Problem.residuals`) and the rows of every bound
(:mod:`constrained_tma.solvers.bound_forms`), in the window-scaled state z.

Build once, solve many
    The symbolic NLP (SX, ``expand``) and its IPOPT instance depend only on the number of
    samples N, on the *form* of every bound in order (its kind's rows, ``kind.form(bound)``:
    norm, linear, wedge, half-plane, ray, arc, free for the built-in kinds, the angle's by its
    arc's width class), and on the
    options baked into the instance (``hessian``, ``tol``, ``max_iterations``, whether it
    stops at the round-off floor: phase two has its own instance of the same NLP, and whether
    it records its iterates, ``record``: :mod:`~constrained_tma.solvers.ipopt.record`); that
    tuple is the cache key. Everything else enters per solve: measured delays, assumed sensor
    positions (N, 3, 2), sample times, sigma and sound speed, and for every bound its
    ``q.matrix`` (column-scaled), ``q.offset``, centre or arc ends (as cosines and sines) and
    scale, in the parameter vector ``p``; the row bounds as ``lbg``/``ubg``. Which sides of
    a bound are finite is not part of the key: a missing side is an infinite ``lbg`` or
    ``ubg``, which IPOPT reads as no bound on that row, so an equality and an inequality on
    the same functional share an instance. Instances are cached at module level;
    :func:`build_count` says how many were built, :func:`clear_cache` drops them.

Scaling
    IPOPT's tolerances are absolute on its (gradient-scaled) NLP, so the decision variable is
    ``z = [r_x(0), r_y(0), v_x T_w, v_y T_w]`` with ``T_w = max |t_k|`` (the window when
    ``t_0 = 0``): the velocity becomes the displacement over the window (in L, like the
    position), the contact is ``r(t) = r(0) + u t / T_w``, and each bound's matrix is
    ``M diag(1, 1, 1/T_w, 1/T_w)``. Undone on return. The rows are dimensionless (each over
    its bound's scale; speed: ``S^2 / S_max^2 ~ 1``), so IPOPT's absolute constraint
    tolerances mean the same for every functional.

Options baked into an instance
    ``tol``, ``max_iter``, the Hessian, ``bound_relax_factor = 0`` (see the solver's module
    docstring), silent output, ``calc_lam_p`` off, and whether it stops at the round-off floor
    (below); all of them are in the cache key. IPOPT's defaults are kept where a measured
    alternative did not help or moved the optimum (fig6 grid x modes and the straight
    catalogue x speed-bound modes, against the defaults): ``mu_strategy = "adaptive"`` (19 %
    higher cost at some fig6 points: another local minimum; in phase one only, 5 fewer
    iterations on fig6 equality but a higher local minimum, 2194 against 2143, at a figure-7a
    point with the known side), ``barrier_tol_factor = 100`` on every instance (4 fewer iterations on fig6
    equality, but on four noise-free catalogue cases with a degenerate active bound the cost,
    ~1e-7..1e-6, ended up to 88 % higher), ``mu_init = 1e-2`` or ``1e-3``, a looser phase-one
    ``tol`` (1e-3..1e-6: phase one 3 iterations shorter, phase two as much longer), a warm start
    of phase two from phase one's multipliers (``warm_start_init_point``, ``mu_init = 1e-9``: one
    iteration more), no NLP scaling (2-3x the iterations), MUMPS without its scalings,
    ``fast_step_computation``, ``min_refinement_steps = 0``, ``max_soc = 0`` (costs moved by up
    to 5e-8 relative, no faster), SPRAL instead of MUMPS (2.6x slower), ``record_time`` off,
    ``bound_consistency`` off, ``check_derivatives_for_naninf``, ``timing_statistics`` (no
    difference beyond the noise). ``benchmarks/ipopt_options.py`` prints the table.

Stopping at the round-off floor (:data:`FLOOR_OPTIONS`)
    ``tol = 1e-10`` is absolute on IPOPT's scaled NLP, and IPOPT scales the cost by its gradient
    at the start. Phase two starts next to the optimum, where that gradient is 1e3-1e4 times
    smaller than at the fix: the cost is scaled ~1e4 times less down than in phase one, and its
    dual infeasibility stalls at round-off (~1e-9, the residuals' own round-off, steps ~1e-12,
    line searches of 14-18 trials) above ``tol``. IPOPT then took its 15 "acceptable" iterations
    (``acceptable_iter``) to give up: 15 of the 31 iterations on fig6 equality, 52 of 61 points.
    The same stall ends the NLPs without rows (unconstrained: 17 iterations and 356 cost
    evaluations at fig6 f = 1, 7 and 22 now). Their instances stop once two consecutive
    iterations are acceptable and changed the cost by less than 1e-12 relative
    (``acceptable_iter = 2``, ``acceptable_obj_change_tol = 1e-12``, IPOPT's other acceptable
    tolerances at their defaults). Measured against the previous options with a fresh instance
    per solve, on every ipopt solve of tests/test_ipopt.py, test_general_bounds.py,
    test_solver_contract.py and test_scipy_solvers.py (slow tests included) and the fig6 and
    fig7 grids in all three modes (fig7 also with the known side), 740 solves: the same status
    everywhere and the cost within 1e-9 relative (+1e-14 absolute, the noise-free costs ~1e-20),
    iterations 13,728 -> 11,273; fig6 equality 31 -> 22 (phase one 16 + phase two 6),
    unconstrained 7 -> 6 (fig7: 19 -> 8). With phase two skipped when phase one's solution
    meets every row (:mod:`~constrained_tma.solvers.ipopt.solver`, Phase one): the same check, 0
    failures, 10,738 iterations, fig6 equality 16. Not for an NLP with rows in its first (or
    only) phase: there the barrier is still being driven down when the cost stops moving (costs
    1.4-3.3e-9 relative higher on three catalogue cases with a speed or bearing bound; on phase
    one at tol / 10 alone, fig7 equality 21 -> 16 iterations, but 1.4e-9 higher on the crlb
    case of tests/test_ipopt.py, whose cost is flat to a few 1e-9 at that noise level).

Phase one's barrier (:data:`PHASE_ONE_OPTIONS`)
    Phase one's instance (at ``tol / 10``, see the solver's module docstring) decreases the
    barrier parameter once each subproblem is solved to ``100 mu`` (IPOPT's
    ``barrier_tol_factor``, default 10): fig6 equality 16 -> 11 median iterations; the final
    accuracy is still ``tol / 10``. The same check as above (740 solves, fresh instances): 0
    failures, 10,738 -> 9,774 iterations. On every instance instead it moved four noise-free
    catalogue optima with a degenerate active bound (above), so it is phase one's only.

Compiled evaluations (environment ``CTMA_IPOPT_COMPILE=1``, off by default)
    The NLP's functions (cost, rows, their derivatives and the Hessian above) are written as
    C by CasADi's code generator, compiled once with ``$CC`` (default ``gcc``, ``-O1``) into
    ``$CTMA_CACHE/ipopt`` (default ``~/.cache/constrained-tma/ipopt``) under the SHA-256 of the
    source, and IPOPT is built from that library: the same arithmetic, so the same iterates
    (identical costs, iterations and x on the catalogue), 6-26 % less time per solve. A compile
    takes 6-13 s per instance on the 2-core machine (-O0 compiles in 1.6 s but is no faster),
    which a process pays once per new instance unless the library is cached from an earlier
    run: hence off by default. Without a compiler, or if anything fails, the SX instance is
    used (no error).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

from constrained_tma.numerics.failures import CompiledPathWarning
from constrained_tma.numerics.jit import cache_root

from .. import bound_forms as forms
from .record import Recorder

# IPOPT's acceptable-level test made a stop at the round-off floor (module docstring, Stopping at
# the floor): two consecutive iterations whose objective changed by less than 1e-12 relative
# (and within IPOPT's default acceptable tolerances). Baked into the instances of the NLPs without
# rows and into the instance of phase two.
FLOOR_OPTIONS = {"ipopt.acceptable_iter": 2, "ipopt.acceptable_obj_change_tol": 1e-12}

# Phase one's instance (module docstring, Phase one's barrier): each barrier subproblem solved
# to 100 mu instead of 10 mu before mu is decreased.
PHASE_ONE_OPTIONS = {"ipopt.barrier_tol_factor": 100.0}

_CACHE: dict[tuple, tuple[ca.Function, threading.Lock]] = {}
_CACHE_LOCK = threading.Lock()
_BUILDS = 0
_RECORDERS: list[Recorder] = []   # every recording instance's callback, kept alive with the process


def build_count() -> int:
    """How many IPOPT instances this process has built (one per cache key, module docstring)."""
    return _BUILDS


def clear_cache() -> None:
    """Forget every built instance (the build count keeps counting)."""
    with _CACHE_LOCK:
        _CACHE.clear()


def structure(problem) -> tuple:
    """The form of every bound, in order: the constraint part of the cache key (``None`` for a
    functional without one, which ``ipopt`` refuses)."""
    return tuple(forms.form_of(b) for b in problem.bounds)


def column_scale(problem) -> np.ndarray:
    """``D = diag(1, 1, T_w, T_w)``: ``z = D x`` (module docstring, Scaling)."""
    window = forms.window_of(problem)
    return np.array([1.0, 1.0, window, window])


def parameters(problem) -> np.ndarray:
    """The parameter vector ``p`` of one Problem, in the layout :func:`_build` expects.

    ``[delays (N*2, row-major), sensors (N*3*2, row-major), t / T_w (N), sigma (N*2, row-major:
    each delay's std), c]`` followed by one block per bound (:func:`~constrained_tma.solvers.bound_forms.block`).
    """
    scale = column_scale(problem)
    blocks = [forms.block(b, f, scale, scale[2]) for b, f in zip(problem.bounds, structure(problem))]
    return np.concatenate([problem.delays.ravel(), problem.sensors.ravel(), problem.times / scale[2],
                           problem.delay_sigma.ravel(), [problem.sound_speed], *blocks])


def row_limits(problem) -> tuple[np.ndarray, np.ndarray]:
    """``(lbg, ubg)`` of every row, in order."""
    lower, upper = [], []
    for bound, form in zip(problem.bounds, structure(problem)):
        lo, hi = form.limits(bound)
        lower += lo
        upper += hi
    return np.array(lower, dtype=float), np.array(upper, dtype=float)


def _residuals(z, p, samples: int):
    """Symbolic residuals of eq. (4.3) at the scaled state z, ordered as Problem.residuals."""
    n = samples
    delays = ca.reshape(p[: 2 * n], 2, n).T               # (N, 2); casadi reshapes column-major
    sensors = ca.reshape(p[2 * n: 8 * n], 6, n).T          # (N, 6): [a1x, a1y, a2x, a2y, a3x, a3y]
    times = p[8 * n: 9 * n]
    sigma = ca.reshape(p[9 * n: 11 * n], 2, n).T           # (N, 2)
    sound_speed = p[11 * n]
    rx = z[0] + times * z[2]
    ry = z[1] + times * z[3]
    dist = [ca.sqrt((rx - sensors[:, 2 * i]) ** 2 + (ry - sensors[:, 2 * i + 1]) ** 2) for i in range(3)]
    f1 = (delays[:, 0] - (dist[1] - dist[0]) / sound_speed) / sigma[:, 0]
    f2 = (delays[:, 1] - (dist[2] - dist[1]) / sound_speed) / sigma[:, 1]
    return ca.vec(ca.horzcat(f1, f2).T)                    # interleave: [f1(t0), f2(t0), f1(t1), ...]


def _rows(z, p, samples: int, shape: tuple) -> list:
    """Symbolic rows of every bound, from its block of p (its form's ``values``, on CasADi symbols)."""
    out, at = [], 11 * samples + 1
    for form in shape:
        data = p[at: at + forms.block_size(form)]
        at += forms.block_size(form)
        if form.rows == 0:
            continue
        matrix, offset, d = forms.split(form, data)
        n = form.size
        u = ca.reshape(matrix, 4, n).T @ z - offset        # row-major M: columns of the reshape
        out += form.values([u[i] for i in range(n)], [d[i] for i in range(d.shape[0])], ca)
    return out


def _build(samples: int, shape: tuple, hessian: str, tol: float, max_iterations: int,
           floor: bool, phase_one: bool, record: bool) -> ca.Function:
    z = ca.SX.sym("z", 4)
    p = ca.SX.sym("p", 11 * samples + 1 + sum(forms.block_size(f) for f in shape))
    f = _residuals(z, p, samples)
    nlp = {"x": z, "p": p, "f": ca.sumsqr(f)}
    rows = _rows(z, p, samples, shape)
    g = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    if rows:
        nlp["g"] = g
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
        "ipopt.bound_relax_factor": 0.0,
        **(FLOOR_OPTIONS if floor else {}),
        **(PHASE_ONE_OPTIONS if phase_one else {}),
    }
    if hessian == "gauss-newton":
        lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", len(rows))
        jac = ca.jacobian(f, z)
        hess = lam_f * 2.0 * (jac.T @ jac)
        # Curvature of every row but those of a form that is not ``curved`` (the arc's: atan2's
        # Hessian is indefinite in u for either sign of the multiplier, and with it IPOPT ran off
        # to a stationary point at infinity).
        curved = [i for i, form in enumerate(f for f in shape for _ in range(f.rows)) if form.curved]
        if curved:
            hess += ca.hessian(ca.dot(lam_g[curved], g[curved]), z)[0]
        options["hess_lag"] = ca.Function("nlp_hess_l", [z, p, lam_f, lam_g], [ca.triu(hess)],
                                          ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    tags = ("".join(filter(str.isalnum, f.name)) for f in shape)
    name = "_".join(["ctma_ipopt", str(samples), *tags, *(["floor"] if floor else []),
                     *(["one"] if phase_one else []), *(["record"] if record else [])])
    if record:   # IPOPT's iterates to the solve's History (:mod:`.record`)
        _RECORDERS.append(Recorder(f"{name}_callback"))
        options["iteration_callback"] = _RECORDERS[-1]
    solver = ca.nlpsol(name, "ipopt", nlp, options)
    if compile_requested():
        compiled = _compiled(solver, nlp, options)
        if compiled is not None:
            return compiled, "casadi-c"
    return solver, "casadi-sx"


def compile_requested() -> bool:
    """True when ``CTMA_IPOPT_COMPILE`` asks for the compiled library (module docstring)."""
    return os.environ.get("CTMA_IPOPT_COMPILE", "") not in ("", "0")


def _compiled(solver: ca.Function, nlp: dict, options: dict) -> ca.Function | None:
    """``solver`` rebuilt from a compiled library of its functions (module docstring), or None."""
    compiler = shutil.which(os.environ.get("CC", "gcc"))
    if compiler is None:
        warnings.warn(f"ipopt: CTMA_IPOPT_COMPILE is set but no C compiler ({os.environ.get('CC', 'gcc')}) "
                      "was found; the SX instance runs", CompiledPathWarning, stacklevel=4)
        return None
    try:
        folder = cache_root() / "ipopt"
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            gen = ca.CodeGenerator("ctma_nlp.c", {"with_header": False})
            gen.add(ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp.get("g", ca.SX(0, 1))],
                                ["x", "p"], ["f", "g"]))
            for name in solver.get_function():
                fn = solver.get_function(name)
                if name == "nlp_hess_l":   # the names CasADi's factory looks up in a library
                    fn = ca.Function(name, fn.sx_in(), fn.call(fn.sx_in()), ["x", "p", "lam_f", "lam_g"],
                                     ["triu_hess_gamma_x_x"])
                gen.add(fn)
            gen.generate(tmp + os.sep)
            source = Path(tmp) / "ctma_nlp.c"
            library = folder / f"{hashlib.sha256(source.read_bytes()).hexdigest()[:32]}.so"
            if not library.exists():  # compiled to a temporary name, then renamed: atomic for racing processes
                partial = Path(tmp) / "nlp.so"
                subprocess.run([compiler, "-fPIC", "-shared", "-O1", str(source), "-o", str(partial)],
                               check=True, capture_output=True, timeout=600)
                shutil.move(str(partial), str(library.with_suffix(f".{os.getpid()}.tmp")))
                os.replace(library.with_suffix(f".{os.getpid()}.tmp"), library)
        rest = {k: v for k, v in options.items() if k not in ("hess_lag", "expand")}
        return ca.nlpsol(solver.name(), "ipopt", str(library), rest)
    except (OSError, subprocess.SubprocessError, RuntimeError) as exc:  # no write access, compiler error
        warnings.warn(f"ipopt: compiling the NLP failed ({type(exc).__name__}: {exc}); the SX instance runs",
                      CompiledPathWarning, stacklevel=4)
        return None


def _instance(samples: int, shape: tuple, options: dict, floor: bool = False,
              phase_one: bool = False) -> tuple[ca.Function, threading.Lock, str]:
    """The cached IPOPT instance of this key, its lock and its kernel (``"casadi-c"``: the
    compiled library, ``"casadi-sx"``: CasADi's SX virtual machine); ``floor``: with
    :data:`FLOOR_OPTIONS`, ``phase_one``: with :data:`PHASE_ONE_OPTIONS`, ``options["record"]``:
    with a :class:`~.record.Recorder` (module docstring)."""
    global _BUILDS
    key = (samples, shape, options["hessian"], float(options["tol"]), int(options["max_iterations"]), bool(floor),
           bool(phase_one), bool(options.get("record", False)))
    with _CACHE_LOCK:
        if key not in _CACHE:
            solver, kernel = _build(*key)
            _CACHE[key] = (solver, threading.Lock(), kernel)
            _BUILDS += 1
        return _CACHE[key]
