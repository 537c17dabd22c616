"""The reaching task as a Gymnasium environment, single (`ReachEnv`) and batched
(`ReachVectorEnv`).

Both are thin shells over `ReachBatch`, which holds B episodes as arrays: the single env is
a batch of one, so the two can never drift apart. Importing this module registers
``legible/Reach-v0``: ``gymnasium.make("legible/Reach-v0", reward="effdist")`` and
``gymnasium.make_vec("legible/Reach-v0", num_envs=8, vectorization_mode="vector_entry_point")``.

Observation (float32), in this order (`observation_layout` gives the slices):
    joint angles (7) · joint velocities (7) · last H tool-tip positions, oldest first (3H) ·
    true goal position (3) · distances to all goals, true goal first, then the others in
    left-to-right order (N) · every goal's position relative to the tool tip, in the same
    order and in the episode's reach frame (3N, see `reach_frame`) · predictor encoder
    state (E, zeros without a predictor). A policy needs the directions to the *other*
    goals to move away from them (distances alone do not say which way they lie).
Action: desired joint velocities (rad/s), Box(−0.5, 0.5)⁷; `control.py` applies the limits.
Reward: r_task + ω · r_legible with the configured method's reward (contracts/methods.py);
every method's term is also returned in `info` for logging (one that needs the predictor's
forecast, like TrajDist, only when it is the reward: the others skip the decoder). t in
EffDist/TrajDist is the index of the state the step arrives at (1 for the first step of an episode).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from contracts import methods
from training import rewards
from training.config import ARM_JOINTS, CATEGORIES, EnvConfig
from training.prediction import ConstantVelocityPredictor, Predictor
from training.scenarios import Scenario, scenario
from training.sim import ArmSim

ENV_ID = "legible/Reach-v0"
#: The residual task over the scripted reach, which the bundled policies solve
#: (training/residual_env.py).
RESIDUAL_ENV_ID = "legible/ResidualReach-v0"
N_JOINTS = len(ARM_JOINTS)


def observation_layout(config: EnvConfig) -> dict[str, slice]:
    """Name → slice of each part of the observation vector."""
    sizes = {"qpos": N_JOINTS, "qvel": N_JOINTS, "ee_history": 3 * config.history_len,
             "goal": 3, "distances": config.scene.n_goals,
             "goal_offsets": 3 * config.scene.n_goals,
             "encoder_state": config.encoder_state_dim}
    layout, start = {}, 0
    for name, size in sizes.items():
        layout[name] = slice(start, start + size)
        start += size
    return layout


def reach_frame(start: NDArray[np.float64], goal: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3, 3) rows x̂, ŷ, ẑ of an episode's reach frame: x̂ the horizontal direction from the
    tool tip's start to the true goal, ẑ up, ŷ = ẑ × x̂ (to the left of the reach).

    Which way a goal lies *relative to the reach* is what legibility is about, and it reads
    the same in every scenario in this frame; the world frame would make a policy learn the
    rotation first."""
    x = np.array([goal[0] - start[0], goal[1] - start[1], 0.0])
    norm = np.linalg.norm(x)
    x = x / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])
    z = np.array([0.0, 0.0, 1.0])
    return np.stack([x, np.cross(z, x), z])


def make_config(config: EnvConfig | None = None, **overrides: Any) -> EnvConfig:
    """A config from an optional base and top-level field overrides (reward=..., omega=...)."""
    base = config or EnvConfig()
    return dataclasses.replace(base, **overrides) if overrides else base


