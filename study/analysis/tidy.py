"""The tidy exports (docs/architecture.md, "Contracts"): column sets, reading with clear errors, and
recomputing `responses` from `strokes` and the clips' manifests.

Reading from CSV files or from the study database must end in the same DataFrames, so
everything downstream (tables, plots, report) takes only these.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from contracts.exports import (
    LIKERT_COLUMNS,
    RESPONSE_COLUMNS,
    STROKE_COLUMNS,
    STROKE_DISPLAY_COLUMNS,
)
from study.analysis.manifest import ClipTrack
from study.analysis.measures import COMPLETED, Stroke, response_measures

__all__ = ["LIKERT_COLUMNS", "RESPONSE_COLUMNS", "STROKE_COLUMNS", "TidyError",
           "read_csv", "read_likert", "read_responses", "read_strokes", "responses_from_strokes"]


class TidyError(ValueError):
    """An export file is missing columns or holds values that cannot be read."""


def read_csv(path: str | Path, columns: list[str],
             optional: Iterable[str] = ()) -> pd.DataFrame:
    """The export's `columns`, in that order; an `optional` one an older export lacks is
    blank, any other missing column is an error that names it."""
    path = Path(path)
    if not path.is_file():
        raise TidyError(f"{path}: no such file")
    frame = pd.read_csv(path, encoding="utf-8")
    optional = set(optional)
    missing = [c for c in columns if c not in frame.columns and c not in optional]
    if missing:
        raise TidyError(f"{path}: missing column(s) {', '.join(missing)}")
    return frame.reindex(columns=columns)


def read_responses(path: str | Path) -> pd.DataFrame:
    frame = read_csv(path, RESPONSE_COLUMNS)
    frame["effective"] = frame["effective"].map(_as_bool)
    return frame


def read_strokes(path: str | Path) -> pd.DataFrame:
    return read_csv(path, STROKE_COLUMNS,
                    optional=[*STROKE_DISPLAY_COLUMNS, "server_lag_s", "clock"])


def read_likert(path: str | Path) -> pd.DataFrame:
    """likert.csv; its values are whole points from 1 (a study sets its own top point,
    `likert_points`, so a 7-point questionnaire reads as well as the default 5)."""
    frame = read_csv(path, LIKERT_COLUMNS)
    value = pd.to_numeric(frame["value"], errors="coerce")
    bad = (~((value >= 1) & (value == value.round()))).to_numpy()
    if bad.any():
        row = int(bad.argmax())
        raise TidyError(f"{path}: Likert values must be whole points from 1 (row {row + 2}: "
                        f"{frame['value'].iloc[row]})")
    return frame.assign(value=value.astype(int))


def _as_bool(value) -> bool:
    if isinstance(value, str):
        return value.strip().lower() in {"true", "1", "yes"}
    return bool(value)


def responses_from_strokes(strokes: pd.DataFrame, clips: Mapping[str, ClipTrack],
                           views: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per view (participant × clip × view) with every measure recomputed.

    `views` (columns participant, clip, view, block, view_status, and optionally practice,
    backdated, failed_attention, unwatched and replayed)
    adds what strokes alone cannot say: views without any stroke, interrupted views and
    blocks. Without it every view that has strokes counts as completed.
    """
    unknown = sorted(set(strokes["clip"].astype(str)) - set(clips))
    if unknown:
        raise TidyError(f"strokes name clips that no manifest lists: {', '.join(unknown[:5])}")
    key = ["participant", "clip", "view"]
    if views is None:
        views = strokes[key].drop_duplicates().assign(block=np.nan, view_status=COMPLETED)
    rows_of = strokes.groupby(key, sort=False).indices  # view → row positions, no copies
    start = strokes["start_s"].to_numpy(float)
    end = strokes["end_s"].to_numpy(float)
    goal = strokes["goal"].to_numpy(float)  # NaN: the stroke resolved to no goal
    rows = []
    for v in views.itertuples(index=False):
        clip = clips[str(v.clip)]
        at = rows_of.get((v.participant, v.clip, v.view), ())
        stroke_list = [Stroke(start[i], end[i], None if np.isnan(goal[i]) else int(goal[i]))
                       for i in at]
        m = response_measures(stroke_list, clip.true_goal, clip.duration_s, clip.times,
                              clip.path_length, view_status=v.view_status,
                              practice=bool(getattr(v, "practice", False)),
                              backdated=_as_bool(getattr(v, "backdated", False)),
                              failed_attention=_as_bool(getattr(v, "failed_attention", False)),
                              unwatched=_as_bool(getattr(v, "unwatched", False)),
                              replayed=_as_bool(getattr(v, "replayed", False)))
        rows.append({
            "participant": v.participant, "block": v.block, "method": clip.method,
            "category": clip.category, "clip": clip.id, "view_status": v.view_status,
            "duration_s": clip.duration_s, "first_stroke_s": m.first_stroke_s,
            "correct_s": m.correct_s, "final_goal": m.final_goal, "true_goal": clip.true_goal,
            "idle_time_s": m.idle_time_s, "time_ratio": m.time_ratio,
            "trajectory_ratio": m.trajectory_ratio, "effective": m.effective,
            "exclusion_reason": m.exclusion_reason,
        })
    return pd.DataFrame(rows, columns=RESPONSE_COLUMNS)
