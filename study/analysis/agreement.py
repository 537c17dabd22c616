"""People against a machine observer on the same clips: where they read the motion as the
model does and where not (the report's "agreement" section).

Both are turned into the same thing, the goal a watcher names at each moment of a clip's
motion (the goal of the last guess ended by then; none before the first), on a grid of
normalised motion time: a person from their strokes, the observer from the strokes it
would draw (study/analysis/observers.py, its reaction delay included). From that:

- moment by moment: the share of views in which the person's goal is the observer's, per
  normalised time and over all, and Cohen's κ over every (view, moment) pair, "no guess
  yet" being a category of its own (agreeing that nobody knows yet is agreement);
- clip by clip: people's median trajectory ratio against the observer's, their Spearman
  correlation with a 95 % interval (Fisher's z), and the clips where people and the
  observer disagree most (lowest share), by id, for a researcher to watch.

Pure functions of the tidy tables and the clip tracks; `legible analyze --agree-with`
writes them (docs/architecture.md, "Figures from files" for the plot's file).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy import stats

from study.analysis.manifest import ClipTrack
from study.analysis.measures import Stroke, ordered_guesses, response_measures
from study.analysis.observers import guess_strokes, load_predictor
from study.config import ObserverConfig

#: Moments per view: every 5 % of the motion, its start and end included.
GRID = np.linspace(0.0, 1.0, 21)
#: Views that are not an answer to the clip as played (the exports' exclusion reasons):
#: they are left out; a wrong or missing final guess is an answer and stays in.
NOT_ANSWERS = ("practice", "failed_attention", "interrupted", "unwatched", "replayed", "backdated")
#: How many of the clips that disagree most the report lists.
WORST = 10


def goal_at(strokes: Sequence[Stroke], times: NDArray[np.float64]) -> NDArray[np.int64]:
    """The goal named at each of `times` (motion time): the last guess ended by then, −1
    before the first (a stroke that names no goal changes nothing)."""
    out = np.full(len(times), -1, dtype=np.int64)
    for s in ordered_guesses(strokes):
        if s.goal is not None:  # always (ordered_guesses keeps guesses only): for the types
            out[times >= s.end_s] = s.goal
    return out


def cohen_kappa(a: NDArray[np.int64], b: NDArray[np.int64]) -> float:
    """Cohen's κ of two raters' labels: (p_o − p_e) / (1 − p_e). NaN without any pair;
    1 where both give one same label throughout (p_e = 1, full agreement)."""
    a, b = np.asarray(a), np.asarray(b)
    if len(a) == 0:
        return math.nan
    p_o = float(np.mean(a == b))
    labels = np.union1d(a, b)
    p_e = float(sum(np.mean(a == k) * np.mean(b == k) for k in labels))
    if p_e >= 1.0:
        return 1.0 if p_o == 1.0 else 0.0
    return (p_o - p_e) / (1.0 - p_e)


def spearman_interval(x: Sequence[float] | NDArray[np.float64],
                      y: Sequence[float] | NDArray[np.float64], level: float = 0.95
                      ) -> tuple[float, float, float, int]:
    """Spearman's ρ with its interval by Fisher's z (SE 1.06 / √(n − 3), Fieller et al.),
    and n; NaN bounds below 4 pairs or for a constant series."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    keep = ~(np.isnan(x) | np.isnan(y))
    x, y = x[keep], y[keep]
    n = len(x)
    if n < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan, math.nan, math.nan, n
    rho = float(stats.spearmanr(x, y).statistic)
    if n < 4 or abs(rho) >= 1.0:
        return rho, math.nan, math.nan, n
    half = stats.norm.ppf(0.5 + level / 2) * 1.06 / math.sqrt(n - 3)
    z = math.atanh(rho)
    return rho, math.tanh(z - half), math.tanh(z + half), n


