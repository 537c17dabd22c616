"""Objective measures of one response (one participant × one clip view), paper §IV-C1.

All times are *motion time*: seconds since the robot starts moving (video time minus the
clip's `motion_start_s`). D is the clip's `duration_s`, motion start to arrival. A guess is
a stroke; it is made when the stroke ends, and a later stroke replaces an earlier guess.

Definitions (the paper §IV-C; docs/architecture.md):

- idle time = s₁, the start of the first stroke ("the time between the start of the motion
  and the time the participant begins to choose the target"); it is reported as drawn, so
  a stroke begun before the motion gives a negative idle time.
- t_c = the time of the guess after which every guess names the true goal. It exists only
  when the final guess is correct.
- time ratio = min(t_c, D) / D: the share of the motion elapsed when the participant settled
  on the right goal (lower is better). t_c before the motion starts counts as 0.
- trajectory ratio = 1 − L(min(t_c, D)) / L(D), with L the cumulative path length of the
  end-effector, linearly interpolated between frames: the share of the path still *remaining*
  when the participant settled (higher is better). It differs from the time ratio when the
  arm does not move at a uniform speed.
- effective: a completed view whose final guess is correct; otherwise the exclusion reason
  is the first that applies of ``practice``, ``interrupted``, ``no_guess``, ``incorrect``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

COMPLETED = "completed"


@dataclass(frozen=True)
class Stroke:
    """One stroke: start and end in motion time (s) and the goal it resolved to."""

    start_s: float
    end_s: float
    goal: int | None


@dataclass(frozen=True)
class ResponseMeasures:
    first_stroke_s: float | None
    correct_s: float | None  # t_c
    final_goal: int | None
    idle_time_s: float | None
    time_ratio: float | None
    trajectory_ratio: float | None
    effective: bool
    exclusion_reason: str | None


def ordered_guesses(strokes: Sequence[Stroke]) -> list[Stroke]:
    """Strokes that name a goal, in the order they were made (by end time, then start)."""
    return sorted((s for s in strokes if s.goal is not None), key=lambda s: (s.end_s, s.start_s))


def idle_time(strokes: Sequence[Stroke]) -> float | None:
    """s₁: the start of the first stroke, or None without strokes."""
    return min((s.start_s for s in strokes), default=None)


def correct_time(strokes: Sequence[Stroke], true_goal: int) -> float | None:
    """t_c: end of the first guess of the final unbroken run of correct guesses."""
    guesses = ordered_guesses(strokes)
    if not guesses or guesses[-1].goal != true_goal:
        return None
    k = len(guesses) - 1
    while k > 0 and guesses[k - 1].goal == true_goal:
        k -= 1
    return guesses[k].end_s


def time_ratio(t_c: float, duration: float) -> float:
    """min(t_c, D) / D, with t_c clipped to [0, D]."""
    if duration <= 0:
        raise ValueError(f"duration must be positive, got {duration}")
    return float(np.clip(t_c, 0.0, duration) / duration)


def trajectory_ratio(t_c: float, times: ArrayLike, path_length: ArrayLike,
                     duration: float) -> float:
    """1 − L(min(t_c, D)) / L(D), L interpolated linearly in the per-frame path lengths."""
    times = np.asarray(times, dtype=float)
    path_length = np.asarray(path_length, dtype=float)
    total = float(np.interp(duration, times, path_length))
    if total <= 0:
        raise ValueError("the clip's path length is zero: the arm never moved")
    at = float(np.interp(np.clip(t_c, 0.0, duration), times, path_length))
    return 1.0 - at / total


#: Why a response is not effective, in the order `response_measures` decides it (the
#: accuracy table counts each; contracts/exports.py's codebook explains them).
EXCLUSION_REASONS = ("practice", "failed_attention", "interrupted", "unwatched", "replayed",
                     "backdated", "no_guess", "incorrect")
#: Reasons that say a clip was not watched through: its block's questionnaire, which
#: judges the motions seen, is left out of the analysis too.
UNWATCHED_REASONS = ("interrupted", "unwatched")


def response_measures(strokes: Sequence[Stroke], true_goal: int, duration: float,
                      times: ArrayLike, path_length: ArrayLike,
                      view_status: str = COMPLETED, practice: bool = False,
                      backdated: bool = False, failed_attention: bool = False,
                      unwatched: bool = False, replayed: bool = False) -> ResponseMeasures:
    """Every measure of one response, from its strokes and its clip's manifest entries.
    `backdated`: a stroke's claimed times do not fit the server's clock (protocol's
    clock_tolerance_s), so the view's times cannot be trusted. `failed_attention`: the
    participant failed the study's attention checks, so none of their responses counts.
    `unwatched`: completed sooner after the video began to play than the clip runs.
    `replayed`: shown again after a reload cut it off, so the guess saw part of it twice."""
    guesses = ordered_guesses(strokes)
    final = guesses[-1].goal if guesses else None
    t_c = correct_time(strokes, true_goal)
    if practice:
        reason = "practice"
    elif failed_attention:
        reason = "failed_attention"
    elif view_status != COMPLETED:
        reason = "interrupted"
    elif unwatched:
        reason = "unwatched"
    elif replayed:
        reason = "replayed"
    elif backdated:
        reason = "backdated"
    elif final is None:
        reason = "no_guess"
    elif t_c is None:
        reason = "incorrect"
    else:
        reason = None
    return ResponseMeasures(
        first_stroke_s=idle_time(strokes),
        correct_s=t_c,
        final_goal=final,
        idle_time_s=idle_time(strokes),
        time_ratio=None if t_c is None else time_ratio(t_c, duration),
        trajectory_ratio=None if t_c is None else trajectory_ratio(t_c, times, path_length,
                                                                   duration),
        effective=reason is None,
        exclusion_reason=reason,
    )
