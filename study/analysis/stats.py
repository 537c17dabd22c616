"""Statistics of Tables II–III (paper §V), as pure functions; each one's docstring states
its conventions (numpydoc, as scipy.stats does).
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
    """Table II's descriptive statistics of one sample.

    Parameters
    ----------
    values : array_like
        The observations; NaN entries (a response without that measure) are dropped.

    Returns
    -------
    Descriptive
        ``n``, ``M`` (mean), ``SD`` (the sample standard deviation, ddof = 1, as the paper's
        tables and R's ``sd`` give it; NaN for n < 2) and ``Mdn`` (median).
    """
    x = np.asarray(values, dtype=float)
    x = x[~np.isnan(x)]
    if len(x) == 0:
        return Descriptive(0, math.nan, math.nan, math.nan)
    sd = float(np.std(x, ddof=1)) if len(x) > 1 else math.nan
    return Descriptive(len(x), float(np.mean(x)), sd, float(np.median(x)))


def normality(values: ArrayLike) -> tuple[float, float]:
    """Shapiro–Wilk normality test of one sample (``scipy.stats.shapiro``).

    Returns
    -------
    (W, p) : tuple of float
        NaN for fewer than 3 values or a constant sample. For n > 5000 scipy's p is an
        approximation (its warning is silenced here; the report says so).
    """
    x = np.asarray(values, dtype=float)
    x = x[~np.isnan(x)]
    if len(x) < 3 or np.ptp(x) == 0:
        return math.nan, math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # n > 5000: p is approximate
        result = stats.shapiro(x)
    return float(result.statistic), float(result.pvalue)


def rank_sum(a: ArrayLike, b: ArrayLike) -> RankSum:
    """Two-sided Wilcoxon rank-sum test (= Mann–Whitney U) of Table III.

    Parameters
    ----------
    a, b : array_like
        The two samples; NaN entries are dropped.

    Returns
    -------
    RankSum
        ``U``: the statistic of the *first* sample, U₁ = R₁ − n₁(n₁+1)/2 with midranks for
        ties. ``z``: the signed standard score of U₁ by the normal approximation with the
        tie and continuity corrections, z = (U₁ − n₁n₂/2 ∓ ½) / σ with
        σ² = n₁n₂/12 · ((N+1) − Σ(t³−t)/(N(N−1))), N = n₁ + n₂ and t the size of each tie
        group. ``p`` = 2Φ(−|z|), two-sided. ``r`` = z / √N, the effect size (positive: `a`
        ranks higher). ``n_a``, ``n_b``: the sample sizes used.

    Notes
    -----
    These are the conventions of ``scipy.stats.mannwhitneyu(a, b, alternative="two-sided",
    method="asymptotic", use_continuity=True)`` and of R's ``wilcox.test(a, b,
    exact = FALSE, correct = TRUE)``, computed here from the ranks (the tests check the
    figures against a hand-worked example and against scipy). With every value equal
    there is no evidence either way: z = 0, p = 1.
    """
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
    if var <= 0:
        return RankSum(u1, 0.0, 1.0, 0.0, n1, n2)
    diff = u1 - n1 * n2 / 2.0
    z = float(np.sign(diff) * max(abs(diff) - 0.5, 0.0) / math.sqrt(var))
    p = min(1.0, math.erfc(abs(z) / math.sqrt(2.0)))  # 2 Φ(−|z|)
    return RankSum(u1, z, p, z / math.sqrt(n), n1, n2)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment within one family of p-values (here: the pairwise
    comparisons of one measure).

    Returns
    -------
    list of float
        The adjusted p-values in the input order, capped at 1; NaN entries stay NaN and
        do not count towards the family's size.
    """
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
