"""The server's clock of a view: when its video began to play, and whether a stroke's
claimed video times fit it.

A view's clock starts when its video begins to play, as the page reports it
(flow.record_playing), held within the study's `clock_startup_s` after the video's first
request; every stroke's claimed video times are checked against it on arrival, and flagged
(never refused: the strokes of a slow connection are data too) where they do not fit.
Bots of `legible simulate` (simulated participants) keep their own clock.
"""

from __future__ import annotations

import datetime as dt
from enum import StrEnum

from sqlalchemy import Row

from app.models import aware, now
from study.protocol import StudyConfig


class ClockFlag(StrEnum):
    """Why a stroke's claimed times do not fit the server's clock (Stroke.clock)."""

    #: It arrived before the server had served any of the view's video.
    UNPLAYED = "unplayed"
    #: Its last video time trails where the video was by then (a guess dated earlier).
    BACKDATED = "backdated"
    #: A video time beyond where the video could have been by then.
    AHEAD = "ahead"
    #: Its video-time span does not match its wall-clock span (the video ran faster than
    #: the clock, or stood still before its end).
    SPAN = "span"


def playing_for_s(video_at: dt.datetime | None, playing_at: dt.datetime | None) -> float | None:
    """Seconds since a view's video began to play by the server's clock: since the page's
    report of it (`record_playing`, held within the study's `clock_startup_s` after the
    video's first request), else since the first request itself (None: never requested)."""
    start = playing_at or video_at
    return None if start is None else (now() - aware(start)).total_seconds()


def clock_check(points: list[list[float]], video_s: float, elapsed_s: float | None,
                tolerance_s: float) -> tuple[ClockFlag | None, float | None]:
    """(flag, lag) of a stroke whose points ([x, y, video_t, wall_ms]) arrive `elapsed_s`
    after the view's video began to play (`playing_for_s`; None: its video was never
    requested).

    The video plays in real time from then on (the page starts it at once, muted, and
    cannot pause or seek it), so at arrival it stands at min(elapsed, video_s):
    the stroke's last point can be at most `tolerance_s` behind that (`lag`) and no point
    ahead of `elapsed_s` by more. Within a stroke, video time runs with the wall clock
    until the video ends: a span of video time longer than its span of wall-clock time, or
    shorter while the clip still ran, was not drawn on the playing video. Pure, so each
    rule is tested with numbers."""
    if elapsed_s is None:
        return ClockFlag.UNPLAYED, None
    first, last = points[0][2], points[-1][2]
    lag = min(elapsed_s, video_s) - last
    if lag > tolerance_s:
        return ClockFlag.BACKDATED, lag
    if max(p[2] for p in points) > elapsed_s + tolerance_s:
        return ClockFlag.AHEAD, lag
    video_span, wall_span = last - first, (points[-1][3] - points[0][3]) / 1000.0
    if video_span > wall_span + tolerance_s or (
            video_span < wall_span - tolerance_s and last < video_s - tolerance_s):
        return ClockFlag.SPAN, lag
    return None, lag


def stroke_clock(view: Row, points: list[list[float]]) -> tuple[ClockFlag | None, float | None]:
    """`clock_check` of a stroke arriving now on `view` (app.deps.view_of_cookie's row):
    unchecked (None, None) for a simulated participant, whose clock is its own."""
    if view.simulated:
        return None, None
    elapsed = playing_for_s(view.video_at, view.playing_at)
    tolerance = view.config.get("clock_tolerance_s",
                                StudyConfig.model_fields["clock_tolerance_s"].default)
    return clock_check(points, view.video_s, elapsed, tolerance)
