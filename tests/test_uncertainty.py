"""Bootstrap intervals against closed forms: a normal mean's interval and a ratio's coverage."""

import numpy as np
import pytest

from constrained_tma.uncertainty import mean_ci, ratio_ci


def test_mean_interval_matches_the_normal_theory_width():
    rng = np.random.default_rng(1)
    values = rng.normal(3.0, 2.0, size=400)
    lo, hi = mean_ci(values)
    half = 1.959964 * values.std(ddof=1) / np.sqrt(values.size)   # the t/normal interval
    assert lo < values.mean() < hi
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.1)


def test_degenerate_samples():
    assert mean_ci([1.0]) == (pytest.approx(np.nan, nan_ok=True), pytest.approx(np.nan, nan_ok=True))
    assert mean_ci([2.0, 2.0, 2.0]) == (2.0, 2.0)
    assert np.isnan(ratio_ci([1.0], [2.0])[0])


def test_paired_ratio_interval_covers_the_true_ratio_about_95_percent():
    rng = np.random.default_rng(2)
    covered = 0
    for _ in range(200):
        den = rng.exponential(1.0, size=60)
        num = 0.5 * den * rng.uniform(0.8, 1.2, size=60)           # true ratio of means: 0.5
        lo, hi = ratio_ci(num, den, resamples=500, seed=int(rng.integers(1 << 31)))
        covered += lo <= 0.5 <= hi
    assert 0.88 <= covered / 200 <= 0.99


def test_variance_ratio_interval_with_few_runs_is_defined():
    """Five pairs: some resamples repeat one pair (variance 0/0); the interval ignores them."""
    rng = np.random.default_rng(3)
    den = rng.normal(0.0, 1.0, size=5)
    num = 0.5 * den + rng.normal(0.0, 0.05, size=5)

    def variance(a, axis=-1):
        return np.var(a, axis=axis, ddof=1)

    lo, hi = ratio_ci(num, den, statistic=variance)
    assert np.isfinite(lo) and np.isfinite(hi) and lo <= hi