class ReachBatch:
    """B reaching episodes advanced together; all state is arrays with a leading B axis."""

    def __init__(self, config: EnvConfig, num: int, predictor: Predictor | None = None):
        self.config = config
        self.num = num
        self.sim = ArmSim(config, num)
        self.predictor = predictor or ConstantVelocityPredictor(config.prediction_len,
                                                                config.encoder_state_dim)
        n, h = config.scene.n_goals, config.history_len
        self.goals = np.zeros((num, n, 3))
        self.true_goal = np.zeros(num, dtype=int)
        self.t = np.zeros(num, dtype=int)
        self.history = np.zeros((num, h, 3))
        self.distance = np.zeros(num)
        self.encoder_state = np.zeros((num, config.encoder_state_dim))
        self.predicted = np.zeros((num, config.prediction_len, 3))
        self.scenarios: list[Scenario | None] = [None] * num
        #: Each episode's reach frame (rows x̂, ŷ, ẑ), fixed at its reset.
        self.frames = np.tile(np.eye(3), (num, 1, 1))
        self.obs_dim = observation_layout(config)["encoder_state"].stop
        # Distances are reported true goal first: a per-env permutation of goal indices.
        self._order = np.zeros((num, n), dtype=int)

    def reset_env(self, i: int, sc: Scenario) -> None:
        self.sim.reset(i, sc.start_qpos, sc.goals)
        self.scenarios[i] = sc
        self.goals[i] = sc.goals
        self.true_goal[i] = sc.true_goal
        others = [g for g in range(len(sc.goals)) if g != sc.true_goal]
        self._order[i] = [sc.true_goal, *others]
        self.t[i] = 0
        ee = self.sim.ee()[i]
        self.frames[i] = reach_frame(ee, sc.goals[sc.true_goal])
        self.history[i] = ee  # a short history is padded with the first position
        self.distance[i] = np.linalg.norm(ee - sc.goals[sc.true_goal])
        # The first observation needs the encoder's state; the forecast is not read before
        # the next step makes a new one, so the decoder (most of the cost) does not run.
        enc, _ = self.predictor.predict(self.history[i:i + 1], positions=False)
        self.encoder_state[i] = enc[0]

    @property
    def _wants_predictions(self) -> bool:
        """Whether the configured reward reads the forecast (only then the decoder runs).
        A property: training swaps the config between iterations (FastApp first)."""
        return methods.get(self.config.reward).needs_predictions

    def observe(self) -> NDArray[np.float32]:
        b = np.arange(self.num)
        ee = self.history[:, -1]
        d_all = rewards.goal_distances(ee, self.goals)
        ordered = np.take_along_axis(self.goals, self._order[..., None], 1)  # true first
        offsets = np.einsum("bij,bnj->bni", self.frames, ordered - ee[:, None])
        parts = [self.sim.qpos(), self.sim.qvel(), self.history.reshape(self.num, -1),
                 self.goals[b, self.true_goal], np.take_along_axis(d_all, self._order, 1),
                 offsets.reshape(self.num, -1), self.encoder_state]
        return np.concatenate(parts, axis=1).astype(np.float32)

    def step(self, actions: NDArray, active: NDArray[np.bool_] | None = None
             ) -> tuple[NDArray, NDArray, NDArray, dict[str, NDArray]]:
        """One control step; returns reward, terminated, truncated, info (arrays of B)."""
        cfg = self.config
        collided = self.sim.step(actions, active)
        ee = self.sim.ee()
        self.t += 1 if active is None else active.astype(int)
        self.history = np.concatenate([self.history[:, 1:], ee[:, None]], axis=1)
        self.encoder_state, predicted = self.predictor.predict(self.history,
                                                                self._wants_predictions)
        if predicted is not None:
            self.predicted = predicted
        d_prev, d_now = self.distance, np.linalg.norm(ee - self.goals[np.arange(self.num),
                                                                      self.true_goal], axis=1)
        self.distance = d_now
        inputs = rewards.RewardInputs(
            ee=ee, goals=self.goals, true_goal=self.true_goal, t=self.t, d_prev=d_prev,
            d_now=d_now, time_constant=cfg.rewards.time_constant,
            predicted=self.predicted if self._wants_predictions else None)
        legible = {name: np.asarray(reward(inputs), dtype=float)
                   for name, reward in _step_rewards(cfg.reward, methods.names()).items()}
        rc = cfg.rewards
        r_task = rewards.task_reward(d_now, collided, rc.arrival_distance, rc.arrival_reward,
                                     rc.collision_reward)
        r_legible = legible[cfg.reward]
        reward = rewards.total_reward(r_task, r_legible, cfg.legibility_weight)
        arrived = d_now < rc.arrival_distance
        terminated = arrived | collided
        truncated = ~terminated & (self.t >= cfg.max_episode_steps)
        info = {"success": arrived & ~collided, "collision": collided, "distance": d_now,
                "t": self.t.copy(), "r_task": r_task, "r_legible": r_legible,
                **{f"r_{k}": v for k, v in legible.items()}}
        return reward, terminated, truncated, info


@functools.cache
def _step_rewards(reward: str, registered: tuple[str, ...]) -> dict[str, Callable]:
    """The rewards a step computes: the configured one and, for the log, every other that
    needs no forecast (cached per reward and registry)."""
    chosen = methods.get(reward)
    return {spec.name: methods.resolve(spec.reward)
            for spec in map(methods.get, methods.trained_methods())
            if spec == chosen or not spec.needs_predictions}


def spaces(config: EnvConfig, obs_dim: int) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    v = config.limits.max_velocity
    action = gym.spaces.Box(-v, v, shape=(N_JOINTS,), dtype=np.float32)
    obs = gym.spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
    return obs, action


