"""The scripted base's planner, fast loops against its plain formulation (the sweep issue's
item 8): every trained run plans 16 IK seeds per episode and checks the shield's look-ahead
every step with it, so its Python overhead is training time.

In one run, on the same scenarios and the same states:

- plan: `_Planner.plan` per scenario (16 IK seeds, the clear-path checks), with the fast
  `ik` and with `reference_ik` (np.linalg.norm, np.linalg.solve, np.clip) in its place;
- raw env: `SB3ReachEnv` stepping with zero actions as training does (32 envs, the bundled
  recipe: planner, shield, resets, physics), both ways; and whether both ways gave the very
  same observations (the plans are bit for bit the same).

    python benchmarks/planner_speed.py [--scenarios 90] [--decisions 40]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from record import emit  # benchmarks/record.py

from training import controllers
from training.config import CATEGORIES, EnvConfig, ScriptedConfig, TrainConfig
from training.controllers import _Planner, reference_ik
from training.joint import _make_env
from training.run_dir import new_predictor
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", type=int, default=90)
    parser.add_argument("--decisions", type=int, default=40)
    args = parser.parse_args()
    config, env = ScriptedConfig(), EnvConfig()
    per = max(1, args.scenarios // len(CATEGORIES))
    scenarios = [scenario(4242, c, i, env) for c in CATEGORIES for i in range(per)]
    _use(reference_ik)
    plain_ms, plain_plans = plan_ms(scenarios, config)
    plain_rate, plain_obs = raw_env(args.decisions)
    _use(FAST_IK)
    fast_ms, fast_plans = plan_ms(scenarios, config)
    fast_rate, fast_obs = raw_env(args.decisions)
    same = all((a is None and b is None) or (a is not None and b is not None
                                               and np.array_equal(a, b))
               for a, b in zip(plain_plans, fast_plans))
    emit({"benchmark": "planner_speed", "scenarios": len(scenarios),
          "plan_ms_plain": round(plain_ms, 2), "plan_ms_fast": round(fast_ms, 2),
          "plan_ratio": round(plain_ms / fast_ms, 2),
          "raw_env_steps_per_s_plain": round(plain_rate), "raw_env_steps_per_s_fast": round(fast_rate),
          "raw_env_ratio": round(fast_rate / plain_rate, 3),
          "plans_identical": bool(same),
          "observations_identical": bool(np.array_equal(plain_obs, fast_obs))})


if __name__ == "__main__":
    main()
