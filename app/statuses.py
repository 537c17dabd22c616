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


class SessionEnd(StrEnum):
    """Why a session ended before its last item (Participant.ended)."""

    #: Reloads cut its videos off more often than the study allows (max_interruptions).
    INTERRUPTED = "interrupted"


class VideoFailure(StrEnum):
    """Why a view was passed over without its video (SessionItem.video_failed)."""

    #: The clip's file was not on the server when the page gave up on it.
    MISSING = "missing"
    #: The file was there; the participant's browser could not load or play it.
    PLAYER = "player"


class ItemStatus(StrEnum):
    """Views: pending → started → completed (a reload shows a started view again from the
    start; `interrupted`: a session that ended on it, or cut off by a reload under an
    earlier version, which moved on); Likert blocks: pending → completed."""

    PENDING = "pending"
    STARTED = "started"
    COMPLETED = "completed"
    INTERRUPTED = "interrupted"
