"""``ipopt``'s iterates with ``record=True`` (docs/solvers.md, "Recording the iterates").

IPOPT calls nlpsol's ``iteration_callback`` once per iteration, its iteration 0 (the start of
the solve) included: ``iter_count + 1`` calls, the last one at the point the solve returns
(bit for bit). A recording instance is an instance of its own (``record`` is part of the cache
key of :mod:`~constrained_tma.solvers.ipopt.nlp`), built with a :class:`Recorder` of its own;
the instances without one are those of before, which pay nothing. A solve through
:func:`solve` with a History hands every iterate but the first (the phase's start: the run's
x0, already row 0, or the point the previous phase ended at, already the last row) to that
History, in the state ``x = z / D`` (the same arithmetic as the returned x), with the clock
read in the callback. The callback reads the History of its own thread: an instance is used
by one solve at a time (its lock), and IPOPT calls back on the thread that solves.
"""

from __future__ import annotations

import threading

import casadi as ca
import numpy as np

_SINK = threading.local()   # the current solve's _Phase, per thread


class Recorder(ca.Callback):
    """nlpsol's ``iteration_callback``: takes the iterate ``x`` (its other inputs declared empty,
    which nlpsol allows) to the solve's :class:`_Phase` and returns 0 (go on)."""

    def __init__(self, name: str, size: int = 4):
        ca.Callback.__init__(self)
        self.size = size
        self.construct(name, {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.size, 1) if ca.nlpsol_out(i) == "x" else ca.Sparsity(0, 0)

    def eval(self, arg):
        phase = getattr(_SINK, "current", None)
        if phase is not None:
            phase.take(arg[0])
        return [0]


class _Phase:
    """One solve's iterates into a History: all but the first (the solve's start)."""

    __slots__ = ("history", "scale", "started")

    def __init__(self, history, scale: np.ndarray):
        self.history, self.scale, self.started = history, scale, False

    def take(self, z) -> None:
        if self.started:
            self.history.add(np.array(z, dtype=float).ravel() / self.scale)
        self.started = True


def solve(instance, history, scale: np.ndarray, **arguments):
    """``instance(**arguments)``; with a History (not None), the iterates after the start into
    it (module docstring)."""
    if history is None:
        return instance(**arguments)
    _SINK.current = _Phase(history, scale)
    try:
        return instance(**arguments)
    finally:
        _SINK.current = None
