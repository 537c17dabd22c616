"""Statistics across training seeds: how much of a method's advantage survives retraining.

One training run per method says little: Henderson et al. (AAAI 2018) showed two groups of
five seeds of one algorithm looking like different algorithms. Agarwal et al. (NeurIPS
2021, "Deep RL at the edge of the statistical precipice") ask for interval estimates across
runs; this module implements the ones `legible sweep` reports, on one number per run (a
legible method's seed: its mean Bayes trajectory ratio on the study test set, say):

- the mean and the interquartile mean (IQM: the mean of the middle 50 %, robust to one
  odd seed yet less noisy than the median) of each legible seed's difference from FastApp;
- 95 % stratified bootstrap intervals of those, with `scipy.stats.bootstrap` (percentile
  method, as rliable uses): the legible method's seeds and FastApp's are resampled
  separately (each method is a stratum), so the interval carries the spread of both;
- the probability of improvement P(X > Y) over every (legible seed, FastApp seed) pair,
  ties counting one half;
- a performance profile: the share of seeds whose difference is above each threshold.

rliable itself is archived and pins old dependencies, so it is not a dependency.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

#: Resamples of each bootstrap interval (rliable's default is 2,000; 10,000 keeps the
#: interval's ends stable to about 0.002 on five seeds).
RESAMPLES = 10_000


def iqm(values: ArrayLike, axis: int = -1) -> NDArray[np.float64] | float:
    """Interquartile mean: the mean of the middle 50 % (25 % trimmed off each end)."""
    return stats.trim_mean(np.asarray(values, float), 0.25, axis=axis)


def _mean(values: ArrayLike, axis: int = -1):
    return np.mean(np.asarray(values, float), axis=axis)


AGGREGATES = {"mean": _mean, "iqm": iqm}


@dataclass(frozen=True)
class Interval:
    estimate: float
    low: float
    high: float


def difference_interval(treated: ArrayLike, control: ArrayLike, aggregate: str = "mean",
                        confidence: float = 0.95, seed: int = 0,
                        resamples: int = RESAMPLES) -> Interval:
    """aggregate(treated) − mean(control) with its stratified bootstrap interval.

    `treated`: one value per seed of the legible method; `control`: one per FastApp seed
    (its pooled level, so a mean). A single control value is a fixed reference."""
    agg = AGGREGATES[aggregate]
    x, y = np.asarray(treated, float), np.asarray(control, float)
    estimate = float(agg(x) - np.mean(y))
    if len(x) < 2:
        return Interval(estimate, float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    if len(y) < 2:
        res = stats.bootstrap((x,), lambda a, axis: agg(a, axis=axis) - y[0], vectorized=True,
                              paired=False, confidence_level=confidence,
                              n_resamples=resamples, method="percentile", rng=rng)
    else:
        res = stats.bootstrap((x, y), lambda a, b, axis: agg(a, axis=axis) - np.mean(b, axis=axis),
                              vectorized=True, paired=False, confidence_level=confidence,
                              n_resamples=resamples, method="percentile", rng=rng)
    ci = res.confidence_interval
    return Interval(estimate, float(ci.low), float(ci.high))


def probability_of_improvement(treated: ArrayLike, control: ArrayLike) -> float:
    """P(X > Y) for X a treated seed and Y a control seed, over all pairs (ties ½): the
    Mann–Whitney U statistic over the number of pairs."""
    x, y = np.asarray(treated, float)[:, None], np.asarray(control, float)[None, :]
    return float(np.mean((x > y) + 0.5 * (x == y)))


def performance_profile(values: ArrayLike, thresholds: ArrayLike) -> NDArray[np.float64]:
    """The share of `values` strictly above each threshold (Agarwal et al.'s run-score
    distribution)."""
    v = np.asarray(values, float)[None, :]
    return np.mean(v > np.asarray(thresholds, float)[:, None], axis=1)
