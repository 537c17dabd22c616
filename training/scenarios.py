"""Seeded scenarios: goal positions, the true goal, and a valid start configuration.

Paper §IV-A: the start is a random joint configuration in the valid space, the workspace is
split into a left and a right half at the middle goal, and a scenario falls in one of three
categories by where the start lies relative to the true goal:

- ``same_side``: start and target on the same side (left→left, right→right);
- ``different_side``: start on the other side (left→right, right→left);
- ``middle``: the target is the middle goal, the start on either side.

"Left" and "right" are as the study participant sees them: points are ordered by their
azimuth from the participant's camera (`lateral`). Goals are indexed left to right.

`scenario(seed, category, index)` draws from a generator seeded by (seed, category, index)
alone, so a scenario never depends on how many others were drawn before it, and every
method is evaluated and rendered on exactly the same scenarios.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from training.config import CATEGORIES, EnvConfig
from training.scene import SceneIndex, build_padded_model

#: Draws allowed before a scenario is declared impossible (a config error, not bad luck:
#: with the default scene a start is found in ~50 draws).
MAX_DRAWS = 200_000
#: Start draws tested at once (a start takes ~110 draws on average, 68 at the median).
START_BLOCK = 64
#: Bits of a study's scenario seed when none is given (`legible render`, `legible
#: reproduce`): the seed regenerates every scene's true goal, and 31 bits were searched in
#: hours from one clip's goal positions; 128 bits are out of reach. (The demo's fixed seeds
#: are a demo's.)
STUDY_SEED_BITS = 128


def study_seed() -> int:
    """A fresh secret scenario seed for a study's clip set."""
    import secrets

    return secrets.randbits(STUDY_SEED_BITS)


@dataclass(frozen=True, eq=False)
class Scenario:
    """One start–goal combination; arrays are world-frame metres / radians."""

    seed: int
    category: str
    index: int
    goals: NDArray[np.float64]  # (N, 3), ordered left to right as the participant sees them
    true_goal: int
    start_qpos: NDArray[np.float64]  # (7,) arm joint angles
    start_ee: NDArray[np.float64]  # (3,) tool-tip position at the start
    start_side: str  # "left" or "right" of the middle goal

    def key(self) -> str:
        return f"{self.seed}/{self.category}/{self.index}"


def lateral(points: NDArray[np.float64], config: EnvConfig) -> NDArray[np.float64]:
    """Azimuth (radians, positive to the participant's right) of points (..., 3)."""
    cam = np.array(config.scene.camera_pos, float)
    forward = np.array(config.scene.camera_lookat, float) - cam
    forward[2] = 0.0
    forward /= np.linalg.norm(forward)
    right = np.array([forward[1], -forward[0], 0.0])  # forward × up, horizontal
    rel = np.asarray(points, float) - cam
    return np.arctan2(rel @ right, rel @ forward)


