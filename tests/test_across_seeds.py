"""Across-seed statistics (study/analysis/across_seeds.py) on cases with a known answer."""

import numpy as np
import pytest
from scipy import stats

from study.analysis.across_seeds import (
    difference_interval,
    iqm,
    performance_profile,
    probability_of_improvement,
)


def test_iqm_is_the_mean_of_the_middle_half():
    # 8 values: the lowest two and the highest two are dropped.
    assert iqm([100, 1, 2, 3, 4, 5, 6, -100]) == pytest.approx(np.mean([2, 3, 4, 5]))
    assert iqm([1.0, 2.0, 3.0, 4.0]) == pytest.approx(2.5)


def test_the_bootstrap_interval_of_a_mean_matches_the_normal_theory():
    """For a large normal sample the percentile bootstrap of the mean is x̄ ± 1.96 s/√n."""
    rng = np.random.default_rng(3)
    x = rng.normal(0.2, 0.1, 4000)
    got = difference_interval(x, [0.05], "mean", seed=1, resamples=4000)
    half = 1.96 * x.std(ddof=1) / np.sqrt(len(x))
    assert got.estimate == pytest.approx(x.mean() - 0.05)
    assert got.low == pytest.approx(got.estimate - half, abs=0.15 * half)
    assert got.high == pytest.approx(got.estimate + half, abs=0.15 * half)


def test_the_stratified_interval_carries_both_samples_spread():
    """Two independent samples: the difference's half-width is 1.96 √(s₁²/n₁ + s₂²/n₂), and
    it is wider than with the control held fixed."""
    rng = np.random.default_rng(4)
    x, y = rng.normal(1.0, 0.3, 3000), rng.normal(0.5, 0.4, 2000)
    both = difference_interval(x, y, "mean", seed=2, resamples=4000)
    half = 1.96 * np.sqrt(x.var(ddof=1) / len(x) + y.var(ddof=1) / len(y))
    assert both.high - both.low == pytest.approx(2 * half, rel=0.15)
    fixed = difference_interval(x, [y.mean()], "mean", seed=2, resamples=4000)
    assert fixed.high - fixed.low < both.high - both.low


def test_an_iqm_interval_is_degenerate_when_every_seed_agrees():
    got = difference_interval([0.3] * 5, [0.1] * 5, "iqm")
    assert (got.estimate, got.low, got.high) == pytest.approx((0.2, 0.2, 0.2))


def test_one_seed_gives_no_interval():
    got = difference_interval([0.3], [0.1, 0.2], "mean")
    assert got.estimate == pytest.approx(0.15) and np.isnan(got.low) and np.isnan(got.high)


def test_probability_of_improvement_is_mann_whitney_u_over_pairs():
    x, y = [0.3, 0.5, 0.2, 0.5], [0.1, 0.5, 0.25]
    # Hand count: 0.3 beats 0.1, 0.25 (2); 0.5 beats 0.1, 0.25, ties 0.5 (2.5) twice; 0.2
    # beats 0.1 (1): (2 + 2.5 + 1 + 2.5) / 12.
    assert probability_of_improvement(x, y) == pytest.approx(8 / 12)
    u = stats.mannwhitneyu(x, y).statistic
    assert probability_of_improvement(x, y) == pytest.approx(u / 12)


def test_performance_profile_counts_seeds_strictly_above():
    assert performance_profile([0.05, 0.1, 0.2], [0.0, 0.1, 0.2]).tolist() == [1.0, 1 / 3, 0.0]
