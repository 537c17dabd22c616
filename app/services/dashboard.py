"""What the dashboard shows about a study: progress, balance, data quality, each person.

Counting is done here with SQL; the results page's statistics are app/services/
live_results.py's, from the analysis module.
"""

from __future__ import annotations

import io
import math
from collections import Counter
from dataclasses import dataclass, field

from sqlalchemy import func, select
from sqlalchemy.orm import Session, selectinload

from app.models import (
    AuditEntry,
    Decline,
    Participant,
    ScreenOut,
    SessionItem,
    Stroke,
    Study,
    StudyClip,
    aware,
)
from app.services.assignment import participant_state
from app.services.exports import participant_code, view_counts
from app.statuses import ItemStatus, ParticipantStatus, StudyStatus
from study.protocol import StudyConfig
from study.steps import MEASURED_KINDS, step_kind

STATUSES = tuple(StudyStatus)


def _count(session: Session, query) -> int:
    return int(session.scalars(query).one())


@dataclass
class Progress:
    counts: dict[str, int]
    pilots: int
    target: int
    #: (method, category) → completed views
    responses: dict[tuple[str, str], int]
    #: (clip id, scene, method, category, times assigned), per clip: each (scene, method)
    #: pair should be assigned about equally often
    exposure: list[tuple[str, str, str, str, int]]
    slots: dict[int, int]
    flags: dict[str, int]
    fast_sessions: list[str] = field(default_factory=list)
    #: Participants with views completed sooner than their clip runs (fast_completion "flag")
    fast_views: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class PersonSummary:
    """One line of the participants list."""

    code: str
    participant: Participant
    state: str
    views_done: int
    views_total: int
    accuracy: float | None  # effective / guessed completed views (pilots: not analysed)
    median_time_ratio: float | None
    session_s: float  # to completion, else to the last request
    interrupted: int
    too_fast: int
    video_failed: int

    @property
    def flags(self) -> list[str]:
        return ([f"{self.interrupted} interrupted"] if self.interrupted else []) + \
               ([f"{self.too_fast} too fast"] if self.too_fast else []) + \
               ([f"{self.video_failed} video failed"] if self.video_failed else []) + \
               (["pilot"] if self.participant.pilot else [])


#: The participants list's sort keys (?sort=NAME); blanks sort last either way.
PERSON_SORTS = ("code", "state", "views", "accuracy", "time_ratio", "session", "flags")


def people_summary(session: Session, study: Study, config: StudyConfig, analysis,
                   sort: str = "code", descending: bool = False) -> list[PersonSummary]:
    """Per participant: views done, accuracy and median time ratio (from the live analysis,
    which leaves pilots out), session length and flags; sorted by `sort`."""
    people = session.scalars(select(Participant).options(selectinload(Participant.items))
                             .where(Participant.study_id == study.id)
                             .order_by(Participant.id)).all()
    measures: dict[str, tuple[float | None, float | None]] = {}
    if analysis is not None:
        from study.analysis.tables import accuracy_of

        r = analysis.responses
        for code, mine in r.groupby(r["participant"].astype(str)):
            effective = mine[mine["effective"].astype(bool)]
            share = accuracy_of(mine)
            measures[code] = (None if math.isnan(share) else share,
                              float(effective["time_ratio"].median()) if len(effective) else None)
    rows = []
    for p in people:
        code = participant_code(p)
        counts = view_counts(p)
        end = aware(p.completed_at or p.last_seen_at)
        accuracy, ratio = measures.get(code, (None, None))
        rows.append(PersonSummary(
            code, p, participant_state(p, config), counts["views_completed"],
            sum(step_kind(i.kind).measured for i in p.items), accuracy, ratio,
            (end - aware(p.created_at)).total_seconds(), counts["views_interrupted"],
            counts["views_too_fast"], counts["views_failed"]))
    keys = {"code": lambda x: x.code, "state": lambda x: x.state,
            "views": lambda x: x.views_done, "accuracy": lambda x: x.accuracy,
            "time_ratio": lambda x: x.median_time_ratio, "session": lambda x: x.session_s,
            "flags": lambda x: len(x.flags)}
    key = keys.get(sort, keys["code"])
    present = sorted((x for x in rows if key(x) is not None), key=key, reverse=descending)
    return present + [x for x in rows if key(x) is None]


