"""What a participant can see: the participant's view (RenderConfig's camera height, the
tool's drawn thickness, the key light, the balls' glow) against the view before it (the
scene's camera at 1.25 m, the tool as thick as it is, the light tilted 17 degrees, no
glow), in the same run on the same clips (training/view_check.py measures them).

Clips: the study test set (the first N successes per category, as `legible render` picks
them) of the scripted reach and each bundled policy, on a scenario seed no choice was made
on. Figures per view: the tool's fewest visible pixels near the goal (the last fifth of the
motion) over the clips, how many clips show under 50 pixels of it there; with shadows,
the darkest a goal ball gets (its green, shadows over none) and how often the table under
the tool is shadowed.

    python benchmarks/tool_visibility.py [--seed 4242] [--per-category 10]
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
            "ball_light_min": round(float(balls.min()), 3),
            "clips_ball_darker_than_0.9": int((balls < 0.9).sum()),
            "under_tool_shadowed_share": round(float((under < 0.9).mean()), 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=4242)
    parser.add_argument("--per-category", type=int, default=10)
    args = parser.parse_args()
    env = EnvConfig()
    sources = [scripted_source(), *policy_sources(BUNDLED)]
    episodes = [ep for source in sources
                for ep in select(source, env, seed=args.seed, per_category=args.per_category)[0]]
    now = RenderConfig(shadows=True)
    before = dataclasses.replace(now, **BEFORE)
    after_figures = figures(ViewCheck(env, now), episodes)
    before_figures = figures(ViewCheck(env, before), episodes)
    emit({"benchmark": "tool_visibility", "seed": args.seed, "clips": len(episodes),
          "sources": [s.method for s in sources], "view": {k: getattr(now, k) for k in BEFORE},
          "before_view": BEFORE, "after": after_figures, "before": before_figures,
          "tool_px_min_ratio": round(after_figures["tool_px_min"]
                                     / max(before_figures["tool_px_min"], 1), 1)})


if __name__ == "__main__":
    main()
