"""The joint actor-critic loop (paper Algorithm 1), writing a run directory
(training/run_dir.py, which says what it holds and is the only reader of it).

Each iteration runs `updates_per_iteration` PPO updates (Algorithm 2, Stable-Baselines3) with
the current predictor's encoder states in the observation and, for TrajDist, its predictions
in the reward; the finished episodes' tool-tip paths fill the buffer; then the predictor is
trained on the buffer and the buffer is cleared. Iteration 1 uses FastApp only.

Every iteration starts from a state that its checkpoint holds completely (the env is reset
and every random generator reseeded from (seed, iteration)), so `--resume` after a stop
gives the same run as never stopping, and Ctrl-C loses at most the iteration in progress.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecNormalize
from tqdm import tqdm

from training.config import EnvConfig
from training.env import ReachBatch
from training.plots import plot_training
from training.predictor import MotionPredictor
from training.residual import base_controller
from training.run_dir import (
    FIGURE_FILE,
    METRICS_FILE,
    NORMALIZER_FILE,
    POLICY_FILE,
    PREDICTOR_FILE,
    STATE_FILE,
    check_checkpoint,
    checkpoint_path,
    checkpoints,
    latest_checkpoint,
    load_normalizer,
    load_predictor,
    new_predictor,
    read_config,
    run_digest,
)
from training.sb3_env import EpisodeStats, SB3ReachEnv
from training.train_config import TrainConfig

# What PPO's own update records in SB3's logger (`train/...`), kept per update: a run's
# health (a KL that blows up, an entropy that collapses) is read from these, not guessed.
PPO_DIAGNOSTICS = ("approx_kl", "clip_fraction", "entropy_loss", "explained_variance",
                   "value_loss", "policy_gradient_loss", "std")

METRIC_COLUMNS = (
    "kind", "iteration", "update", "env_steps", "reward", "arrival_distance", "episodes",
    "success_rate",
    "collision_rate", "episode_length", "task_reward", "legible_reward",
    "predictor_train_loss", "predictor_val_loss", "predictor_val_l2",
    *(f"ppo_{k}" for k in PPO_DIAGNOSTICS),
)


class Curriculum:
    """The arrival radius now (see CurriculumConfig); saved with every checkpoint."""

    def __init__(self, config: TrainConfig, radius: float | None = None):
        self.config = config.curriculum
        final = config.env.rewards.arrival_distance
        self.final = final
        self.radius = radius if radius is not None else (
            max(self.config.start, final) if self.config else final)

    def apply(self, env: EnvConfig) -> EnvConfig:
        return dataclasses.replace(env, rewards=dataclasses.replace(
            env.rewards, arrival_distance=self.radius))

    def update(self, success_rate: float) -> bool:
        """Tighten after a successful update; True when the radius changed."""
        if self.config is None or self.radius <= self.final or success_rate <= self.config.target:
            return False
        self.radius = max(self.final, self.radius * self.config.factor)
        return True


def iteration_seed(seed: int, iteration: int) -> int:
    return int(np.random.SeedSequence([seed, iteration]).generate_state(1)[0])


def _save_checkpoint(run: Path, iteration: int, model: PPO, venv: VecNormalize,
                     predictor: MotionPredictor, curriculum: Curriculum,
                     train_s: float = 0.0) -> None:
    """Write the iteration's checkpoint into a temporary folder and rename it into place."""
    final = checkpoint_path(run, iteration)
    tmp = final.with_name(final.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    model.save(tmp / POLICY_FILE)
    venv.save(str(tmp / NORMALIZER_FILE))
    torch.save(predictor.state_dict(), tmp / PREDICTOR_FILE)
    raw = venv.venv
    assert isinstance(raw, SB3ReachEnv), "a run trains on SB3ReachEnv (training/sb3_env.py)"
    (tmp / STATE_FILE).write_text(json.dumps(
        {"iteration": iteration, "num_timesteps": model.num_timesteps,
         "env_steps": raw.env_steps, "arrival_distance": curriculum.radius,
         # seconds of training up to here, over every session that worked on the run
         "train_s": round(train_s, 1),
         "config_digest": run_digest(run)}, indent=1))
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)