def progress(session: Session, study: Study) -> Progress:
    config = study.definition
    people = session.scalars(select(Participant).where(Participant.study_id == study.id)).all()
    real = [p for p in people if not p.pilot]
    states = Counter(participant_state(p, config) for p in real)
    counts = {"consented": len(real), "in_progress": states["in_progress"],
              "completed": states["completed"], "dropped": states["dropped"],
              "interrupted": states["interrupted"], "duplicate_id": states["duplicate_id"],
              "simulated": sum(p.simulated for p in real),
              # withdrawal deletes the rows: the audit log is what remembers it
              "withdrawn": _count(session, select(func.count()).select_from(AuditEntry).where(
                  AuditEntry.study_id == study.id, AuditEntry.action == "withdraw")),
              "declined": _count(session, select(func.count()).select_from(Decline)
                                 .where(Decline.study_id == study.id)),
              "screened_out": _count(session, select(func.count()).select_from(ScreenOut)
                                     .where(ScreenOut.study_id == study.id))}
    views = (select(StudyClip.method, StudyClip.category, func.count(SessionItem.id))
             .join(SessionItem, SessionItem.study_clip_id == StudyClip.id)
             .join(Participant, Participant.id == SessionItem.participant_id)
             .where(StudyClip.study_id == study.id, Participant.pilot.is_(False),
                    SessionItem.kind.in_(MEASURED_KINDS), SessionItem.status == ItemStatus.COMPLETED)
             .group_by(StudyClip.method, StudyClip.category))
    responses = {(m, c): n for m, c, n in session.execute(views)}
    exposure_q = (select(StudyClip.clip_id, StudyClip.scenario, StudyClip.method,
                         StudyClip.category, func.count(SessionItem.id))
                  .outerjoin(SessionItem, SessionItem.study_clip_id == StudyClip.id)
                  .where(StudyClip.study_id == study.id, StudyClip.practice.is_(False))
                  .group_by(StudyClip.clip_id, StudyClip.scenario, StudyClip.method,
                            StudyClip.category)
                  .order_by(StudyClip.category, StudyClip.scenario, StudyClip.method))
    exposure = [(str(c), str(sc), str(m), str(k), int(n))
                for c, sc, m, k, n in session.execute(exposure_q)]
    slots = Counter(p.slot for p in real if p.slot is not None)
    interrupted = _count(
        session,
        select(func.count()).select_from(SessionItem).join(Participant)
        .where(Participant.study_id == study.id, Participant.pilot.is_(False),
               SessionItem.status == ItemStatus.INTERRUPTED))
    no_guess = _count(
        session,
        select(func.count()).select_from(SessionItem).join(Participant)
        .where(Participant.study_id == study.id, Participant.pilot.is_(False),
               SessionItem.kind.in_(MEASURED_KINDS), SessionItem.status == ItemStatus.COMPLETED,
               ~select(Stroke.id).where(Stroke.item_id == SessionItem.id).exists()))
    fast = _fast_sessions(session, study, real)
    fast_views = session.execute(
        select(SessionItem.participant_id, func.count()).join(Participant)
        .where(Participant.study_id == study.id, Participant.pilot.is_(False),
               SessionItem.too_fast.is_(True)).group_by(SessionItem.participant_id)).all()
    by_id = {p.id: p for p in real}
    replayed = _count(
        session,
        select(func.count()).select_from(SessionItem).join(Participant)
        .where(Participant.study_id == study.id, Participant.pilot.is_(False),
               SessionItem.replays > 0))
    video_failed = _count(
        session,
        select(func.count()).select_from(SessionItem).join(Participant)
        .where(Participant.study_id == study.id, Participant.pilot.is_(False),
               SessionItem.video_failed.is_not(None)))
    off_clock = _count(
        session,
        select(func.count(func.distinct(Stroke.item_id))).join(SessionItem)
        .join(Participant).where(Participant.study_id == study.id,
                                 Participant.pilot.is_(False), Stroke.clock.is_not(None)))
    return Progress(counts, len(people) - len(real), config.target_participants, responses,
                    exposure, dict(sorted(slots.items())),
                    {"interrupted views": interrupted,
                     "views shown again after a reload (left out as replayed)": replayed,
                     "views with a stroke off the server's clock (left out as backdated)":
                         off_clock,
                     "views passed over because the video could not be shown (left out "
                     "as unwatched)": video_failed,
                     "views without a guess": no_guess,
                     "views completed faster than their clip runs":
                         sum(n for _, n in fast_views),
                     "very fast sessions": len(fast)}, fast,
                    [participant_code(by_id[pid]) for pid, _ in fast_views])


