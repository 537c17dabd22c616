"""`legible/ResidualReach-v0`: the task the bundled policies solve, as a plain Gymnasium env.

`legible/Reach-v0` (training/env.py) is the paper's bare task: the action is the joint
velocities. The bundled policies act on another one, the residual over the scripted reach
(training/residual.py): a tool-tip offset in [-1, 1]^3, held for `action_repeat` control
steps, bent into the base's command through the same limiter and safety shield. Training
uses it through `training/sb3_env.py`, a batched SB3 VecEnv; this env is the same step for one
episode, so another RL library can train the same task from `gymnasium.make` alone
(tests/test_env.py trains SB3's PPO on it that way).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from training.config import EnvConfig, ResidualConfig, ScriptedConfig
from training.env import ReachEnv
from training.prediction import Predictor
from training.residual import base_controller, held_step, residual_action_space
from training.train_config import PPOConfig


class ResidualReachEnv(gym.Env):
    """One episode of the residual task. Its reward is the sum of the control steps' rewards
    over one decision, as the training adapter's is; the info is the last step's."""

    metadata = ReachEnv.metadata

    def __init__(self, config: EnvConfig | None = None, *, residual: ResidualConfig | None = None,
                 action_repeat: int = PPOConfig.action_repeat, base_seed: int = 0,
                 scripted: ScriptedConfig | None = None, predictor: Predictor | None = None,
                 render_mode: str | None = None,
                 **overrides: Any):
        self.inner = ReachEnv(config, predictor=predictor, render_mode=render_mode, **overrides)
        self.config, self.render_mode = self.inner.config, render_mode
        self.metadata = self.inner.metadata
        base = base_controller("scripted", base_seed, scripted)
        assert base is not None
        self.base = base
        self.residual = residual or ResidualConfig()
        self.action_repeat = action_repeat
        self.observation_space = self.inner.observation_space
        self.action_space = residual_action_space()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return self.inner.reset(seed=seed, options=options)

    def step(self, action):
        if self.inner.scenario is None:
            raise RuntimeError("call reset() before step()")
        bend = np.asarray(action, dtype=np.float64).reshape(1, 3)
        d = held_step(self.inner.batch, self.base, bend, self.residual, self.action_repeat)
        return self.inner.outcome(d.reward, d.terminated, d.truncated, d.info)

    def render(self):
        return self.inner.render()

    def close(self) -> None:
        self.inner.close()
