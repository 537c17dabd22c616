"""Machine observers: they watch a clip's end-effector track frame by frame (only the past)
and guess the goal, in the same form as a participant's strokes, so a clip set's legibility
can be measured with no human at all (the paper measures "the objective performance of both
humans and Seq2seq models").

- `nearest`: the goal closest to the current end-effector position (the EffDist view).
- `bayes`: Dragan & Srinivasa's goal inference with path-length cost,
  P(G | ξ_S→Q) ∝ exp(−β(C(ξ_S→Q) + C*(Q→G))) / exp(−β C*(S→G)), where C is the length of
  the path so far and C* the straight-line distance (the optimal path length); with a
  uniform prior. It guesses the most probable goal once its probability reaches
  `threshold` and keeps that guess until another goal passes the threshold.

- `seq2seq`: the TrajDist view, from a trained predictor's K = 20 predicted positions.
  The predictor sees what it saw in training: the last H = 10 tool-tip positions one
  control period apart (interpolated from the clip's frames, padded with the first position
  before the motion starts). Each goal's cost is the forecast's closest approach to it,
  d_G, and its confidence P(G) ∝ exp(−β d_G), the Bayes observer's form with the detour
  replaced by the forecast's miss (both in metres, so one β scale serves both). It commits
  as the Bayes observer does, at `seq2seq_threshold`; by default 0, so it names the goal
  nearest the forecast at every frame (the paper's reading of the predictor). A threshold
  makes it a person who waits until the forecast is clear: what `legible calibrate
  --observer seq2seq` fits.

Every observer reacts `reaction_delay_s` after the frame that made it change its mind; a
change of guess is one stroke whose start and end are that moment.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from contracts.goal_inference import detours, softmax_confidence
from contracts.goal_inference import goal_posterior as posterior
from contracts.names import OBSERVER_BETA, OBSERVERS
from study.analysis.manifest import ClipTrack
from study.analysis.measures import COMPLETED
from study.config import SIMULATED_PEOPLE, CalibratedObserver, ObserverConfig

#: The strokes table an observer's (or a simulated person's) guesses make: the tidy export's
#: columns that the measures read.
STROKE_FIELDS = ["participant", "clip", "view", "stroke", "start_s", "end_s", "goal",
                 "n_points"]


def _motion_frames(track: ClipTrack) -> NDArray[np.bool_]:
    return (track.times >= 0) & (track.times <= track.duration_s)


def nearest_guesses(track: ClipTrack) -> NDArray[np.int64]:
    """Per motion frame, the goal nearest the end-effector (−1 never occurs)."""
    ee = track.ee_world[_motion_frames(track)]
    return np.linalg.norm(ee[:, None] - track.goals_world[None], axis=-1).argmin(axis=1)


def goal_posterior(track: ClipTrack, beta: float) -> NDArray[np.float64]:
    """Per motion frame, P(G | path so far) over the goals, (F, N): the goal inference of
    contracts/goal_inference.py on the clip's frames, with its measured path length."""
    motion = _motion_frames(track)
    return posterior(track.ee_world[motion], track.goals_world, beta,
                     path=track.path_length[motion])


def committed(probabilities: NDArray[np.float64], threshold: float) -> NDArray[np.int64]:
    """Per frame of (F, N) goal probabilities, the committed guess: the most probable goal
    once its probability reaches `threshold`, kept until another goal's does (−1 before the
    first commitment). At a threshold ≤ 1/N the most probable goal at every frame."""
    guesses = np.full(len(probabilities), -1)
    current = -1
    for k, p in enumerate(probabilities):
        best = int(p.argmax())
        if p[best] >= threshold:
            current = best
        guesses[k] = current
    return guesses


def bayes_guesses(track: ClipTrack, beta: float, threshold: float) -> NDArray[np.int64]:
    """Per motion frame, the committed guess (−1 before the first commitment)."""
    return committed(goal_posterior(track, beta), threshold)


def load_predictor(source: str | None):
    """(predictor, control period) from a run directory or a bare predictor.pt."""
    from pathlib import Path

    if not source:
        raise ValueError("the seq2seq observer needs a predictor (--predictor RUN)")
    from training.predictor import MotionPredictor

    path = Path(source)
    if path.is_dir():
        from training.run_dir import latest_checkpoint, read_config
        from training.run_dir import load_predictor as from_run

        config = read_config(path)
        return from_run(latest_checkpoint(path), config), config.env.physics.control_period
    if not path.is_file():
        raise ValueError(f"--predictor {source}: no such run directory or predictor file")
    from training.config import PhysicsConfig

    return MotionPredictor.load(path), PhysicsConfig().control_period


def forecast_distances(track: ClipTrack, predictor, period: float) -> NDArray[np.float64]:
    """Per motion frame, each goal's distance from the nearest of the positions the
    predictor forecasts from there, (F, N) in metres (one batched prediction for all frames
    of the clip)."""
    times = track.times[_motion_frames(track)]
    h = predictor.config.history_len
    lags = times[:, None] - period * np.arange(h - 1, -1, -1)[None, :]  # oldest first
    clamped = np.clip(lags, 0.0, None)  # before the motion: the first position
    history = np.stack([np.interp(clamped, track.times, track.ee_world[:, k]) for k in range(3)],
                       axis=-1)
    _, predicted = predictor.predict(history)
    dist = np.linalg.norm(predicted[:, :, None] - track.goals_world[None, None], axis=-1)
    return dist.min(axis=1)


