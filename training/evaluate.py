"""Running a controller over seeded scenarios and summarising the episodes.

For now the scripted controller; trained policies plug in through the same recording loop.
"""

from __future__ import annotations

import numpy as np

from training.config import CATEGORIES, EnvConfig
from training.controllers import ScriptedController
from training.recording import record
from training.scenarios import scenario


def run_scripted(seed: int = 0, per_category: int = 3, config: EnvConfig | None = None) -> dict:
    """Episodes of the scripted controller, `per_category` scenarios of each category (all
    simulated together in one batch: a second for hundreds of episodes)."""
    config = config or EnvConfig()
    scenarios = [scenario(seed, c, i, config) for c in CATEGORIES for i in range(per_category)]
    episodes = record(scenarios, ScriptedController(), config)
    rows = [{"scenario": ep.scenario.key(), "category": ep.scenario.category,
             "outcome": ep.outcome, "steps": ep.steps,
             "path_length": float(np.linalg.norm(np.diff(ep.ee, axis=0), axis=1).sum())}
            for ep in episodes]
    return {"episodes": rows,
            "success_rate": float(np.mean([r["outcome"] == "success" for r in rows]))}
