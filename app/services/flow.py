"""A participant's way through their stored sequence, and storing what they do.

The position in the sequence lives in the database, so a reload, a second tab or a server
restart resumes at the same place. A clip item becomes `started` when its page is served.
Serving it again finds it started: the view was cut off (reload, crash, back button). A GET
changes nothing then (a link on another site can make a browser GET a page): the page
offers to watch the clip again from the start, and that POST (`replay_view`) shows it anew,
counting the replay; the reload after the study's `max_interruptions` ends the session
instead. So the end page, and its completion code, come only after every study clip has
been completed.

Time comes from the server: a view's clock starts when its video begins to play, as the page
reports it, held within the study's `clock_startup_s` after the video's first request
(app/services/clock.py); every stroke's claimed video times are checked against it on
arrival, and a completion needs that much time to have passed. Bots of `legible
simulate` (simulated participants) keep their own clock.

Every change of a participant's state first locks their row (`locked`): concurrent
requests of one participant then take turns, each seeing what the one before stored, so a
race answers with the first answer or a 409, never a unique-constraint error.

Strokes are stored idempotently by their client UUID and re-resolved here (the browser's
goal is only kept for comparison).
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

from sqlalchemy import Row, bindparam, func, select
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.orm import Session, selectinload

from app.models import LikertAnswer, Participant, SessionItem, Stroke, aware, now
from app.services.assignment import is_planned, plan_session
from app.services.clock import playing_for_s, stroke_clock
from app.statuses import ItemStatus, ParticipantStatus, SessionEnd, VideoFailure
from contracts.languages import N_
from study.protocol import StudyConfig, resolve_guess
from study.steps import step_kind

#: The tap threshold of a stored study definition that predates the setting: the default
#: its page is given too (StudyConfig), so page and server agree on what a tap is.
MIN_STROKE_PX: float = StudyConfig.model_fields["min_stroke_px"].default
#: How much sooner than the clip's running time a completion may come (the server's two
#: timestamps bracket the video's start and its last frame).
COMPLETION_SLACK_S = 0.25

#: The stroke path's statements, built once: building a Core statement per request cost more
#: than running it (benchmarks/server_load.py); SQLAlchemy caches their compiled form.
_INSERT_STROKE = {
    name: make(Stroke).on_conflict_do_nothing(index_elements=["uuid"]).returning(Stroke.id)
    for name, make in (("sqlite", sqlite_insert), ("postgresql", pg_insert))}


class FlowError(ValueError):
    """A request that does not fit the participant's place in the study (a 409)."""


class TooMuch(FlowError):
    """A stroke past a cap of its view or its participant (StrokeLimits)."""


class AlreadyAnswered(FlowError):
    """An answer to what is final already: a completed view, a submitted questionnaire."""


class InvalidStroke(FlowError):
    """A stroke that cannot have been drawn on this clip (a 422: sending it again is no use)."""


#: Video time a point may carry beyond the clip's running time (the last frame's time and
#: the file's duration differ by a frame or so). None before 0: a video's time starts there.
VIDEO_TIME_MARGIN_S = 1.0


def check_stroke(view, points: list[list[float]], client_goal: int | None) -> None:
    """What only the clip can tell: every point's video time within its running time, a
    client goal the clip has."""
    end = view.video_s + VIDEO_TIME_MARGIN_S
    if any(not 0.0 <= p[2] <= end for p in points):
        raise InvalidStroke(f"video times must lie within the clip (0 to {end:.1f} s)")
    if client_goal is not None and client_goal >= len(view.goals_px):
        raise InvalidStroke(f"this clip has {len(view.goals_px)} goals (0-{len(view.goals_px) - 1})")


def record_playing(session: Session, participant: Participant, key: str,
                   startup_s: float) -> None:
    """The page says the view's video began to play: kept once, as the server's time of
    the report held within [first request, first request + `startup_s`]. A page cannot
    date the start later than that (so back-date its strokes by more), nor before the
    first request. Commits."""
    participant = locked(session, participant)
    item = item_of(participant, key)
    if item.status == ItemStatus.STARTED and item.video_at is not None \
            and item.playing_at is None:
        first = aware(item.video_at)
        item.playing_at = min(max(now(), first), first + dt.timedelta(seconds=startup_s))
    session.commit()


def stroke_span(points: list[list[float]]) -> float:
    """The larger side of the stroke's bounding box, in the pixels it was drawn in."""
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    return max(max(xs) - min(xs), max(ys) - min(ys))


