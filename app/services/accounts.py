"""Admin accounts, sessions and the login rate limit.

Passwords are hashed with argon2id (argon2-cffi's defaults, which follow RFC 9106's
recommendation) and never logged. A session cookie holds a random token; the database keeps
only its SHA-256, with the session's CSRF token and expiry. Failed logins are rows in the
database, so the limit holds across workers; they are counted per (user name, client
address) and slow further tries down rather than lock the account (`login_delay`).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import re
import secrets

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from app.models import AdminSession, AdminUser, LoginAttempt, aware, now

_hasher = PasswordHasher()
#: Verified against when the user name is unknown, so that a wrong name takes as long as a
#: wrong password (otherwise the answer's time tells which user names exist).
_DUMMY_HASH = _hasher.hash(secrets.token_urlsafe(16))
USERNAME = re.compile(r"^[A-Za-z0-9_.@-]{1,64}$")
MIN_PASSWORD = 10


class AccountError(ValueError):
    """A request about accounts that cannot be done (the message says why)."""


def _check_password(password: str) -> None:
    if len(password) < MIN_PASSWORD:
        raise AccountError(f"a password needs at least {MIN_PASSWORD} characters")


def create_user(session: Session, username: str, password: str) -> AdminUser:
    if not USERNAME.match(username):
        raise AccountError("a user name is 1-64 letters, digits or _ . @ -")
    if session.scalar(select(AdminUser).where(AdminUser.username == username)):
        raise AccountError(f"user {username!r} exists; use `legible admin reset-password`")
    _check_password(password)
    user = AdminUser(username=username, password_hash=_hasher.hash(password))
    session.add(user)
    session.commit()
    return user


def reset_password(session: Session, username: str, password: str) -> None:
    """New password; every session of the user ends and their failed logins are forgotten."""
    user = session.scalar(select(AdminUser).where(AdminUser.username == username))
    if user is None:
        raise AccountError(f"no user {username!r}")
    _check_password(password)
    user.password_hash = _hasher.hash(password)
    session.execute(delete(AdminSession).where(AdminSession.user_id == user.id))
    session.execute(delete(LoginAttempt).where(LoginAttempt.username == username))
    session.commit()


def list_users(session: Session) -> list[AdminUser]:
    return list(session.scalars(select(AdminUser).order_by(AdminUser.username)))


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def login_delay(session: Session, username: str, client: str, max_failures: int,
                window: dt.timedelta) -> float:
    """Seconds this (user name, client address) must still wait before its next try.

    `max_failures` failures within the window are free; each one after them doubles the
    wait after the last failure (1 s, 2 s, 4 s, ... up to the window's length). Counting
    per pair, not per user, means a guesser elsewhere never locks the researcher out, and
    a wait instead of a lock means nobody can keep an account locked for good.
    """
    count, last = session.execute(select(func.count(), func.max(LoginAttempt.at)).where(
        LoginAttempt.at >= now() - window, LoginAttempt.username == username[:64],
        LoginAttempt.client == client[:64])).one()
    if count < max_failures or last is None:
        return 0.0
    wait = min(2.0 ** (count - max_failures), window.total_seconds())
    return max(0.0, wait - (now() - aware(last)).total_seconds())


def unlock(session: Session, username: str) -> int:
    """Forget the user's failed logins (every address); returns how many there were."""
    result = session.execute(delete(LoginAttempt).where(LoginAttempt.username == username))
    session.commit()
    return int(result.rowcount or 0)  # type: ignore[attr-defined]


def authenticate(session: Session, username: str, password: str, client: str) -> AdminUser | None:
    """The user if the password is right; a wrong one is recorded as a failure."""
    user = session.scalar(select(AdminUser).where(AdminUser.username == username[:64]))
    try:
        if _hasher.verify(user.password_hash if user else _DUMMY_HASH, password) and user:
            return user
    except (VerificationError, InvalidHashError):
        pass
    session.add(LoginAttempt(username=username[:64], client=client[:64]))
    session.commit()
    return None


def open_session(session: Session, user: AdminUser, hours: float) -> tuple[str, AdminSession]:
    """A new session: returns the cookie token (stored only as its hash) and the row."""
    raw = secrets.token_urlsafe(32)
    row = AdminSession(token_hash=hash_token(raw), user_id=user.id,
                       expires_at=now() + dt.timedelta(hours=hours))
    session.add(row)
    session.execute(delete(AdminSession).where(AdminSession.expires_at < now()))
    session.commit()
    return raw, row


def session_of(session: Session, raw: str | None) -> AdminSession | None:
    if not raw:
        return None
    row = session.scalar(select(AdminSession).where(AdminSession.token_hash == hash_token(raw)))
    if row is None:
        return None
    return row if aware(row.expires_at) > now() else None


def close_session(session: Session, raw: str | None) -> None:
    if raw:
        session.execute(delete(AdminSession).where(AdminSession.token_hash == hash_token(raw)))
        session.commit()
