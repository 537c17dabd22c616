"""Admin accounts, sessions and the login rate limit.

Passwords are hashed with argon2id (argon2-cffi's defaults, which follow RFC 9106's
recommendation) and never logged. A session cookie holds a random token; the database keeps
only its SHA-256, with the session's CSRF token and expiry. Failed logins are rows in the
database, so the limit holds across workers; they are counted per (user name, client
address) and slow further tries down rather than lock the account (`login_delay`). Every
user name that is no account's counts as one (`UNKNOWN_USER`), so a client inventing names
meets the same per-address limit, writes no audit entry per try, and rows past the window
are pruned: what a client can make the server keep stays bounded.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import hmac
import re
import secrets
from dataclasses import dataclass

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
    # fullmatch: `$` also matches before a trailing newline, which let "bob\n" (a name that
    # can never log in) in beside "bob".
    if not USERNAME.fullmatch(username):
        raise AccountError("a user name is 1-64 letters, digits or _ . @ -")
    # Unique regardless of case: "ADMIN" beside "admin" is one person's typo or an impostor.
    if session.scalar(select(AdminUser).where(func.lower(AdminUser.username)
                                              == username.lower())):
        raise AccountError(f"user {username!r} exists (user names are case-insensitive); use "
                           "`legible admin reset-password`")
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


def _backoff(count: int, free: int, last: dt.datetime | None, most: float) -> float:
    """Seconds still to wait after `count` failures of which `free` cost nothing: each one
    beyond doubles the wait after the last failure (1 s, 2 s, 4 s, ... up to `most`)."""
    if count < free or last is None:
        return 0.0
    return max(0.0, min(2.0 ** (count - free), most) - (now() - aware(last)).total_seconds())


@dataclass(frozen=True)
class LoginDelay:
    seconds: float
    #: "address": this (user name, client) pair's failures; "account": the user name's
    #: from every address together.
    why: str


#: The name failed logins are counted under when the name given is no account's (not a
#: valid user name, so no account can have it).
UNKNOWN_USER = "*"


def counted_name(session: Session, username: str) -> str:
    """The name a login's failures are counted under: the account's, or UNKNOWN_USER."""
    user = session.scalar(select(AdminUser.username).where(AdminUser.username == username[:64]))
    return user if user is not None else UNKNOWN_USER


def device_token(secret: str, username: str) -> str:
    """The dashboard's "known device" cookie for one account: set at a successful login,
    it lets that browser past the account-wide throttle (OWASP's device cookies), so
    nobody elsewhere can keep the researcher out by failing logins under their name."""
    return hmac.new(secret.encode(), f"device:{username}".encode(), hashlib.sha256).hexdigest()


def login_delay(session: Session, username: str, client: str, max_failures: int,
                window: dt.timedelta, account_max_failures: int = 0,
                account_max_wait_s: float = 60.0, known_device: bool = False) -> LoginDelay:
    """How long this (user name, client) must still wait before its next try.

    Per pair: `max_failures` failures within the window are free, then the wait doubles up
    to the window's length; a guesser elsewhere never slows the researcher down that way.
    Per account, across addresses (`account_max_failures`, 0: off): past that many
    failures from anywhere, every try waits, doubling up to `account_max_wait_s`, so guesses
    spread over many addresses are slowed too, while the researcher waits at most that long.
    A wait instead of a lock means nobody can keep an account locked for good, and a browser
    the account logged in from before (`known_device`, `device_token`) skips the account-wide
    wait: only its own address's failures slow it. `client` is the address's HMAC
    (participants.client_key): the table stores no address. Failures older than the window
    count for nothing and are deleted here.
    """
    since = now() - window
    session.execute(delete(LoginAttempt).where(LoginAttempt.at < since))
    name = counted_name(session, username)
    count, last = session.execute(select(func.count(), func.max(LoginAttempt.at)).where(
        LoginAttempt.at >= since, LoginAttempt.username == name,
        LoginAttempt.client == client[:64])).one()
    pair = _backoff(count, max_failures, last, window.total_seconds())
    account = 0.0
    if account_max_failures > 0 and not known_device and name != UNKNOWN_USER:
        count, last = session.execute(select(func.count(), func.max(LoginAttempt.at)).where(
            LoginAttempt.at >= since, LoginAttempt.username == name)).one()
        account = _backoff(count, account_max_failures, last, account_max_wait_s)
    return LoginDelay(pair, "address") if pair >= account else LoginDelay(account, "account")


def unlock(session: Session, username: str) -> int:
    """Forget the user's failed logins (every address); returns how many there were."""
    result = session.execute(delete(LoginAttempt).where(LoginAttempt.username == username))
    session.commit()
    return int(result.rowcount or 0)  # type: ignore[attr-defined]


def authenticate(session: Session, username: str, password: str, client: str) -> AdminUser | None:
    """The user if the password is right; a wrong one is recorded as a failure (under
    UNKNOWN_USER where the name is no account's)."""
    user = session.scalar(select(AdminUser).where(AdminUser.username == username[:64]))
    try:
        if _hasher.verify(user.password_hash if user else _DUMMY_HASH, password) and user:
            return user
    except (VerificationError, InvalidHashError):
        pass
    session.add(LoginAttempt(username=user.username if user else UNKNOWN_USER,
                             client=client[:64]))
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
