"""Request dependencies, as in the FastAPI full-stack template's `api/deps.py`: the
database session, the posted form, the study of the path, the current participant (with the
study's parsed config) and the current admin (with the CSRF check of state-changing forms).

A dependency that must send the browser elsewhere raises `Redirect`; the app answers it with
a 303 See Other (main.py).
"""

from __future__ import annotations

import datetime as dt
import secrets
from collections.abc import AsyncIterator, Mapping
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from sqlalchemy import Row, bindparam, select, update
from sqlalchemy.orm import Session, selectinload

from app.cookies import ADMIN_COOKIE, participant_cookie
from app.models import AdminSession, Participant, SessionItem, Study, StudyClip, aware, now
from app.services import accounts
from app.services.participants import token_of
from app.services.studies import find_study
from app.statuses import StudyStatus
from contracts.languages import N_, SOURCE_LANGUAGE
from study.protocol import StudyConfig


async def get_session(request: Request) -> AsyncIterator[Session]:
    """The request's session. An async generator on purpose: its clean-up (closing the
    session, returning its connection) then runs on the event loop. A sync generator's
    clean-up needs a thread-pool thread, and with every thread busy waiting for a database
    connection that only this clean-up would free, the server deadlocked under load."""
    read_only = getattr(request.state, "read_only", False)
    session = (request.app.state.read_sessions if read_only else request.app.state.sessions)()
    try:
        yield session
    finally:
        session.close()


SessionDep = Annotated[Session, Depends(get_session)]


async def reads_only(request: Request) -> None:
    """A router's dependency (the dashboard's): its GET and HEAD requests get a read-only
    session (app/db.py `read_session_factory`), for the request and every dependency in it.
    A router's own dependencies are solved before its routes' parameters, so this runs
    before `get_session`; async, so it costs no thread hop. A dashboard page that reads for
    a second then holds up no participant's write; one that tried to write would fail in
    the tests."""
    if request.method in ("GET", "HEAD"):
        request.state.read_only = True


def get_study(session: Session, name: str) -> Study:
    """The study called `name`, or the participant's 404."""
    study = find_study(session, name)
    if study is None:
        raise HTTPException(404, N_("There is no study at this address."))
    return study


def participant_from_cookie(request: Request, session: Session, study: Study) -> Participant | None:
    cookie = request.cookies.get(participant_cookie(study.name))
    if not cookie:
        return None
    return session.scalar(select(Participant).options(selectinload(Participant.items))
                          .where(Participant.token_hash == accounts.hash_token(token_of(cookie)),
                                 Participant.study_id == study.id))


SESSION_OVER = N_("This session is over: the study has closed, or it was begun too long "
                  "ago. Your answers are saved. If you have questions, contact the "
                  "researcher.")


def session_over(created_at: dt.datetime, study_status: str, study_config: dict) -> bool:
    """Whether a participant's cookie no longer opens their session: the study is closed,
    or they agreed longer ago than the study's `session_hours` (read from the stored
    definition, as the stroke path has it)."""
    hours = study_config.get("session_hours", StudyConfig.model_fields["session_hours"].default)
    return study_status == StudyStatus.CLOSED or \
        now() - aware(created_at) > dt.timedelta(hours=hours)


def client_address(request: Request) -> str:
    """The client's address as the rate limits count it (the connection's, or the
    forwarded one where `legible serve` trusts the proxy)."""
    return request.client.host if request.client else "unknown"


class Redirect(Exception):
    """Go to `url` instead (303 See Other): raised where a dependency, not a route, knows."""

    def __init__(self, url: str):
        super().__init__(url)
        self.url = url


async def form_fields(request: Request) -> dict[str, str]:
    """The posted form, parsed on the event loop so that the (blocking, database-using)
    handlers can run as plain functions in the thread pool. An async handler that waited on
    the database would block the event loop, and with it the request holding SQLite's write
    lock."""
    form = await request.form()
    fields = {k: str(v)[:500] for k, v in form.items()}
    if any("\x00" in k or "\x00" in v for k, v in fields.items()):
        raise HTTPException(400, N_("The form holds a character that is not allowed (NUL)."))
    return fields


FormDep = Annotated[dict[str, str], Depends(form_fields)]

#: The longest value a long form (the dashboard's study definition) may hold per field.
LONG_FIELD_CHARS = 20_000


