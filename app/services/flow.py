"""A participant's way through their stored sequence, and storing what they do.

The position in the sequence lives in the database, so a reload, a second tab or a server
restart resumes at the same place. A clip item becomes `started` when its page is served;
serving it again finds it started, so the view was interrupted (reload, crash, back button):
it is kept, flagged `interrupted`, and the participant goes on with the next item.

Strokes are stored idempotently by their client UUID and re-resolved here (the browser's
goal is only kept for comparison). Strokes are accepted for any of the participant's views,
also late (an interrupted view's queued strokes still arrive and are kept).
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import Row, bindparam, func, select, update
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.orm import Session

from app.models import LikertAnswer, Participant, SessionItem, Stroke, aware, now
from app.services.assignment import is_planned, plan_session
from app.statuses import ItemStatus, ParticipantStatus
from contracts.languages import N_
from study.protocol import VIEW_KINDS, ItemKind, StudyConfig, resolve_guess

#: The tap threshold of a stored study definition that predates the setting: the default
#: its page is given too (StudyConfig), so page and server agree on what a tap is.
MIN_STROKE_PX: float = StudyConfig.model_fields["min_stroke_px"].default
#: How much sooner than the clip's running time a completion may come (the server's two
#: timestamps bracket the page's load and the video's last frame).
COMPLETION_SLACK_S = 0.25

#: The stroke path's statements, built once: building a Core statement per request cost more
#: than running it (benchmarks/server_load.py); SQLAlchemy caches their compiled form.
_INSERT_STROKE = {
    name: make(Stroke).on_conflict_do_nothing(index_elements=["uuid"]).returning(Stroke.id)
    for name, make in (("sqlite", sqlite_insert), ("postgresql", pg_insert))}
_TOUCH = (update(Participant).where(Participant.id == bindparam("pid"))
          .values(last_seen_at=bindparam("seen")))


class FlowError(ValueError):
    """A request that does not fit the participant's place in the study (a 409)."""


class TooMuch(FlowError):
    """A stroke past a cap of its view or its participant (StrokeLimits)."""


class AlreadyAnswered(FlowError):
    """An answer to what is final already: a completed view, a submitted questionnaire."""


class InvalidStroke(FlowError):
    """A stroke that cannot have been drawn on this clip (a 422: sending it again is no use)."""


#: Video times a point may carry beyond [0, running time] (the page's clock and the last
#: frame's time differ by a frame or so; −1 is before the first frame is decoded).
VIDEO_TIME_MARGIN_S = 1.0


def check_stroke(view, points: list[list[float]], client_goal: int | None) -> None:
    """What only the clip can tell: every point's video time within its running time, a
    client goal the clip has."""
    end = view.video_s + VIDEO_TIME_MARGIN_S
    if any(not -VIDEO_TIME_MARGIN_S <= p[2] <= end for p in points):
        raise InvalidStroke(f"video times must lie within the clip (-1 to {end:.1f} s)")
    if client_goal is not None and client_goal >= len(view.goals_px):
        raise InvalidStroke(f"this clip has {len(view.goals_px)} goals (0-{len(view.goals_px) - 1})")


def stroke_span(points: list[list[float]]) -> float:
    """The larger side of the stroke's bounding box, in the pixels it was drawn in."""
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    return max(max(xs) - min(xs), max(ys) - min(ys))


@dataclass(frozen=True)
class Step:
    item: SessionItem | None  # None: the study is finished
    clip_number: int  # 1-based among non-practice clips (0 for practice / likert)
    clip_total: int


def touch(participant: Participant) -> None:
    participant.last_seen_at = now()