def random_scenario(rng: np.random.Generator, config: EnvConfig) -> Scenario:
    """A training scenario: uniform category, fresh scenario seed from the env's generator."""
    cats = [c for c in CATEGORIES if c != "middle" or config.scene.n_goals % 2]
    return scenario(int(rng.integers(2**31)), str(rng.choice(cats)), 0, config)


def _scenario_from_options(options: dict | None, rng: np.random.Generator,
                           config: EnvConfig) -> Scenario:
    """options: {"scenario": Scenario} or {"seed", "category", "index"}; else random."""
    options = options or {}
    if "scenario" in options:
        return options["scenario"]
    if "category" in options:
        return scenario(int(options.get("seed", 0)), options["category"],
                        int(options.get("index", 0)), config)
    return random_scenario(rng, config)


class ReachEnv(gym.Env):
    """One reaching episode at a time (a `ReachBatch` of one)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, config: EnvConfig | None = None, *, render_mode: str | None = None,
                 predictor: Predictor | None = None, width: int = 640, height: int = 480,
                 **overrides: Any):
        self.config = make_config(config, **overrides)
        self.batch = ReachBatch(self.config, 1, predictor)
        self.observation_space, self.action_space = spaces(self.config, self.batch.obs_dim)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1 / self.config.physics.control_period)}
        self._render_size = (width, height)
        self._renderer: mujoco.Renderer | None = None

    @property
    def scenario(self) -> Scenario | None:
        return self.batch.scenarios[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.batch.reset_env(0, _scenario_from_options(options, self.np_random, self.config))
        scenario = self.batch.scenarios[0]
        assert scenario is not None  # reset_env set it
        return self.batch.observe()[0], {"scenario": scenario.key()}

    def step(self, action):
        if self.scenario is None:
            raise RuntimeError("call reset() before step()")
        return self.outcome(*self.batch.step(np.asarray(action)[None]))

    def outcome(self, reward: NDArray, terminated: NDArray, truncated: NDArray,
                info: dict[str, NDArray]) -> tuple:
        """Gymnasium's step tuple from the batch's arrays of one: what a wrapper that steps
        the batch itself (training.residual_env) returns too."""
        obs = self.batch.observe()[0]
        return (obs, float(reward[0]), bool(terminated[0]), bool(truncated[0]),
                {k: v[0].item() for k, v in info.items()})

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            w, h = self._render_size
            self._renderer = mujoco.Renderer(self.batch.sim.model, height=h, width=w)
        self._renderer.update_scene(self.batch.sim.data(0), camera=self.batch.sim.index.camera)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class ReachVectorEnv(VectorEnv):
    """num_envs episodes stepped in one call, arrays in and out; autoreset in the same step.

    A finished episode is reset at once: the returned observation is the new episode's,
    and ``info["final_obs"]`` / ``info["final_info"]`` (masked by ``info["_final_obs"]``)
    hold the last observation and info of the one that ended, as SB3 and CleanRL expect.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 8, config: EnvConfig | None = None, *,
                 predictor: Predictor | None = None, **overrides: Any):
        self.config = make_config(config, **overrides)
        self.num_envs = num_envs
        self.batch = ReachBatch(self.config, num_envs, predictor)
        self.single_observation_space, self.single_action_space = spaces(self.config,
                                                                          self.batch.obs_dim)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._rng = np.random.default_rng()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self.action_space.seed(seed)
        scenarios = (options or {}).get("scenarios")
        for i in range(self.num_envs):
            sc = scenarios[i] if scenarios is not None else random_scenario(self._rng, self.config)
            self.batch.reset_env(i, sc)
        return self.batch.observe(), {}

    def step(self, actions):
        reward, terminated, truncated, step_info = self.batch.step(np.asarray(actions))
        info: dict[str, object] = dict(step_info)  # Gymnasium's vector info: arrays and dicts
        obs = self.batch.observe()
        done = terminated | truncated
        if done.any():
            info["final_obs"] = np.where(done[:, None], obs, 0.0)
            info["_final_obs"] = done
            info["final_info"] = {k: v.copy() for k, v in step_info.items()}
            for i in map(int, np.flatnonzero(done)):
                self.batch.reset_env(i, random_scenario(self._rng, self.config))
            obs = self.batch.observe()
        return obs, reward.astype(np.float64), terminated, truncated, info


gym.register(id=ENV_ID, entry_point="training.env:ReachEnv",
             vector_entry_point="training.env:ReachVectorEnv")
gym.register(id=RESIDUAL_ENV_ID, entry_point="training.residual_env:ResidualReachEnv")
