"""The study database as the tidy exports (`responses`, `strokes`, `likert`, ...;
docs/architecture.md, "Contracts").

One mapping serves the dashboard's downloads, `legible export` and `legible analyze --db`,
so the CSV files and the database can never disagree. `responses` is not stored: it is
recomputed per participant from the strokes and the clips' manifests by the analysis
module's own function (`study.tidy.responses_from_strokes`), exactly as `legible analyze
--strokes` would. Rows are produced one participant at a time, so a download streams (the ZIP through a
spooled temporary file).

Participants appear under a pseudonymous code (P00042), never their cookie token or
recruitment ID. Practice views and pilot sessions are left out (pilots on request).
"""

from __future__ import annotations

import csv
import io
import json
import tempfile
import zipfile
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from app.models import LikertAnswer, Participant, SessionItem, Stroke, Study, StudyClip, aware
from app.statuses import ItemStatus
from contracts.exports import (
    LIKERT_COLUMNS,
    LIKERT_SCALES,
    PARTICIPANT_COLUMNS,
    POINT_COLUMNS,
    RESPONSE_COLUMNS,
    STROKE_COLUMNS,
)
from study.manifest import ClipTrack, load_clips
from study.protocol import StudyConfig

if TYPE_CHECKING:  # pandas is imported by the exports that use it, not by the server
    import pandas as pd

KINDS = {"responses": RESPONSE_COLUMNS, "strokes": STROKE_COLUMNS, "likert": LIKERT_COLUMNS,
         "points": POINT_COLUMNS, "participants": PARTICIPANT_COLUMNS}