@dataclass(frozen=True)
class Step:
    item: SessionItem | None  # None: the session is over (finished, or ended: `ended`)
    clip_number: int  # 1-based among the measured clips (0 for practice / likert)
    clip_total: int
    #: Its block (1-based, 0 for the practice), the session's blocks, and the clip's place
    #: among its block's clips (the page says "block 1 of 3 · clip 2 of 5").
    block: int = 0
    blocks: int = 0
    block_number: int = 0
    block_total: int = 0
    #: The item is a study clip whose showing was cut off (the page is asked for again):
    #: the participant is offered to watch it again from the start (`replay_view`).
    cut_off: bool = False
    #: Why the session ended early (SessionEnd), or None.
    ended: str | None = None


def touch(participant: Participant) -> None:
    participant.last_seen_at = now()


def locked(session: Session, participant: Participant) -> Participant:
    """The participant read afresh with their items, their row locked until the
    transaction ends (PostgreSQL: SELECT ... FOR UPDATE; SQLite's transactions take the
    database's write lock at BEGIN, app/db.py). What the request's dependency loaded came
    from an earlier transaction: deciding on it let two concurrent requests both plan the
    blocks or both store one questionnaire."""
    return session.scalars(select(Participant).where(Participant.id == participant.id)
                           .options(selectinload(Participant.items))
                           .with_for_update(of=Participant)
                           .execution_options(populate_existing=True)).one()


def _step(participant: Participant, cut_off: bool = False) -> Step:
    items = participant.items
    if participant.ended is not None:
        return Step(None, 0, 0, ended=participant.ended)
    if participant.position >= len(items):
        return Step(None, 0, 0)
    clips = [i for i in items if step_kind(i.kind).measured]
    item = items[participant.position]
    if not step_kind(item.kind).measured:
        return Step(item, 0, len(clips), cut_off=cut_off)
    in_block = [i for i in clips if i.block == item.block]
    return Step(item, clips.index(item) + 1, len(clips), cut_off=cut_off, block=item.block,
                blocks=len({i.block for i in clips}), block_number=in_block.index(item) + 1,
                block_total=len(in_block))


def current_step(session: Session, participant: Participant) -> Step:
    """The item to show now (commits): a pending view becomes started, a practice view
    cut off is shown again from the start (it measures nothing), a study view cut off is
    left as it is for the participant to replay (`Step.cut_off`); the blocks are planned
    when the practice is done. At the end, the session is completed only if every study
    clip was (a session of an earlier version may have skipped some)."""
    participant = locked(session, participant)
    items = participant.items
    touch(participant)
    cut_off = False
    if participant.ended is None:
        if participant.position >= len(items) and not is_planned(participant):
            plan_session(session, participant)
        if participant.position < len(items):
            item = items[participant.position]
            kind = step_kind(item.kind)
            if kind.view and item.status == ItemStatus.STARTED:
                if kind.measured:
                    cut_off = True
                else:  # measures nothing: shown again from the start
                    item.started_at, item.video_at, item.playing_at = now(), None, None
            elif kind.view and item.status == ItemStatus.PENDING:
                item.status = ItemStatus.STARTED
                item.started_at = now()
            if participant.status == ParticipantStatus.CONSENTED:
                participant.status = ParticipantStatus.IN_PROGRESS
        elif participant.status != ParticipantStatus.COMPLETED:
            if all(i.status == ItemStatus.COMPLETED for i in items
                   if step_kind(i.kind).measured):
                participant.status = ParticipantStatus.COMPLETED
                participant.completed_at = now()
            else:
                participant.ended = SessionEnd.INTERRUPTED
    session.commit()
    return _step(participant, cut_off)


def interruptions(participant: Participant) -> int:
    """How often reloads cut the participant's study clips off so far."""
    return sum(i.replays for i in participant.items if step_kind(i.kind).measured)


def replay_view(session: Session, participant: Participant, key: str, showing: int,
                config: StudyConfig) -> Step:
    """Show the current study view, cut off by a reload, again from the start; past the
    study's `max_interruptions` the session ends instead (SessionEnd.INTERRUPTED), the
    view `interrupted`. `showing` is the replay count the page was made for: a second
    press of the same button (or a second tab) replays nothing more. Commits."""
    participant = locked(session, participant)
    item = item_of(participant, key)
    current = (participant.items[participant.position]
               if participant.position < len(participant.items) else None)
    if (participant.ended is not None or item is not current or not step_kind(item.kind).measured
            or item.status != ItemStatus.STARTED or showing != item.replays):
        session.commit()
        return _step(participant)
    touch(participant)
    if interruptions(participant) >= config.max_interruptions:
        item.status = ItemStatus.INTERRUPTED
        item.completed_at = now()
        participant.ended = SessionEnd.INTERRUPTED
    else:
        item.replays += 1  # pending again: the next step page shows it as new
        item.status, item.started_at = ItemStatus.PENDING, None
        item.video_at = item.playing_at = None
    session.commit()
    return _step(participant)


