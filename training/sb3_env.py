"""Our batched episodes seen through Stable-Baselines3's `VecEnv` interface.

SB3's own vectorisation steps one Python env per copy; this adapter steps all copies of a
`ReachBatch` as arrays, so the motion predictor runs once per control step for all of them.

The policy decides every `action_repeat` control steps and its command is held in between
(frame skip, `training.residual.held_step`). The env, its limits, rewards and the predictor
still run at every 0.1 s control step; only the policy's decision rate is lower. Under the
0.1 rad/s² acceleration limit one 0.1 s step can change a joint's velocity by 0.008 rad/s at
most, so a single decision barely matters and PPO's credit assignment drowns in noise;
holding it for a few steps is what makes the task learnable in minutes (docs/methods.md,
"Learning").

The adapter also keeps the per-episode figures of the training log (task and legibility
return, success, collision, length) and, while `record_paths` is on, every finished
episode's tool-tip path: the trajectory buffer of Algorithm 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv

from training.config import ResidualConfig
from training.controllers import ScriptedController
from training.env import ReachBatch, random_scenario, spaces
from training.residual import held_step, residual_action_space


@dataclass(frozen=True)
class EpisodeStats:
    success: bool
    collision: bool
    length: int
    task_return: float
    legible_return: float


class SB3ReachEnv(VecEnv):
    """`num` episodes of a ReachBatch as an SB3 VecEnv (autoreset, per-env info dicts)."""

    def __init__(self, batch: ReachBatch, action_repeat: int = 1,
                 base: ScriptedController | None = None,
                 residual: ResidualConfig | None = None):
        obs_space, act_space = spaces(batch.config, batch.obs_dim)
        if base is not None:
            act_space = residual_action_space()
        self.batch = batch
        self.render_mode = None  # nothing to show: clips are rendered by training/clips.py
        super().__init__(batch.num, obs_space, act_space)
        self.action_repeat = action_repeat
        #: The policy's action bends this controller's reach (training/residual.py).
        self.base, self.residual = base, residual or ResidualConfig()
        self.record_paths = False
        self.paths: list[NDArray[np.float64]] = []
        self.completed: list[EpisodeStats] = []
        self._rng = np.random.default_rng()
        self._seed: int | None = None
        self._actions: NDArray | None = None
        #: Control steps simulated so far (all episodes); saved with a checkpoint.
        self.env_steps = 0
        n = batch.num
        self._task, self._legible = np.zeros(n), np.zeros(n)
        self._trace: list[list[NDArray]] = [[] for _ in range(n)]

    def _begin(self, i: int) -> None:
        self.batch.reset_env(i, random_scenario(self._rng, self.batch.config))
        self._task[i] = self._legible[i] = 0.0
        self._trace[i] = [self.batch.history[i, -1].copy()]

    def reset(self) -> NDArray[np.float32]:
        if self._seed is not None:
            self._rng = np.random.default_rng(self._seed)
            self._seed = None
        for i in range(self.num_envs):
            self._begin(i)
        return self.batch.observe()

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Takes effect at the next reset (SB3 calls reset right after seeding)."""
        self._seed = seed
        return [seed] * self.num_envs

    def step_async(self, actions: NDArray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64)

    def step_wait(self):
        assert self._actions is not None, "step_async comes first"
        b, n = self.batch, self.num_envs

        def bookkeeping(active: NDArray[np.bool_], info: dict[str, NDArray]) -> None:
            self._task[active] += info["r_task"][active]
            self._legible[active] += info["r_legible"][active]
            if self.record_paths:
                for i in map(int, np.flatnonzero(active)):
                    self._trace[i].append(b.history[i, -1].copy())

        decision = held_step(b, self.base, self._actions, self.residual, self.action_repeat,
                             bookkeeping)
        self.env_steps += decision.steps
        terminated, truncated, final = decision.terminated, decision.truncated, decision.info
        done = terminated | truncated
        infos: list[dict] = [{} for _ in range(n)]
        if done.any():
            last_obs = b.observe()
            for i in map(int, np.flatnonzero(done)):
                infos[i] = {"terminal_observation": last_obs[i],
                            "TimeLimit.truncated": bool(truncated[i] and not terminated[i])}
                self.completed.append(EpisodeStats(
                    bool(final["success"][i]), bool(final["collision"][i]), int(final["t"][i]),
                    float(self._task[i]), float(self._legible[i])))
                if self.record_paths:
                    self.paths.append(np.array(self._trace[i]))
                self._begin(i)
        return b.observe(), decision.reward.astype(np.float32), done, infos

    def drain(self) -> list[EpisodeStats]:
        """The episodes finished since the last call."""
        out, self.completed = self.completed, []
        return out

    def take_paths(self) -> list[NDArray[np.float64]]:
        """The buffered tool-tip paths, emptying the buffer (Algorithm 1, line 17)."""
        out, self.paths = self.paths, []
        return out

    # SB3 asks these of any VecEnv; ours has no sub-envs to forward them to.
    def close(self) -> None:
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name)] * len(list(self._get_indices(indices)))

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        raise NotImplementedError(f"{type(self).__name__} has no sub-envs to call {method_name}")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))