CODEBOOK = {
    "responses": {
        "participant": "pseudonymous participant code (P + database number)",
        "block": "block number in the participant's order (1 = first method shown)",
        "method": "planner that produced the clip (fastapp, effdist, trajdist, ...)",
        "category": "same_side, different_side or middle (scenario category)",
        "clip": "clip id in the clip set's manifest",
        "view_status": "completed or interrupted (a reload cut the view off)",
        "duration_s": "D: seconds from motion start to arrival (motion time: 0 = the robot "
                      "starts moving)",
        "first_stroke_s": "start of the first stroke, seconds of motion time",
        "correct_s": "t_c: end of the stroke after which every guess names the true goal, "
                     "seconds of motion time (blank when the final guess is wrong or missing)",
        "final_goal": "goal index of the last stroke (blank: no guess)",
        "true_goal": "goal index the robot reached (goals are numbered left to right)",
        "idle_time_s": "idle time = first_stroke_s, seconds of motion time",
        "time_ratio": "min(t_c, D) / D (both in motion time)",
        "trajectory_ratio": "1 - L(min(t_c, D)) / L(D), L the cumulative path length",
        "effective": "true for a completed view with a correct final guess",
        "exclusion_reason": "why a response is not effective: interrupted, backdated (a stroke "
                            "claimed a video time the server's clock rules out, see "
                            "server_lag_s), no_guess, incorrect",
    },
    "strokes": {
        "participant": "pseudonymous participant code",
        "clip": "clip id",
        "view": "position of the view in the participant's session",
        "stroke": "stroke number within the view (1 = first, in order of its end time)",
        "start_s": "motion time of the stroke's first point: its video time minus the "
                   "clip's motion_start_s",
        "end_s": "motion time of the stroke's last point (its guess time); the participant "
                 "page and timeline show video time = end_s + motion_start_s",
        "goal": "goal the server resolved the stroke to (enclosed, else nearest centroid)",
        "n_points": "number of recorded points",
        "display_w_px": "width of the video on the participant's screen as they drew, CSS px "
                        "(blank for strokes stored before it was recorded)",
        "display_h_px": "height of the video on the participant's screen as they drew, CSS px",
        "server_lag_s": "seconds by which the stroke's claimed video time (its last point's) is "
                        "behind the server's clock since the view's page was served (page "
                        "load and the trip included); over the study's clock_tolerance_s the "
                        "view is backdated",
    },
    "likert": {
        "participant": "pseudonymous participant code",
        "method": "method of the block the answers follow",
        "item": "Table I item number (1-6)",
        "scale": "legibility (1-2), learnability (3-4) or naturalness (5-6)",
        "value": "answer on the 1-5 scale",
    },
    "points": {
        "participant": "pseudonymous participant code",
        "clip": "clip id",
        "view": "position of the view in the participant's session",
        "stroke": "stroke number within the view (as in strokes.csv)",
        "point": "point number within the stroke (1 = first)",
        "x_px": "x in video pixels (origin top-left, x right; the manifest's coordinates)",
        "y_px": "y in video pixels (y down)",
        "video_time_s": "video time of the point, seconds from the video's start",
        "motion_time_s": "motion time of the point: video_time_s minus the clip's "
                         "motion_start_s (the time base of strokes.csv and responses.csv)",
        "wall_clock_ms": "the participant's clock, ms since 1970 (UTC)",
    },
    "participants": {
        "participant": "pseudonymous participant code",
        "latin_square_row": "row of the balanced Latin square (0-based; the method order); "
                            "blank until the first study clip",
        "status": "consented, in_progress or completed",
        "started_at": "consent time, ISO 8601 UTC (server clock)",
        "ended_at": "completion time, ISO 8601 UTC (server clock; blank: not finished)",
        "session_s": "ended_at minus started_at, seconds (server clock; blank: not finished)",
        "views_completed": "study clips completed",
        "views_interrupted": "study clips cut off by a reload",
        "views_too_fast": "study clips completed sooner than they run (fast_completion = flag)",
        "age_band": "demographics: age band",
        "gender": "demographics: gender",
        "familiarity": "demographics: familiarity with robots, 1-5",
        "prior_studies": "demographics: took part in robotics studies before (true/false)",
        "screen": "device: screen size, CSS px (WIDTHxHEIGHT), as the browser reported it",
        "viewport": "device: browser window size at the demographics page, CSS px",
        "pointer": "device: primary pointer, fine (mouse, pen) or coarse (touch)",
        "video_display": "device: the video's size on screen (CSS px, WIDTHxHEIGHT) that most "
                         "of their strokes were drawn at (blank: no stroke recorded it)",
    },
    "notes": "UTF-8, header row; times in seconds of motion time (video time minus the "
             "clip's motion_start_s) unless a column says video time. Practice views and "
             "pilot sessions are not included.",
}


def participant_code(participant: Participant) -> str:
    return f"P{participant.id:05d}"


@dataclass
class _Participant:
    code: str
    views: list[dict]
    strokes: list[dict]
    likert: list[dict]
    points: list[dict]
    row: dict


