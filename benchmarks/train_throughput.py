"""Environment steps per second of PPO training: our batched path against SB3's usual one.

Both sides run Stable-Baselines3's PPO with the project's settings on the TrajDist reward
(the costliest: the predictor's decoder runs every step) with a `MotionPredictor` plugged in:

- batched (ours): `SB3ReachEnv` over one `ReachBatch`: one physics loop and one predictor
  call per step for all environments;
- baseline: SB3's `DummyVecEnv` over `ReachEnv` copies, each calling the predictor itself.

We did not write our own PPO: one would be worth it only if it beat SB3 by 1.5x, and the
time per step goes to the simulation and the predictor more than to PPO.
Prints one JSON line.

    python benchmarks/train_throughput.py [--envs 16] [--updates 3]
"""

from __future__ import annotations

import argparse
import time

import torch
from record import emit  # benchmarks/record.py
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from training.config import EnvConfig
from training.env import ReachBatch, ReachEnv
from training.predictor import MotionPredictor
from training.sb3_env import SB3ReachEnv
from training.train_config import PPOConfig


def timed_learn(venv, ppo: PPOConfig, updates: int, envs: int) -> dict:
    model = PPO("MlpPolicy", VecNormalize(venv, gamma=ppo.gamma), n_steps=ppo.n_steps,
                batch_size=ppo.batch_size, n_epochs=ppo.n_epochs, learning_rate=ppo.learning_rate,
                use_sde=ppo.use_sde, seed=0, device="cpu", verbose=0)
    model.learn(ppo.n_steps * envs)  # warm-up: first rollout, first update
    start = time.perf_counter()
    model.learn(updates * ppo.n_steps * envs, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    return {"wall_s": wall, "steps_per_s": updates * ppo.n_steps * envs / wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--updates", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = EnvConfig(reward="trajdist")
    ppo = PPOConfig(n_steps=128, action_repeat=1, use_sde=True)  # a bare policy, as measured
    predictor = MotionPredictor()
    ours = timed_learn(SB3ReachEnv(ReachBatch(config, args.envs, predictor), 1), ppo,
                       args.updates, args.envs)
    base = timed_learn(DummyVecEnv([lambda: ReachEnv(config, predictor=predictor)
                                    for _ in range(args.envs)]), ppo, args.updates, args.envs)
    emit({"benchmark": "train_throughput", "envs": args.envs,
                      "batched_steps_per_s": round(ours["steps_per_s"], 1),
                      "dummyvecenv_steps_per_s": round(base["steps_per_s"], 1),
                      "ratio": round(ours["steps_per_s"] / base["steps_per_s"], 2)})


if __name__ == "__main__":
    main()
