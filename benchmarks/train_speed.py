"""Where a training's time goes: env steps per second of PPO training against the raw
batched environment, and the share of each part.

In one run, with the bundled recipe's settings (32 envs, the scripted base, the shield):

- physics: the same 32 copies stepped by `ArmSim.step` alone with a zero command (the rate
  the simulation allows, no controller, no episode resets);
- raw env: `SB3ReachEnv` stepping with zero actions (base planner, IK, shield, predictor,
  resets, rewards; no PPO);
- training: `training.joint.train` of one iteration of `--updates` PPO updates (Algorithm
  1's first iteration, predictor training included);

and, inside the raw env, the time spent in the base planner's IK, the shield's look-ahead,
the scenario sampler, the physics and the predictor (wall-clock timers around each).
Prints one JSON line; `ratio` is training steps/s over raw env steps/s.

    python benchmarks/train_speed.py [--decisions 24] [--updates 3]
"""

from __future__ import annotations

import argparse
import collections
import functools
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from record import emit  # benchmarks/record.py

from training import controllers, env, residual, sb3_env, sim
from training.config import EnvConfig
from training.joint import _make_env, train
from training.predictor import MotionPredictor
from training.run_dir import latest_checkpoint, new_predictor, read_state, start_run
from training.train_config import TrainConfig

PARTS = {"ik_planner": (controllers._Planner, "plan"), "shield": (residual, "shield"),
         "physics": (sim.ArmSim, "step"), "predictor": (MotionPredictor, "predict"),
         "scenarios": (sb3_env, "random_scenario")}


def _timed(spent: dict[str, float]) -> None:
    """Wrap each part's function with a wall-clock timer (nested calls are not counted
    twice: the shield's and the planner's MuJoCo calls are not the physics')."""
    for label, (owner, name) in PARTS.items():
        original = getattr(owner, name)

        @functools.wraps(original)
        def timed(*args, _f=original, _label=label, **kwargs):
            start = time.perf_counter()
            try:
                return _f(*args, **kwargs)
            finally:
                spent[_label] += time.perf_counter() - start

        setattr(owner, name, timed)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decisions", type=int, default=24, help="raw env: policy decisions")
    parser.add_argument("--updates", type=int, default=3, help="training: PPO updates")
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = TrainConfig(envs=32, seed=1, updates_per_iteration=args.updates, iterations=1)

    physics = sim.ArmSim(EnvConfig(), config.envs)
    rng = np.random.default_rng(0)
    for i in range(config.envs):
        sc = env.random_scenario(rng, physics.config)
        physics.reset(i, sc.start_qpos, sc.goals)
    steps = args.decisions * config.ppo.action_repeat
    start = time.perf_counter()
    for _ in range(steps):
        physics.step(np.zeros((config.envs, 7)))
    physics_rate = steps * config.envs / (time.perf_counter() - start)

    spent: dict[str, float] = collections.defaultdict(float)
    _timed(spent)
    raw = _make_env(config, new_predictor(config))
    raw.seed(0)
    raw.reset()
    raw.step(np.zeros((config.envs, 3)))  # compiles the planner's model
    spent.clear()
    before, start = raw.env_steps, time.perf_counter()
    for _ in range(args.decisions):
        raw.step(np.zeros((config.envs, 3)))
    raw_wall = time.perf_counter() - start
    raw_steps = raw.env_steps - before
    shares = {k: round(v / raw_wall, 3) for k, v in sorted(spent.items(), key=lambda kv: -kv[1])}
    shares["other"] = round(1 - sum(shares.values()), 3)

    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        start_run(config, run)
        start = time.perf_counter()
        train(run, progress=False)
        train_wall = time.perf_counter() - start
        state = read_state(latest_checkpoint(run))
    emit({
        "benchmark": "train_speed", "envs": config.envs,
        "physics_steps_per_s": round(physics_rate), "raw_env_steps_per_s": round(raw_steps / raw_wall),
        "raw_env_ms_per_step": round(1000 * raw_wall / raw_steps, 3),
        "raw_env_share": shares,
        "train_steps_per_s": round(state["env_steps"] / train_wall),
        "train_wall_s": round(train_wall, 1), "train_env_steps": state["env_steps"],
        "ratio": round(state["env_steps"] / train_wall / (raw_steps / raw_wall), 3),
        "physics_ratio": round(raw_steps / raw_wall / physics_rate, 3)})


if __name__ == "__main__":
    main()
