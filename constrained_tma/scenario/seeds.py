"""How a grid point of a sweep is seeded: the Monte Carlo draws (random phase, then the delay
noise) of run ``run`` (``[sweep] draws``, docs/scenarios.md). The harness, the benchmark's test
sets and the analysis that realizes a table's row again all seed through here.
"""

from __future__ import annotations

import numpy as np

__all__ = ["point_seed", "realization_seed"]


def realization_seed(seed: int, run: int, frequency: float | None = None,
                     amplitude: float | None = None) -> np.random.SeedSequence:
    """The seed of Monte Carlo run ``run`` of a sweep seeded ``seed``.

    Keyed by (seed, run) only (``[sweep] draws = "per-run"``, the default): every frequency,
    amplitude, noise level, mode and solver of a run sees the same draws (phase first, then the
    delay noise), whatever the execution order. With ``frequency`` and ``amplitude`` (``draws =
    "per-point"``) the bits of both join the key: each (f_n, amplitude) of a run draws its own
    phase and noise, so one unlucky draw does not shift a whole curve; the noise levels, turns,
    modes and solvers of a point still share its draws.
    """
    if frequency is None:
        return np.random.SeedSequence([seed, run])
    bits = [int(np.float64(v).view(np.uint64)) for v in (frequency, amplitude)]
    return np.random.SeedSequence([seed, run, *bits])


def point_seed(scenario, seed: int, run: int, frequency: float, amplitude: float):
    """:func:`realization_seed` of a grid point, per the scenario's ``[sweep] draws``."""
    if scenario.sweep.get("draws", "per-run") == "per-point":
        return realization_seed(seed, run, frequency, amplitude)
    return realization_seed(seed, run)
