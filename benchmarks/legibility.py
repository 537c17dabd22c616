"""How legible each method's motion is, measured by machine observers.

For each method (a run directory, or the scripted reach as the baseline) it selects the
study test set exactly as `legible render` does (the first `--per-category` successes per
category of the seeded scenario sequence, `training.sources.select`), lets the `bayes`,
`nearest` and `seq2seq` observers watch every motion (reaction delay 0, the motion's own
control steps instead of video frames), and runs `legible evaluate`'s code on
`--episodes` random scenarios for success and collisions. Prints one JSON line per method
(success, collisions, render skip rate, path / start–goal ratio, duration, per observer the
mean trajectory and time ratio and the share of correct final guesses) and one per pair of
a legible method against FastApp and against the baseline (per observer: the difference
of the mean trajectory ratio, the one-sided Wilcoxon rank-sum p that it is higher, and the
effect size r = z / √N; the path ratio as a multiple of FastApp's), then all of them as
one object, kept in results/benchmarks/legibility_SEED.json (the results page's tables of it).

    python benchmarks/legibility.py --run fastapp=policies/fastapp --run effdist=policies/effdist \
        --run trajdist=policies/trajdist [--seed 2027] [--per-category 30] [--episodes 1000]

The seed's default, 2027, is held out: the bundled policies were tuned on none of its
scenarios (training draws its own; the design checks used seeds 11 and 777).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import pandas as pd
from record import emit  # benchmarks/record.py
from scipy import stats

from study.analysis.legibility import episode_track, observer_measures
from study.analysis.observers import OBSERVERS
from study.analysis.stats import rank_sum
from study.config import ObserverConfig
from training.config import EnvConfig
from training.evaluate import evaluate
from training.policy import TrainedPolicy, run_source
from training.sources import Source, scripted_source, select

BASELINE = "scripted"


def _sources(runs: dict[str, Path]) -> list[Source]:
    return [scripted_source(BASELINE, seed=1), *(run_source(r, m) for m, r in runs.items())]


def one_sided(a: pd.Series, b: pd.Series) -> dict:
    """Is `a` stochastically larger than `b`? Rank-sum p (normal approximation with tie and
    continuity corrections, study.analysis.stats.rank_sum's z) and r."""
    rs = rank_sum(a.to_numpy(float), b.to_numpy(float))
    p = float(stats.norm.sf(rs.z)) if not math.isnan(rs.z) else math.nan
    return {"p_one_sided": p, "r": rs.r, "n": [rs.n_a, rs.n_b]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", action="append", default=[], metavar="METHOD=RUN",
                        help="a method's run directory (repeatable)")
    parser.add_argument("--seed", type=int, default=2027, help="study test-set seed")
    parser.add_argument("--per-category", type=int, default=30)
    parser.add_argument("--episodes", type=int, default=1000,
                        help="random scenarios for success and collisions (0: skip)")
    parser.add_argument("--predictor", help="run whose predictor the seq2seq observer uses "
                                            "(default: the trajdist run)")
    args = parser.parse_args()
    runs = {k: Path(v) for k, v in (r.split("=", 1) for r in args.run)}
    env = EnvConfig()
    predictor = args.predictor or (str(runs["trajdist"]) if "trajdist" in runs else None)
    observers = [o for o in OBSERVERS if o != "seq2seq" or predictor]

    measures, summaries, lines = [], {}, []
    for source in _sources(runs):
        episodes, skipped = select(source, env, args.seed, args.per_category)
        tracks = [episode_track(e, source.method, env.physics.control_period) for e in episodes]
        for observer in observers:
            config = ObserverConfig(reaction_delay_s=0.0, predictor=predictor)
            measures.append(observer_measures(tracks, observer, config))
        summary = {"skip_rate": len(skipped) / (len(skipped) + len(episodes))}
        if args.episodes:
            controller = source.make_controller()
            config = controller.config if isinstance(controller, TrainedPolicy) else env
            ev, _ = evaluate(controller, config, args.episodes, seed=0)
            summary |= {k: ev[k] for k in ("success_rate", "collision_rate", "timeout_rate")}
        summaries[source.method] = summary
    df = pd.concat(measures, ignore_index=True)

    for method, summary in summaries.items():
        rows = df[df.method == method]
        first = rows[rows.observer == observers[0]]
        line = {"benchmark": "legibility", "method": method, "seed": args.seed,
                "clips": len(first), **summary,
                "path_ratio": float(first.path_ratio.mean()),
                "path_ratio_sd": float(first.path_ratio.std(ddof=1)),
                "duration_s": float(first.duration_s.mean())}
        for observer in observers:
            o = rows[rows.observer == observer]
            line[observer] = {"trajectory_ratio": float(o.trajectory_ratio.mean()),
                              "trajectory_ratio_sd": float(o.trajectory_ratio.std(ddof=1)),
                              "time_ratio": float(o.time_ratio.mean()),
                              "correct": float(o.correct.mean())}
        print(json.dumps(line), flush=True)
        lines.append(line)

    legible = [m for m in runs if m != "fastapp"]
    against = [m for m in ("fastapp", BASELINE) if m in summaries]
    pairs = [(m, b) for m in legible for b in against] + (
        [("fastapp", BASELINE)] if "fastapp" in runs else [])
    if {"effdist", "trajdist"} <= set(runs):
        pairs.append(("trajdist", "effdist"))
    for a, b in pairs:
        line = {"benchmark": "legibility", "pair": f"{a}-{b}", "seed": args.seed}
        pa = df[(df.method == a) & (df.observer == observers[0])].path_ratio
        pb = df[(df.method == b) & (df.observer == observers[0])].path_ratio
        line["path_ratio_x"] = float(pa.mean() / pb.mean())
        for observer in observers:
            x = df[(df.method == a) & (df.observer == observer)]
            y = df[(df.method == b) & (df.observer == observer)]
            line[observer] = {
                "trajectory_ratio_diff": float(x.trajectory_ratio.mean() - y.trajectory_ratio.mean()),
                "time_ratio_diff": float(x.time_ratio.mean() - y.time_ratio.mean()),
                **one_sided(x.trajectory_ratio, y.trajectory_ratio)}
        print(json.dumps(line), flush=True)
        lines.append(line)
    emit({"benchmark": "legibility", "seed": args.seed, "per_category": args.per_category,
          "episodes": args.episodes, "runs": {m: str(r) for m, r in runs.items()},
          "methods": {x["method"]: x for x in lines if "method" in x},
          "pairs": {x["pair"]: x for x in lines if "pair" in x}},
         name=f"legibility_{args.seed}")


if __name__ == "__main__":
    main()