def seq2seq_guesses(track: ClipTrack, predictor, period: float, beta: float = OBSERVER_BETA,
                    threshold: float = 0.0) -> NDArray[np.int64]:
    """Per motion frame, the committed guess from the forecast (module docstring): at the
    default threshold the goal nearest to any of the predicted positions."""
    return committed(softmax_confidence(forecast_distances(track, predictor, period), beta),
                     threshold)


def goal_costs(track: ClipTrack, observer: str, predictor=None) -> NDArray[np.float64]:
    """Per motion frame, what each goal costs the observer, (F, N), its confidence being
    softmax(−β · cost): `bayes` the detour the motion so far makes on the way to it,
    `seq2seq` the forecast's miss (`predictor`: (predictor, control period)). What a
    calibration evaluates for many β and thresholds at once."""
    motion = _motion_frames(track)
    if observer == "bayes":
        return detours(track.ee_world[motion], track.goals_world, track.path_length[motion])
    if observer == "seq2seq":
        if predictor is None:
            raise ValueError("the seq2seq observer needs a predictor (--predictor RUN)")
        return forecast_distances(track, *predictor)
    raise ValueError(f"observer {observer!r} commits by no confidence; calibrate bayes or "
                     "seq2seq")


def guess_strokes(track: ClipTrack, observer: str, config: ObserverConfig,
                  predictor=None) -> list[dict]:
    """The observer's strokes on one clip: one per change of guess, in motion time."""
    if observer == "nearest":
        guesses = nearest_guesses(track)
    elif observer == "bayes":
        guesses = bayes_guesses(track, config.beta, config.threshold)
    elif observer == "seq2seq":
        if predictor is None:
            raise ValueError("the seq2seq observer needs a predictor (--predictor RUN)")
        model, period = predictor
        guesses = seq2seq_guesses(track, model, period, config.seq2seq_beta,
                                  config.seq2seq_threshold)
    else:
        raise ValueError(f"unknown observer {observer!r}; choose from {', '.join(OBSERVERS)}")
    times = track.times[_motion_frames(track)]
    strokes, last = [], -1
    for t, g in zip(times, guesses):
        if g >= 0 and g != last:
            at = float(t + config.reaction_delay_s)
            strokes.append({"start_s": at, "end_s": at, "goal": int(g)})
            last = g
    return strokes


def observe(clips: Iterable[ClipTrack], observer: str,
            config: ObserverConfig | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(strokes, views) in the tidy form, the observer playing one participant per clip set."""
    config = config or ObserverConfig()
    predictor = None
    if observer == "seq2seq":
        predictor = load_predictor(config.predictor)
    strokes, views = [], []
    for track in clips:
        views.append({"participant": observer, "clip": track.id, "view": 1, "block": np.nan,
                      "view_status": COMPLETED})
        for k, s in enumerate(guess_strokes(track, observer, config, predictor), start=1):
            strokes.append({"participant": observer, "clip": track.id, "view": 1, "stroke": k,
                            **s, "n_points": 1})
    return pd.DataFrame(strokes, columns=STROKE_FIELDS), pd.DataFrame(views)


def observe_people(clips: Iterable[ClipTrack], model: CalibratedObserver,
                   participants: int = SIMULATED_PEOPLE, clips_per_method: int = 15,
                   seed: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(strokes, views) of `participants` simulated people playing a calibrated observer
    (study/analysis/person.py), each watching `clips_per_method` clips of every method
    drawn at random (as a session of the protocol does), so that a power estimate sees a
    person's worth of responses per person. Strokes resolve to the ball they enclose where
    the clips know where the balls are drawn (the aim can then miss), else to the goal."""
    from study.analysis.person import aimed_circle, person_guesses
    from study.protocol import resolve_guess

    tracks = list(clips)
    by_method: dict[str, list[ClipTrack]] = {}
    for t in tracks:
        by_method.setdefault(t.method, []).append(t)
    rng = np.random.default_rng(seed)
    config = model.observer_config()
    predictor = load_predictor(config.predictor) if model.observer == "seq2seq" else None
    watched: dict[str, list[dict]] = {}  # the observer's strokes per clip: the same for all
    strokes, views = [], []
    for k in range(participants):
        person, view = f"calibrated-{k + 1:03d}", 0
        for pool in by_method.values():
            chosen = rng.choice(len(pool), size=min(clips_per_method, len(pool)), replace=False)
            for c in chosen:
                track, view = pool[int(c)], view + 1
                views.append({"participant": person, "clip": track.id, "view": view,
                              "block": np.nan, "view_status": COMPLETED})
                if track.id not in watched:
                    watched[track.id] = guess_strokes(track, model.observer, config, predictor)
                guesses = person_guesses(track, watched[track.id],
                                         config.reaction_delay_s, model.person, rng)
                for n, g in enumerate(guesses, start=1):
                    goal = g["goal"]
                    if len(track.goals_px):
                        cx, cy = track.goals_px[goal]
                        circle = aimed_circle(float(cx), float(cy), g["end_s"], model.person, rng)
                        goal = resolve_guess([p[:2] for p in circle], track.goals_px.tolist())
                    strokes.append({"participant": person, "clip": track.id, "view": view,
                                    "stroke": n, "start_s": g["start_s"], "end_s": g["end_s"],
                                    "goal": goal, "n_points": 1})
    return pd.DataFrame(strokes, columns=STROKE_FIELDS), pd.DataFrame(views)
