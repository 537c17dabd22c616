"""Finding and withdrawing a participant: every row of theirs is deleted, and their
Latin-square row is free again (the audit log keeps who did it and the pseudonymous code)."""

from __future__ import annotations

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from app.models import LikertAnswer, Participant, SessionItem, Stroke, Study
from app.services.accounts import hash_token
from study.protocol import StudyConfig

#: Database ids are 64-bit; a longer "P…" code cannot name anyone (and would overflow).
_MAX_ID = 2**63 - 1


def participant_by_code(session: Session, study: Study, code: str) -> Participant | None:
    """By pseudonymous code (P00042) only."""
    code = code.strip()
    if not (code[:1].upper() == "P" and code[1:].isdigit() and int(code[1:]) <= _MAX_ID):
        return None
    p = session.get(Participant, int(code[1:]))
    return p if p is not None and p.study_id == study.id else None


def find_participant(session: Session, study: Study, who: str) -> Participant | None:
    """By pseudonymous code (P00042), session token or recruitment ID."""
    who = who.strip()
    config = StudyConfig.model_validate(study.config)
    external = config.normalised_id(config.identity_param, who)  # stored normalised
    return participant_by_code(session, study, who) or session.scalar(select(Participant).where(
        Participant.study_id == study.id,
        (Participant.token_hash == hash_token(who)) | (Participant.external_id == external)))


def withdraw(session: Session, participant: Participant) -> None:
    """Delete the participant and everything they produced (not committed)."""
    items = select(SessionItem.id).where(SessionItem.participant_id == participant.id)
    session.execute(delete(Stroke).where(Stroke.item_id.in_(items)))
    session.execute(delete(LikertAnswer).where(LikertAnswer.item_id.in_(items)))
    session.execute(delete(SessionItem).where(SessionItem.participant_id == participant.id))
    session.execute(delete(Participant).where(Participant.id == participant.id))
