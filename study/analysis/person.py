"""How a person's guesses scatter around a machine observer's: the one model the bots play
(study/bots.py), the calibrated observer simulates (`observe_people`) and `legible
calibrate` fits (study/analysis/calibration.py), so what is fitted is what is played.

Three ways a person differs from the observer, each one parameter (study/config.py,
`PersonNoise`):

- `delay_sd_s`: each guess comes the observer's reaction delay after the frame that made
  it, give or take a normal spread of this SD (s);
- `noise`: with this probability a guess names one of the other goals (a lapse);
- `motor_noise_px`: the circle a hand draws around the ball is off by a normal offset of
  this SD (px) in x and y, and each of its points by a third of it, so a stroke may
  enclose another ball (the page resolves it as the server does).
"""

from __future__ import annotations

import math

import numpy as np

from study.analysis.manifest import ClipTrack
from study.config import PersonNoise

#: A drawn circle's radius (video px) and its points: a ball's ring, as the bots draw it.
CIRCLE_RADIUS_PX = 14.0
CIRCLE_POINTS = 16
#: How long drawing the circle takes (s): a stroke ends at the guess's time.
CIRCLE_S = 0.3


def circle_points(cx: float, cy: float, t0: float, t1: float, r: float = CIRCLE_RADIUS_PX,
                  n: int = CIRCLE_POINTS, wall_ms: int | None = None) -> list[list[float]]:
    """A closed circle of n + 1 stroke points [x, y, video_time, wall_clock_ms]."""
    import time

    wall = int(time.time() * 1000) if wall_ms is None else wall_ms
    return [[cx + r * math.cos(2 * math.pi * k / n), cy + r * math.sin(2 * math.pi * k / n),
             t0 + (t1 - t0) * k / n, wall + k] for k in range(n + 1)]


def end_goal(track: ClipTrack) -> int:
    """The goal nearest the tool when the motion ends: the guess of one never sure before."""
    last = track.ee_world[track.times <= track.duration_s][-1]
    return int(np.linalg.norm(track.goals_world - last, axis=1).argmin())


def person_guesses(track: ClipTrack, guesses: list[dict], reaction_delay_s: float,
                   noise: PersonNoise, rng: np.random.Generator) -> list[dict]:
    """The observer's guesses on a clip (dicts with start_s, end_s, goal; motion time) as a
    person makes them. An observer never sure enough guesses, like a person, once the motion
    is over: the goal nearest the tool there, a reaction delay after the end. Then lapses
    (one draw per guess, as the bots always drew them), then the timing spread, kept in the
    observer's order (a later guess never comes first)."""
    out = [dict(g) for g in guesses]
    if not out:
        at = track.duration_s + reaction_delay_s
        out = [{"start_s": at, "end_s": at, "goal": end_goal(track)}]
    n_goals = len(track.goals_world)
    for g in out:
        if noise.noise and rng.random() < noise.noise:
            g["goal"] = int(rng.choice([k for k in range(n_goals) if k != g["goal"]]))
    if noise.delay_sd_s:
        last = -math.inf
        for g in out:
            at = max(float(g["end_s"] + rng.normal(0.0, noise.delay_sd_s)), last)
            g["start_s"] = g["end_s"] = last = at
    return out


def aimed_circle(cx: float, cy: float, t: float, noise: PersonNoise,
                 rng: np.random.Generator) -> list[list[float]]:
    """A circle around the ball at (cx, cy) ending at video time t, drawn with the aim of
    `noise.motor_noise_px` (exactly around the ball without it)."""
    sd = noise.motor_noise_px
    if not sd:
        return circle_points(cx, cy, max(0.0, t - CIRCLE_S), t)
    dx, dy = rng.normal(0.0, sd, 2)
    radius = CIRCLE_RADIUS_PX * float(rng.uniform(0.7, 1.3))
    points = circle_points(cx + dx, cy + dy, max(0.0, t - CIRCLE_S), t, r=radius)
    for p in points:
        p[0] += float(rng.normal(0.0, sd / 3))
        p[1] += float(rng.normal(0.0, sd / 3))
    return points
