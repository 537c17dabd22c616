"""Enrolment and a participant's sequence.

A consent creates the participant with their practice items only. Their slot in the balanced
Latin square and their blocks are decided when they reach their first study clip
(`plan_session`, called by flow.current_step), under a lock on the study row (PostgreSQL:
SELECT ... FOR UPDATE; SQLite: the write lock taken at BEGIN), so concurrent arrivals cannot
share a slot, and a flood of consents that go no further takes no rows of the square.

Only active participants count: consented or in progress and seen within the dropout
window, or completed. A dropout's slot goes to the next arrival, as in psiTurk and Gorilla.
"""

from __future__ import annotations

import datetime as dt
import secrets
from collections import Counter

import numpy as np
from sqlalchemy import func, or_, select
from sqlalchemy.orm import Session

from app.models import Participant, SessionItem, Study, StudyClip, aware, now
from app.services.participants import Credentials
from app.services.studies import clips_by_method
from app.statuses import ParticipantStatus
from study.protocol import StudyConfig, balanced_latin_square, plan_blocks
from study.steps import MEASURED_KINDS, ItemKind, step_kind

ACTIVE = (ParticipantStatus.CONSENTED, ParticipantStatus.IN_PROGRESS)


def dropout_cutoff(config: StudyConfig) -> dt.datetime:
    """Participants not seen since this moment (and not finished) have dropped out."""
    return now() - dt.timedelta(minutes=config.dropout_minutes)


def participant_state(p: Participant, config: StudyConfig) -> str:
    """A participant's outcome so far: completed / failed_attention (finished, failed the
    attention checks) / in_progress / dropped (idle past the dropout window) /
    interrupted (reloads cut more clips off than the study allows, SessionEnd) /
    duplicate_id (a second session under a recruitment ID, begun without the first one's
    secret); the dashboard, participants.csv and submissions.csv say it alike."""
    if p.duplicate_id:
        return "duplicate_id"
    if p.ended is not None:
        return p.ended
    if p.status == ParticipantStatus.COMPLETED:
        return "failed_attention" if p.failed_attention else p.status
    return "dropped" if aware(p.last_seen_at) < dropout_cutoff(config) else "in_progress"


def active_filter(study: Study, config: StudyConfig):
    cutoff = dropout_cutoff(config)
    # one who failed the attention checks is left out of the analysis, so their Latin
    # square row goes to the next newcomer, as a dropout's does
    return (Participant.study_id == study.id) & (Participant.pilot.is_(False)) & (
        Participant.failed_attention.is_(False)) & (Participant.ended.is_(None)) & or_(
        Participant.status == ParticipantStatus.COMPLETED,
        (Participant.status.in_(ACTIVE)) & (Participant.last_seen_at >= cutoff))


def next_slot(session: Session, study: Study, config: StudyConfig) -> int:
    rows = len(balanced_latin_square(len(config.methods)))
    taken = Counter(dict(session.execute(
        select(Participant.slot, func.count()).where(active_filter(study, config))
        .group_by(Participant.slot)).all()))
    # A random row among the least used: handed out in turn, the row (and so the block
    # order) of one's next session would be predictable, and two sessions of one's own
    # would narrow down the robot label → method mapping.
    fewest = min(taken.get(r, 0) for r in range(rows))
    return secrets.choice([r for r in range(rows) if taken.get(r, 0) == fewest])


def shown_counts(session: Session, study: Study, config: StudyConfig) -> dict[str, int]:
    """How often each clip (a (scene, method) pair) is in an active participant's blocks."""
    rows = session.execute(
        select(StudyClip.clip_id, func.count(SessionItem.id))
        .join(SessionItem, SessionItem.study_clip_id == StudyClip.id)
        .join(Participant, Participant.id == SessionItem.participant_id)
        .where(StudyClip.study_id == study.id, SessionItem.kind.in_(MEASURED_KINDS),
               active_filter(study, config))
        .group_by(StudyClip.clip_id)).all()
    return dict(rows)


def enrol(session: Session, study_id: int, recruitment: dict, external_id: str | None,
          credentials: Credentials, pilot: bool = False, duplicate_id: bool = False,
          simulated: bool = False) -> Participant:
    """Create a consented participant with their practice items (commits)."""
    study = session.get_one(Study, study_id)
    config = study.definition
    participant = Participant(study_id=study.id, external_id=external_id, recruitment=recruitment,
                              status=ParticipantStatus.CONSENTED, pilot=pilot,
                              duplicate_id=duplicate_id, simulated=simulated,
                              token_hash=credentials.token_hash, token_salt=credentials.salt)
    practice = session.scalars(select(StudyClip.id).where(StudyClip.study_id == study.id,
                                                          StudyClip.practice.is_(True))).all()
    rng = np.random.default_rng(secrets.randbits(64))
    for position, k in enumerate(rng.permutation(len(practice))[:config.practice_clips]):
        participant.items.append(SessionItem(position=position, kind=ItemKind.PRACTICE, block=0,
                                             study_clip_id=practice[k]))
    session.add(participant)
    session.commit()
    return participant


def is_planned(participant: Participant) -> bool:
    """Whether the blocks are in the sequence yet (the practice has no questionnaire;
    every block of a plan ends with one)."""
    return any(step_kind(item.kind).questionnaire for item in participant.items)


def plan_session(session: Session, participant: Participant) -> None:
    """Give the participant a Latin-square slot and their blocks, after the practice items
    (not committed; the caller's transaction holds the study row's lock)."""
    study = session.scalars(select(Study).where(Study.id == participant.study_id)
                            .with_for_update()).one()
    config = study.definition
    slot = None if participant.pilot else next_slot(session, study, config)
    square = balanced_latin_square(len(config.methods))
    order = [config.methods[i] for i in square[slot if slot is not None else 0]]
    clips = session.scalars(select(StudyClip).where(StudyClip.study_id == study.id,
                                                    StudyClip.practice.is_(False))).all()
    by_id = {c.clip_id: c for c in clips}
    rng = np.random.default_rng(secrets.randbits(64))
    blocks = plan_blocks(clips_by_method(clips), order, config.clips_per_category,
                         config.categories, shown_counts(session, study, config), rng)
    participant.slot = slot
    position = len(participant.items)
    for b, (method, ids) in enumerate(zip(order, blocks), start=1):
        for cid in ids:
            participant.items.append(SessionItem(position=position, kind=ItemKind.CLIP, block=b,
                                                 method=method, study_clip_id=by_id[cid].id))
            position += 1
        participant.items.append(SessionItem(position=position, kind=ItemKind.LIKERT, block=b,
                                             method=method))
        position += 1
    session.flush()
