"""How many participants a study needs: power of Table III's rank-sum test, two ways.

From any responses at hand (machine observers, a pilot, or the study's own data so far),
per measure and pair of methods:

- **Normal approximation** (Noether 1987): with p = P(A > B) + ½P(A = B) the probability
  of superiority and c the share of observations in A, the rank-sum test reaches power
  1 − β at two-sided level α with N = (z₁₋α/₂ + z₁₋β)² / (12 c (1 − c) (p − ½)²)
  observations in all. A participant gives k_A + k_B of them (the counts seen per
  participant, so the exclusion rate seen is included), hence N / (k_A + k_B) participants.
- **Simulation**: draw n participants with replacement from those seen (each with all of
  their observations, so a participant's own correlation is kept), run the test, count how
  often p < α; the smallest n with power ≥ 1 − β is found by doubling, then bisection.

Responses without participants (a machine observer plays one participant per clip set)
make pseudo-participants of the protocol's clips per method, each response drawn at random
from the method's own.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import numpy as np
import pandas as pd
from scipy import stats

from study.analysis.stats import rank_sum
from study.config import PowerConfig

#: Neither method of estimation looks past this many participants ("more than").
MAX_PARTICIPANTS = 2000

POWER_COLUMNS = ["measure", "method_a", "method_b", "participants", "per_participant_a",
                 "per_participant_b", "d", "p_superiority", "power_now", "needed_normal",
                 "needed_simulated"]


def superiority(a: np.ndarray, b: np.ndarray) -> float:
    """P(A > B) + ½ P(A = B): U of A over n_A n_B."""
    res = rank_sum(a, b)
    return res.U / (res.n_a * res.n_b) if res.n_a and res.n_b else math.nan


def cohen_d(a: np.ndarray, b: np.ndarray) -> float:
    """Mean difference over the pooled SD (ddof 1); NaN when undefined."""
    if len(a) < 2 or len(b) < 2:
        return math.nan
    pooled = ((len(a) - 1) * a.var(ddof=1) + (len(b) - 1) * b.var(ddof=1)) / (len(a) + len(b) - 2)
    return float((a.mean() - b.mean()) / math.sqrt(pooled)) if pooled > 0 else math.nan


def noether_participants(p_sup: float, k_a: float, k_b: float, alpha: float,
                         power: float) -> float:
    """Participants for the given power by the normal approximation (inf: no effect)."""
    if not (k_a > 0 and k_b > 0) or math.isnan(p_sup) or p_sup == 0.5:
        return math.inf
    c = k_a / (k_a + k_b)
    z = stats.norm.ppf(1 - alpha / 2) + stats.norm.ppf(power)
    total = z**2 / (12 * c * (1 - c) * (p_sup - 0.5) ** 2)
    return math.ceil(total / (k_a + k_b))


Sampler = Callable[[int, np.random.Generator], tuple[np.ndarray, np.ndarray]]


def _participant_sampler(people_a: list[np.ndarray], people_b: list[np.ndarray]) -> Sampler:
    """n participants drawn with replacement, each with all of their observations."""
    def sample(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        pick = rng.integers(0, len(people_a), n)
        return (np.concatenate([people_a[i] for i in pick]),
                np.concatenate([people_b[i] for i in pick]))
    return sample


def _response_sampler(xa: np.ndarray, xb: np.ndarray, per: int) -> Sampler:
    """Without participants: n pseudo-participants of `per` responses per method, each
    response drawn with replacement from the method's own."""
    def sample(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        return xa[rng.integers(0, len(xa), n * per)], xb[rng.integers(0, len(xb), n * per)]
    return sample


def _simulated_power(sample: Sampler, n: int, config: PowerConfig,
                     rng: np.random.Generator) -> float:
    hits = 0
    for _ in range(config.simulations):
        a, b = sample(n, rng)
        hits += rank_sum(a, b).p < config.alpha
    return hits / config.simulations


def _simulated_participants(sample: Sampler, config: PowerConfig, seed: tuple) -> float:
    """Smallest n with simulated power ≥ target (inf beyond MAX_PARTICIPANTS)."""

    def power(n: int) -> float:  # common random numbers per n: reruns give the same answer
        return _simulated_power(sample, n, config, np.random.default_rng([*seed, n]))

    low, high = 1, 2
    while power(high) < config.power:
        low, high = high, high * 2
        if high > MAX_PARTICIPANTS:
            return math.inf
    while high - low > 1:
        mid = (low + high) // 2
        low, high = (low, mid) if power(mid) >= config.power else (mid, high)
    return high


def power_table(obs: pd.DataFrame, methods: list[str], config: PowerConfig = PowerConfig()
                ) -> pd.DataFrame:
    """Per measure and pair of methods: effect sizes, the power the data at hand has now,
    and the participants needed, by the normal approximation and by simulation.

    `obs`: long form (measure, method, participant, value), as `study.analysis.tables.observations`.
    With fewer than two participants (a machine observer), `participants` counts the
    pseudo-participants of `clips_per_method` responses the data would fill.
    """
    obs = obs.dropna(subset=["value"])
    rows = []
    for m_index, measure in enumerate(obs["measure"].drop_duplicates()):
        sel = obs[obs.measure == measure]
        pseudo = sel["participant"].nunique() < 2
        people = sorted(sel["participant"].astype(str).unique())
        by = {(str(p), str(m)): g["value"].to_numpy(float)
              for (p, m), g in sel.groupby([sel.participant.astype(str), "method"])}
        for a, b in itertools.combinations(methods, 2):
            xa = sel.loc[sel.method == a, "value"].to_numpy(float)
            xb = sel.loc[sel.method == b, "value"].to_numpy(float)
            seed = (config.seed, m_index, methods.index(a), methods.index(b))
            row = {"measure": measure, "method_a": a, "method_b": b,
                   "d": cohen_d(xa, xb), "p_superiority": superiority(xa, xb)}
            if pseudo:
                per = config.clips_per_method
                n_now = max(1, min(len(xa), len(xb)) // per)
                k_a = k_b = float(per)
                sample = _response_sampler(xa, xb, per)
            else:
                n_now = len(people)
                k_a, k_b = len(xa) / n_now, len(xb) / n_now
                sample = _participant_sampler([by.get((p, a), np.empty(0)) for p in people],
                                              [by.get((p, b), np.empty(0)) for p in people])
            enough = len(xa) > 0 and len(xb) > 0 and config.simulations > 0
            row.update({
                "participants": n_now, "per_participant_a": k_a, "per_participant_b": k_b,
                "power_now": _simulated_power(sample, n_now, config,
                                              np.random.default_rng([*seed, 0]))
                if enough else math.nan,
                "needed_normal": noether_participants(row["p_superiority"], k_a, k_b,
                                                      config.alpha, config.power),
                "needed_simulated": _simulated_participants(sample, config, seed)
                if enough else math.nan})
            rows.append(row)
    return pd.DataFrame(rows, columns=POWER_COLUMNS)


def shown(n: float) -> str:
    """A participant count as a report prints it."""
    if math.isnan(n):
        return "–"
    return f"> {MAX_PARTICIPANTS}" if math.isinf(n) or n > MAX_PARTICIPANTS else str(int(n))


def figure(x: float, places: int = 2) -> str:
    """An effect size or a power as a report prints it: "–" where it is undefined (a
    measure with no spread in the data has no standardised effect)."""
    return "–" if math.isnan(x) else f"{x:.{places}f}"


def more_needed(table: pd.DataFrame, participants: int) -> pd.DataFrame:
    """The dashboard's line per measure and pair: participants still to recruit, at the
    effect and the responses per participant seen so far (normal approximation)."""
    return table.assign(more=[max(0.0, n - participants) for n in table.needed_normal])
