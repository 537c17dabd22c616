"""Legibility of recorded motions measured by a machine observer, without rendering.

The same measures as a study's (trajectory ratio, time ratio, study/analysis/measures.py) with a
machine observer in the participant's place (study/analysis/observers.py), on episodes straight from
the simulator: the tool tip's track at every control step instead of a clip's frames. This
is what `benchmarks/legibility.py` and the policy tests use to tell whether the methods
differ, before anyone renders a clip.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import pandas as pd

from contracts.goal_inference import legibility_score
from study.analysis.manifest import ClipTrack
from study.analysis.measures import Stroke, response_measures
from study.analysis.observers import goal_posterior, guess_strokes, load_predictor
from study.config import ObserverConfig


def episode_track(episode, method: str, control_period: float, clip_id: str = "") -> ClipTrack:
    """A `training.recording.Episode` as the ClipTrack an observer watches (motion time)."""
    ee = np.asarray(episode.ee, float)
    steps = len(ee) - 1
    sc = episode.scenario
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ee, axis=0), axis=1))])
    return ClipTrack(id=clip_id or sc.key(), method=method, category=sc.category,
                     true_goal=int(sc.true_goal), duration_s=steps * control_period,
                     motion_start_s=0.0, goals_world=np.asarray(sc.goals, float),
                     times=np.arange(steps + 1, dtype=np.float64) * control_period, ee_world=ee,
                     path_length=path)


def motion_legibility(track: ClipTrack, beta: float = ObserverConfig.beta) -> float:
    """Dragan & Srinivasa's legibility score of a motion (RSS 2013, eq. 6;
    contracts/goal_inference.py): the true goal's posterior under the `bayes` observer's goal
    inference, weighted so that early confidence counts most. A property of the motion
    alone (no commitment threshold, no reaction delay), in [0, 1]."""
    motion = (track.times >= 0) & (track.times <= track.duration_s)
    p = goal_posterior(track, beta)[:, track.true_goal]
    return legibility_score(p, track.times[motion])


def observer_measures(tracks: Iterable[ClipTrack], observer: str,
                      config: ObserverConfig | None = None) -> pd.DataFrame:
    """One row per track: method, category, trajectory and time ratio (NaN where the
    observer's final guess is wrong), correct, and the path / start–goal ratio."""
    config = config or ObserverConfig()
    predictor = load_predictor(config.predictor) if observer == "seq2seq" else None
    rows = []
    for track in tracks:
        strokes = [Stroke(s["start_s"], s["end_s"], s["goal"])
                   for s in guess_strokes(track, observer, config, predictor)]
        m = response_measures(strokes, track.true_goal, track.duration_s, track.times,
                              track.path_length)
        straight = float(np.linalg.norm(track.goals_world[track.true_goal] - track.ee_world[0]))
        rows.append({"clip": track.id, "method": track.method, "category": track.category,
                     "observer": observer, "correct": m.effective,
                     "trajectory_ratio": m.trajectory_ratio, "time_ratio": m.time_ratio,
                     "path_ratio": float(track.path_length[-1]) / straight,
                     "motion_legibility": motion_legibility(track, config.beta),
                     "duration_s": track.duration_s})
    return pd.DataFrame(rows)