# -- metrics --------------------------------------------------------------------------------
class _MetricsLog:
    """Appends rows to metrics.csv (flushed at once: a stopped run keeps its curve)."""

    def __init__(self, path: Path, keep_through_iteration: int | None):
        rows = []
        if keep_through_iteration is not None and path.exists():
            with open(path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["iteration"]) <= keep_through_iteration]
        self.file = open(path, "w", newline="")  # noqa: SIM115 (open while the run lasts)
        self.writer = csv.DictWriter(self.file, METRIC_COLUMNS)
        self.writer.writeheader()
        self.writer.writerows(rows)
        self.file.flush()

    def write(self, row: dict) -> None:
        self.writer.writerow({k: _fmt(row.get(k, "")) for k in METRIC_COLUMNS})
        self.file.flush()

    def close(self) -> None:
        self.file.close()


def _fmt(value) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def summarize(episodes: list[EpisodeStats]) -> dict[str, float]:
    if not episodes:
        return {"episodes": 0}
    return {"episodes": len(episodes),
            "success_rate": float(np.mean([e.success for e in episodes])),
            "collision_rate": float(np.mean([e.collision for e in episodes])),
            "episode_length": float(np.mean([e.length for e in episodes])),
            "task_reward": float(np.mean([e.task_return for e in episodes])),
            "legible_reward": float(np.mean([e.legible_return for e in episodes]))}


class _UpdateLogger(BaseCallback):
    """One metrics row and one tick of the progress bar per PPO update.

    A rollout's row is written once PPO has updated on it, with the update's diagnostics
    from SB3's logger: SB3 records them in `train()`, after the rollout ends and before the
    next one starts (`_on_rollout_start`), and the last update's when `learn` returns
    (`flush`)."""

    def __init__(self, env: SB3ReachEnv, log: _MetricsLog, bar: tqdm, iteration: int,
                 env_config: EnvConfig, first_update: int, curriculum: Curriculum):
        super().__init__()
        self.env, self.log, self.bar = env, log, bar
        self.iteration, self.env_config = iteration, env_config
        self.update = first_update
        self.curriculum = curriculum
        self.pending: dict | None = None

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        self.flush()

    def flush(self) -> None:
        """Write the pending rollout's row with the diagnostics of the update made on it."""
        if self.pending is None:
            return
        recorded = self.model.logger.name_to_value
        self.log.write({**self.pending, **{f"ppo_{k}": float(recorded[f"train/{k}"])
                                           for k in PPO_DIAGNOSTICS if f"train/{k}" in recorded}})
        self.pending = None

    def _on_rollout_end(self) -> None:
        self.update += 1
        stats = summarize(self.env.drain())
        self.pending = {"kind": "ppo", "iteration": self.iteration, "update": self.update,
                        "env_steps": self.env.env_steps, "reward": self.env_config.reward,
                        "arrival_distance": self.curriculum.radius, **stats}
        if stats["episodes"]:
            if self.curriculum.update(stats["success_rate"]):
                self.env.batch.config = self.curriculum.apply(self.env_config)
            self.bar.set_postfix(it=self.iteration, success=f"{stats['success_rate']:.2f}",
                                 task=f"{stats['task_reward']:.0f}",
                                 legible=f"{stats['legible_reward']:.3f}")
        self.bar.update(1)


# -- training -------------------------------------------------------------------------------
def _make_env(config: TrainConfig, predictor: MotionPredictor) -> SB3ReachEnv:
    batch = ReachBatch(config.env_config(1), config.envs, predictor)
    base = base_controller(config.base, config.seed, config.scripted)
    return SB3ReachEnv(batch, config.ppo.action_repeat, base, config.residual)


def _new_model(config: TrainConfig, venv: VecNormalize) -> PPO:
    p = config.ppo
    return PPO("MlpPolicy", venv, learning_rate=p.learning_rate, n_steps=p.n_steps,
               batch_size=p.batch_size, n_epochs=p.n_epochs, gamma=p.gamma,
               gae_lambda=p.gae_lambda, clip_range=p.clip_range, ent_coef=p.ent_coef,
               vf_coef=p.vf_coef, max_grad_norm=p.max_grad_norm,
               policy_kwargs={"net_arch": {"pi": list(p.hidden), "vf": list(p.hidden)},
                              "log_std_init": p.log_std_init},
               use_sde=config.sde, seed=config.seed, device="cpu", verbose=0)


