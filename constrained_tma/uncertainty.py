"""Monte Carlo uncertainty: percentile-bootstrap confidence intervals of a mean and of a ratio of
two statistics, with ``scipy.stats.bootstrap`` doing the resampling.

Used by the report and the figures (figure-8 means, figure-9 ratios). Seeded through
``numpy.random.default_rng(seed)``: the same table gives the same interval.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import stats

LEVEL = 0.95        # confidence level of every interval the toolkit reports
RESAMPLES = 2000    # bootstrap resamples: the interval ends move by < 1% of its width beyond this
SEED = 0


def _finite(values) -> np.ndarray:
    values = np.asarray(values, dtype=float).ravel()
    return values[np.isfinite(values)]


def mean_ci(values, level: float = LEVEL, resamples: int = RESAMPLES, seed: int = SEED) -> tuple[float, float]:
    """Percentile-bootstrap interval of the mean of the finite ``values``; ``(nan, nan)`` for
    fewer than two values, ``(v, v)`` when they are all equal."""
    values = _finite(values)
    if values.size < 2:
        return float("nan"), float("nan")
    if np.all(values == values[0]):
        return float(values[0]), float(values[0])
    return _percentile_interval((values,), np.mean, False, level, resamples, seed)


def _percentile_interval(samples, statistic, paired: bool, level: float, resamples: int, seed: int):
    """The percentile interval of the bootstrap distribution, ignoring resamples whose statistic
    is undefined (a resample of one repeated pair gives a variance ratio 0/0): scipy's own
    interval would be NaN then. Every resample equal (an inactive bound: constrained errors are
    the unconstrained ones) is no warning here: the interval is that value."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        res = stats.bootstrap(samples, statistic, paired=paired, vectorized=True, confidence_level=level,
                              n_resamples=resamples, method="percentile", random_state=np.random.default_rng(seed))
    distribution = np.asarray(res.bootstrap_distribution, dtype=float)
    if not np.any(np.isfinite(distribution)):
        return float("nan"), float("nan")
    low, high = np.nanpercentile(distribution, [50.0 * (1.0 - level), 50.0 * (1.0 + level)])
    return float(low), float(high)


def ratio_ci(numerator, denominator, statistic=np.mean, paired: bool = True, level: float = LEVEL,
             resamples: int = RESAMPLES, seed: int = SEED) -> tuple[float, float]:
    """Percentile-bootstrap interval of ``statistic(numerator) / statistic(denominator)``.

    ``paired`` (default): the two samples come from the same runs (constrained and unconstrained
    estimates of one realization) and are resampled together, row by row; rows where either is
    not finite are dropped. ``statistic`` is e.g. ``np.mean`` (figure 9a, of absolute errors) or
    ``np.var`` with ``ddof=1`` wrapped by the caller (figure 9b)."""
    num, den = np.asarray(numerator, dtype=float).ravel(), np.asarray(denominator, dtype=float).ravel()
    if paired:
        keep = np.isfinite(num) & np.isfinite(den)
        num, den = num[keep], den[keep]
    else:
        num, den = _finite(num), _finite(den)
    if min(num.size, den.size) < 2:
        return float("nan"), float("nan")

    def ratio(a, b, axis=-1):
        with np.errstate(divide="ignore", invalid="ignore"):
            return statistic(a, axis=axis) / statistic(b, axis=axis)

    return _percentile_interval((num, den), ratio, paired, level, resamples, seed)
