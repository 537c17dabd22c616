"""A trained run as a controller: its policy, observation normaliser and predictor together.

The recording loop (and so evaluation and the clip renderer) drives it like the scripted
controller, with the predictor whose encoder state the policy saw in training. It acts
deterministically (the Gaussian's mean) and, like in training, holds each decision for
`action_repeat` control steps, added to the run's base controller's command if it has one.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from stable_baselines3 import PPO

from training.config import EnvConfig
from training.env import ReachBatch
from training.predictor import MotionPredictor
from training.residual import base_controller, command
from training.run_dir import (
    POLICY_FILE,
    Checkpoint,
    RunError,
    check_checkpoint,
    check_compatible,
    checkpoints,
    load_normalizer,
    load_predictor,
    read_config,
    run_identity,
)
from training.sources import Source
from training.train_config import TrainConfig


class TrainedPolicy:
    def __init__(self, run: Path, iteration: int | None = None):
        self.run = Path(run)
        self.train_config: TrainConfig = read_config(self.run)
        every = {c.iteration: c for c in checkpoints(self.run)}
        wanted = iteration if iteration is not None else max(every, default=None)
        if wanted not in every:
            raise RunError(f"{self.run} has no checkpoint" +
                           (f" for iteration {iteration}" if iteration is not None else ""))
        self.checkpoint: Checkpoint = every[wanted]
        check_checkpoint(self.checkpoint)
        # The policy of iteration k was trained observing the predictor of iteration k − 1
        # (Algorithm 1 trains the predictor after the policy), so that is the one it acts
        # through; the checkpoint's own predictor is the newer, better one (the seq2seq
        # observer's).
        seen = every.get(self.checkpoint.iteration - 1, self.checkpoint)
        self.predictor: MotionPredictor = load_predictor(seen, self.train_config)
        self.normalizer = load_normalizer(self.checkpoint)
        self.model = PPO.load(self.checkpoint.path / POLICY_FILE, device="cpu")
        self.action_repeat = self.train_config.ppo.action_repeat
        self.base = base_controller(self.train_config.base, self.train_config.seed,
                                    self.train_config.scripted)
        self._held: NDArray[np.float64] | None = None

    @property
    def config(self) -> EnvConfig:
        """The env the policy was trained for (with its own legibility reward)."""
        return self.train_config.env_config(self.train_config.iterations)

    @property
    def method(self) -> str:
        return self.train_config.reward

    def act(self, batch: ReachBatch, active: NDArray[np.bool_] | None = None
            ) -> NDArray[np.float64]:
        obs = self.normalizer.normalize_obs(batch.observe())
        if self._held is None or len(self._held) != batch.num:
            shape = self.model.action_space.shape
            assert shape is not None, "a Box action space"
            self._held = np.zeros((batch.num, *shape))
        decide = batch.t % self.action_repeat == 0
        if decide.any():
            action, _ = self.model.predict(obs[decide], deterministic=True)
            self._held[decide] = action
        return command(self.base, batch, self._held.copy(), self.train_config.residual, active)


def run_source(run: Path, method: str | None = None, env: EnvConfig | None = None) -> Source:
    """A run as a clip source: its method (the run's reward unless named), the run's one
    identity (training/run_dir.py), and the compatibility rule applied."""
    config = check_compatible(run, env)
    return Source(method or config.reward, run_identity(run), partial(TrainedPolicy, run))
