"""The study database as the tidy exports (`responses`, `strokes`, `likert`, ...;
docs/architecture.md, "Contracts").

One mapping serves the dashboard's downloads, `legible export` and `legible analyze --db`,
so the CSV files and the database can never disagree. `responses` is not stored: it is
recomputed per participant from the strokes and the clips' manifests by the analysis
module's own function (`study.analysis.tidy.responses_from_strokes`), exactly as `legible analyze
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
from app.services.assignment import participant_state
from app.services.studies import find_study
from app.statuses import ItemStatus
from contracts.exports import CODEBOOK, KINDS, STROKE_COLUMNS, SUBMISSION_COLUMNS
from study.analysis.manifest import ClipTrack, load_clips
from study.protocol import StudyConfig
from study.steps import step_kind

if TYPE_CHECKING:  # pandas is imported by the exports that use it, not by the server
    import pandas as pd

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
    attention: list[dict]


class Exporter:
    """The tidy rows of one study, participant by participant."""

    def __init__(self, session: Session, study: Study, clips_dir: Path,
                 include_pilot: bool = False):
        self.session, self.study, self.include_pilot = session, study, include_pilot
        self.config = study.definition
        self.tolerance = self.config.clock_tolerance_s
        sets = session.scalars(select(StudyClip.clip_set).where(
            StudyClip.study_id == study.id, StudyClip.practice.is_(False)).distinct()).all()
        self.tracks: dict[str, ClipTrack] = {}
        for clip_set in sets:
            self.tracks.update(load_clips(Path(clips_dir) / clip_set))

    #: Participants whose strokes and answers are read in one query each: the export
    #: streams in batches of this many people, in bounded memory, with no query per person.
    BATCH = 100

    def _participants(self) -> Iterator[_Participant]:
        query = (select(Participant).where(Participant.study_id == self.study.id)
                 .options(selectinload(Participant.items).selectinload(SessionItem.clip))
                 .order_by(Participant.id))
        if not self.include_pilot:
            query = query.where(Participant.pilot.is_(False))
        people = self.session.scalars(query).all()
        for first in range(0, len(people), self.BATCH):
            batch = people[first:first + self.BATCH]
            item_ids = [i.id for p in batch for i in p.items]
            by_item: dict[int, list[Stroke]] = {}
            answers_of: dict[int, list[LikertAnswer]] = {}
            if item_ids:
                for s in self.session.scalars(select(Stroke).where(Stroke.item_id.in_(item_ids))
                                              .order_by(Stroke.end_s, Stroke.id)):
                    by_item.setdefault(s.item_id, []).append(s)
                for a in self.session.scalars(select(LikertAnswer).where(
                        LikertAnswer.item_id.in_(item_ids)).order_by(LikertAnswer.item_id,
                                                                     LikertAnswer.question)):
                    answers_of.setdefault(a.item_id, []).append(a)
            for participant in batch:
                yield self._rows(participant, by_item, answers_of)

    def _rows(self, participant: Participant, by_item: dict[int, list[Stroke]],
              answers_of: dict[int, list[LikertAnswer]]) -> _Participant:
        code = participant_code(participant)
        views: list[dict] = []
        strokes: list[dict] = []
        likert: list[dict] = []
        attention: list[dict] = []
        points: list[dict] = []
        stroke_rows = [s for i in participant.items for s in by_item.get(i.id, [])]
        for item in participant.items:
            if step_kind(item.kind).questionnaire:
                for a in answers_of.get(item.id, []):
                    check = self.config.attention_check(a.question)
                    if check is None:
                        likert.append({"participant": code, "method": item.method,
                                       "item": a.question, "value": a.value,
                                       "scale": self.config.likert_scale(a.question)})
                    else:
                        attention.append({"participant": code, "block": item.block,
                                          "check": a.question - self.config.likert_count,
                                          "instructed": check.answer, "answer": a.value,
                                          "passed": a.value == check.answer})
                continue
            if not step_kind(item.kind).measured or item.status not in (ItemStatus.COMPLETED,
                                                        ItemStatus.INTERRUPTED):
                continue  # practice, and views not yet reached or still playing
            clip = item.clip
            assert clip is not None, "a view's item always has its clip"
            offset = clip.motion_start_s
            checks = [self._clock(participant, item, s) for s in by_item.get(item.id, [])]
            views.append({"participant": code, "clip": clip.clip_id, "view": item.position,
                          "block": item.block, "view_status": item.status,
                          "failed_attention": bool(participant.failed_attention),
                          "unwatched": bool(item.too_fast or item.video_failed), "replayed": item.replays > 0,
                          "backdated": any(clock is not None for clock, _ in checks)})
            for k, (s, (clock, lag)) in enumerate(zip(by_item.get(item.id, []), checks),
                                                  start=1):
                strokes.append({"participant": code, "clip": clip.clip_id, "view": item.position,
                                "stroke": k, "start_s": s.start_s - offset,
                                "end_s": s.end_s - offset, "goal": s.goal,
                                "n_points": len(s.points), "display_w_px": s.display_w,
                                "display_h_px": s.display_h,
                                "server_lag_s": None if lag is None else round(lag, 3),
                                "clock": clock})
                points.extend({"participant": code, "clip": clip.clip_id, "view": item.position,
                               "stroke": k, "point": j, "x_px": x, "y_px": y,
                               "video_time_s": t, "motion_time_s": t - offset,
                               "wall_clock_ms": wall}
                              for j, (x, y, t, wall) in enumerate(s.points, start=1))
        return _Participant(code, views, strokes, likert, points,
                            _summary(code, participant, stroke_rows, self.config), attention)

    def _clock(self, participant: Participant, item: SessionItem,
               stroke: Stroke) -> tuple[str | None, float | None]:
        """A stroke's clock flag and lag as checked on arrival (clock.clock_check). A stroke
        stored before strokes were checked on arrival (no flag, no lag, no video request)
        is checked as it was then: its last video time against the time since the view's
        page was served, with the study's tolerance."""
        if stroke.clock is not None or stroke.server_lag_s is not None or \
                participant.simulated or item.video_at is not None:
            return stroke.clock, stroke.server_lag_s
        lag = _server_lag(item, stroke)
        return ("backdated" if lag is not None and lag > self.tolerance else None), lag

    def rows(self, kind: str) -> Iterator[dict]:
        if kind not in KINDS:
            raise ValueError(f"unknown export {kind!r} (known: {', '.join(KINDS)})")
        for p in self._participants():
            if kind == "strokes":
                yield from p.strokes
            elif kind == "likert":
                yield from p.likert
            elif kind == "attention":
                yield from p.attention
            elif kind == "points":
                yield from p.points
            elif kind == "participants":
                yield p.row
            elif p.views:
                import pandas as pd

                from study.analysis.tidy import responses_from_strokes

                strokes = pd.DataFrame(p.strokes, columns=STROKE_COLUMNS)
                table = responses_from_strokes(strokes, self.tracks, pd.DataFrame(p.views))
                yield from table.to_dict("records")

    def submissions(self) -> Iterator[str]:
        """submissions.csv (contracts/exports.py SUBMISSION_COLUMNS): every participant's
        recruitment ID and outcome, pilots left out."""
        query = (select(Participant).where(Participant.study_id == self.study.id,
                                           Participant.pilot.is_(False))
                 .order_by(Participant.id))
        identity = self.config.identity_param
        rows = ({"recruitment_id": p.external_id or (p.recruitment or {}).get(identity),
                 "participant": participant_code(p), "outcome": participant_state(p, self.config)}
                for p in self.session.scalars(query))
        yield from _csv_chunks(rows, SUBMISSION_COLUMNS)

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
    """A participant's study clips: completed, interrupted, too fast, passed over without
    their video and replayed (participants.csv
    and the dashboard's participants list count them alike)."""
    clips = [i for i in p.items if step_kind(i.kind).measured]
    return {"views_completed": sum(i.status == ItemStatus.COMPLETED for i in clips),
            "views_interrupted": sum(i.status == ItemStatus.INTERRUPTED for i in clips),
            "views_too_fast": sum(bool(i.too_fast) for i in clips),
            "views_failed": sum(i.video_failed is not None for i in clips),
            "views_replayed": sum(i.replays > 0 for i in clips)}