def item_of(participant: Participant, key: str) -> SessionItem:
    for item in participant.items:
        if item.key == key:
            return item
    raise LookupError(N_("no such view in this session"))


@dataclass(frozen=True)
class StrokeLimits:
    """What one view and one participant may store (Settings sets them): a participant
    draws a few strokes per clip, so the caps sit far above that and far below what a
    script could send (400 strokes of 5,000 points grew a database by 142 MB in 24 s)."""

    interrupted_grace_s: float = 60.0
    view_strokes: int = 60
    view_points: int = 30_000
    participant_strokes: int = 1_500
    participant_points: int = 300_000


_VIEW_TOTALS = select(func.count(Stroke.id), func.coalesce(func.sum(Stroke.n_points), 0)) \
    .where(Stroke.item_id == bindparam("item"))
_PARTICIPANT_TOTALS = (
    select(func.count(Stroke.id), func.coalesce(func.sum(Stroke.n_points), 0))
    .join(SessionItem, SessionItem.id == Stroke.item_id)
    .where(SessionItem.participant_id == bindparam("pid")))


def _check_caps(session: Session, view: Row, n_points: int, limits: StrokeLimits) -> None:
    """Refuse a stroke that would take its view or its participant past a cap."""
    connection = session.connection()
    strokes, points = connection.execute(_VIEW_TOTALS, {"item": view.id}).one()
    if strokes >= limits.view_strokes or points + n_points > limits.view_points:
        raise TooMuch(f"this video already holds as many strokes as it can take "
                      f"({limits.view_strokes} strokes, {limits.view_points:,} points); your "
                      "earlier ones are kept")
    strokes, points = connection.execute(_PARTICIPANT_TOTALS,
                                         {"pid": view.participant_id}).one()
    if strokes >= limits.participant_strokes or points + n_points > limits.participant_points:
        raise TooMuch(N_("this session already holds as many strokes as a session can take; "
                      "your earlier ones are kept. Please contact the researcher"))


def _closed(view: Row, interrupted_grace_s: float) -> bool:
    """Whether a view takes no new strokes: completed, or interrupted (the session moved on
    past it) longer ago than the grace in which the page's queued strokes still arrive."""
    if view.status == ItemStatus.COMPLETED:
        return True
    if view.status != ItemStatus.INTERRUPTED or view.completed_at is None:
        return False
    return (now() - aware(view.completed_at)).total_seconds() > interrupted_grace_s


def add_stroke(session: Session, view: Row, uuid: str, points: list[list[float]],
               display: tuple[float, float], client_goal: int | None,
               client_time: str | None, limits: StrokeLimits = StrokeLimits()
               ) -> tuple[int | None, bool]:
    """Store a stroke once; returns (resolved goal, created). Points arrive in displayed
    pixels. The hot path of the server: one INSERT ... ON CONFLICT DO NOTHING, so a retry or
    a double send (also through another worker) never makes a second row. `view` is
    app.deps.view_of_cookie's row, read after the participant was marked seen and their row
    locked (`lock=True`), so that a completion committed meanwhile is seen here and no
    stroke lands after it. The caller commits (app.writer batches many strokes per
    transaction)."""
    if not step_kind(view.kind).view:
        raise FlowError(N_("strokes belong to clip views"))
    if _closed(view, limits.interrupted_grace_s):
        # A completed view's guess is final: only a retry of a stroke it already holds is
        # answered (an interrupted view takes the strokes its page had queued for
        # `limits.interrupted_grace_s`, then nothing: the session has moved on).
        stored = session.execute(select(Stroke.item_id, Stroke.goal)
                                 .where(Stroke.uuid == uuid)).first()
        if stored is None or stored.item_id != view.id:
            raise AlreadyAnswered(N_("this video is finished; its guess can no longer change"))
        return stored.goal, False
    check_stroke(view, points, client_goal)
    if session.execute(select(Stroke.id).where(Stroke.uuid == uuid)).first() is None:
        _check_caps(session, view, len(points), limits)  # a retry of a stored one passes
    sx, sy = view.width / display[0], view.height / display[1]
    video_points = [[p[0] * sx, p[1] * sy, p[2], p[3]] for p in points]
    goal = None  # a tap names no goal: idle time would measure reflexes
    if stroke_span(points) >= view.config.get("min_stroke_px", MIN_STROKE_PX):
        goal = resolve_guess([p[:2] for p in video_points], view.goals_px)
    clock, lag = stroke_clock(view, points)
    connection = session.connection()
    result = connection.execute(_INSERT_STROKE[connection.dialect.name], {
        "uuid": uuid, "item_id": view.id, "points": video_points, "n_points": len(points),
        "start_s": float(points[0][2]),
        "end_s": float(points[-1][2]), "display_w": display[0], "display_h": display[1],
        "goal": goal, "client_goal": client_goal,
        "client_time": client_time, "server_time": now(), "clock": clock,
        "server_lag_s": None if lag is None else round(lag, 3)})
    created = result.first() is not None  # no row back: the UUID was stored already
    if not created:
        existing = session.execute(select(Stroke.item_id, Stroke.goal)
                                   .where(Stroke.uuid == uuid)).one()
        if existing.item_id != view.id:  # the same words whoever's view it is
            raise FlowError(N_("this stroke id is taken; send the stroke under a new one"))
        goal = existing.goal
    return goal, created


