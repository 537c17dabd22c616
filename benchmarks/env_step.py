"""Simulated seconds per wall-clock second: our env (single and batched) vs FetchReach-v4.

gymnasium-robotics' own Fetch envs need mujoco 3.3.0 (they assert under our pinned 4.0.1),
so FetchReach-v4 runs in a separate virtual environment that this script creates once under
benchmarks/.venv-fetch (mujoco 3.3.0, gymnasium 1.4.0, gymnasium-robotics 1.4.2). Both sides
take uniformly random actions and reset when an episode ends, for the same wall time, in the
same run. Prints one JSON line.

    python benchmarks/env_step.py [--seconds 5] [--envs 16]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import textwrap
import time
import venv
from pathlib import Path

import numpy as np
from record import emit  # benchmarks/record.py

FETCH_VENV = Path(__file__).resolve().parent / ".venv-fetch"
FETCH_PINS = ["mujoco==3.3.0", "gymnasium==1.4.0", "gymnasium-robotics==1.4.2"]

FETCH_SNIPPET = textwrap.dedent("""
    import json, sys, time, gymnasium as gym, gymnasium_robotics
    gym.register_envs(gymnasium_robotics)
    env = gym.make("FetchReach-v4"); env.reset(seed=0); env.action_space.seed(0)
    seconds = float(sys.argv[1]); n = 0; start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, te, tr, _ = env.step(env.action_space.sample()); n += 1
        if te or tr: env.reset()
    wall = time.perf_counter() - start
    print(json.dumps({"steps": n, "wall": wall, "dt": env.unwrapped.dt}))
""")


def fetch_python() -> Path:
    python = FETCH_VENV / "bin" / "python"
    if not python.exists():
        print(f"creating {FETCH_VENV} for FetchReach-v4 ({', '.join(FETCH_PINS)})", file=sys.stderr)
        venv.create(FETCH_VENV, with_pip=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", *FETCH_PINS], check=True)
    return python


def measure_fetch(seconds: float) -> dict:
    out = subprocess.run([str(fetch_python()), "-c", FETCH_SNIPPET, str(seconds)],
                         check=True, capture_output=True, text=True).stdout
    r = json.loads(out.strip().splitlines()[-1])
    return {"steps_per_s": r["steps"] / r["wall"], "sim_s_per_s": r["steps"] * r["dt"] / r["wall"]}


def measure_single(seconds: float) -> dict:
    from training.env import ReachEnv

    env = ReachEnv()
    env.reset(seed=0)
    env.action_space.seed(0)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, te, tr, _ = env.step(env.action_space.sample())
        n += 1
        if te or tr:
            env.reset()
    wall = time.perf_counter() - start
    dt = env.config.physics.control_period
    return {"steps_per_s": n / wall, "sim_s_per_s": n * dt / wall}


def measure_batched(seconds: float, num: int) -> dict:
    from training.env import ReachVectorEnv

    env = ReachVectorEnv(num)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    v = env.config.limits.max_velocity
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        env.step(rng.uniform(-v, v, size=(num, 7)).astype(np.float32))
        n += num
    wall = time.perf_counter() - start
    dt = env.config.physics.control_period
    return {"steps_per_s": n / wall, "sim_s_per_s": n * dt / wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--envs", type=int, default=16)
    args = parser.parse_args()
    from training.config import PhysicsConfig

    fetch = measure_fetch(args.seconds)
    single = measure_single(args.seconds)
    batched = measure_batched(args.seconds, args.envs)
    physics = PhysicsConfig()
    emit({
        "benchmark": "env_step",
        "ours_single_sim_s_per_s": round(single["sim_s_per_s"], 1),
        "ours_single_steps_per_s": round(single["steps_per_s"], 1),
        "ours_batched_sim_s_per_s": round(batched["sim_s_per_s"], 1),
        "ours_batched_envs": args.envs,
        "fetchreach_v4_sim_s_per_s": round(fetch["sim_s_per_s"], 1),
        "fetchreach_v4_steps_per_s": round(fetch["steps_per_s"], 1),
        "ratio_single": round(single["sim_s_per_s"] / fetch["sim_s_per_s"], 2),
        "ratio_batched": round(batched["sim_s_per_s"] / fetch["sim_s_per_s"], 2),
        "target_ratio_single": 3.0,
        "timestep_s": physics.timestep,
        "substeps": physics.substeps,
        "control_period_s": physics.control_period,
    })


if __name__ == "__main__":
    main()