@dataclass(frozen=True)
class Agreement:
    """People against one observer (see the module's docstring)."""

    observer: str
    views: int
    share: float  # of all (view, moment) pairs, the person's goal is the observer's
    kappa: float
    over_time: pd.DataFrame  # u, share, views
    per_clip: pd.DataFrame  # clip, method, category, views, share, people_ratio, observer_ratio
    rho: float
    rho_low: float
    rho_high: float

    def worst(self, k: int = WORST) -> pd.DataFrame:
        """The clips where people and the observer agree least (ties: more views first)."""
        return self.per_clip.sort_values(["share", "views"], ascending=[True, False]).head(k)


def _strokes_by_response(strokes: pd.DataFrame) -> dict[tuple, list[Stroke]]:
    """A participant's strokes on a clip (a participant sees a clip once: responses are
    keyed by participant and clip)."""
    out: dict[tuple, list[Stroke]] = {}
    for r in strokes.itertuples(index=False):
        goal = None if pd.isna(r.goal) else int(r.goal)
        out.setdefault((r.participant, r.clip), []).append(
            Stroke(float(r.start_s), float(r.end_s), goal))
    return out


def agreement(strokes: pd.DataFrame, responses: pd.DataFrame,
              clips: Mapping[str, ClipTrack], observer: str,
              config: ObserverConfig | None = None) -> Agreement:
    """People (tidy `strokes` with their `responses`, one row per view) against
    `observer` on the clips they watched."""
    config = config or ObserverConfig()
    predictor = load_predictor(config.predictor) if observer == "seq2seq" else None
    answered = responses[~responses.exclusion_reason.isin(NOT_ANSWERS)]
    by_response = _strokes_by_response(strokes)
    pairs_person, pairs_model, moments, rows = [], [], [], []
    for clip_id, views in answered.groupby("clip", sort=False):
        track = clips[str(clip_id)]
        # the observer watches the clip once: its timeline and its trajectory ratio
        guesses = [Stroke(s["start_s"], s["end_s"], s["goal"])
                   for s in guess_strokes(track, observer, config, predictor)]
        timeline = goal_at(guesses, GRID * track.duration_s)
        own = response_measures(guesses, track.true_goal, track.duration_s, track.times,
                                track.path_length).trajectory_ratio
        matches = []
        for v in views.itertuples(index=False):
            person = goal_at(by_response.get((v.participant, v.clip), []),
                             GRID * track.duration_s)
            pairs_person.append(person)
            pairs_model.append(timeline)
            matches.append(person == timeline)
        match = np.array(matches)
        moments.append(match)
        ratios = views.trajectory_ratio[views.effective.astype(bool)].astype(float)
        rows.append({"clip": clip_id, "method": track.method, "category": track.category,
                     "views": len(views), "share": float(match.mean()),
                     "people_ratio": float(ratios.median()) if len(ratios) else np.nan,
                     "observer_ratio": np.nan if own is None else own})
    if not rows:
        raise ValueError("no answered views to compare with the observer")
    person_all, model_all = np.concatenate(pairs_person), np.concatenate(pairs_model)
    every = np.concatenate(moments)
    per_clip = pd.DataFrame(rows)
    rho, low, high, _ = spearman_interval(per_clip.people_ratio, per_clip.observer_ratio)
    return Agreement(observer=observer, views=len(every), share=float(every.mean()),
                     kappa=cohen_kappa(person_all, model_all),
                     over_time=pd.DataFrame({"u": GRID, "share": every.mean(axis=0),
                                             "views": len(every)}),
                     per_clip=per_clip, rho=rho, rho_low=low, rho_high=high)


def summary(results: Sequence[Agreement]) -> pd.DataFrame:
    """One row per observer: views, share of moments agreed, κ, and ρ with its interval."""
    return pd.DataFrame([{"observer": a.observer, "views": a.views, "clips": len(a.per_clip),
                          "share": a.share, "kappa": a.kappa, "rho": a.rho,
                          "rho_low": a.rho_low, "rho_high": a.rho_high} for a in results])
