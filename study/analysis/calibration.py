"""A machine observer calibrated on people (`legible calibrate`): the Bayes
observer's rationality β and commit threshold τ (or the seq2seq observer's: the scale β of
its confidence in the forecast and its threshold, study/analysis/observers.py; the same
form, softmax(−β · cost), with the forecast's miss for the detour), and how a person's
guesses scatter around it (study/analysis/person.py: reaction delay d with SD σ, lapses ε,
aim in px), fitted to a study's strokes.

The model of one view: the observer watching the clip first commits (its posterior of the
most probable goal reaches τ) at motion time t₁(β, τ) to goal g₁(β, τ); on a clip where it
never does, at the end, t₁ = D, to the goal nearest the tool there (as the bots do). The
person's first guess ends at

    s = t₁ + d + η,  η ~ N(0, σ²),   and names g₁ with probability 1 − ε, else one of
    the N − 1 other goals.

The first guess, not every stroke: it is the one every answered view has, and where τ and
β show (how early, and on which clips a person commits). For each (β, τ) on a grid, d, σ and
ε have closed-form maximum-likelihood estimates (the residuals' mean and SD, the share of
other goals), so the grid's best cell is the joint maximum. σ is kept at least one video
frame: the times are measured in frames, and a bot without spread would otherwise fit
"exactly" with an infinite likelihood.

Intervals: the fit repeated on participants drawn with replacement (percentile bootstrap),
because views of one person are not independent and people differ; the aim (motor noise)
from the strokes' points: each stroke's centre against the ball it named, a 2-D normal
offset, σ̂² = mean |offset|² / 2, bootstrapped the same way.

β and τ trade against each other (a sharper observer with a higher threshold commits at
nearly the same moment); what separates them is the mix of scenes: with the true goal
between the others (two near rivals) the threshold is reached later, for a given β, than
beside one rival, and that difference grows with τ. The report's surface plot shows how well
the data do it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.special import xlogy

from contracts.names import PRACTICE
from study.analysis.manifest import ClipTrack
from study.analysis.measures import Stroke, ordered_guesses
from study.analysis.observers import goal_costs, load_predictor
from study.analysis.person import end_goal
from study.config import (
    CALIBRATED_PARAMETERS,
    CalibratedObserver,
    CalibrationConfig,
    PersonNoise,
)


class CalibrationError(ValueError):
    """Data a calibration cannot fit, with what is missing."""


@dataclass(frozen=True)
class Commitments:
    """The observer's first commitment on each clip for every (β, τ) of the grid."""

    betas: NDArray[np.float64]  # (B,)
    thresholds: NDArray[np.float64]  # (T,)
    times: NDArray[np.float64]  # (clips, B, T) motion time of the commitment
    goals: NDArray[np.int64]  # (clips, B, T)


def first_commitments(tracks: list[ClipTrack], betas: NDArray[np.float64],
                      thresholds: NDArray[np.float64], observer: str = "bayes",
                      predictor=None) -> Commitments:
    """t₁ and g₁ per clip, β and τ: the first motion frame at which the largest posterior
    reaches τ (the observer's first stroke, before its reaction delay), else D and the goal
    nearest the end."""
    times = np.empty((len(tracks), len(betas), len(thresholds)))
    goals = np.empty(times.shape, dtype=np.int64)
    for c, track in enumerate(tracks):
        frame_times, best, top = confidence(track, betas, observer, predictor)
        reached = np.maximum.accumulate(top, axis=1)
        hit = reached[:, :, None] >= thresholds[None, None, :]  # (B, F, T)
        first = hit.argmax(axis=1)
        ever = hit.any(axis=1)
        times[c] = np.where(ever, frame_times[first], track.duration_s)
        goals[c] = np.where(ever, best[first], end_goal(track))
    return Commitments(betas, thresholds, times, goals)