async def long_form_fields(request: Request) -> dict[str, str]:
    """A form whose texts may be long (consent text, a pasted TOML definition): refused
    whole, with a message, where a value is too long, never cut."""
    form = await request.form()
    fields = {k: str(v) for k, v in form.items()}
    if any("\x00" in k or "\x00" in v for k, v in fields.items()):
        raise HTTPException(400, N_("The form holds a character that is not allowed (NUL)."))
    if any(len(v) > LONG_FIELD_CHARS for v in fields.values()):
        raise HTTPException(413, f"A field is longer than {LONG_FIELD_CHARS} characters.")
    return fields


LongFormDep = Annotated[dict[str, str], Depends(long_form_fields)]


def end_read(session: Session) -> None:
    """End a dependency's (read-only) transaction before the request moves to another
    thread: FastAPI runs each sync dependency and the handler in a thread of their own, and
    a transaction left open across that hop held SQLite's write lock (BEGIN IMMEDIATE, see
    app/db.py) while the request waited for a thread, so a burst that took every thread
    stalled every writer behind it. Loaded objects stay usable (expire_on_commit=False)."""
    session.commit()


def study_of_path(request: Request, study_name: str, session: SessionDep) -> Study:
    """The study named in the path (/s/{study_name}, /admin/studies/{study_name}), or 404.
    Its pages are in its language (app/i18n.py)."""
    study = get_study(session, study_name)
    end_read(session)
    # the stored definition was validated when the study was made: its language is read
    # from it as stored (a participant request parses the definition once, in config_of)
    request.state.language = study.config.get("language", SOURCE_LANGUAGE)
    return study


StudyDep = Annotated[Study, Depends(study_of_path)]


def config_of(study: StudyDep) -> StudyConfig:
    return study.definition


StudyConfigDep = Annotated[StudyConfig, Depends(config_of)]


@dataclass(frozen=True)
class CurrentParticipant:
    """Who is asking, in which study, under which definition."""

    study: Study
    config: StudyConfig
    participant: Participant


def enrolled(request: Request, session: SessionDep, study: StudyDep,
             config: StudyConfigDep) -> CurrentParticipant:
    """The participant whose cookie the request carries; without one, back to the welcome."""
    participant = participant_from_cookie(request, session, study)
    end_read(session)
    if participant is None:
        raise Redirect(f"/s/{study.name}")
    if session_over(participant.created_at, study.status, study.config):
        raise HTTPException(410, SESSION_OVER)
    request.state.pilot = participant.pilot  # every page of a pilot session says so
    return CurrentParticipant(study, config, participant)


EnrolledDep = Annotated[CurrentParticipant, Depends(enrolled)]


def with_demographics(current: EnrolledDep) -> CurrentParticipant:
    """An enrolled participant, sent to the demographics form until it is answered."""
    if current.participant.demographics is None:
        raise Redirect(f"/s/{current.study.name}/demographics")
    return current


ParticipantDep = Annotated[CurrentParticipant, Depends(with_demographics)]


# -- admins -----------------------------------------------------------------------------------


class LoginRequired(Exception):
    """Raised by `require_admin`; the app turns it into a redirect or a 401."""


def require_admin(request: Request, session: SessionDep) -> AdminSession:
    row = accounts.session_of(session, request.cookies.get(ADMIN_COOKIE))
    end_read(session)
    if row is None:
        raise LoginRequired()
    request.state.admin = row
    return row


AdminDep = Annotated[AdminSession, Depends(require_admin)]


def tokens_match(given: str, expected: str) -> bool:
    """Constant-time comparison that also takes tokens with non-ASCII characters (a
    forged form field must get a 403, not a TypeError)."""
    return secrets.compare_digest(given.encode(), expected.encode())


def _checked(admin: AdminSession, form: dict[str, str]) -> AdminSession:
    """The one CSRF check of the dashboard: the form's token is the admin session's."""
    if not tokens_match(form.get("csrf", ""), admin.csrf_token):
        raise HTTPException(403, "the form is missing its security token; reload the page "
                                 "and try again")
    return admin


def require_csrf(admin: AdminDep, form: FormDep) -> AdminSession:
    return _checked(admin, form)


