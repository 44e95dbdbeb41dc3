"""Across-seed statistics (skylane.experiments.stats): IQM by hand, bootstrap coverage, smoothing."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.experiments.stats import (
    aggregate,
    bootstrap_band,
    bootstrap_ci,
    bootstrap_replicates,
    iqm,
    moving_average,
)


def test_iqm_by_hand():
    # n = 5: drop floor(5/4) = 1 value at each end of the sorted [1, 2, 3, 4, 100] -> mean(2, 3, 4) = 3
    assert iqm(np.array([100.0, 3.0, 1.0, 4.0, 2.0])) == pytest.approx(3.0)
    # n = 4: drop 1 at each end of [1, 2, 3, 4] -> mean(2, 3) = 2.5
    assert iqm(np.array([4.0, 1.0, 3.0, 2.0])) == pytest.approx(2.5)
    # n = 3: floor(3/4) = 0, nothing dropped -> the mean (1 + 2 + 9) / 3 = 4
    assert iqm(np.array([1.0, 2.0, 9.0])) == pytest.approx(4.0)
    # n = 8: drop 2 at each end of 1..8 -> mean(3, 4, 5, 6) = 4.5; along axis 0 of a [8, 2] array
    x = np.stack([np.arange(1.0, 9.0), np.arange(1.0, 9.0)[::-1] * 10], axis=1)
    np.testing.assert_allclose(iqm(x, axis=0), [4.5, 45.0])
    assert aggregate([1.0, 2.0, 9.0], "mean") == pytest.approx(4.0)
    with pytest.raises(ValueError, match="statistic"):
        aggregate([1.0], "median")


def test_bootstrap_is_seeded_and_shaped():
    x = np.random.default_rng(0).normal(size=7)
    a = bootstrap_replicates(x, "mean", n_boot=100, seed=3)
    assert a.shape == (100,)
    np.testing.assert_array_equal(a, bootstrap_replicates(x, "mean", n_boot=100, seed=3))
    assert not np.array_equal(a, bootstrap_replicates(x, "mean", n_boot=100, seed=4))
    # leading axes share the resample indices: replicates of x and of 2x + 1 are the same affine map
    both = bootstrap_replicates(np.stack([x, 2 * x + 1]), "mean", n_boot=100, seed=3)
    assert both.shape == (100, 2)
    np.testing.assert_allclose(both[:, 1], 2 * both[:, 0] + 1)


def test_single_seed_interval_is_degenerate():
    ci = bootstrap_ci(np.array([2.5]))
    assert (ci.point, ci.lo, ci.hi, ci.n) == (2.5, 2.5, 2.5, 1)


@pytest.mark.parametrize("statistic", ["mean", "iqm"])
def test_bootstrap_interval_covers_the_true_value_at_about_95_percent(statistic):
    # 400 independent samples of n = 25 from N(1, 2^2); the symmetric law's mean and IQM are both 1.
    # The percentile interval undercovers a little at this n (about 0.93), so accept 0.89-0.985:
    # under exact 95% coverage, 400 trials give a binomial sd of sqrt(0.95 * 0.05 / 400) = 0.011.
    rng = np.random.default_rng(12345)
    samples = rng.normal(1.0, 2.0, size=(400, 25))
    reps = bootstrap_replicates(samples, statistic, n_boot=2000, seed=7)  # [2000, 400]
    lo, hi = np.percentile(reps, [2.5, 97.5], axis=0)
    coverage = np.mean((lo <= 1.0) & (hi >= 1.0))
    assert 0.89 <= coverage <= 0.985
    width = np.mean(hi - lo)
    # the mean's interval is about 2 * 1.96 * 2 / sqrt(25) = 1.57 wide
    if statistic == "mean":
        assert width == pytest.approx(1.57, rel=0.1)


def test_moving_average_by_hand():
    # window 2 over [1, 2, 3, 4]: [1/1, (1+2)/2, (2+3)/2, (3+4)/2]
    np.testing.assert_allclose(moving_average(np.array([1.0, 2.0, 3.0, 4.0]), 2), [1.0, 1.5, 2.5, 3.5])
    # window 3 along axis 1 of two rows; window 1 is the identity
    x = np.array([[3.0, 0.0, 3.0, 6.0], [1.0, 1.0, 1.0, 1.0]])
    np.testing.assert_allclose(moving_average(x, 3, axis=1), [[3.0, 1.5, 2.0, 3.0], [1.0, 1.0, 1.0, 1.0]])
    np.testing.assert_array_equal(moving_average(x, 1, axis=1), x)
    with pytest.raises(ValueError):
        moving_average(x, 0)


def test_band_brackets_the_curve():
    curves = np.random.default_rng(1).normal(size=(5, 30)) + np.linspace(0, 3, 30)
    point, lo, hi = bootstrap_band(curves, "iqm", n_boot=500)
    assert point.shape == lo.shape == hi.shape == (30,)
    assert np.all(lo <= point + 1e-12) and np.all(point <= hi + 1e-12)
    np.testing.assert_allclose(point, iqm(curves, axis=0))
