"""Reading a clip set's `manifest.json` (the contract between training/ and app/, DESIGN.md).

Only what the analysis needs is kept: per clip its method, category, true goal, goals, the
motion's timing and its end-effector track with the cumulative path length. Frame times
`t` in the manifest are video seconds; here they become motion time (minus
`motion_start_s`), the clock every measure uses.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

MANIFEST = "manifest.json"


class ManifestError(ValueError):
    """A manifest is missing or does not follow the contract."""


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


def _track(clip: dict, source: Path) -> ClipTrack:
    try:
        frames = clip["frames"]
        start = float(clip["motion_start_s"])
        return ClipTrack(
            id=str(clip["id"]), method=str(clip["method"]), category=str(clip["category"]),
            true_goal=int(clip["true_goal"]), duration_s=float(clip["duration_s"]),
            motion_start_s=start, goals_world=np.asarray(clip["goals_world"], float),
            times=np.array([f["t"] for f in frames], float) - start,
            ee_world=np.array([f["ee_world"] for f in frames], float),
            path_length=np.array([f["path_length"] for f in frames], float),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ManifestError(f"{source}: clip {clip.get('id', '?')!r} lacks or garbles {exc}") from exc


def load_clips(path: str | Path) -> dict[str, ClipTrack]:
    """Clips by id from a clip-set folder, a manifest file, or a folder of clip sets."""
    path = Path(path)
    if path.is_file():
        manifests = [path]
    elif (path / MANIFEST).is_file():
        manifests = [path / MANIFEST]
    else:
        manifests = sorted(path.glob(f"*/{MANIFEST}"))
    if not manifests:
        raise ManifestError(f"no {MANIFEST} in {path} or in its sub-folders")
    clips: dict[str, ClipTrack] = {}
    for manifest in manifests:
        try:
            data = json.loads(manifest.read_text())
        except json.JSONDecodeError as exc:
            raise ManifestError(f"{manifest} is not valid JSON: {exc}") from exc
        for clip in data.get("clips", []):
            track = _track(clip, manifest)
            clips[track.id] = track
    return clips
