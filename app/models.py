"""Database models (SQLAlchemy 2). Every participant-facing identifier is a random token,
never a database id, a clip id or a file name."""

from __future__ import annotations

import datetime as dt
import secrets

from sqlalchemy import JSON, Boolean, DateTime, Float, ForeignKey, Integer, String, UniqueConstraint
from sqlalchemy import false as sa_false
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

from app.statuses import ItemStatus, StudyStatus
from study.protocol import StudyConfig


def now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def aware(moment: dt.datetime) -> dt.datetime:
    """A stored time as an aware UTC datetime (SQLite gives them back naive, in UTC)."""
    return moment if moment.tzinfo else moment.replace(tzinfo=dt.UTC)


def token() -> str:
    return secrets.token_urlsafe(24)


class Base(DeclarativeBase):
    pass


class Study(Base):
    __tablename__ = "studies"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    title: Mapped[str] = mapped_column(String(200))
    status: Mapped[str] = mapped_column(String(16), default=StudyStatus.OPEN)  # StudyStatus
    config: Mapped[dict] = mapped_column(JSON)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now)
    clips: Mapped[list[StudyClip]] = relationship(back_populates="study")

    @property
    def definition(self) -> StudyConfig:
        """The stored definition, parsed: the one way the server reads a study's config."""
        return StudyConfig.model_validate(self.config)


class StudyClip(Base):
    __tablename__ = "study_clips"
    __table_args__ = (UniqueConstraint("study_id", "clip_id"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), index=True)
    clip_id: Mapped[str] = mapped_column(String(64))
    clip_set: Mapped[str] = mapped_column(String(200))
    file: Mapped[str] = mapped_column(String(200))
    method: Mapped[str] = mapped_column(String(64))
    category: Mapped[str] = mapped_column(String(32))
    true_goal: Mapped[int] = mapped_column(Integer)
    goals_px: Mapped[list] = mapped_column(JSON)
    width: Mapped[int] = mapped_column(Integer)
    height: Mapped[int] = mapped_column(Integer)
    motion_start_s: Mapped[float] = mapped_column(Float)
    duration_s: Mapped[float] = mapped_column(Float)
    practice: Mapped[bool] = mapped_column(Boolean, default=False)
    #: The scene the clip shows, the same for every method's clip of it
    #: ("seed:category:index"): no participant is shown one scene twice (protocol.plan_blocks).
    scenario: Mapped[str] = mapped_column(String(64), default="", server_default="")
    #: The video's running time (s), holds included (migration 0003 filled it in for clips
    #: of older studies as the motion's start and duration plus a second).
    video_s: Mapped[float] = mapped_column(Float, default=0.0, server_default="0")
    study: Mapped[Study] = relationship(back_populates="clips")


class Participant(Base):
    __tablename__ = "participants"
    __table_args__ = (UniqueConstraint("study_id", "external_id"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), index=True)
    #: SHA-256 of the cookie's token (app.services.participants): a leaked database holds
    #: no cookie that could be replayed.
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    #: The cookie's token is HMAC(secret key, salt): the server can give a returning
    #: participant (all recruitment parameters matching) their cookie again without keeping it.
    token_salt: Mapped[str | None] = mapped_column(String(64), nullable=True)
    external_id: Mapped[str | None] = mapped_column(String(128), nullable=True)
    recruitment: Mapped[dict] = mapped_column(JSON, default=dict)
    #: ParticipantStatus
    status: Mapped[str] = mapped_column(String(16), index=True)
    slot: Mapped[int | None] = mapped_column(Integer, nullable=True)
    demographics: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    position: Mapped[int] = mapped_column(Integer, default=0)
    pilot: Mapped[bool] = mapped_column(Boolean, default=False)
    #: Answered the study's attention checks otherwise than instructed (by its rule): set
    #: when the questionnaire holding the deciding check is stored.
    failed_attention: Mapped[bool] = mapped_column(Boolean, default=False,
                                                   server_default=sa_false())
    #: A bot of `legible simulate` (it enrolled with the study's simulation token,
    #: app/services/simulation.py): its clock is its own (it runs faster than the videos
    #: play), so its times are taken as claimed; exported and analysed like anyone's.
    simulated: Mapped[bool] = mapped_column(Boolean, default=False, server_default=sa_false())
    #: Enrolled with a recruitment ID that an earlier session of the study holds, without
    #: that session's secret (StudyConfig.secret_params): a session of its own, never the
    #: earlier one, and its outcome says so (no second payment for one ID).
    duplicate_id: Mapped[bool] = mapped_column(Boolean, default=False,
                                               server_default=sa_false())
    #: Why the session ended before its end (SessionEnd), or None.
    ended: Mapped[str | None] = mapped_column(String(16), nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now)
    last_seen_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now)
    completed_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    items: Mapped[list[SessionItem]] = relationship(back_populates="participant",
                                                    order_by="SessionItem.position")