def train(out: Path, iterations: int | None = None, progress: bool = True,
          threads: int = 1, after_iteration: Callable[[int], None] | None = None) -> Path:
    """Run (or continue) the loop of the run in `out` until `iterations` (default: the
    config's) are done; returns the last checkpoint's folder. `threads`: torch's (small
    networks: one is fastest and deterministic; a sweep trial given more CPUs uses them).
    `after_iteration(k)` is called once iteration k's checkpoint is in place (a sweep
    shares iteration 1 with its other trials from there)."""
    config = read_config(out)
    iterations = iterations or config.iterations
    torch.set_num_threads(threads)
    found = checkpoints(out)
    if found:
        ckpt = found[-1]
        state = check_checkpoint(ckpt)
        predictor = load_predictor(ckpt, config)
        raw = _make_env(config, predictor)
        venv = load_normalizer(ckpt, raw)
        model = PPO.load(ckpt.path / POLICY_FILE, env=venv, device="cpu")
        raw.env_steps = state["env_steps"]
        curriculum = Curriculum(config, state["arrival_distance"])
        done = ckpt.iteration
        trained_s = float(state.get("train_s", 0.0))
    else:
        predictor = new_predictor(config)
        raw = _make_env(config, predictor)
        venv = VecNormalize(raw, norm_obs=True, norm_reward=config.ppo.norm_reward,
                            gamma=config.ppo.gamma)
        model = _new_model(config, venv)
        curriculum = Curriculum(config)
        _save_checkpoint(out, 0, model, venv, predictor, curriculum)
        done = 0
        trained_s = 0.0
    log = _MetricsLog(out / METRICS_FILE, keep_through_iteration=done)
    per_iter = config.updates_per_iteration
    bar = tqdm(total=iterations * per_iter, initial=done * per_iter, unit="update",
               desc=f"train {config.reward}", disable=not progress, dynamic_ncols=True)
    try:
        for iteration in range(done + 1, iterations + 1):
            began = time.perf_counter()
            _run_iteration(config, iteration, model, venv, raw, predictor, log, bar, curriculum)
            trained_s += time.perf_counter() - began
            _save_checkpoint(out, iteration, model, venv, predictor, curriculum, trained_s)
            if after_iteration is not None:
                after_iteration(iteration)
    finally:
        bar.close()
        log.close()
        plot_training(out / METRICS_FILE, out / FIGURE_FILE)
    return latest_checkpoint(out).path


def _run_iteration(config: TrainConfig, iteration: int, model: PPO, venv: VecNormalize,
                   raw: SB3ReachEnv, predictor: MotionPredictor, log: _MetricsLog,
                   bar: tqdm, curriculum: Curriculum) -> None:
    seed = iteration_seed(config.seed, iteration)
    set_random_seed(seed)
    venv.seed(seed)
    env_config = config.env_config(iteration)
    raw.batch.config = curriculum.apply(env_config)
    model._last_obs = None  # start the iteration from a fresh reset of every episode
    raw.record_paths = True
    first = (iteration - 1) * config.updates_per_iteration
    callback = _UpdateLogger(raw, log, bar, iteration, env_config, first, curriculum)
    model.learn(config.updates_per_iteration * config.ppo.n_steps * config.envs,
                callback=callback, reset_num_timesteps=False, progress_bar=False)
    callback.flush()
    paths = raw.take_paths()
    raw.record_paths = False
    # A buffer without one episode longer than the horizon (only in tiny runs) leaves the
    # predictor as it was; the metrics row then has no losses.
    usable = any(len(p) > config.predictor.horizon for p in paths)
    losses = predictor.train(paths, np.random.default_rng(seed)) if usable else {}
    log.write({"kind": "predictor", "iteration": iteration, "episodes": len(paths),
               **{f"predictor_{k}": v for k, v in losses.items()}})

