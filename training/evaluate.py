"""Running a controller over seeded scenarios and summarising the episodes.

For now the scripted controller; trained policies plug in through the same loop.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from training.config import CATEGORIES, EnvConfig
from training.controllers import ScriptedController
from training.env import ReachBatch
from training.scenarios import scenario


def run_scripted(seed: int = 0, per_category: int = 3, config: EnvConfig | None = None,
                 progress: Callable[..., Iterable] | None = None) -> dict:
    """Episodes of the scripted controller, `per_category` scenarios of each category."""
    config = config or EnvConfig()
    scenarios = [scenario(seed, c, i, config) for c in CATEGORIES for i in range(per_category)]
    batch = ReachBatch(config, len(scenarios))
    for i, sc in enumerate(scenarios):
        batch.reset_env(i, sc)
    controller = ScriptedController()
    active = np.ones(len(scenarios), bool)
    outcome = np.array(["timeout"] * len(scenarios), dtype=object)
    path = np.zeros(len(scenarios))
    steps = np.zeros(len(scenarios), int)
    bar = progress(total=len(scenarios), desc="episodes", unit="ep") if progress else None
    while active.any():
        before = batch.sim.ee()
        _, term, trunc, info = batch.step(controller.act(batch), active)
        path += np.where(active, np.linalg.norm(batch.sim.ee() - before, axis=1), 0.0)
        done = active & (term | trunc)
        outcome[done & info["success"]] = "success"
        outcome[done & info["collision"]] = "collision"
        steps[done] = info["t"][done]
        active &= ~done
        if bar is not None:
            bar.update(int(done.sum()))
    if bar is not None:
        bar.close()
    episodes = [{"scenario": sc.key(), "category": sc.category, "outcome": str(outcome[i]),
                 "steps": int(steps[i]), "path_length": float(path[i])}
                for i, sc in enumerate(scenarios)]
    return {"episodes": episodes, "success_rate": float(np.mean(outcome == "success"))}
