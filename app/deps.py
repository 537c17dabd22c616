"""Request dependencies: the database session and the current participant."""

from __future__ import annotations

from collections.abc import AsyncIterator, Mapping
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from sqlalchemy import Row, bindparam, select
from sqlalchemy.orm import Session, selectinload

from app.models import Participant, SessionItem, Study, StudyClip


async def get_session(request: Request) -> AsyncIterator[Session]:
    """The request's session. An async generator on purpose: its clean-up (closing the
    session, returning its connection) then runs on the event loop. A sync generator's
    clean-up needs a thread-pool thread, and with every thread busy waiting for a database
    connection that only this clean-up would free, the server deadlocked under load."""
    session = request.app.state.sessions()
    try:
        yield session
    finally:
        session.close()


SessionDep = Annotated[Session, Depends(get_session)]


def cookie_name(study_name: str) -> str:
    return f"legible_{study_name}"


def get_study(session: Session, name: str) -> Study:
    study = session.scalar(select(Study).where(Study.name == name))
    if study is None:
        raise HTTPException(404, "There is no study at this address.")
    return study


def participant_from_cookie(request: Request, session: Session, study: Study) -> Participant | None:
    token = request.cookies.get(cookie_name(study.name))
    if not token:
        return None
    return session.scalar(select(Participant).options(selectinload(Participant.items))
                          .where(Participant.token == token, Participant.study_id == study.id,
                                 Participant.status != "withdrawn"))


#: The look-up of a view key for the stroke and video paths, built once: building the
#: statement per request cost more than running it, and plain rows cost less than entities.
_VIEW_OF_KEY = (
    select(SessionItem.id, SessionItem.kind, SessionItem.participant_id, StudyClip.clip_set,
           StudyClip.file, StudyClip.width, StudyClip.height, StudyClip.goals_px,
           Participant.token, Study.name.label("study"))
    .join(Participant, Participant.id == SessionItem.participant_id)
    .join(Study, Study.id == Participant.study_id)
    .outerjoin(StudyClip, StudyClip.id == SessionItem.study_clip_id)
    .where(SessionItem.key == bindparam("key"), Participant.status != "withdrawn"))


def view_of_cookie(cookies: Mapping[str, str], session: Session, key: str) -> Row:
    """A view key's item and clip (`id, kind, participant_id, clip_set, file, width, height,
    goals_px`), checked against the request's cookies in one query. It takes the cookies,
    not the request, because the stroke path runs it on app.writer's thread."""
    view = session.connection().execute(_VIEW_OF_KEY, {"key": key}).first()
    if view is None:
        raise HTTPException(404, "unknown view")
    if cookies.get(cookie_name(view.study)) != view.token:
        raise HTTPException(403, "this view belongs to another session")
    return view


def participant_of_item(request: Request, session: Session, key: str) -> tuple[Participant, SessionItem]:
    """The participant owning a view key, who must also hold that participant's cookie."""
    item = session.scalar(select(SessionItem).where(SessionItem.key == key))
    if item is None:
        raise HTTPException(404, "unknown view")
    participant = session.scalar(select(Participant).options(selectinload(Participant.items))
                                 .where(Participant.id == item.participant_id))
    study = session.get(Study, participant.study_id)
    if request.cookies.get(cookie_name(study.name)) != participant.token:
        raise HTTPException(403, "this view belongs to another session")
    return participant, item
