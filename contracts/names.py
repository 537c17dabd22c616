"""Names every part agrees on: the paper's three methods and the scenario categories."""

from __future__ import annotations

from typing import Literal

#: The paper's legibility rewards, and the study's methods, in the paper's order.
METHODS: tuple[str, ...] = ("fastapp", "effdist", "trajdist")
Method = Literal["fastapp", "effdist", "trajdist"]

#: Test-scenario categories (paper §IV-A): both goals on the start's side, on different
#: sides, or the true goal between the others.
CATEGORIES: tuple[str, ...] = ("same_side", "different_side", "middle")
Category = Literal["same_side", "different_side", "middle"]

#: How tables and figures name a method.
DISPLAY_NAMES: dict[str, str] = {"fastapp": "FastApp", "effdist": "EffDist",
                                 "trajdist": "TrajDist"}

#: The machine observers (study/observers.py) that play a person watching a clip.
OBSERVERS: tuple[str, ...] = ("nearest", "bayes", "seq2seq")
