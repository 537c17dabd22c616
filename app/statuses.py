"""The statuses a study, a participant and a session item move through (stored as their
string values, so the database and exports read plain words)."""

from __future__ import annotations

from enum import StrEnum


class StudyStatus(StrEnum):
    DRAFT = "draft"
    OPEN = "open"
    PAUSED = "paused"
    CLOSED = "closed"


class ParticipantStatus(StrEnum):
    """Withdrawal deletes a participant's rows, so it has no status of its own."""

    CONSENTED = "consented"
    IN_PROGRESS = "in_progress"
    COMPLETED = "completed"


class ItemStatus(StrEnum):
    """Views: pending → started → completed (or interrupted by a reload); Likert blocks:
    pending → completed."""

    PENDING = "pending"
    STARTED = "started"
    COMPLETED = "completed"
    INTERRUPTED = "interrupted"