def require_csrf_long(admin: AdminDep, form: LongFormDep) -> AdminSession:
    """The same check for the forms with long fields (a study's definition)."""
    return _checked(admin, form)


CsrfDep = Annotated[AdminSession, Depends(require_csrf)]
LongCsrfDep = Annotated[AdminSession, Depends(require_csrf_long)]


#: The look-up of a view key for the stroke and video paths, built once: building the
#: statement per request cost more than running it, and plain rows cost less than entities.
_VIEW_OF_KEY = (
    select(SessionItem.id, SessionItem.kind, SessionItem.status, SessionItem.participant_id,
           SessionItem.started_at, SessionItem.completed_at, SessionItem.video_at,
           SessionItem.playing_at,
           StudyClip.clip_set, StudyClip.file, StudyClip.clip_id,
           StudyClip.width, StudyClip.height, StudyClip.goals_px, StudyClip.video_s,
           Participant.token_hash, Participant.simulated, Participant.created_at,
           Study.name.label("study"), Study.status.label("study_status"),
           Study.config.label("config"))
    .join(Participant, Participant.id == SessionItem.participant_id)
    .join(Study, Study.id == Participant.study_id)
    .outerjoin(StudyClip, StudyClip.id == SessionItem.study_clip_id)
    .where(SessionItem.key == bindparam("key")))
#: The stroke writer's lock on the participant of a view key: it marks them seen, and an
#: UPDATE holds the row's lock until the transaction ends (PostgreSQL; SQLite's write
#: transactions hold the whole database). Every change of a participant's views is made
#: under that lock (app/services/flow.py `locked`), so a completion committed meanwhile is
#: waited for and seen by the look-up that follows. (Locking the view's row instead took
#: the two locks in the opposite order to a completion's, and they deadlocked; taking the
#: lock with the touch the stroke path makes anyway saves a SELECT ... FOR UPDATE.)
_TOUCH_PARTICIPANT_OF_KEY = (
    update(Participant).where(Participant.id == select(SessionItem.participant_id).where(
        SessionItem.key == bindparam("key")).scalar_subquery())
    .values(last_seen_at=bindparam("seen")))

#: One answer for a key that does not exist and for someone else's: which of the two it is
#: would tell a guesser that a key is real.
UNKNOWN_VIEW = "unknown view"


def _holds(cookies: Mapping[str, str], study: str, token_hash: str) -> bool:
    cookie = cookies.get(participant_cookie(study))
    return cookie is not None and tokens_match(accounts.hash_token(token_of(cookie)), token_hash)


def view_of_cookie(cookies: Mapping[str, str], session: Session, key: str,
                   lock: bool = False) -> Row:
    """A view key's item, clip and participant (`id, kind, status, participant_id,
    started_at, completed_at, video_at, playing_at, clip_set, file, clip_id, width, height, goals_px,
    video_s, simulated, config`), checked against the request's cookies in one query;
    `lock`: the participant marked seen and their row locked for the transaction first
    (the caller's savepoint undoes the mark where the cookie is not theirs). It takes the
    cookies, not the request, because the stroke path runs it on app.writer's thread."""
    connection = session.connection()
    if lock:
        connection.execute(_TOUCH_PARTICIPANT_OF_KEY, {"key": key, "seen": now()})
    view = connection.execute(_VIEW_OF_KEY, {"key": key}).first()
    if view is None or not _holds(cookies, view.study, view.token_hash):
        raise HTTPException(404, UNKNOWN_VIEW)
    if session_over(view.created_at, view.study_status, view.config):
        raise HTTPException(410, SESSION_OVER)
    return view


def participant_of_item(request: Request, session: Session, key: str) -> tuple[Participant, SessionItem]:
    """The participant owning a view key, who must also hold that participant's cookie."""
    item = session.scalar(select(SessionItem).where(SessionItem.key == key))
    if item is None:
        raise HTTPException(404, UNKNOWN_VIEW)
    participant = session.scalars(select(Participant).options(selectinload(Participant.items))
                                  .where(Participant.id == item.participant_id)).one()
    study = session.get_one(Study, participant.study_id)
    if not _holds(request.cookies, study.name, participant.token_hash):
        raise HTTPException(404, UNKNOWN_VIEW)
    if session_over(participant.created_at, study.status, study.config):
        raise HTTPException(410, SESSION_OVER)
    return participant, item
