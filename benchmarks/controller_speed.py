"""The scripted reach's planning speed: the IK's 3 × 3 solve as training/controllers.py
does it (`solve_spd3`, the adjugate on Python floats) against numpy's bare LAPACK kernel
for one right-hand side (`numpy.linalg._umath_linalg.solve1`, a private module, called here
only as the baseline it replaced) and against the public `np.linalg.solve` (the same
kernel through its wrapper), in one process, rounds interleaved so that all three see the
machine's same hour.

`ratio` is this solve's time per plan over the kernel's (target: at most 1.10). The two
kernels' plans agree bit for bit; the adjugate's differ in the last bits of a converged IK
solution, so the run reports the largest joint difference of any plan (and fails above
1e-9 rad) and how many plans agree exactly.

    python benchmarks/controller_speed.py [--plans 150] [--rounds 5]
"""

from __future__ import annotations

import argparse
import functools
import time

import numpy as np
from numpy.linalg import _umath_linalg
from record import emit  # benchmarks/record.py

from training import controllers
from training.config import CATEGORIES, EnvConfig, ScriptedConfig
from training.scenarios import scenario

#: The baseline: the kernel np.linalg.solve dispatches to for a vector right-hand side.
KERNEL = functools.partial(_umath_linalg.solve1, signature="dd->d")


def plans(planner, cases) -> tuple[float, list]:
    """Seconds for every case's plan, and the plans."""
    start = time.perf_counter()
    out = [planner.plan(q, goal, np.random.default_rng(seed)) for q, goal, seed in cases]
    return time.perf_counter() - start, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plans", type=int, default=150)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    env, config = EnvConfig(), ScriptedConfig()
    planner = controllers._Planner(env, config)
    per = -(-args.plans // len(CATEGORIES))
    cases = []
    for category in CATEGORIES:
        for i in range(per):
            sc = scenario(9090, category, i, env)
            cases.append((sc.start_qpos, sc.goals[sc.true_goal] + [0, 0, config.aim_offset], i))
    cases = cases[:args.plans]
    ours = controllers._solve
    solves = {"adjugate": ours, "kernel": KERNEL, "np.linalg.solve": np.linalg.solve}
    times: dict[str, list[float]] = {name: [] for name in solves}
    results: dict[str, list] = {}
    for _ in range(args.rounds):
        for name, solve in solves.items():
            controllers._solve = solve
            try:
                seconds, found = plans(planner, cases)
            finally:
                controllers._solve = ours
            times[name].append(seconds)
            results.setdefault(name, found)
    kernel = results["kernel"]
    assert [p is None for p in results["adjugate"]] == [p is None for p in kernel]
    pairs = [(a, b) for a, b in zip(results["adjugate"], kernel) if a is not None]
    largest = max(float(np.abs(a - b).max()) for a, b in pairs)
    assert largest < 1e-9, f"the adjugate's plans differ from LAPACK's by {largest} rad"
    assert all(a is None and b is None or np.array_equal(a, b)
               for a, b in zip(results["np.linalg.solve"], kernel)), "one kernel, two plans"
    ms = {k: 1000 * min(v) / len(cases) for k, v in times.items()}
    emit({"benchmark": "controller_speed", "plans": len(cases), "rounds": args.rounds,
          "adjugate_ms_per_plan": round(ms["adjugate"], 3),
          "kernel_ms_per_plan": round(ms["kernel"], 3),
          "public_solve_ms_per_plan": round(ms["np.linalg.solve"], 3),
          "ratio": round(ms["adjugate"] / ms["kernel"], 3),
          "public_solve_ratio": round(ms["np.linalg.solve"] / ms["kernel"], 3),
          "plans_found": len(pairs), "plans_identical": sum(np.array_equal(a, b) for a, b in pairs),
          "largest_difference_rad": largest, "target_ratio": 1.10})


if __name__ == "__main__":
    main()