def current_step(session: Session, participant: Participant) -> Step:
    """The item to show now; flags an interrupted study view and moves past it (a practice
    view is shown again), and plans the blocks when the practice is done (commits)."""
    items = participant.items
    touch(participant)
    while True:
        if participant.position >= len(items) and not is_planned(participant):
            plan_session(session, participant)
        if participant.position >= len(items):
            break
        item = items[participant.position]
        if item.kind == ItemKind.PRACTICE and item.status == ItemStatus.STARTED:
            # a reload during the practice shows it again from the start: it measures
            # nothing, and skipping it would leave the participant unpractised
            item.started_at = now()
            break
        if item.kind in VIEW_KINDS and item.status == ItemStatus.STARTED:
            item.status = ItemStatus.INTERRUPTED
            item.completed_at = now()
            participant.position += 1
            continue
        if item.kind in VIEW_KINDS and item.status == ItemStatus.PENDING:
            item.status = ItemStatus.STARTED
            item.started_at = now()
        if participant.status == ParticipantStatus.CONSENTED:
            participant.status = ParticipantStatus.IN_PROGRESS
        break
    if participant.position >= len(items) and participant.status != ParticipantStatus.COMPLETED:
        participant.status = ParticipantStatus.COMPLETED
        participant.completed_at = now()
    session.commit()
    if participant.position >= len(items):
        return Step(None, 0, 0)
    clips = [i for i in items if i.kind == ItemKind.CLIP]
    item = items[participant.position]
    number = clips.index(item) + 1 if item.kind == ItemKind.CLIP else 0
    return Step(item, number, len(clips))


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
    app.deps.view_of_cookie's row. The caller commits (app.writer batches many strokes per
    transaction)."""
    if view.kind not in VIEW_KINDS:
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
    connection = session.connection()
    result = connection.execute(_INSERT_STROKE[connection.dialect.name], {
        "uuid": uuid, "item_id": view.id, "points": video_points, "n_points": len(points),
        "start_s": float(points[0][2]),
        "end_s": float(points[-1][2]), "display_w": display[0], "display_h": display[1],
        "goal": goal, "client_goal": client_goal,
        "client_time": client_time, "server_time": now()})
    created = result.first() is not None  # no row back: the UUID was stored already
    if not created:
        existing = session.execute(select(Stroke.item_id, Stroke.goal)
                                   .where(Stroke.uuid == uuid)).one()
        if existing.item_id != view.id:  # the same words whoever's view it is
            raise FlowError(N_("this stroke id is taken; send the stroke under a new one"))
        goal = existing.goal
    connection.execute(_TOUCH, {"pid": view.participant_id, "seen": now()})
    return goal, created


def has_guess(session: Session, item: SessionItem) -> bool:
    return bool(session.scalar(select(func.count(Stroke.id))
                               .where(Stroke.item_id == item.id, Stroke.goal.is_not(None))))


def complete_view(session: Session, participant: Participant, key: str,
                  fast_completion: str = "refuse") -> None:
    """Finish the current view (idempotent) and move on.

    A completion sooner after the page was served than the clip runs cannot follow a
    watched clip: `fast_completion` "refuse" answers it with a FlowError, "flag" keeps the
    view and marks it `too_fast` (the dashboard lists such views)."""
    item = item_of(participant, key)
    if item.status in (ItemStatus.COMPLETED, ItemStatus.INTERRUPTED):
        return
    if item.kind not in VIEW_KINDS:
        raise FlowError(N_("only clip views are completed this way"))
    items = participant.items
    current = items[participant.position] if participant.position < len(items) else None
    if current is not item:
        raise FlowError(N_("this is not the current view"))
    if not has_guess(session, item):
        raise FlowError(N_("draw your guess on the video first"))
    assert item.clip is not None and item.started_at is not None, "a started view has its clip"
    watched = (now() - aware(item.started_at)).total_seconds()
    if watched < item.clip.video_s - COMPLETION_SLACK_S:
        if fast_completion == "refuse":
            raise FlowError(N_("please watch the video to its end first"))
        item.too_fast = True
    item.status = ItemStatus.COMPLETED
    item.completed_at = now()
    participant.position += 1
    touch(participant)
    session.commit()


def attention_answers(session: Session, participant: Participant,
                      config: StudyConfig) -> dict[int, int]:
    """The participant's stored answers to attention checks (question → value)."""
    items = [it.id for it in participant.items if it.kind == ItemKind.LIKERT]
    return {a.question: a.value for a in session.scalars(
        select(LikertAnswer).where(LikertAnswer.item_id.in_(items),
                                   LikertAnswer.question > config.likert_count))}


def answer_likert(session: Session, participant: Participant, key: str,
                  answers: dict[int, int], config: StudyConfig) -> None:
    """Store a block's answers (every question of the study's questionnaire, each on its
    1..N scale) and move on; a submitted block is final."""
    item = item_of(participant, key)
    if item.kind != ItemKind.LIKERT:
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
