"""Dragan & Srinivasa's legible trajectory optimisation (the `dragan` method) against its
trust region κ, beside the bundled FastApp policy (the field's classic).

Per κ: the seeded study test set (the first `--per-category` successes per category, as
`legible render` selects them), its Bayes trajectory and time ratio (no reaction delay),
Dragan's L of the executed motion (study/analysis/legibility.py; the bundled EffDist and
TrajDist policies' too, on the same set), the path / start–goal
ratio, the trust region as executed (C[ξ] / C[ξ₀] of the executed tip path against the
scripted reach's planned one, normalised time, contracts/goal_inference.py), the planning
time per scenario, and success and collisions on `--episodes` random scenarios (the
default κ on `--episodes-default`). FastApp's row is the same measures of the bundled
policy; `− FastApp (p)` the one-sided rank-sum on the trajectory ratio. One JSON line,
kept in results/benchmarks/dragan.json (the results page's κ table).

    python benchmarks/dragan.py [--kappas 0.25,0.5,1,2] [--seed 5150] [--per-category 30]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from legibility import one_sided  # benchmarks/legibility.py
from record import emit  # benchmarks/record.py

from contracts.goal_inference import squared_velocity_cost
from legible.policies import BUNDLED
from study.analysis.legibility import episode_track, observer_measures
from study.config import ObserverConfig
from training.config import DraganConfig, EnvConfig
from training.dragan import dragan_source
from training.evaluate import evaluate
from training.policy import run_source
from training.sources import Source, select, source_env


def measure(source: Source, env: EnvConfig, seed: int, per_category: int,
            episodes: int) -> tuple[dict, object]:
    """The study test set's measures and the random scenarios' outcomes of one source."""
    controller = source.make_controller()
    began = time.perf_counter()
    chosen, skipped = select(source, env, seed, per_category)
    select_s = time.perf_counter() - began
    tracks = [episode_track(e, source.method, env.physics.control_period) for e in chosen]
    m = observer_measures(tracks, "bayes", ObserverConfig(reaction_delay_s=0.0))
    row = {"clips": len(chosen), "skip_rate": len(skipped) / (len(skipped) + len(chosen)),
           "trajectory_ratio": float(m.trajectory_ratio.mean()),
           "time_ratio": float(m.time_ratio.mean()),
           "motion_legibility": float(m.motion_legibility.mean()),
           "path_ratio": float(m.path_ratio.mean()), "duration_s": float(m.duration_s.mean()),
           "select_s": round(select_s, 1)}
    if episodes:
        ev, _ = evaluate(controller, source_env(controller), episodes, seed=0)
        row |= {k: ev[k] for k in ("success_rate", "collision_rate", "timeout_rate")}
        row["episodes"] = episodes
    return row, (m, chosen, controller)


def trust_region(chosen, source: Source, env: EnvConfig) -> dict:
    """C of each executed tip path over the scripted reach's planned C[ξ₀] (normalised
    time), and the plans' own ratios and times, for the test set's episodes."""
    controller = source.make_controller()
    from training.recording import record

    episodes = record([e.scenario for e in chosen], controller, env)
    executed, planned, seconds, kept = [], [], [], []
    for e in episodes:
        plan = controller.plans[e.scenario.key()]
        ee = np.asarray(e.ee, float)
        tau = np.linspace(0.0, 1.0, len(ee))
        executed.append(squared_velocity_cost(ee, tau) / plan.base_cost)
        planned.append(plan.cost_ratio)
        seconds.append(plan.seconds)
        kept.append(plan.bend_kept)
    return {"executed_cost_ratio_median": float(np.median(executed)),
            "executed_cost_ratio_max": float(np.max(executed)),
            "planned_cost_ratio_max": float(np.max(planned)),
            "plan_s_mean": float(np.mean(seconds)), "plan_s_max": float(np.max(seconds)),
            "bend_kept_mean": float(np.mean(kept)),
            "fallback_rate": float(np.mean(np.asarray(kept) == 0))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kappas", default="0.25,0.5,1,2")
    parser.add_argument("--seed", type=int, default=5150, help="study test-set seed")
    parser.add_argument("--per-category", type=int, default=30)
    parser.add_argument("--episodes", type=int, default=300,
                        help="random scenarios per κ for success and collisions")
    parser.add_argument("--episodes-default", type=int, default=2000,
                        help="random scenarios at the default κ")
    args = parser.parse_args()
    env = EnvConfig()
    fastapp_source = run_source(BUNDLED / "fastapp", "fastapp")
    fastapp, (fm, _, _) = measure(fastapp_source, env, args.seed, args.per_category, 0)
    rows = {"fastapp": fastapp}
    for method in ("effdist", "trajdist"):  # the learned methods' L, on the same test set
        rows[method], _ = measure(run_source(BUNDLED / method, method), env, args.seed,
                                  args.per_category, 0)
    for kappa in [float(k) for k in args.kappas.split(",")]:
        default = kappa == DraganConfig.kappa
        source = dragan_source(kappa=kappa)
        row, (m, chosen, _) = measure(source, env, args.seed, args.per_category,
                                      args.episodes_default if default else args.episodes)
        row |= trust_region(chosen, source, env)
        row |= {"kappa": kappa, "default": default,
                "vs_fastapp": one_sided(m.trajectory_ratio.dropna(),
                                        fm.trajectory_ratio.dropna())}
        row["trajectory_diff"] = row["trajectory_ratio"] - fastapp["trajectory_ratio"]
        rows[f"kappa_{kappa:g}"] = row
        print(kappa, row, flush=True)
    emit({"benchmark": "dragan", "seed": args.seed, "per_category": args.per_category,
          "rows": rows})


if __name__ == "__main__":
    main()
