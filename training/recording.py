"""Recording episodes of a controller on given scenarios, batched.

A controller is anything with `act(batch: ReachBatch) -> (B, 7)` desired joint velocities:
the scripted controller now, a trained policy later. An `Episode` keeps the joint
configuration at every control step, which is all a renderer needs to replay it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from training.config import EnvConfig
from training.env import ReachBatch
from training.prediction import Predictor
from training.scenarios import Scenario


class Controller(Protocol):
    @property
    def predictor(self) -> Predictor | None:
        """The motion predictor the controller observes through (None: the env's
        placeholder). Read-only here, so that a controller may hold a narrower type."""
        ...

    def act(self, batch: ReachBatch, active: NDArray[np.bool_] | None = None
            ) -> NDArray[np.float64]:
        """(B, 7) desired joint velocities. `active`: the copies the step will move; the
        others' rows are not used, so a controller may skip work on them (the shield's
        look-ahead: in a batch of 500 evaluation episodes most wait for the slowest)."""
        ...


@dataclass(frozen=True, eq=False)
class Episode:
    scenario: Scenario
    outcome: str  # "success", "collision" or "timeout"
    qpos: NDArray[np.float64]  # (steps + 1, 7): the start and every control step after it
    ee: NDArray[np.float64]  # (steps + 1, 3) tool-tip positions at those steps

    @property
    def steps(self) -> int:
        return len(self.qpos) - 1


def record(scenarios: Sequence[Scenario], controller: Controller,
           config: EnvConfig) -> list[Episode]:
    """Run the controller on every scenario at once; one Episode per scenario, in order."""
    n = len(scenarios)
    if n == 0:
        return []
    batch = ReachBatch(config, n, controller.predictor)
    for i, sc in enumerate(scenarios):
        batch.reset_env(i, sc)
    qpos, ee = [batch.sim.qpos()], [batch.sim.ee()]
    active = np.ones(n, bool)
    outcome = np.array(["timeout"] * n, dtype=object)
    steps = np.full(n, config.max_episode_steps)
    while active.any():
        _, term, trunc, info = batch.step(controller.act(batch, active), active)
        qpos.append(batch.sim.qpos())
        ee.append(batch.sim.ee())
        done = active & (term | trunc)
        outcome[done & info["success"]] = "success"
        outcome[done & info["collision"]] = "collision"
        steps[done] = info["t"][done]
        active &= ~done
    q_all, ee_all = np.stack(qpos, axis=1), np.stack(ee, axis=1)  # (n, T + 1, ...)
    return [Episode(sc, str(outcome[i]), q_all[i, :steps[i] + 1], ee_all[i, :steps[i] + 1])
            for i, sc in enumerate(scenarios)]
