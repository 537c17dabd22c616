"""The kinds of step a participant's session is made of, and how each behaves.

A session is a sequence of steps (`session_items`): practice views, study views and each
block's questionnaire. What a kind of step does is declared once, in `STEP_KINDS`; the
server's flow, the participant's pages, the assignment, the export and the dashboard read
its traits.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class ItemKind(StrEnum):
    """What a step of a session is: a practice view, a study view, or a block's Likert
    questionnaire (stored as these strings in `session_items.kind`)."""

    PRACTICE = "practice"
    CLIP = "clip"
    LIKERT = "likert"


@dataclass(frozen=True)
class StepKind:
    """How a kind of step behaves, declared once: the server's flow, the participant's
    pages, the assignment, the export and the dashboard read these traits rather than
    compare kinds, so a new kind is one row of `STEP_KINDS` (and its page)."""

    #: The participant's page of it (templates/<page>.html; its page data's "page", which
    #: the bots of study/bots.py read).
    page: str
    #: It plays a video and takes strokes: the server's clock, the stroke caps, and a
    #: completion no sooner than the video's end.
    view: bool = False
    #: It measures: numbered on its page ("clip k of n"), offered again from the start
    #: after a cut-off (counted against the study's `max_interruptions`), exported as a
    #: response, counted by the dashboard, and needed for the completion code. A view that
    #: measures nothing (the practice) simply restarts after a cut-off.
    measured: bool = False
    #: Its page shows the true goal once guessed and played (never a measured view's).
    reveals_answer: bool = False
    #: It takes the block's questionnaire.
    questionnaire: bool = False

    def __post_init__(self) -> None:
        if self.reveals_answer and self.measured:
            raise ValueError("a measured view never shows its answer")


STEP_KINDS: dict[ItemKind, StepKind] = {
    ItemKind.PRACTICE: StepKind("clip", view=True, reveals_answer=True),
    ItemKind.CLIP: StepKind("clip", view=True, measured=True),
    ItemKind.LIKERT: StepKind("likert", questionnaire=True),
}


def step_kind(kind: str) -> StepKind:
    """The traits of a stored step's kind (`session_items.kind`)."""
    return STEP_KINDS[ItemKind(kind)]


#: The kinds of step that measure, for the database's filters (which cannot call
#: `step_kind`).
MEASURED_KINDS = tuple(k for k, traits in STEP_KINDS.items() if traits.measured)