class Exporter:
    """The tidy rows of one study, participant by participant."""

    def __init__(self, session: Session, study: Study, clips_dir: Path,
                 include_pilot: bool = False):
        self.session, self.study, self.include_pilot = session, study, include_pilot
        self.tolerance = StudyConfig.model_validate(study.config).clock_tolerance_s
        sets = session.scalars(select(StudyClip.clip_set).where(
            StudyClip.study_id == study.id, StudyClip.practice.is_(False)).distinct()).all()
        self.tracks: dict[str, ClipTrack] = {}
        for clip_set in sets:
            self.tracks.update(load_clips(Path(clips_dir) / clip_set))

    def _participants(self) -> Iterator[_Participant]:
        query = (select(Participant).where(Participant.study_id == self.study.id)
                 .options(selectinload(Participant.items).selectinload(SessionItem.clip))
                 .order_by(Participant.id))
        if not self.include_pilot:
            query = query.where(Participant.pilot.is_(False))
        for participant in self.session.scalars(query):
            yield self._rows(participant)

    def _rows(self, participant: Participant) -> _Participant:
        code = participant_code(participant)
        views: list[dict] = []
        strokes: list[dict] = []
        likert: list[dict] = []
        points: list[dict] = []
        item_ids = [i.id for i in participant.items]
        stroke_rows = self.session.scalars(select(Stroke).where(Stroke.item_id.in_(item_ids))
                                           .order_by(Stroke.end_s, Stroke.id)).all() if item_ids else []
        by_item: dict[int, list[Stroke]] = {}
        for s in stroke_rows:
            by_item.setdefault(s.item_id, []).append(s)
        answers = self.session.scalars(select(LikertAnswer).where(
            LikertAnswer.item_id.in_(item_ids)).order_by(LikertAnswer.item_id,
                                                         LikertAnswer.question)).all() if item_ids else []
        answers_of: dict[int, list[LikertAnswer]] = {}
        for a in answers:
            answers_of.setdefault(a.item_id, []).append(a)
        for item in participant.items:
            if item.kind == "likert":
                likert.extend({"participant": code, "method": item.method, "item": a.question,
                               "scale": LIKERT_SCALES[a.question], "value": a.value}
                              for a in answers_of.get(item.id, []))
                continue
            if item.kind != "clip" or item.status not in (ItemStatus.COMPLETED,
                                                        ItemStatus.INTERRUPTED):
                continue  # practice, and views not yet reached or still playing
            clip = item.clip
            assert clip is not None, "a view's item always has its clip"
            offset = clip.motion_start_s
            lags = [_server_lag(item, s) for s in by_item.get(item.id, [])]
            views.append({"participant": code, "clip": clip.clip_id, "view": item.position,
                          "block": item.block, "view_status": item.status,
                          "backdated": any(lag is not None and lag > self.tolerance
                                           for lag in lags)})
            for k, (s, lag) in enumerate(zip(by_item.get(item.id, []), lags), start=1):
                strokes.append({"participant": code, "clip": clip.clip_id, "view": item.position,
                                "stroke": k, "start_s": s.start_s - offset,
                                "end_s": s.end_s - offset, "goal": s.goal,
                                "n_points": len(s.points), "display_w_px": s.display_w,
                                "display_h_px": s.display_h,
                                "server_lag_s": None if lag is None else round(lag, 3)})
                points.extend({"participant": code, "clip": clip.clip_id, "view": item.position,
                               "stroke": k, "point": j, "x_px": x, "y_px": y,
                               "video_time_s": t, "motion_time_s": t - offset,
                               "wall_clock_ms": wall}
                              for j, (x, y, t, wall) in enumerate(s.points, start=1))
        return _Participant(code, views, strokes, likert, points,
                            _summary(code, participant, stroke_rows))

    def rows(self, kind: str) -> Iterator[dict]:
        if kind not in KINDS:
            raise ValueError(f"unknown export {kind!r} (known: {', '.join(KINDS)})")
        for p in self._participants():
            if kind == "strokes":
                yield from p.strokes
            elif kind == "likert":
                yield from p.likert
            elif kind == "points":
                yield from p.points
            elif kind == "participants":
                yield p.row
            elif p.views:
                import pandas as pd

                from study.tidy import responses_from_strokes

                strokes = pd.DataFrame(p.strokes, columns=STROKE_COLUMNS)
                table = responses_from_strokes(strokes, self.tracks, pd.DataFrame(p.views))
                yield from table.to_dict("records")

    def frame(self, kind: str) -> pd.DataFrame:
        import pandas as pd

        return pd.DataFrame(list(self.rows(kind)), columns=KINDS[kind])

    def csv_chunks(self, kind: str) -> Iterator[str]:
        """The CSV text, a participant's worth of rows at a time."""
        yield from _csv_chunks(self.rows(kind), KINDS[kind])

    def write(self, out: Path) -> dict[str, Path]:
        """The CSV files (one per export kind) and the codebook into a folder."""
        out.mkdir(parents=True, exist_ok=True)
        paths = {}
        for kind in KINDS:
            paths[kind] = out / f"{kind}.csv"
            with open(paths[kind], "w", encoding="utf-8", newline="") as f:
                for chunk in self.csv_chunks(kind):
                    f.write(chunk)
        paths["codebook"] = out / "codebook.json"
        paths["codebook"].write_text(json.dumps(CODEBOOK, indent=1))
        return paths

    def zip_chunks(self, chunk_size: int = 1 << 16) -> Iterator[bytes]:
        """The CSV files and the codebook as one ZIP, written to a temporary file
        (in memory up to 8 MB, on disk beyond) and read back in chunks, so a large study
        never sits in memory whole."""
        with tempfile.SpooledTemporaryFile(max_size=8 << 20) as spool:
            with zipfile.ZipFile(spool, "w", zipfile.ZIP_DEFLATED) as z:
                for kind in KINDS:
                    with z.open(f"{kind}.csv", "w") as f:
                        for chunk in self.csv_chunks(kind):
                            f.write(chunk.encode("utf-8"))
                z.writestr("codebook.json", json.dumps(CODEBOOK, indent=1))
            spool.seek(0)
            while block := spool.read(chunk_size):
                yield block


