"""The audit log: who did what on the dashboard (logins, status changes, definitions,
exports, pilots, withdrawals), one row per action, kept when a participant's rows are
deleted (a withdrawal is counted from it)."""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.models import AdminSession, AuditEntry, Study


def record(session: Session, admin: AdminSession | str, action: str,
           study: Study | None = None, code: str | None = None,
           detail: str | None = None) -> None:
    """Add an entry (the caller commits it with the change it records); `admin` is the
    signed-in admin, or the user name a login attempt gave."""
    actor = admin if isinstance(admin, str) else admin.user.username
    session.add(AuditEntry(actor=actor[:64], action=action,
                           study_id=study.id if study else None, participant_code=code,
                           detail=detail))
