"""Evaluating a controller (a trained run or the scripted baseline) on seeded scenarios.

The figures are those the paper reports (§V): success and collision rate, episode duration,
and the ratio of the tool tip's path length to the straight start–goal distance (FastApp
2.56 ± 2.40, EffDist 3.60 ± 2.67, TrajDist 3.26 ± 2.13 over 8000 motions). Duration and length
ratio are taken over the successful episodes: a timeout's path is not a motion to the goal.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from training.config import EnvConfig
from training.env import random_scenario
from training.recording import Controller, Episode, record
from training.scenarios import Scenario

#: Episodes simulated together (one batch); bigger batches are faster but hold more memory.
CHUNK = 500


@dataclass(frozen=True)
class EpisodeSummary:
    scenario: str
    category: str
    outcome: str
    steps: int
    path_length: float
    start_goal_distance: float

    @property
    def length_ratio(self) -> float:
        return self.path_length / self.start_goal_distance


def summarize_episode(ep: Episode) -> EpisodeSummary:
    sc = ep.scenario
    path = float(np.linalg.norm(np.diff(ep.ee, axis=0), axis=1).sum())
    straight = float(np.linalg.norm(sc.goals[sc.true_goal] - ep.ee[0]))
    return EpisodeSummary(sc.key(), sc.category, ep.outcome, ep.steps, path, straight)


def random_scenarios(n: int, seed: int, config: EnvConfig) -> list[Scenario]:
    """The evaluation scenarios: the training distribution, from its own seed."""
    rng = np.random.default_rng([seed, 7919])  # apart from the training streams
    return [random_scenario(rng, config) for _ in range(n)]


def run_episodes(controller: Controller, scenarios: Sequence[Scenario], config: EnvConfig,
                 progress: bool = False, label: str = "evaluate", position: int = 0
                 ) -> list[Episode]:
    """Every scenario's episode; the progress bar is named `label`, on line `position`
    (several evaluations in parallel processes each keep a line of their own)."""
    out: list[Episode] = []
    with tqdm(total=len(scenarios), unit="episode", desc=label, position=position,
              disable=not progress) as bar:
        for start in range(0, len(scenarios), CHUNK):
            chunk = scenarios[start:start + CHUNK]
            out.extend(record(chunk, controller, config))
            bar.update(len(chunk))
    return out


def metrics(rows: Sequence[EpisodeSummary], control_period: float) -> dict:
    """The summary figures (keys are the JSON line's)."""
    outcomes = np.array([r.outcome for r in rows])
    ok = [r for r in rows if r.outcome == "success"]

    def msd(values: list[float]) -> tuple[float | None, float | None]:
        if not values:
            return None, None
        return float(np.mean(values)), (float(np.std(values, ddof=1)) if len(values) > 1 else None)

    ratio_m, ratio_sd = msd([r.length_ratio for r in ok])
    dur_m, dur_sd = msd([r.steps * control_period for r in ok])
    return {"episodes": len(rows),
            "success_rate": float(np.mean(outcomes == "success")) if rows else None,
            "collision_rate": float(np.mean(outcomes == "collision")) if rows else None,
            "timeout_rate": float(np.mean(outcomes == "timeout")) if rows else None,
            "duration_s_mean": dur_m, "duration_s_sd": dur_sd,
            "length_ratio_mean": ratio_m, "length_ratio_sd": ratio_sd}


def evaluate(controller: Controller, config: EnvConfig, episodes: int, seed: int,
             progress: bool = False, label: str = "evaluate", position: int = 0
             ) -> tuple[dict, list[EpisodeSummary]]:
    """Run `episodes` random scenarios; returns the summary and one row per episode."""
    scenarios = random_scenarios(episodes, seed, config)
    rows = [summarize_episode(ep) for ep in run_episodes(controller, scenarios, config, progress,
                                                         label, position)]
    return metrics(rows, config.physics.control_period), rows