def view_counts(p: Participant) -> dict[str, int]:
    """A participant's study clips: completed, interrupted and too fast (participants.csv
    and the dashboard's participants list count them alike)."""
    clips = [i for i in p.items if i.kind == "clip"]
    return {"views_completed": sum(i.status == ItemStatus.COMPLETED for i in clips),
            "views_interrupted": sum(i.status == ItemStatus.INTERRUPTED for i in clips),
            "views_too_fast": sum(bool(i.too_fast) for i in clips)}


def _server_lag(item: SessionItem, stroke: Stroke) -> float | None:
    """How far the stroke's claimed video time is behind the server's clock (seconds since
    the view's page was served when the stroke arrived); None where either time is missing."""
    if item.started_at is None or stroke.server_time is None:
        return None
    elapsed = (aware(stroke.server_time) - aware(item.started_at)).total_seconds()
    return elapsed - stroke.end_s


def _summary(code: str, p: Participant, strokes: Iterable[Stroke]) -> dict:
    """The participants.csv row: the session, the demographics answers and the video's
    usual size on their screen (from their strokes)."""
    started, ended = aware(p.created_at), aware(p.completed_at) if p.completed_at else None
    return {"participant": code, "latin_square_row": p.slot, "status": p.status,
            "started_at": started.isoformat(), "ended_at": ended.isoformat() if ended else None,
            "session_s": (ended - started).total_seconds() if ended else None,
            **view_counts(p),
            **{k: (p.demographics or {}).get(k) for k in
               ("age_band", "gender", "familiarity", "prior_studies", "screen", "viewport",
                "pointer")},
            "video_display": _usual_display(strokes)}


def _usual_display(strokes: Iterable[Stroke]) -> str | None:
    """The video size (CSS px, "WxH") most of a participant's strokes were drawn at: one
    figure per person for how big the balls looked (a phone turned mid-session has two)."""
    sizes = Counter(f"{round(s.display_w)}x{round(s.display_h)}" for s in strokes
                    if s.display_w is not None and s.display_h is not None)
    return sizes.most_common(1)[0][0] if sizes else None


def _csv_chunks(rows: Iterable[dict], columns: list[str], every: int = 500) -> Iterator[str]:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, columns, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for n, row in enumerate(rows, start=1):
        writer.writerow({k: _cell(row.get(k)) for k in columns})
        if n % every == 0:
            yield buffer.getvalue()
            buffer.seek(0)
            buffer.truncate()
    yield buffer.getvalue()


def _cell(value):
    """Blank for undefined measures (None / NaN), as the export contract asks; repr-exact
    floats."""
    if value is None or (isinstance(value, float) and value != value):
        return ""
    return value


def find_study(session: Session, name: str) -> Study:
    study = session.scalar(select(Study).where(Study.name == name))
    if study is None:
        names = ", ".join(session.scalars(select(Study.name))) or "none"
        raise LookupError(f"no study named {name!r} (studies: {names})")
    return study