def middle_lateral(goals: NDArray[np.float64], config: EnvConfig) -> float:
    """Where the workspace splits: the middle goal's azimuth (mean of the two central ones
    when N is even)."""
    lat = np.sort(lateral(goals, config))
    n = len(lat)
    return float(lat[n // 2] if n % 2 else 0.5 * (lat[n // 2 - 1] + lat[n // 2]))


def side_of(point: NDArray[np.float64], goals: NDArray[np.float64], config: EnvConfig) -> str:
    return "left" if lateral(point, config) < middle_lateral(goals, config) else "right"


class ScenarioSampler:
    """Rejection sampler for one config; holds its own MjData for the validity checks."""

    def __init__(self, config: EnvConfig):
        self.config = config
        # Starts must keep their distance from the table and floor (see build_padded_model).
        self.model = build_padded_model(config, config.scene.start_clearance)
        self.index = SceneIndex(self.model)
        self.data = mujoco.MjData(self.model)
        rng = self.index.joint_range
        # Unlimited roll joints are sampled over one turn.
        self.low = np.where(np.isfinite(rng[:, 0]), rng[:, 0], -np.pi)
        self.high = np.where(np.isfinite(rng[:, 1]), rng[:, 1], np.pi)

    def sample(self, seed: int, category: str, index: int) -> Scenario:
        if category not in CATEGORIES:
            raise ValueError(f"category must be one of {', '.join(CATEGORIES)}, not {category!r}")
        n = self.config.scene.n_goals
        if category == "middle" and n % 2 == 0:
            raise ValueError(f"the 'middle' category needs an odd number of goals, not {n}")
        rng = np.random.default_rng([seed, CATEGORIES.index(category), index])
        goals = self._goals(rng)
        middle = n // 2
        if category == "middle":
            true_goal = middle
            side = str(rng.choice(["left", "right"]))
        else:
            candidates = [i for i in range(n) if not (n % 2 and i == middle)]
            true_goal = int(rng.choice(candidates))
            target_side = "left" if true_goal < n / 2 - 0.25 else "right"
            other = "right" if target_side == "left" else "left"
            side = target_side if category == "same_side" else other
        qpos, ee = self._start(rng, goals, side)
        return Scenario(seed, category, index, goals, true_goal, qpos, ee, side)

    def _goals(self, rng: np.random.Generator) -> NDArray[np.float64]:
        s = self.config.scene
        z = s.table_top + s.goal_radius
        for _ in range(MAX_DRAWS):
            xy = np.column_stack([rng.uniform(*s.goal_x, s.n_goals), rng.uniform(*s.goal_y, s.n_goals)])
            gaps = np.linalg.norm(xy[:, None] - xy[None], axis=-1)[np.triu_indices(s.n_goals, 1)]
            if gaps.min() >= s.min_goal_separation:
                goals = np.column_stack([xy, np.full(s.n_goals, z)])
                return goals[np.argsort(lateral(goals, self.config))]
        raise RuntimeError("no goal layout satisfies the separation; widen goal_x/goal_y")

    def _start(self, rng: np.random.Generator, goals: NDArray[np.float64],
               side: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The first joint draw whose tool tip is in the start box, on `side`, away from the
        goals and free of contact. Drawn START_BLOCK at a time and tested at once: the
        generator gives the same numbers in one call of shape (k, 7) as in k calls, and
        nothing draws from it after the start, so the scenarios are those of one draw at a
        time (tests/test_scenarios.py holds them to a digest), at ~half the cost."""
        s, m, d, idx = self.config.scene, self.model, self.data, self.index
        split = middle_lateral(goals, self.config)
        z_low, z_high = s.table_top + s.start_height[0], s.table_top + s.start_height[1]
        ee = np.empty((START_BLOCK, 3))
        for _ in range(0, MAX_DRAWS, START_BLOCK):
            qs = rng.uniform(self.low, self.high, size=(START_BLOCK, len(self.low)))
            for k, q in enumerate(qs):
                d.qpos[idx.qpos_slice] = q
                mujoco.mj_kinematics(m, d)
                ee[k] = d.site_xpos[idx.tool_tip]
            ok = ((s.start_x[0] <= ee[:, 0]) & (ee[:, 0] <= s.start_x[1])
                  & (s.start_y[0] <= ee[:, 1]) & (ee[:, 1] <= s.start_y[1])
                  & (z_low <= ee[:, 2]) & (ee[:, 2] <= z_high)
                  & ((lateral(ee, self.config) < split) == (side == "left"))
                  & (np.linalg.norm(goals[None] - ee[:, None], axis=2).min(axis=1)
                     >= s.min_start_goal_distance))
            for k in map(int, np.flatnonzero(ok)):
                d.qpos[idx.qpos_slice] = qs[k]
                mujoco.mj_kinematics(m, d)
                mujoco.mj_collision(m, d)
                if d.ncon == 0:
                    return qs[k].copy(), ee[k].copy()
        raise RuntimeError(f"no valid start on the {side} side found in {MAX_DRAWS} draws")


@functools.lru_cache(maxsize=8)
def sampler(config: EnvConfig) -> ScenarioSampler:
    return ScenarioSampler(config)


def scenario(seed: int, category: str, index: int, config: EnvConfig | None = None) -> Scenario:
    """The scenario number `index` of `category` for `seed`; deterministic."""
    return sampler(config or EnvConfig()).sample(seed, category, index)


def test_set(seed: int, category: str, config: EnvConfig | None = None,
             start: int = 0) -> Iterator[Scenario]:
    """Scenarios index start, start+1, ... of a category, in order (an endless generator)."""
    index = start
    while True:
        yield scenario(seed, category, index, config)
        index += 1


setattr(test_set, "__test__", False)  # noqa: B010 (not a pytest test, despite its name)
