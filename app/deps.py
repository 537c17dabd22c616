"""Request dependencies: the database session and the current participant."""

from __future__ import annotations

from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from sqlalchemy import select
from sqlalchemy.orm import Session, joinedload, selectinload

from app.models import Participant, SessionItem, Study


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


def item_of_cookie(request: Request, session: Session, key: str) -> SessionItem:
    """A view key's item, checked against the cookie in one query (the stroke hot path)."""
    row = session.execute(
        select(SessionItem, Participant.token, Study.name)
        .join(Participant, Participant.id == SessionItem.participant_id)
        .join(Study, Study.id == Participant.study_id)
        .options(joinedload(SessionItem.clip))  # one query: the hot path
        .where(SessionItem.key == key, Participant.status != "withdrawn")).first()
    if row is None:
        raise HTTPException(404, "unknown view")
    item, token, study_name = row
    if request.cookies.get(cookie_name(study_name)) != token:
        raise HTTPException(403, "this view belongs to another session")
    return item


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