class SessionItem(Base):
    """One step of a participant's fixed sequence: a clip view or a Likert block."""

    __tablename__ = "session_items"
    __table_args__ = (UniqueConstraint("participant_id", "position"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("participants.id", ondelete="CASCADE"),
                                                index=True)
    position: Mapped[int] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(String(16))  # practice / clip / likert
    block: Mapped[int] = mapped_column(Integer)  # 0 for practice
    method: Mapped[str | None] = mapped_column(String(64), nullable=True)
    study_clip_id: Mapped[int | None] = mapped_column(ForeignKey("study_clips.id"), nullable=True)
    key: Mapped[str] = mapped_column(String(64), unique=True, default=token)
    #: ItemStatus (views: pending / started / completed / interrupted; Likert: pending /
    #: completed)
    status: Mapped[str] = mapped_column(String(16), default=ItemStatus.PENDING)
    started_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    completed_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    #: Completed sooner after its page was served than the clip runs (StudyConfig
    #: `fast_completion` = "flag" keeps such a view; "refuse" does not let it complete).
    too_fast: Mapped[bool] = mapped_column(Boolean, default=False, server_default=sa_false())
    #: When the server got the first request for the video of this showing.
    video_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    #: When the page said the video began to play, held within the study's
    #: `clock_startup_s` after `video_at`: the clock every stroke's video time and the
    #: completion are checked against (clock.playing_for_s, clock.clock_check).
    playing_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True),
                                                           nullable=True)
    #: How often the view was shown again from the start after a reload cut it off.
    replays: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    #: Passed over because its video could not be shown (VideoFailure), else None: the
    #: participant went on without it and the analysis leaves it out as unwatched.
    video_failed: Mapped[str | None] = mapped_column(String(16), nullable=True)
    participant: Mapped[Participant] = relationship(back_populates="items")
    clip: Mapped[StudyClip | None] = relationship()


class Stroke(Base):
    __tablename__ = "strokes"
    id: Mapped[int] = mapped_column(primary_key=True)
    uuid: Mapped[str] = mapped_column(String(64), unique=True)
    item_id: Mapped[int] = mapped_column(ForeignKey("session_items.id", ondelete="CASCADE"), index=True)
    #: [[x, y, video_t, wall_ms], ...] in video pixels
    points: Mapped[list] = mapped_column(JSON)
    #: len(points): what the caps per view and per participant add up (flow.StrokeLimits).
    n_points: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    start_s: Mapped[float] = mapped_column(Float)  # video time of the first point
    end_s: Mapped[float] = mapped_column(Float)  # video time of the last point
    #: The video's size on the participant's screen when they drew (CSS px): how big the
    #: balls looked. Blank for strokes stored before it was recorded.
    display_w: Mapped[float | None] = mapped_column(Float, nullable=True)
    display_h: Mapped[float | None] = mapped_column(Float, nullable=True)
    goal: Mapped[int | None] = mapped_column(Integer, nullable=True)  # resolved by the server
    client_goal: Mapped[int | None] = mapped_column(Integer, nullable=True)
    client_time: Mapped[str | None] = mapped_column(String(40), nullable=True)
    server_time: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now)
    #: What the server's clock says of the stroke's claimed times at its arrival
    #: (clock.clock_check: None when they fit, else the reason, ClockFlag); a flagged stroke
    #: is kept, and its view is left out of the analysis.
    clock: Mapped[str | None] = mapped_column(String(16), nullable=True)
    #: Seconds by which the stroke's last video time trails the video's playing time by the
    #: server's clock at arrival (None: the video was never requested).
    server_lag_s: Mapped[float | None] = mapped_column(Float, nullable=True)


