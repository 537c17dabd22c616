"""Statistics of Tables II–III (paper §V), as pure functions with their conventions stated.

- `describe`: M (mean), SD with ddof = 1 (the sample SD), Mdn (median), n.
- `normality`: Shapiro–Wilk W and p (`scipy.stats.shapiro`); undefined for n < 3 or a
  constant sample; for n > 5000 scipy's p is an approximation (its warning is silenced here
  and the report says so).
- `rank_sum`: the two-sided Wilcoxon rank-sum test (= Mann–Whitney U) by the normal
  approximation with tie correction and continuity correction, i.e. `scipy.stats.mannwhitneyu(
  a, b, alternative="two-sided", method="asymptotic", use_continuity=True)`, which equals R's
  `wilcox.test(a, b, exact = FALSE, correct = TRUE)`. U is the statistic of the first sample
  (U₁ = R₁ − n₁(n₁+1)/2). z is the signed standard score of U₁ with the same corrections,
  z = (U₁ − n₁n₂/2 ∓ ½) / σ, σ² = n₁n₂/12 · ((N+1) − Σ(t³−t)/(N(N−1))), so p = 2Φ(−|z|)
  reproduces scipy's p; effect size r = z / √N with N = n₁ + n₂ (positive: a ranks higher).
- `holm`: Holm's step-down adjustment within one family of p-values (here, the pairwise
  comparisons of one measure).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats


@dataclass(frozen=True)
class Descriptive:
    n: int
    M: float
    SD: float
    Mdn: float


@dataclass(frozen=True)
class RankSum:
    U: float
    z: float
    p: float
    r: float
    n_a: int
    n_b: int


def describe(values: ArrayLike) -> Descriptive:
    x = np.asarray(values, dtype=float)
    x = x[~np.isnan(x)]
    if len(x) == 0:
        return Descriptive(0, math.nan, math.nan, math.nan)
    sd = float(np.std(x, ddof=1)) if len(x) > 1 else math.nan
    return Descriptive(len(x), float(np.mean(x)), sd, float(np.median(x)))


def normality(values: ArrayLike) -> tuple[float, float]:
    """Shapiro–Wilk (W, p); NaN for fewer than 3 values or a constant sample."""
    x = np.asarray(values, dtype=float)
    x = x[~np.isnan(x)]
    if len(x) < 3 or np.ptp(x) == 0:
        return math.nan, math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # n > 5000: p is approximate
        result = stats.shapiro(x)
    return float(result.statistic), float(result.pvalue)


def rank_sum(a: ArrayLike, b: ArrayLike) -> RankSum:
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    x, y = x[~np.isnan(x)], y[~np.isnan(y)]
    n1, n2 = len(x), len(y)
    if n1 == 0 or n2 == 0:
        return RankSum(math.nan, math.nan, math.nan, math.nan, n1, n2)
    n = n1 + n2
    ranks = stats.rankdata(np.concatenate([x, y]))
    u1 = float(ranks[:n1].sum() - n1 * (n1 + 1) / 2)
    _, counts = np.unique(np.concatenate([x, y]), return_counts=True)
    ties = float((counts**3 - counts).sum())
    var = n1 * n2 / 12.0 * ((n + 1) - ties / (n * (n - 1))) if n > 1 else 0.0
    if var <= 0:  # every value equal: no evidence either way
        return RankSum(u1, 0.0, 1.0, 0.0, n1, n2)
    diff = u1 - n1 * n2 / 2.0
    z = float(np.sign(diff) * max(abs(diff) - 0.5, 0.0) / math.sqrt(var))
    p = float(stats.mannwhitneyu(x, y, alternative="two-sided", method="asymptotic",
                                 use_continuity=True).pvalue)
    return RankSum(u1, z, p, z / math.sqrt(n), n1, n2)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm-adjusted p-values, in the input order; NaN entries stay NaN and do not count."""
    p = np.asarray(pvalues, dtype=float)
    out = np.full(len(p), math.nan)
    valid = np.flatnonzero(~np.isnan(p))
    order = valid[np.argsort(p[valid], kind="stable")]
    m = len(order)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out.tolist()
