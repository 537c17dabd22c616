"""Statistics against hand-worked examples, R's figures and, as an independent cross-check
of our own rank arithmetic, scipy."""

import math

import numpy as np
import pytest
from scipy import stats as sps

from study.analysis.stats import describe, holm, normality, rank_sum


def test_describe_uses_the_sample_sd():
    d = describe([1.0, 2.0, 3.0, 4.0, 10.0])
    # M = 20/5 = 4; deviations -3,-2,-1,0,6 -> squares 9+4+1+0+36 = 50; SD = sqrt(50/4)
    assert d.n == 5 and d.M == 4.0 and d.Mdn == 3.0
    assert pytest.approx(math.sqrt(12.5)) == d.SD


def test_describe_ignores_missing_values():
    assert describe([1.0, float("nan"), 3.0]).n == 2


def test_rank_sum_hand_worked_with_ties():
    a, b = [1, 2, 2, 4], [2, 3, 5]
    # pooled ranks: 1->1, the three 2s -> (2+3+4)/3 = 3, 3->5, 4->6, 5->7
    # R_a = 1 + 3 + 3 + 6 = 13; U_a = 13 - 4*5/2 = 3; mean n1 n2 / 2 = 6
    # ties: one group of 3 -> t^3 - t = 24; var = 4*3/12 * ((7+1) - 24/(7*6)) = 8 - 4/7
    sigma = math.sqrt(8 - 24 / 42)
    z = -(6 - 3 - 0.5) / sigma  # continuity: |U - mean| - 1/2
    res = rank_sum(a, b)
    assert res.U == 3.0
    assert res.z == pytest.approx(z)  # -0.91725
    assert res.p == pytest.approx(math.erfc(abs(z) / math.sqrt(2)))  # 2 Phi(-|z|) = 0.35901
    assert res.r == pytest.approx(z / math.sqrt(7))
    assert res.z == pytest.approx(-0.917249, abs=1e-6) and res.p == pytest.approx(0.359012, abs=1e-6)


def test_rank_sum_hand_worked_without_ties():
    """The normal approximation of R's wilcox.test(a, b, exact = FALSE, correct = TRUE):
    pooled ranks of a are 1, 2, 4, 5, 6 -> R = 18, U = 18 - 5*6/2 = 3 (W in R); mean 10,
    sigma^2 = 5*4*10/12; z = -(10 - 3 - 0.5) / sigma = -1.59217;
    p = 2 Phi(-|z|) = erfc(|z| / sqrt 2) = 0.11135."""
    res = rank_sum([1.1, 2.2, 3.3, 4.4, 5.5], [3.0, 6.1, 7.2, 8.3])
    assert res.U == 3.0
    assert res.z == pytest.approx(-6.5 / math.sqrt(200 / 12))
    assert res.z == pytest.approx(-1.592168, abs=1e-6) and res.p == pytest.approx(0.111347, abs=1e-6)
    assert (res.n_a, res.n_b) == (5, 4) and res.r == pytest.approx(res.z / 3.0)


def test_rank_sum_matches_scipy():
    rng = np.random.default_rng(1)
    for _ in range(25):
        a = rng.integers(1, 6, size=rng.integers(5, 40)).astype(float)  # Likert: many ties
        b = rng.integers(1, 6, size=rng.integers(5, 40)).astype(float)
        ref = sps.mannwhitneyu(a, b, alternative="two-sided", method="asymptotic")
        res = rank_sum(a, b)
        assert pytest.approx(ref.statistic) == res.U
        assert res.p == pytest.approx(ref.pvalue, rel=1e-9)
        assert 2 * sps.norm.sf(abs(res.z)) == pytest.approx(ref.pvalue, rel=1e-9)


def test_rank_sum_sign_follows_the_first_sample():
    assert rank_sum([5, 6, 7], [1, 2, 3]).z > 0 and rank_sum([1, 2, 3], [5, 6, 7]).z < 0


def test_rank_sum_of_constant_samples():
    res = rank_sum([3, 3, 3], [3, 3])
    assert res.p == 1.0 and res.z == 0.0


def test_normality_matches_scipy_and_needs_three_values():
    x = np.random.default_rng(2).exponential(size=50)
    ref = sps.shapiro(x)
    assert normality(x) == pytest.approx((ref.statistic, ref.pvalue))
    assert all(math.isnan(v) for v in normality([1.0, 2.0]))


def test_holm_hand_worked():
    # sorted 0.01, 0.03, 0.04 -> 3*0.01 = 0.03; 2*0.03 = 0.06; 1*0.04 = 0.04 -> max(0.06, 0.04)
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])  # capped at 1
    out = holm([0.01, float("nan"), 0.02])
    assert out[0] == pytest.approx(0.02) and math.isnan(out[1]) and out[2] == pytest.approx(0.02)
