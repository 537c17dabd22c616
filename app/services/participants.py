"""Participants' cookies and the enrolment rate limit, both keyed by the server's secret key.

A participant's cookie holds a token the database does not: the token is HMAC(secret key,
salt), and only its SHA-256 and the salt are stored. A leaked database therefore replays no
session, while the server can still hand a returning participant (every recruitment
parameter matching) their cookie in a new browser. Client addresses are counted for the
enrolment limit under their HMAC too, so the table names no address.
"""

from __future__ import annotations

import base64
import datetime as dt
import hashlib
import hmac
import secrets
from dataclasses import dataclass

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from app.models import EnrolmentAttempt, Participant, Study, aware, now
from app.services.accounts import hash_token
from study.protocol import MEASURED_SESSIONS


@dataclass(frozen=True)
class Credentials:
    token: str
    salt: str
    token_hash: str

    @property
    def cookie(self) -> str:
        """The cookie's value, "salt.token": the server can tell a cookie it issued from a
        made-up one by the key alone (`issued`), with no database query, so the request
        limits can count a participant as that participant (app/limits.py)."""
        return f"{self.salt}.{self.token}"


def token_of(cookie: str) -> str:
    """The token a participant cookie holds (cookies issued before the salt was added to
    them are the token alone)."""
    return cookie.rpartition(".")[2]


def issued(secret: str, cookie: str) -> bool:
    """Whether the server issued this participant cookie (under this key)."""
    salt, dot, token = cookie.rpartition(".")
    return bool(dot and salt) and hmac.compare_digest(_token(secret, salt).encode(),
                                                      token.encode())


def _mac(secret: str, message: str) -> bytes:
    return hmac.new(secret.encode(), message.encode(), hashlib.sha256).digest()


def _token(secret: str, salt: str) -> str:
    return base64.urlsafe_b64encode(_mac(secret, f"participant:{salt}")).rstrip(b"=").decode()


def credentials_for(secret: str, salt: str) -> Credentials:
    token = _token(secret, salt)
    return Credentials(token=token, salt=salt, token_hash=hash_token(token))


def new_credentials(secret: str) -> Credentials:
    return credentials_for(secret, secrets.token_urlsafe(16))


def simulation_token(secret: str, study_name: str) -> str:
    """The token with which `legible simulate`'s bots enrol in a study as simulated
    participants (Participant.simulated: their clock is their own) and learn which clip
    a view plays (`GET /api/views/{key}/clip`): the dashboard shows it to researchers, and
    whoever runs the server can derive it from its key. A participant cannot: the bots'
    way to know a clip is not through the bytes any participant is sent."""
    return _mac(secret, f"simulate:{study_name}").hex()


def client_key(secret: str, address: str) -> str:
    """The client address as the rate limit counts it: its HMAC, hex."""
    return _mac(secret, f"client:{address}").hex()


def enrolment_allowed(session: Session, key: str, limit: int, window: dt.timedelta) -> bool:
    """Fewer than `limit` enrolments from this client within the window (0: no limit).
    Rows older than the window are dropped here: they count for nothing any more."""
    if limit <= 0:
        return True
    since = now() - window
    session.execute(delete(EnrolmentAttempt).where(EnrolmentAttempt.at < since))
    count = session.scalar(select(func.count()).select_from(EnrolmentAttempt).where(
        EnrolmentAttempt.client == key, EnrolmentAttempt.at >= since))
    return (count or 0) < limit


def record_enrolment(session: Session, key: str) -> None:
    session.add(EnrolmentAttempt(client=key))


def measured_minutes(session: Session, study: Study) -> int | None:
    """The median time from consent to the end page of the study's completed sessions by
    people (not bots, not pilots), in whole minutes rounded up; None before
    MEASURED_SESSIONS of them."""
    import statistics

    rows = session.execute(select(Participant.created_at, Participant.completed_at).where(
        Participant.study_id == study.id, Participant.completed_at.is_not(None),
        Participant.simulated.is_(False), Participant.pilot.is_(False))).all()
    if len(rows) < MEASURED_SESSIONS:
        return None
    median = statistics.median((aware(done) - aware(began)).total_seconds()
                               for began, done in rows if done is not None)
    return max(1, int(-(-median // 60)))
