"""A sweep's training speed, this tree against a baseline commit, in one run (the sweep
issue's item 8): seconds per PPO update and per iteration, and the 15-trial sweep they
project on this 2-core machine.

The two code versions train side by side, one on each core, the same work at the same
time: this machine's speed drifts by a third within minutes (other tenants), so timings
taken one after the other compare the hour, not the code; side by side, both see the
same machine, and each runs at the sweep's own pace (two trials at once). Each version,
in a subprocess run from its own checkout (the baseline from a `git worktree` of
`--baseline`), trains a TrajDist trial's run with `--updates` updates per iteration:
iteration 1 (FastApp, which every method's run starts with), then iteration 2 (the
TrajDist reward: the forecast's decoder runs every control step). `--repeats` rounds.

EffDist's iterations cost what FastApp's do (no decoder; the bundled sweep's seed 5:
17.3 and 17.5 min), so they are not timed separately. Per update is an iteration's time
less its predictor training, over its updates; the projection adds each method's
iterations (4 × 60 updates for FastApp and EffDist, 5 × 60 for TrajDist) at the measured
pace, halves it for two cores, and adds `--measure-min` per trial for evaluation and
legibility. `ratio` is this tree's projected sweep time over the baseline's.

    python benchmarks/sweep_speed.py [--baseline REV] [--updates 12] [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from record import emit  # benchmarks/record.py

ROOT = Path(__file__).resolve().parent.parent
#: The last commit before the sweep's speed-ups (#23 item 8).
BASELINE = "b118dfc"

#: Run in a code version's checkout: train `run` up to `iteration`, print its timings.
CHILD = """
import json, sys, time
from pathlib import Path
from training import predictor
from training.joint import train
spent = [0.0]
fit = predictor.MotionPredictor.train
def timed(self, *args, **kwargs):
    start = time.perf_counter()
    try:
        return fit(self, *args, **kwargs)
    finally:
        spent[0] += time.perf_counter() - start
predictor.MotionPredictor.train = timed
run, iteration = Path(sys.argv[1]), int(sys.argv[2])
start = time.perf_counter()
train(run, iterations=iteration, progress=False)
print(json.dumps({"wall_s": time.perf_counter() - start, "predictor_s": spent[0]}))
"""


def _env(code: Path) -> dict[str, str]:
    """A subprocess environment that imports the project from `code`."""
    return {**os.environ, "PYTHONPATH": str(code), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def _start(code: Path, run: Path, iteration: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", CHILD, str(run), str(iteration)], cwd=code,
                            env=_env(code), stdout=subprocess.PIPE, text=True)


def _result(process: subprocess.Popen, updates: int) -> dict:
    out, _ = process.communicate()
    if process.returncode:
        raise SystemExit(f"a timed training failed (exit {process.returncode})")
    timing = json.loads(out.strip().splitlines()[-1])
    return {"iteration_s": round(timing["wall_s"], 1), "predictor_s": round(timing["predictor_s"], 1),
            "update_s": round((timing["wall_s"] - timing["predictor_s"]) / updates, 3)}


def _new_run(code: Path, folder: Path, updates: int) -> Path:
    """A TrajDist trial's run (the sweep's options for seed 1) with `updates` updates per
    iteration, started by the version's own code."""
    script = ("import sys; from pathlib import Path; from training.config import train_config;"
              "from training.run_dir import start_run; from legible.sweep import SweepSpec;"
              "options = {**SweepSpec().options('trajdist', 1), "
              f"'updates_per_iteration': {updates}, 'iterations': 2}};"
              "start_run(train_config(options), Path(sys.argv[1]))")
    subprocess.run([sys.executable, "-c", script, str(folder)], cwd=code, check=True,
                   env=_env(code))
    return folder


def side_by_side(codes: dict[str, Path], work: Path, updates: int) -> dict[str, dict]:
    """One round: each version's iteration 1 at the same time, then its iteration 2."""
    runs = {name: _new_run(code, work / name, updates) for name, code in codes.items()}
    out: dict[str, dict] = {name: {} for name in codes}
    for kind, iteration in (("fastapp", 1), ("trajdist", 2)):
        started = {name: _start(code, runs[name], iteration) for name, code in codes.items()}
        for name, process in started.items():
            out[name][kind] = _result(process, updates)
    return out


def _mean(rounds: list[dict], kind: str, key: str) -> float:
    return round(sum(r[kind][key] for r in rounds) / len(rounds), 3)


def projected_sweep_min(pace: dict, recipe_updates: int, measure_min: float) -> float:
    """15 trials (5 seeds × FastApp, EffDist, TrajDist) two at a time at the measured pace."""
    def trial_s(kind: str, iterations: int) -> float:
        t = pace[kind]
        return iterations * (recipe_updates * t["update_s"] + t["predictor_s"]) + 60 * measure_min
    per_seed = 2 * trial_s("fastapp", 4) + trial_s("trajdist", 5)
    return round(5 * per_seed / 2 / 60, 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default=BASELINE, help="the commit to compare against")
    parser.add_argument("--updates", type=int, default=12, help="PPO updates per timed iteration")
    parser.add_argument("--repeats", type=int, default=2, help="side-by-side rounds")
    parser.add_argument("--measure-min", type=float, default=2.0,
                        help="minutes per trial for its evaluation and legibility")
    args = parser.parse_args()
    from legible.policies import BUNDLED_RECIPE
    recipe_updates = BUNDLED_RECIPE["updates_per_iteration"]
    with tempfile.TemporaryDirectory() as tmp:
        codes = {"baseline": Path(tmp) / "baseline", "this": ROOT}
        subprocess.run(["git", "worktree", "add", "--detach", "--quiet", str(codes["baseline"]),
                        args.baseline], cwd=ROOT, check=True)
        try:
            started = time.perf_counter()
            rounds = [side_by_side(codes, Path(tmp) / f"round-{k}", args.updates)
                      for k in range(args.repeats)]
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(codes["baseline"])],
                           cwd=ROOT, check=False)
    pace = {name: {kind: {key: _mean([r[name] for r in rounds], kind, key)
                          for key in ("iteration_s", "predictor_s", "update_s")}
                   for kind in ("fastapp", "trajdist")} for name in codes}
    sweep = {name: projected_sweep_min(pace[name], recipe_updates, args.measure_min)
             for name in codes}
    emit({"benchmark": "sweep_speed", "baseline": args.baseline, "updates": args.updates,
          "rounds": rounds, "pace": pace, "projected_sweep_min": sweep,
          "ratio": round(sweep["this"] / sweep["baseline"], 3),
          "update_ratio": {kind: round(pace["this"][kind]["update_s"]
                                       / pace["baseline"][kind]["update_s"], 3)
                           for kind in ("fastapp", "trajdist")},
          "wall_s": round(time.perf_counter() - started)})


if __name__ == "__main__":
    main()
