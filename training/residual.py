"""Residual control: the policy's action is a correction added to a base controller's command.

Residual reinforcement learning (Johannink et al., ICRA 2019; Silver et al., 2018) lets PPO
start from a controller that already reaches the goal: the policy's output, zero at
initialisation, is added to the base's desired joint velocities, and the sum goes through
the same limiter (control.py) as any command; its authority fades out over the base's
timed path, so that the reach still ends where the base plans it (`command`). The paper's
rewards then only have to teach *how* to reach (legibly), not *that* reaching is possible,
which from scratch costs millions of steps under the 0.1 rad/s² acceleration limit. The
base here is the collision-checked scripted reach (controllers.py): deterministic per
scenario, so training, evaluation and the clips all see the same base motion for the same
scenario.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from training.controllers import ScriptedController
from training.env import ReachBatch


def base_controller(name: str | None, seed: int) -> ScriptedController | None:
    """The base controller a TrainConfig names (None: no base, the policy acts alone)."""
    if name is None:
        return None
    if name == "scripted":
        return ScriptedController(seed=seed)
    raise ValueError(f"unknown base controller {name!r}")


def command(base: ScriptedController | None, batch: ReachBatch, action: NDArray[np.float64],
            scale: float) -> NDArray[np.float64]:
    """The desired joint velocities of this control step: the base's command plus the
    action, scaled by `scale` and by the fraction of the base's timed path still ahead (the
    action alone without a base).

    The fade is what lets a legible bend end in an arrival: a constant residual against the
    base's position feedback leaves a steady offset at the end of the path, and with it the
    first residual policies timed out 4 % of the time (and fell below 95 % success) where
    the base alone times out 0.7 %. Legibility is about the early part of the motion, where
    the residual keeps its full authority."""
    if base is None:
        return action
    return base.act(batch) + scale * base.remaining(batch)[:, None] * action
