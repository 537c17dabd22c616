"""Finding and withdrawing a participant: every row of theirs is deleted, and their
Latin-square row is free again (the audit log keeps who did it and the pseudonymous code)."""

from __future__ import annotations

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from app.models import LikertAnswer, Participant, SessionItem, Stroke, Study
from app.services.accounts import hash_token
from app.services.participants import token_of

#: Database ids are 64-bit; a longer "P…" code cannot name anyone (and would overflow).
_MAX_ID = 2**63 - 1
#: Hex digits of a personal code (48 bits: guessing one of a study's codes takes ~10^14
#: tries per participant).
PERSONAL_CODE_DIGITS = 12


def personal_code(participant: Participant) -> str:
    """The code a participant is shown at the end, to name their data when they ask to
    withdraw: the first 48 bits of their session token's hash, as XXXX-XXXX-XXXX. Unlike the
    P-code (a counter anyone can guess) it names one person; unlike the token it opens no
    session, and the hash gives nothing of the token back."""
    digits = participant.token_hash[:PERSONAL_CODE_DIGITS].upper()
    return "-".join(digits[k:k + 4] for k in range(0, PERSONAL_CODE_DIGITS, 4))


def participant_by_personal_code(session: Session, study: Study,
                                 code: str) -> Participant | None:
    """By personal code, dashes, spaces and case aside (None for anything else)."""
    digits = "".join(ch for ch in code if ch not in "- ").lower()
    if len(digits) != PERSONAL_CODE_DIGITS or any(ch not in "0123456789abcdef" for ch in digits):
        return None
    return session.scalar(select(Participant).where(
        Participant.study_id == study.id, Participant.token_hash.startswith(digits)))


def participant_by_code(session: Session, study: Study, code: str) -> Participant | None:
    """By pseudonymous code (P00042) only."""
    code = code.strip()
    if not (code[:1].upper() == "P" and code[1:].isdigit() and int(code[1:]) <= _MAX_ID):
        return None
    p = session.get(Participant, int(code[1:]))
    return p if p is not None and p.study_id == study.id else None


def find_participant(session: Session, study: Study, who: str) -> Participant | None:
    """By personal code, pseudonymous code (P00042), session token (the cookie's value, or
    its token alone) or recruitment ID."""
    who = who.strip()
    config = study.definition
    external = config.normalised_id(config.identity_param, who)  # stored normalised
    return participant_by_personal_code(session, study, who) or participant_by_code(
        session, study, who) or session.scalar(select(Participant).where(
        Participant.study_id == study.id,
        (Participant.token_hash == hash_token(token_of(who)))
        | (Participant.external_id == external)))


def withdraw(session: Session, participant: Participant) -> None:
    """Delete the participant and everything they produced (not committed)."""
    items = select(SessionItem.id).where(SessionItem.participant_id == participant.id)
    session.execute(delete(Stroke).where(Stroke.item_id.in_(items)))
    session.execute(delete(LikertAnswer).where(LikertAnswer.item_id.in_(items)))
    session.execute(delete(SessionItem).where(SessionItem.participant_id == participant.id))
    session.execute(delete(Participant).where(Participant.id == participant.id))