class LikertAnswer(Base):
    __tablename__ = "likert_answers"
    __table_args__ = (UniqueConstraint("item_id", "question"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    item_id: Mapped[int] = mapped_column(ForeignKey("session_items.id", ondelete="CASCADE"), index=True)
    question: Mapped[int] = mapped_column(Integer)  # 1-6, Table I
    value: Mapped[int] = mapped_column(Integer)  # 1-5
    answered_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now)


class Decline(Base):
    """A declined consent: nothing but the fact and the time."""

    __tablename__ = "declines"
    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), index=True)
    at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now)


class ScreenOut(Base):
    """Someone whose device did not meet the study's requirements when they agreed:
    the reason and the time, nothing about them."""

    __tablename__ = "screen_outs"
    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), index=True)
    reason: Mapped[str] = mapped_column(String(32))
    at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now)


class AdminUser(Base):
    """A researcher who may use the dashboard; the password is stored as an argon2id hash."""

    __tablename__ = "admin_users"
    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    password_hash: Mapped[str] = mapped_column(String(200))
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now)


class AdminSession(Base):
    """A signed-in browser. Only the SHA-256 of the cookie's token is stored, so a leaked
    database cannot be replayed as a login; the CSRF token belongs to the session."""

    __tablename__ = "admin_sessions"
    id: Mapped[int] = mapped_column(primary_key=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("admin_users.id", ondelete="CASCADE"), index=True)
    csrf_token: Mapped[str] = mapped_column(String(64), default=token)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now)
    expires_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))
    user: Mapped[AdminUser] = relationship()


class LoginAttempt(Base):
    """Failed logins, counted per user name and per client address for rate limiting (in the
    database, so every worker sees the same count)."""

    __tablename__ = "login_attempts"
    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), index=True)
    client: Mapped[str] = mapped_column(String(64), index=True)
    at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now, index=True)


class EnrolmentAttempt(Base):
    """A consent that created a participant, counted per client address for the enrolment
    rate limit. The address is stored only as its HMAC under the server's secret key, so the
    table holds no address a leak could reveal."""

    __tablename__ = "enrolment_attempts"
    id: Mapped[int] = mapped_column(primary_key=True)
    client: Mapped[str] = mapped_column(String(64), index=True)
    at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now, index=True)


class AuditEntry(Base):
    """Who did what to which participant, and when. No personal data: the participant is
    named by their pseudonymous export code only."""

    __tablename__ = "audit_log"
    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now)
    actor: Mapped[str] = mapped_column(String(64))
    action: Mapped[str] = mapped_column(String(32))
    study_id: Mapped[int | None] = mapped_column(ForeignKey("studies.id", ondelete="SET NULL"),
                                                 nullable=True)
    participant_code: Mapped[str | None] = mapped_column(String(32), nullable=True)
    detail: Mapped[str | None] = mapped_column(String(200), nullable=True)


__all__ = ["Base", "Study", "StudyClip", "Participant", "SessionItem", "Stroke", "LikertAnswer",
           "Decline",
           "AdminUser", "AdminSession", "LoginAttempt", "EnrolmentAttempt", "AuditEntry"]
