"""Time to a FastApp policy at ≥ 95 % success (target: ≤ 20 min on this 2-core machine).

Trains a FastApp run with the project's defaults (`legible train`'s, a residual on the
scripted reach) for `--iterations` × `--updates` PPO updates, timing each iteration, and
evaluates every checkpoint with `legible evaluate`'s code on the same `--episodes` random
scenarios at the task's 5 cm radius. The baseline, measured in the same run on the same
scenarios, is the scripted reach the policy is a residual on. Prints one JSON line: the
learning curve (wall-clock, env steps and success per checkpoint), the minutes to the first
checkpoint at ≥ 95 %, and the policy's success as a ratio of the baseline's.

    python benchmarks/train_fastapp.py [--iterations 2] [--updates 20] [--episodes 1000]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from record import emit  # benchmarks/record.py

from training.controllers import ScriptedController
from training.evaluate import evaluate
from training.joint import train
from training.policy import TrainedPolicy
from training.run_dir import checkpoints, read_state, start_run
from training.train_config import TrainConfig

TARGET = 0.95


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=2)
    parser.add_argument("--updates", type=int, default=20, help="PPO updates per iteration")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    run = Path(tempfile.mkdtemp(prefix="legible-train-bench-")) / "fastapp"
    config = TrainConfig(iterations=args.iterations,
                         updates_per_iteration=args.updates, seed=args.seed)
    start_run(config, run)
    walls = [0.0]
    start = time.perf_counter()
    for iteration in range(1, args.iterations + 1):
        train(run, iterations=iteration, progress=False)
        walls.append(time.perf_counter() - start)
    curve = []
    for ckpt, wall in zip(checkpoints(run), walls):
        policy = TrainedPolicy(run, ckpt.iteration)
        summary, _ = evaluate(policy, policy.config, args.episodes, seed=0)
        curve.append({"iteration": ckpt.iteration, "wall_min": round(wall / 60, 2),
                      "env_steps": read_state(ckpt)["env_steps"],
                      "success_rate": summary["success_rate"],
                      "collision_rate": summary["collision_rate"]})
    base, _ = evaluate(ScriptedController(seed=args.seed), config.env_config(1), args.episodes,
                       seed=0)
    reached = [c["wall_min"] for c in curve if c["success_rate"] >= TARGET]
    final = curve[-1]["success_rate"]
    emit({
        "benchmark": "train_fastapp", "envs": config.envs, "episodes": args.episodes,
        "curve": curve, "minutes_to_95": reached[0] if reached else None,
        "final_success_rate": final, "baseline": "scripted reach (the residual's base)",
        "baseline_success_rate": base["success_rate"],
        "ratio_success_to_baseline": round(final / base["success_rate"], 3),
        "targets": {"success_rate": TARGET, "minutes": 20},
    })


if __name__ == "__main__":
    main()