def _server_lag(item: SessionItem, stroke: Stroke) -> float | None:
    """How far a stroke stored before arrival checks' claimed video time is behind the
    server's clock (seconds since the view's page was served when the stroke arrived); None
    where either time is missing."""
    if item.started_at is None or stroke.server_time is None:
        return None
    elapsed = (aware(stroke.server_time) - aware(item.started_at)).total_seconds()
    return elapsed - stroke.end_s


def _summary(code: str, p: Participant, strokes: Iterable[Stroke], config: StudyConfig) -> dict:
    """The participants.csv row: the session, the demographics answers and the video's
    usual size on their screen (from their strokes)."""
    started, ended = aware(p.created_at), aware(p.completed_at) if p.completed_at else None
    return {"participant": code, "latin_square_row": p.slot, "status": p.status,
            "outcome": participant_state(p, config),
            "started_at": started.isoformat(), "ended_at": ended.isoformat() if ended else None,
            "session_s": (ended - started).total_seconds() if ended else None,
            **view_counts(p), "simulated": bool(p.simulated),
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


#: What a spreadsheet reads as the start of a formula (OWASP, "CSV Injection"): a text cell
#: that begins with one of these is prefixed with a single quote, so that a recruitment ID
#: such as `=HYPERLINK(...)` opens as the text it is.
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


def _cell(value):
    """Blank for undefined measures (None / NaN), as the export contract asks; repr-exact
    floats; text that a spreadsheet would run as a formula neutralised (FORMULA_STARTS).
    Every CSV of the exports, in a folder or in the ZIP, is written through here."""
    if value is None or (isinstance(value, float) and value != value):
        return ""
    if isinstance(value, str) and value.startswith(FORMULA_STARTS):
        return "'" + value
    return value


def study_named(session: Session, name: str) -> Study:
    """The study called `name`, or a LookupError that lists the studies there are."""
    study = find_study(session, name)
    if study is None:
        names = ", ".join(session.scalars(select(Study.name))) or "none"
        raise LookupError(f"no study named {name!r} (studies: {names})")
    return study