def _fast_sessions(session: Session, study: Study, people: list[Participant]) -> list[str]:
    """Completed sessions shorter than the running time of their own clips: nobody can
    watch every clip that fast, so some views were skipped through."""
    done = {p.id: p for p in people
            if p.status == ParticipantStatus.COMPLETED and p.completed_at is not None}
    if not done:
        return []
    watched = dict(session.execute(
        select(SessionItem.participant_id,
               func.sum(StudyClip.video_s))
        .join(StudyClip, SessionItem.study_clip_id == StudyClip.id)
        .where(SessionItem.participant_id.in_(done)).group_by(SessionItem.participant_id)).all())
    return [participant_code(p) for pid, p in done.items()
            if p.completed_at is not None
            and (aware(p.completed_at) - aware(p.created_at)).total_seconds()
            < (watched.get(pid) or 0.0)]


def timeline_png(session: Session, study: Study) -> bytes:
    """Consented and completed participants over time (cumulative), as a PNG."""
    return _png(timeline_figure(session, study))


def timeline_figure(session: Session, study: Study):
    """The timeline's matplotlib figure (the tests read its axes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.dates as mdates
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    people = session.scalars(select(Participant).where(Participant.study_id == study.id,
                                                       Participant.pilot.is_(False))).all()
    fig, ax = plt.subplots(figsize=(6, 2.6))
    for label, times in (("consented", [aware(p.created_at) for p in people]),
                         ("completed", [aware(p.completed_at) for p in people
                                        if p.completed_at is not None])):
        times = sorted(times)
        if times:
            ax.step(mdates.date2num([times[0], *times]), range(len(times) + 1), where="post",
                    label=label)
    ax.set(ylabel="participants", ylim=(0, None))
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    if not people:  # no dates to show (matplotlib's empty date axis reads 1970-01-01)
        ax.set_xticks([])
        ax.text(0.5, 0.5, "nobody has taken part yet", ha="center", va="center",
                transform=ax.transAxes, color="#555")
        return fig
    locator = mdates.AutoDateLocator()
    ax.xaxis.set_major_locator(locator)
    ax.xaxis.set_major_formatter(mdates.ConciseDateFormatter(locator))
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
    return fig


def _png(fig) -> bytes:
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buffer.getvalue()


def pilot_count(session: Session, study: Study) -> int:
    """Pilot sessions of the study (the results and exports leave them out unless asked)."""
    return _count(session, select(func.count()).select_from(Participant).where(
        Participant.study_id == study.id, Participant.pilot.is_(True)))


def box_png(analysis, measure: str) -> bytes:
    from study.analysis.plots import box_strip_figure

    return _png(box_strip_figure(analysis.observations, measure, analysis.methods))


#: Points of a stroke drawn on a participant's page at most (every k-th, both ends kept):
#: the picture shows the guess's shape; the exports have every point.
DRAWN_POINTS = 120


@dataclass(frozen=True)
class DrawnStroke:
    goal: int | None
    end_s: float
    points: list


def drawn(stroke) -> DrawnStroke:
    """A stored stroke as the participant page draws it (thinned to DRAWN_POINTS)."""
    pts = stroke.points
    step = max(1, -(-len(pts) // DRAWN_POINTS))
    thinned = pts[::step]
    if thinned[-1:] != pts[-1:]:  # the stroke's end is where its guess was made: keep it
        thinned.append(pts[-1])
    return DrawnStroke(stroke.goal, stroke.end_s, thinned)
