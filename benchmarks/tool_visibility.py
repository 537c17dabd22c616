"""What a participant can see: the participant's view (RenderConfig's camera height, the
tool's drawn thickness, the key light, the balls' glow, the hidden tool drawn through the
arm) against the same view without that x-ray and against the view before them all (the
scene's camera at 1.25 m, the tool as thick as it is, the light tilted 17 degrees, no
glow), in the same run on the same clips (training/view_check.py measures them).

Clips: the study test set (the first N successes per category, as `legible render` picks
them) of the scripted reach and each bundled policy, per scenario seed: 4242, on which the
camera, the tool's thickness and the x-ray were chosen (its worst clip is a test), and 3131,
on which nothing was. Figures per view: the tool's fewest visible pixels near the goal (the
last fifth of the motion) over the clips, how many clips show under 50 (and 150) pixels of
it there; with shadows, the darkest a goal ball gets (its green, shadows over none) and how
often the table under the tool is shadowed.

    python benchmarks/tool_visibility.py [--seeds 4242 3131] [--per-category 10]
    python benchmarks/tool_visibility.py --figure docs/frame_tool_xray.png
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
from record import emit  # benchmarks/record.py

from training.video import select_gl_backend

select_gl_backend()

from legible.policies import BUNDLED, policy_sources  # noqa: E402
from training.clips import _frame_qpos  # noqa: E402
from training.config import EnvConfig, RenderConfig  # noqa: E402
from training.sources import scripted_source, select  # noqa: E402
from training.view_check import PREVIOUS_VIEW as BEFORE  # noqa: E402
from training.view_check import ViewCheck  # noqa: E402


def figures(check: ViewCheck, episodes) -> dict:
    env, render = check.env, check.render
    views = []
    for ep in episodes:
        t, q, duration = _frame_qpos(ep.qpos, env.physics.control_period, render)
        views.append(check.clip(ep.scenario.goals, q, t, duration, every=10))
    tool = np.array([v.tool_px_min for v in views])
    balls = np.array([v.ball_light_min for v in views])
    under = np.array([v.under_tool_light for v in views if v.under_tool_light is not None])
    return {"tool_px_min": int(tool.min()), "tool_px_p5": float(np.percentile(tool, 5)),
            "tool_px_median": float(np.median(tool)),
            "clips_tool_under_50px": int((tool < 50).sum()),
            "clips_tool_under_150px": int((tool < 150).sum()),
            "ball_light_min": round(float(balls.min()), 3),
            "clips_ball_darker_than_0.9": int((balls < 0.9).sum()),
            "under_tool_shadowed_share": round(float((under < 0.9).mean()), 3)}


def figure(path: str) -> None:
    """The clips page's picture: the bundled EffDist's reach in scene 4242/middle/2 (the clip
    whose tool the gripper hid) at 80 % of its motion, without the x-ray and with it,
    around the tool, twice the size."""
    import imageio.v3 as iio

    from training.recording import record
    from training.scenarios import scenario

    env = EnvConfig()
    effdist = next(s for s in policy_sources(BUNDLED) if s.method == "effdist")
    (episode,) = record([scenario(4242, "middle", 2, env)], effdist.make_controller(), env)
    halves = []
    for opacity in (0.0, RenderConfig().hidden_tool_opacity):
        render = RenderConfig(hidden_tool_opacity=opacity)
        check = ViewCheck(env, render)
        t, q, duration = _frame_qpos(episode.qpos, env.physics.control_period, render)
        k = int(np.searchsorted(t, render.hold_start_s + 0.8 * duration))
        check._pose(episode.scenario.goals, q[k])
        halves.append(check._frame(False)[150:330, 150:390])
    iio.imwrite(path, np.hstack(halves).repeat(2, axis=0).repeat(2, axis=1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[4242, 3131])
    parser.add_argument("--per-category", type=int, default=10)
    parser.add_argument("--figure", metavar="PNG",
                        help="only draw the clips page's picture of the x-ray (docs/...) and stop")
    args = parser.parse_args()
    if args.figure:
        return figure(args.figure)
    env = EnvConfig()
    sources = [scripted_source(), *policy_sources(BUNDLED)]
    now = RenderConfig(shadows=True)
    views = {"after": now, "without_xray": dataclasses.replace(now, hidden_tool_opacity=0.0),
             "before": dataclasses.replace(now, **BEFORE)}
    checks = {name: ViewCheck(env, view) for name, view in views.items()}
    seeds = {}
    for seed in args.seeds:
        episodes = [ep for source in sources
                    for ep in select(source, env, seed=seed, per_category=args.per_category)[0]]
        seeds[str(seed)] = {"clips": len(episodes),
                            **{name: figures(check, episodes) for name, check in checks.items()}}
    emit({"benchmark": "tool_visibility", "seeds": seeds,
          "sources": [s.method for s in sources], "view": {k: getattr(now, k) for k in BEFORE},
          "before_view": BEFORE,
          "tool_px_min_ratio": {seed: round(f["after"]["tool_px_min"]
                                            / max(f["without_xray"]["tool_px_min"], 1), 1)
                                for seed, f in seeds.items()}})


if __name__ == "__main__":
    main()
