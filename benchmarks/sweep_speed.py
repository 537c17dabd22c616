"""A sweep's training speed, this tree against a baseline commit, in one run: seconds per
PPO update and per iteration, and the 15-trial sweep they project on this 2-core machine.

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
less its predictor training, over its updates. The projection (`projected_sweep_min`)
plays each version's sweep on two cores at the measured pace: its trials in the order
it starts them, each training its iterations (60 updates each) and adding `--measure-min`
for evaluation and legibility; this tree's EffDist trials take FastApp's iteration 1 and
train one fewer (legible/sweep.py). `ratio` is this tree's projected sweep time over the
baseline's; `update_ratio` compares the code alone.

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
#: The default baseline: the last commit before the sweep's training was sped up.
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


def projected_sweep_min(pace: dict, recipe_updates: int, measure_min: float,
                        plan: list[tuple[str, int, int | None]], cores: int = 2) -> float:
    """The sweep's wall time at the measured pace: `plan` lists the trials in the order
    they start, each as (pace kind, iterations it trains, the index of the trial whose
    iteration 1 it waits for, or None); each goes to the first core free (Ray's queue),
    and a trial's measurement adds `measure_min`."""
    def iteration_s(kind: str) -> float:
        return recipe_updates * pace[kind]["update_s"] + pace[kind]["predictor_s"]

    free = [0.0] * cores
    first_done: dict[int, float] = {}
    for i, (kind, iterations, donor) in enumerate(plan):
        core = min(range(cores), key=free.__getitem__)
        begin = max(free[core], first_done[donor] if donor is not None else 0.0)
        first_done[i] = begin + iteration_s(kind)
        free[core] = begin + iterations * iteration_s(kind) + 60 * measure_min
    return round(max(free) / 60, 1)


def sweep_plans() -> dict[str, list[tuple[str, int, int | None]]]:
    """The bundled sweep's 15 trials as each version starts them. The baseline: seed by
    seed, every trial training all its iterations. This tree: `SweepSpec.schedule`'s
    order, EffDist taking FastApp's iteration 1 (`first_iteration_donors`)."""
    from legible.sweep import SweepSpec
    from training.train_config import train_config

    spec = SweepSpec()
    iterations = {t: train_config(spec.options(*t)).iterations for t in spec.trials()}

    def kind(method: str) -> str:  # EffDist's iterations cost what FastApp's do
        return "trajdist" if method == "trajdist" else "fastapp"

    donors, order = spec.first_iteration_donors(), spec.schedule()
    return {"baseline": [(kind(t[0]), iterations[t], None) for t in spec.trials()],
            "this": [(kind(t[0]), iterations[t] - (t in donors),
                      order.index(donors[t]) if t in donors else None) for t in order]}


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
    plans = sweep_plans()
    sweep = {name: projected_sweep_min(pace[name], recipe_updates, args.measure_min, plans[name])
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
