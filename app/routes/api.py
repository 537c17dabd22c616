"""JSON API of the participant's page: strokes and view completion (idempotent)."""

from __future__ import annotations

import math

from fastapi import APIRouter, HTTPException, Request
from pydantic import BaseModel, Field, field_validator
from sqlalchemy.orm import Session

from app.deps import SessionDep, participant_of_item, view_of_cookie
from app.services import flow

router = APIRouter(prefix="/api", tags=["api"])


class StrokeIn(BaseModel):
    uuid: str = Field(pattern=r"^[0-9a-fA-F-]{16,64}$")
    #: [[x, y, video_time_s, wall_clock_ms], ...] in displayed pixels
    points: list[list[float]] = Field(min_length=1, max_length=5000)
    display: tuple[float, float]
    client_goal: int | None = Field(None, ge=0, le=50)
    client_time: str | None = Field(None, max_length=40)

    @field_validator("points")
    @classmethod
    def _points(cls, points: list[list[float]]) -> list[list[float]]:
        for p in points:
            if len(p) != 4 or not all(math.isfinite(v) for v in p):
                raise ValueError("each point is [x, y, video_time, wall_clock_ms] with finite numbers")
            if not (-1e4 < p[0] < 1e5 and -1e4 < p[1] < 1e5 and -1.0 <= p[2] < 1e4):
                raise ValueError("point outside the video")
        return points

    @field_validator("display")
    @classmethod
    def _display(cls, display: tuple[float, float]) -> tuple[float, float]:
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

    def store(session: Session) -> StrokeOut:
        view = view_of_cookie(cookies, session, key)
        try:
            goal, created = flow.add_stroke(session, view, stroke.uuid, stroke.points,
                                            stroke.display, stroke.client_goal, stroke.client_time)
        except flow.FlowError as exc:
            raise HTTPException(409, str(exc)) from exc
        return StrokeOut(uuid=stroke.uuid, goal=goal, created=created)

    return await request.app.state.writer.run(store)


class Done(BaseModel):
    ok: bool = True


@router.post("/views/{key}/complete", response_model=Done)
def complete(key: str, request: Request, session: SessionDep) -> Done:
    participant, _ = participant_of_item(request, session, key)
    try:
        flow.complete_view(session, participant, key)
    except flow.FlowError as exc:
        raise HTTPException(409, str(exc)) from exc
    return Done()


@router.get("/health", response_model=Done)
async def health() -> Done:
    """Trivial endpoint (load balancers; the server benchmark's baseline)."""
    return Done()
