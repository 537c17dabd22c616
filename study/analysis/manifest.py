"""The analysis' view of a clip set: per clip the track a measure needs, read through the
one manifest model (contracts/manifest.py, docs/architecture.md "Contracts").

Only what the analysis needs is kept: per clip its method, category, true goal, goals (in
the world and on the video), the
motion's timing and its end-effector track with the cumulative path length. Frame times
`t` in the manifest are video seconds; here they become motion time (minus
`motion_start_s`), the clock every measure uses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from contracts.manifest import Clip, ManifestError, manifests_under

__all__ = ["ClipTrack", "ManifestError", "load_clips", "track"]


@dataclass(frozen=True, eq=False)
class ClipTrack:
    id: str
    method: str
    category: str
    true_goal: int
    duration_s: float
    motion_start_s: float
    goals_world: NDArray[np.float64]  # (N, 3)
    times: NDArray[np.float64]  # (F,) motion time of each frame
    ee_world: NDArray[np.float64]  # (F, 3)
    path_length: NDArray[np.float64]  # (F,) cumulative, metres
    #: (N, 2) video pixels, where the balls are drawn; empty for a track without a video
    #: (an episode's, a tracks-only manifest has them).
    goals_px: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))


def track(clip: Clip) -> ClipTrack:
    """A manifest clip as the analysis sees it (motion time)."""
    frames = clip.frames
    return ClipTrack(
        id=clip.id, method=clip.method, category=clip.category, true_goal=clip.true_goal,
        duration_s=clip.duration_s, motion_start_s=clip.motion_start_s,
        goals_world=np.asarray(clip.goals_world, float),
        goals_px=np.asarray(clip.goals_px, float).reshape(-1, 2),
        times=np.array([f.t for f in frames], float) - clip.motion_start_s,
        ee_world=np.array([f.ee_world for f in frames], float),
        path_length=np.array([f.path_length for f in frames], float))


def load_clips(path: str | Path) -> dict[str, ClipTrack]:
    """Clips by id from a clip-set folder, a manifest file, or a folder of clip sets."""
    return {clip.id: track(clip) for _, manifest in manifests_under(path)
            for clip in manifest.clips}
