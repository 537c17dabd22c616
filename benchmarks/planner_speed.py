"""The scripted base's planner, fast loops against its plain formulation (the sweep issue's
item 8): every trained run plans 16 IK seeds per episode and checks the shield's look-ahead
every step with it, so its Python overhead is training time.

In one run, on the same scenarios and the same states:

- plan: `_Planner.plan` per scenario (16 IK seeds, the clear-path checks), with the fast
  `ik` and with `reference_ik` (np.linalg.norm, np.linalg.solve, np.clip) in its place;
- raw env: `SB3ReachEnv` stepping with zero actions as training does (32 envs, the bundled
  recipe: planner, shield, resets, physics), both ways;
- training: one iteration of `--updates` PPO updates of `legible train` (the predictor's
  training after it included), both ways, and whether both saved the very same policy
  weights (the plans, and so the training, are bit for bit the same), as the plans and the
  raw env's observations.

Each way runs `--rounds` times, alternated, and keeps its best time (the machine's load
varies between them).

    python benchmarks/planner_speed.py [--scenarios 90] [--decisions 40] [--updates 20]
                                       [--rounds 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np
from record import emit  # benchmarks/record.py

from training import controllers
from training.config import CATEGORIES, EnvConfig, ScriptedConfig, TrainConfig
from training.controllers import _Planner, reference_ik
from training.joint import _make_env, train
from training.run_dir import new_predictor, start_run
from training.scenarios import scenario

FAST_IK = _Planner.ik


def _use(ik) -> None:
    controllers._Planner.ik = ik


def plan_ms(scenarios, config: ScriptedConfig) -> tuple[float, list]:
    planner = _Planner(EnvConfig(), config)
    plans, start = [], time.perf_counter()
    for sc in scenarios:
        goal = sc.goals[sc.true_goal] + [0.0, 0.0, config.aim_offset]
        plans.append(planner.plan(sc.start_qpos, goal, np.random.default_rng([0, sc.seed,
                                                                               sc.index])))
    return 1000 * (time.perf_counter() - start) / len(scenarios), plans


def raw_env(decisions: int) -> tuple[float, np.ndarray]:
    """Env steps per second of the raw env with zero actions, and its last observation."""
    config = TrainConfig(envs=32, seed=1, updates_per_iteration=1, iterations=1)
    env = _make_env(config, new_predictor(config))
    env.seed(0)
    env.reset()
    env.step(np.zeros((config.envs, 3)))  # compiles the planner's model
    before, start = env.env_steps, time.perf_counter()
    for _ in range(decisions):
        obs, *_ = env.step(np.zeros((config.envs, 3)))
    return (env.env_steps - before) / (time.perf_counter() - start), obs


def training(updates: int) -> tuple[float, bytes]:
    """Wall seconds of one iteration of `updates` PPO updates of `legible train` (the
    bundled recipe's 32 envs, seed 1; the predictor's training included), and the policy it
    saved (the bytes of its weights: the same with either planner)."""
    config = TrainConfig(envs=32, seed=1, updates_per_iteration=updates, iterations=1)
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        start_run(config, run)
        start = time.perf_counter()
        train(run, progress=False)
        wall = time.perf_counter() - start
        with zipfile.ZipFile(run / "checkpoints" / "iter-0001" / "policy.zip") as z:
            weights = z.read("policy.pth")
    return wall, weights


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", type=int, default=90)
    parser.add_argument("--decisions", type=int, default=40)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--updates", type=int, default=20, help="training: PPO updates")
    args = parser.parse_args()
    config, env = ScriptedConfig(), EnvConfig()
    per = max(1, args.scenarios // len(CATEGORIES))
    scenarios = [scenario(4242, c, i, env) for c in CATEGORIES for i in range(per)]
    raw_env(2)  # warms up what the first env built would pay for (torch, the models)
    plain_ms = fast_ms = plain_train = fast_train = np.inf
    plain_rate = fast_rate = 0.0
    for _ in range(args.rounds):  # alternated, the best of each: the machine's load varies
        _use(reference_ik)
        ms, plain_plans = plan_ms(scenarios, config)
        rate, plain_obs = raw_env(args.decisions)
        wall, plain_weights = training(args.updates)
        plain_ms, plain_rate, plain_train = min(plain_ms, ms), max(plain_rate, rate), min(
            plain_train, wall)
        _use(FAST_IK)
        ms, fast_plans = plan_ms(scenarios, config)
        rate, fast_obs = raw_env(args.decisions)
        wall, fast_weights = training(args.updates)
        fast_ms, fast_rate, fast_train = min(fast_ms, ms), max(fast_rate, rate), min(
            fast_train, wall)
    same = all((a is None and b is None) or (a is not None and b is not None
                                               and np.array_equal(a, b))
               for a, b in zip(plain_plans, fast_plans))
    emit({"benchmark": "planner_speed", "scenarios": len(scenarios),
          "plan_ms_plain": round(plain_ms, 2), "plan_ms_fast": round(fast_ms, 2),
          "plan_ratio": round(plain_ms / fast_ms, 2),
          "raw_env_steps_per_s_plain": round(plain_rate), "raw_env_steps_per_s_fast": round(fast_rate),
          "raw_env_ratio": round(fast_rate / plain_rate, 3),
          "train_updates": args.updates, "train_s_plain": round(plain_train, 1),
          "train_s_fast": round(fast_train, 1),
          "train_ratio": round(plain_train / fast_train, 3),
          "plans_identical": bool(same),
          "observations_identical": bool(np.array_equal(plain_obs, fast_obs)),
          "policies_identical": plain_weights == fast_weights})


if __name__ == "__main__":
    main()
