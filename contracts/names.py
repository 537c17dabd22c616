"""Names every part agrees on: the scenario categories and the machine observers (the
methods are in their registry, contracts/methods.py)."""

from __future__ import annotations

from typing import Literal

#: Test-scenario categories (paper §IV-A): both goals on the start's side, on different
#: sides, or the true goal between the others.
CATEGORIES: tuple[str, ...] = ("same_side", "different_side", "middle")
Category = Literal["same_side", "different_side", "middle"]

#: The machine observers (study/analysis/observers.py) that play a person watching a clip.
OBSERVERS: tuple[str, ...] = ("nearest", "bayes", "seq2seq")

#: The goal-inference rationality β (1/m) of the `bayes` observer, the motion-legibility
#: measure and the `dragan` planner unless one sets its own (contracts/goal_inference.py):
#: how sharply a path's extra length tells the goals apart. One default, so that the
#: planner optimises the legibility the observers measure.
OBSERVER_BETA = 10.0

#: The method name of practice clips (`legible render`'s practice sets): a practice set is
#: a study's practice, never one of its methods.
PRACTICE = "practice"
