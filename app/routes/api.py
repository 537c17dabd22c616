"""JSON API of the participant's page: strokes and view completion (idempotent)."""

from __future__ import annotations

import math

from fastapi import APIRouter, HTTPException, Request
from pydantic import BaseModel, ConfigDict, Field, field_validator
from sqlalchemy.orm import Session

from app.deps import UNKNOWN_VIEW, SessionDep, participant_of_item, tokens_match, view_of_cookie
from app.models import Study
from app.services import flow
from app.services.participants import simulation_token
from app.services.studies import clip_path
from app.statuses import ItemStatus, VideoFailure
from study.protocol import SIMULATION_HEADER

router = APIRouter(prefix="/api", tags=["api"])


#: A canonical UUID (8-4-4-4-12 hex digits); stored in lower case, so one id is one stroke.
UUID_PATTERN = r"^[0-9a-fA-F]{8}-[0-9a-fA-F]{4}-[0-9a-fA-F]{4}-[0-9a-fA-F]{4}-[0-9a-fA-F]{12}$"
#: Points per stroke the server takes; the page thins longer strokes before sending.
MAX_POINTS = 5000

#: Wall-clock bounds of a point (ms since 1970): 2001-09-09 to 2286-11-20.
WALL_CLOCK_MS = (1e12, 1e13)
#: How far one point's video time may lie before the previous one's (frame-time jitter).
TIME_SLACK_S = 0.1


class StrokeIn(BaseModel):
    """A stroke as the page sends it. Strict types: a number sent as a string, a float goal
    or a boolean coordinate is refused, not coerced. Checks that need the clip (times within
    its running time, a goal it has) are in flow.add_stroke."""

    model_config = ConfigDict(strict=True, extra="forbid")

    uuid: str = Field(pattern=UUID_PATTERN)
    #: [[x, y, video_time_s, wall_clock_ms], ...] in displayed pixels
    points: list[list[float]] = Field(min_length=1, max_length=MAX_POINTS)
    display: list[float] = Field(min_length=2, max_length=2)
    client_goal: int | None = Field(None, ge=0, le=50)
    client_time: str | None = Field(None, pattern=r"^[0-9T:.+Z-]{1,40}$")

    @field_validator("uuid")
    @classmethod
    def _lower(cls, uuid: str) -> str:
        return uuid.lower()

    @field_validator("points")
    @classmethod
    def _points(cls, points: list[list[float]]) -> list[list[float]]:
        for p in points:
            if len(p) != 4 or not all(math.isfinite(v) for v in p):
                raise ValueError("each point is [x, y, video_time, wall_clock_ms] with finite numbers")
            if not (-1e4 < p[0] < 1e5 and -1e4 < p[1] < 1e5):
                raise ValueError("point outside the video")
            if not WALL_CLOCK_MS[0] <= p[3] < WALL_CLOCK_MS[1]:
                raise ValueError("wall clock must be milliseconds since 1970 (years 2001-2286)")
        for a, b in zip(points, points[1:]):
            if b[2] < a[2] - TIME_SLACK_S or b[3] < a[3]:
                raise ValueError("a stroke's points go forward in time")
        return points

    @field_validator("display")
    @classmethod
    def _display(cls, display: list[float]) -> list[float]:
        if not all(math.isfinite(v) and 1 <= v <= 10000 for v in display):
            raise ValueError("display size must be the shown video's width and height in pixels")
        return display


class StrokeOut(BaseModel):
    uuid: str
    goal: int | None
    created: bool


@router.post("/views/{key}/strokes", response_model=StrokeOut)
async def post_stroke(key: str, stroke: StrokeIn, request: Request) -> StrokeOut:
    """Answered once the stroke is committed; stored on the app's writer thread (app.writer),
    batched with the strokes that arrive meanwhile."""
    cookies = dict(request.cookies)

    limits = request.app.state.settings.stroke_limits

    def store(session: Session) -> StrokeOut:
        view = view_of_cookie(cookies, session, key, lock=True)
        try:
            goal, created = flow.add_stroke(session, view, stroke.uuid, stroke.points,
                                            (stroke.display[0], stroke.display[1]),
                                            stroke.client_goal, stroke.client_time, limits)
        except flow.InvalidStroke as exc:
            raise HTTPException(422, str(exc)) from exc
        except flow.FlowError as exc:
            raise HTTPException(409, str(exc)) from exc
        return StrokeOut(uuid=stroke.uuid, goal=goal, created=created)

    return await request.app.state.writer.run(store)


class Done(BaseModel):
    ok: bool = True


@router.post("/views/{key}/playing", response_model=Done)
def playing(key: str, request: Request, session: SessionDep) -> Done:
    """The page's report that the view's video began to play (once; idempotent): where the
    server's clock of the view starts (flow.record_playing)."""
    participant, _ = participant_of_item(request, session, key)
    config = session.get_one(Study, participant.study_id).definition
    flow.record_playing(session, participant, key, config.clock_startup_s)
    return Done()


class ClipOut(BaseModel):
    clip: str


@router.get("/views/{key}/clip", response_model=ClipOut)
def clip_of_view(key: str, request: Request, session: SessionDep) -> ClipOut:
    """Which clip a simulated participant's current view plays: the bots' way to know what
    they watch (a person recognises the scene; a bot would otherwise have to recognise the
    bytes, and the server sends nothing that tells one clip from another). Only with the
    study's simulation token (app/services/participants.py), for a participant who enrolled
    with it; anyone else gets the answer an unknown view gets."""
    view = view_of_cookie(request.cookies, session, key)
    secret = request.app.state.settings.ensure_secret_key()
    if not (view.simulated and view.status == ItemStatus.STARTED and view.clip_id and
            tokens_match(request.headers.get(SIMULATION_HEADER, ""),
                         simulation_token(secret, view.study))):
        raise HTTPException(404, UNKNOWN_VIEW)
    return ClipOut(clip=view.clip_id)


@router.post("/views/{key}/complete", response_model=Done)
def complete(key: str, request: Request, session: SessionDep) -> Done:
    participant, _ = participant_of_item(request, session, key)
    config = session.get_one(Study, participant.study_id).definition
    try:
        flow.complete_view(session, participant, key, config.fast_completion)
    except flow.FlowError as exc:
        raise HTTPException(409, str(exc)) from exc
    return Done()


@router.post("/views/{key}/failed", response_model=Done)
def video_failed(key: str, request: Request, session: SessionDep) -> Done:
    """The page could not show the view's video: the participant goes on without it, and
    the view is marked (flow.pass_over_view) with whether the server had the file."""
    participant, item = participant_of_item(request, session, key)
    present = item.clip is not None and clip_path(request.app.state.settings.clips_dir,
                                                  item.clip).is_file()
    try:
        flow.pass_over_view(session, participant, key,
                            VideoFailure.PLAYER if present else VideoFailure.MISSING)
    except flow.FlowError as exc:
        raise HTTPException(409, str(exc)) from exc
    return Done()


@router.get("/health", response_model=Done)
async def health() -> Done:
    """Trivial endpoint (load balancers; the server benchmark's baseline)."""
    return Done()