def confidence(track: ClipTrack, betas: NDArray[np.float64], observer: str = "bayes",
               predictor=None
               ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Per motion frame of a clip: its motion time, the most probable goal (the one of least
    cost, whatever β) and, per β, that goal's probability (B, F). The probability is
    softmax(−β · cost) (observers.goal_costs: the Bayes observer's detours, the seq2seq
    observer's forecast misses), so one cost table serves every β."""
    motion = (track.times >= 0) & (track.times <= track.duration_s)
    costs = goal_costs(track, observer, predictor)
    gap = costs - costs.min(axis=1, keepdims=True)
    top = 1.0 / np.exp(-betas[:, None, None] * gap[None]).sum(axis=-1)
    return track.times[motion], costs.argmin(axis=1), top


@dataclass(frozen=True)
class FirstGuesses:
    """Each answered view's first guess: participant, clip (index into `clips`), time, goal."""

    clips: list[str]
    participant: NDArray[np.int64]  # (V,) index into `participants`
    participants: list[str]
    clip: NDArray[np.int64]  # (V,)
    time_s: NDArray[np.float64]  # (V,) motion time
    goal: NDArray[np.int64]  # (V,)


def first_guesses(strokes: pd.DataFrame, tracks: Mapping[str, ClipTrack],
                  left_out: set[tuple[str, str]] | None = None) -> FirstGuesses:
    """The first guess of every view in tidy `strokes` (practice clips and the
    (participant, clip) pairs in `left_out`, e.g. failed attention, are not answers)."""
    unknown = sorted(set(strokes["clip"].astype(str)) - set(tracks))
    if unknown:
        raise CalibrationError(f"strokes name clips that no manifest lists: "
                               f"{', '.join(unknown[:5])} (give the study's clip set)")
    rows = []
    for (person, clip, _view), group in strokes.groupby(["participant", "clip", "view"],
                                                         sort=False):
        if tracks[str(clip)].method == PRACTICE or (str(person), str(clip)) in (left_out or ()):
            continue
        guesses = ordered_guesses([Stroke(float(r.start_s), float(r.end_s),
                                          None if pd.isna(r.goal) else int(r.goal))
                                   for r in group.itertuples(index=False)])
        if guesses:
            rows.append((str(person), str(clip), guesses[0].end_s, guesses[0].goal))
    if not rows:
        raise CalibrationError("no view with a guess to calibrate on")
    people = sorted({r[0] for r in rows})
    clips = sorted({r[1] for r in rows})
    person_of = {p: k for k, p in enumerate(people)}
    clip_of = {c: k for k, c in enumerate(clips)}
    return FirstGuesses(clips, np.array([person_of[r[0]] for r in rows]), people,
                        np.array([clip_of[r[1]] for r in rows]),
                        np.array([r[2] for r in rows], float), np.array([r[3] for r in rows]))


@dataclass(frozen=True)
class _Sums:
    """Per weighting of the views (rows) and grid cell (columns): the weight, the residuals'
    mean and variance, and the weight of first guesses that name the observer's goal."""

    s0: NDArray[np.float64]  # (R, 1)
    mean: NDArray[np.float64]  # (R, K)
    var: NDArray[np.float64]
    match: NDArray[np.float64]


def _sums(weights: NDArray[np.float64], data: FirstGuesses, commit: Commitments,
          n_goals: int) -> _Sums:
    """Every sum the likelihood needs, through per-clip aggregates, so that all grid cells
    and all resamples cost a few matrix products."""
    n_clips = len(data.clips)
    onehot = np.zeros((len(data.clip), n_clips))
    onehot[np.arange(len(data.clip)), data.clip] = 1.0
    t1 = commit.times.reshape(n_clips, -1)  # (C, K)
    g1 = commit.goals.reshape(n_clips, -1)
    a0 = weights @ onehot  # (R, C)
    a1 = weights @ (onehot * data.time_s[:, None])
    a2 = weights @ (onehot * data.time_s[:, None] ** 2)
    s0 = a0.sum(axis=1, keepdims=True)
    s1 = a1.sum(axis=1, keepdims=True) - a0 @ t1
    s2 = a2.sum(axis=1, keepdims=True) - 2 * a1 @ t1 + a0 @ t1 ** 2
    match = np.zeros_like(s1)
    for n in range(n_goals):
        named = weights @ (onehot * (data.goal == n)[:, None])  # (R, C)
        match += named @ (g1 == n)
    mean = s1 / s0
    return _Sums(s0, mean, np.maximum(s2 / s0 - mean ** 2, 0.0), match)


def _ll_time(s0, spread, sigma):
    """The timing part of the log-likelihood: `spread` the mean squared residual about
    the delay used, σ the SD used (constants dropped)."""
    return -s0 * np.log(sigma) - s0 * spread / (2 * sigma ** 2)


def _ll_goal(s0, match, eps, n_goals: int):
    return xlogy(match, 1 - eps) + xlogy(s0 - match, eps / (n_goals - 1))


def _maxima(sums: _Sums, n_goals: int, sigma_min: float):
    """d, σ and ε at their closed-form maxima per cell, and the log-likelihood there."""
    sigma = np.sqrt(np.maximum(sums.var, sigma_min ** 2))
    eps = np.clip((sums.s0 - sums.match) / sums.s0, 0.0, (n_goals - 1) / n_goals)
    ll = _ll_time(sums.s0, sums.var, sigma) + _ll_goal(sums.s0, sums.match, eps, n_goals)
    return ll, sums.mean, sigma, eps


def _drop(level: float) -> float:
    """How far below its maximum a profile log-likelihood may fall inside the interval:
    half the χ²(1) quantile at `level` (1.92 at 95 %)."""
    from scipy.stats import chi2

    return float(chi2.ppf(level, 1)) / 2


def _profile_intervals(sums: _Sums, commit: Commitments, n_goals: int, sigma_min: float,
                       level: float) -> dict[str, tuple[float, float]]:
    """Profile-likelihood intervals (every other parameter at its maximum) of β, τ, d, σ
    and ε from the full data (row 0 of `sums`): the values whose profile lies within
    χ²₁(level)/2 of the maximum. β and τ live on the grid, so their bounds are grid values
    (one grid step further out where the bound is the last value kept)."""
    s0, mean, var, match = sums.s0[0], sums.mean[0], sums.var[0], sums.match[0]
    ll, _, sigma, eps = (a[0] for a in _maxima(sums, n_goals, sigma_min))
    top, drop = float(ll.max()), _drop(level)
    keep = ll >= top - drop
    shape = (len(commit.betas), len(commit.thresholds))
    out: dict[str, tuple[float, float]] = {}
    for name, grid, axis in (("beta", commit.betas, 1), ("threshold", commit.thresholds, 0)):
        if len(grid) == 1:
            continue  # held fixed
        inside = np.flatnonzero(keep.reshape(shape).any(axis=axis))
        lo, hi = max(inside.min() - 1, 0), min(inside.max() + 1, len(grid) - 1)
        out[name] = (float(grid[lo]), float(grid[hi]))
    goal_ll = _ll_goal(s0, match, eps, n_goals)
    time_ll = _ll_time(s0, var, sigma)
    cells = np.flatnonzero(keep)  # the rest cannot reach the cut-off in any other value
    # the delay: σ² re-fitted about each delay tried
    delays = np.linspace(mean[cells].min() - 1.0, mean[cells].max() + 1.0, 801)
    spread = var[cells][None] + (mean[cells][None] - delays[:, None]) ** 2
    prof = (_ll_time(s0, spread, np.sqrt(np.maximum(spread, sigma_min ** 2)))
            + goal_ll[cells][None]).max(axis=1)
    out["reaction_delay_s"] = _bounds(delays, prof, top - drop)
    sig = np.geomspace(sigma_min, max(5 * float(sigma[cells].max()), 2 * sigma_min), 801)
    prof = (_ll_time(s0, var[cells][None], sig[:, None]) + goal_ll[cells][None]).max(axis=1)
    out["delay_sd_s"] = _bounds(sig, prof, top - drop)
    e = np.linspace(0.0, (n_goals - 1) / n_goals, 801)
    prof = (_ll_goal(s0, match[cells][None], e[:, None], n_goals)
            + time_ll[cells][None]).max(axis=1)
    out["noise"] = _bounds(e, prof, top - drop)
    return out


#: Bootstrap resamples fitted at once (each a row of every (resamples × cells) array).
BOOTSTRAP_CHUNK = 32


def _best(sums: _Sums, n_goals: int, sigma_min: float, commit: Commitments) -> pd.DataFrame:
    """Per weighting (row), the maximum-likelihood parameters (the motor noise apart)."""
    ll, d, sigma, eps = _maxima(sums, n_goals, sigma_min)
    best = ll.argmax(axis=1)
    rows = np.arange(len(best))
    bi, ti = np.unravel_index(best, (len(commit.betas), len(commit.thresholds)))
    return pd.DataFrame({"beta": commit.betas[bi], "threshold": commit.thresholds[ti],
                         "reaction_delay_s": d[rows, best], "delay_sd_s": sigma[rows, best],
                         "noise": eps[rows, best]})


def _bounds(values: NDArray[np.float64], profile: NDArray[np.float64], cut: float
            ) -> tuple[float, float]:
    inside = np.flatnonzero(profile >= cut)
    return float(values[inside.min()]), float(values[inside.max()])


def _motor_offsets(points: pd.DataFrame, strokes: pd.DataFrame,
                   tracks: Mapping[str, ClipTrack], people: list[str]) -> NDArray[np.float64]:
    """(P, 2): per participant, the sum of squared centre offsets (px²) of their strokes
    from the ball each named, and the number of strokes. A closed circle's repeated first
    point is counted once."""
    goal_of = {(str(r.participant), str(r.clip), r.view, r.stroke): r.goal
               for r in strokes.itertuples(index=False) if not pd.isna(r.goal)}
    out = np.zeros((len(people), 2))
    index = {p: k for k, p in enumerate(people)}
    for key, group in points.groupby(["participant", "clip", "view", "stroke"], sort=False):
        person, clip = str(key[0]), str(key[1])
        goal = goal_of.get((person, clip, key[2], key[3]))
        track = tracks.get(clip)
        if goal is None or person not in index or track is None or not len(track.goals_px):
            continue
        xy = group.sort_values("point")[["x_px", "y_px"]].to_numpy(float)
        if len(xy) > 2 and np.allclose(xy[0], xy[-1]):
            xy = xy[:-1]
        offset = xy.mean(axis=0) - track.goals_px[int(goal)]
        out[index[person]] += (float(offset @ offset), 1.0)
    return out


@dataclass(frozen=True)
class Calibration:
    """A fitted observer, with what it was fitted on and the likelihood surface."""

    model: CalibratedObserver
    participants: int
    views: int
    #: (β, τ) → the profile log-likelihood (d, σ, ε at their maxima), for the plot.
    surface: NDArray[np.float64]  # (B, T)
    betas: NDArray[np.float64]
    thresholds: NDArray[np.float64]
    #: The bootstrap fits, one row per resample (CALIBRATED_PARAMETERS' columns).
    resamples: pd.DataFrame
    #: Parameters whose estimate lies on the edge of their grid (widen it).
    at_edge: tuple[str, ...]
    #: Per view: category, the person's first guess and the fitted observer's (motion s).
    first_times: pd.DataFrame

    def plot(self, path) -> Path:
        """The likelihood surface and the fit's first-guess times, as PNG (and SVG)."""
        from study.analysis.plots import calibration_fit

        return calibration_fit(self.surface, self.betas, self.thresholds, self.resamples,
                               self.model.parameters(), _drop(self.model.level),
                               self.first_times, Path(path).with_suffix(""))[0]

    def summary_lines(self) -> list[str]:
        """What `legible calibrate` prints: each parameter, its interval, and a warning for
        an estimate on the grid's edge."""
        lines = [f"the {self.model.observer} observer fitted on {self.participants} "
                 f"participants, {self.views} views (first guesses); "
                 f"{self.model.level:.0%} intervals:"]
        for name, value in self.model.parameters().items():
            if name in self.model.intervals:
                lo, hi = self.model.intervals[name]
                lines.append(f"  {name:<18}{value:>9.3f}   [{lo:.3f}, {hi:.3f}]")
            else:
                lines.append(f"  {name:<18}{value:>9.3f}   (held, not fitted)")
        for name in self.at_edge:
            lines.append(f"  warning: {name} lies on the edge of its grid; the true value may "
                         "lie beyond it")
        return lines


def calibrate(strokes: pd.DataFrame, tracks: Mapping[str, ClipTrack],
              config: CalibrationConfig = CalibrationConfig(),
              points: pd.DataFrame | None = None,
              left_out: set[tuple[str, str]] | None = None,
              source: str = "", observer: str = "bayes",
              predictor: str | None = None) -> Calibration:
    """Fit the observer (`bayes`, or `seq2seq` with the `predictor` of a run or a
    predictor.pt) to people's `strokes` (tidy strokes.csv) on `tracks`; with `points`
    (points.csv) the aim too, else the motor noise is 0 and has no interval."""
    loaded = load_predictor(predictor) if observer == "seq2seq" else None
    data = first_guesses(strokes, tracks, left_out)
    chosen = [tracks[c] for c in data.clips]
    n_goals = {len(t.goals_world) for t in chosen}
    if len(n_goals) != 1:
        raise CalibrationError(f"the clips have different numbers of goals ({sorted(n_goals)})")
    goals = n_goals.pop()
    frame = float(np.median(np.concatenate([np.diff(t.times) for t in chosen])))
    commit = first_commitments(chosen, config.beta_grid(observer), config.threshold_grid(),
                               observer, loaded)
    people = len(data.participants)
    rng = np.random.default_rng(config.seed)
    draws = rng.integers(0, people, size=(config.bootstrap, people))
    counts = np.array([np.bincount(d, minlength=people) for d in draws],
                      dtype=np.int64).reshape(-1, people)
    sums = _sums(np.ones((1, len(data.clip))), data, commit, goals)
    rows = [_best(sums, goals, frame, commit)]
    for chunk in range(0, config.bootstrap, BOOTSTRAP_CHUNK):  # bounded memory
        weights = counts[chunk:chunk + BOOTSTRAP_CHUNK][:, data.participant].astype(float)
        rows.append(_best(_sums(weights, data, commit, goals), goals, frame, commit))
    fits = pd.concat(rows, ignore_index=True)
    motor = None
    if points is not None and len(points):
        offsets = _motor_offsets(points, strokes, tracks, data.participants)
        per_draw = np.vstack([np.ones(people), counts]) @ offsets  # (R + 1, 2)
        motor = np.sqrt(per_draw[:, 0] / np.maximum(per_draw[:, 1], 1) / 2)
    fits["motor_noise_px"] = motor if motor is not None else 0.0
    point, resamples = fits.iloc[0], fits.iloc[1:].reset_index(drop=True)
    surface = _maxima(sums, goals, frame)[0][0].reshape(len(commit.betas),
                                                         len(commit.thresholds))
    tail = (1 - config.level) / 2
    # the wider of the profile interval (views independent given the parameters) and the
    # participant bootstrap's (people differ; one person's views are not independent)
    intervals = _profile_intervals(sums, commit, goals, frame, config.level)
    beta_held = len(commit.betas) == 1
    if config.bootstrap:
        for p in CALIBRATED_PARAMETERS:
            if (p == "motor_noise_px" and motor is None) or (p == "beta" and beta_held):
                continue
            lo, hi = resamples[p].quantile(tail), resamples[p].quantile(1 - tail)
            was = intervals.get(p, (lo, hi))
            intervals[p] = (float(min(was[0], lo)), float(max(was[1], hi)))
    edge = tuple(p for p, grid in (("beta", commit.betas), ("threshold", commit.thresholds))
                 if len(grid) > 1 and point[p] in (grid[0], grid[-1]))
    k0 = int(np.ravel_multi_index((int(np.flatnonzero(commit.betas == point.beta)[0]),
                                   int(np.flatnonzero(commit.thresholds == point.threshold)[0])),
                                  (len(commit.betas), len(commit.thresholds))))
    first_times = pd.DataFrame({
        "category": [chosen[c].category for c in data.clip], "observed_s": data.time_s,
        "predicted_s": commit.times.reshape(len(chosen), -1)[data.clip, k0]
        + float(point.reaction_delay_s)})
    model = CalibratedObserver(
        float(point.beta), float(point.threshold), float(point.reaction_delay_s),
        PersonNoise(float(point.noise), float(point.motor_noise_px), float(point.delay_sd_s)),
        intervals, config.level,
        {"source": source, "participants": people, "views": len(data.clip),
         "method": "maximum likelihood on each view's first guess; percentile intervals "
                   f"from {config.bootstrap} participant bootstrap resamples",
         "log_likelihood": float(surface.max())},
        observer, predictor if observer == "seq2seq" else None)
    return Calibration(model, people, len(data.clip), surface,
                       commit.betas, commit.thresholds, resamples, edge, first_times)