def has_guess(session: Session, item: SessionItem) -> bool:
    return bool(session.scalar(select(func.count(Stroke.id))
                               .where(Stroke.item_id == item.id, Stroke.goal.is_not(None))))




def complete_view(session: Session, participant: Participant, key: str,
                  fast_completion: str = "refuse") -> None:
    """Finish the current view (idempotent) and move on.

    A completion sooner after the video began to play (`playing_for_s`) than the clip runs
    cannot follow a watched clip: `fast_completion` "refuse" answers it with a FlowError, "flag" keeps
    the view and marks it `too_fast` (the dashboard lists such views, the analysis leaves
    them out as "unwatched"). A simulated participant's clock is its own."""
    participant = locked(session, participant)
    item = _current_view(participant, key)
    if item is None:
        return
    if not has_guess(session, item):
        raise FlowError(N_("draw your guess on the video first"))
    assert item.clip is not None, "a view has its clip"
    watched = playing_for_s(item.video_at, item.playing_at) or 0.0  # never requested: 0
    if not participant.simulated and watched < item.clip.video_s - COMPLETION_SLACK_S:
        if fast_completion == "refuse":
            raise FlowError(N_("please watch the video to its end first"))
        item.too_fast = True
    _finish_view(session, participant, item)


def _current_view(participant: Participant, key: str) -> SessionItem | None:
    """The view `key` if it is the participant's current one; None if it is finished
    already (finishing is idempotent); a FlowError for any other item."""
    item = item_of(participant, key)
    if item.status in (ItemStatus.COMPLETED, ItemStatus.INTERRUPTED):
        return None
    if not step_kind(item.kind).view:
        raise FlowError(N_("only clip views are completed this way"))
    items = participant.items
    if participant.position >= len(items) or items[participant.position] is not item:
        raise FlowError(N_("this is not the current view"))
    return item


def _finish_view(session: Session, participant: Participant, item: SessionItem) -> None:
    item.status = ItemStatus.COMPLETED
    item.completed_at = now()
    participant.position += 1
    touch(participant)
    session.commit()


def pass_over_view(session: Session, participant: Participant, key: str,
                   reason: VideoFailure) -> None:
    """Finish the current view without its video (idempotent): the page could not show it
    (`reason`). The participant goes on; the view is kept, marked `video_failed`, and the
    analysis leaves it out as unwatched, whatever was drawn on it. Commits."""
    participant = locked(session, participant)
    item = _current_view(participant, key)
    if item is None:
        return
    item.video_failed = reason
    _finish_view(session, participant, item)


def attention_answers(session: Session, participant: Participant,
                      config: StudyConfig) -> dict[int, int]:
    """The participant's stored answers to attention checks (question → value)."""
    items = [it.id for it in participant.items if step_kind(it.kind).questionnaire]
    return {a.question: a.value for a in session.scalars(
        select(LikertAnswer).where(LikertAnswer.item_id.in_(items),
                                   LikertAnswer.question > config.likert_count))}


def answer_likert(session: Session, participant: Participant, key: str,
                  answers: dict[int, int], config: StudyConfig) -> None:
    """Store a block's answers (every question of the study's questionnaire, each on its
    1..N scale) and move on; a submitted block is final."""
    participant = locked(session, participant)
    item = item_of(participant, key)
    if not step_kind(item.kind).questionnaire:
        raise FlowError(N_("these answers belong to a questionnaire"))
    if item.status == ItemStatus.COMPLETED:
        raise AlreadyAnswered(N_("you answered these questions already; your answers are kept"))
    points = config.likert_points
    rows = [q for q, _ in config.questionnaire(item.block)]
    if sorted(answers) != sorted(rows) or not all(1 <= v <= points for v in answers.values()):
        raise FlowError(f"answer all {len(rows)} questions on the 1-{points} scale")
    for question, value in answers.items():
        session.add(LikertAnswer(item_id=item.id, question=question, value=value))
    if config.attention_checks:
        participant.failed_attention = config.fails_attention(
            attention_answers(session, participant, config) | answers)
    item.status = ItemStatus.COMPLETED
    item.completed_at = now()
    if participant.items[participant.position] is item:
        participant.position += 1
    touch(participant)
    session.commit()
