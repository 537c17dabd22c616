"""Synthetic study data in the tidy formats, for the analysis benchmark and tests.

It writes what a real study produces: clip manifests with end-effector tracks (straight
reaches at a non-uniform speed towards one of three goals) and participants' strokes, views
and Likert answers, seeded. Each method has its own "legibility" (how early simulated
participants settle on the right goal), so a correct analysis finds the planted ordering.
It never stands in for the real path: the measures are computed from these strokes by the
same code that serves real data.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from contracts import methods as registry
from contracts.manifest import Camera, Clip, ClipSet, Frame, Manifest
from contracts.names import CATEGORIES
from study.protocol import TABLE_I

#: Mean share of the motion elapsed before the right guess, per method (lower: more
#: legible), and the mean Likert answer: the paper's ordering planted for its methods; any
#: other method gets the middle profile (`profile`).
SETTLE = {"fastapp": 0.7, "effdist": 0.5, "trajdist": 0.45}
LIKERT_MEAN = {"fastapp": 2.9, "effdist": 3.8, "trajdist": 4.0}
OTHER = (0.55, 3.5)


def profile(method: str) -> tuple[float, float]:
    """(settle share, mean Likert answer) of a method's simulated participants."""
    return SETTLE.get(method, OTHER[0]), LIKERT_MEAN.get(method, OTHER[1])


def make_clips(per_method: int = 30, methods=None, fps: int = 30, seed: int = 0) -> Manifest:
    """A manifest of straight reaches (no video files: the analysis reads only the tracks)."""
    methods = list(methods or registry.paper_methods())
    rng = np.random.default_rng(seed)
    clips = []
    hold = 0.5
    for method in methods:
        for k in range(per_method):
            goals = np.array([[1.3, 0.5, 0.43], [1.3, 0.75, 0.43], [1.3, 1.0, 0.43]])
            goals[:, 0] += rng.uniform(-0.1, 0.1, 3)
            category = CATEGORIES[k % 3]
            true_goal = 1 if category == "middle" else int(rng.choice([0, 2]))
            start = np.array([1.1, 0.75 + rng.uniform(-0.3, 0.3), 0.8])
            duration = float(rng.uniform(4.0, 8.0))
            n = int(round((duration + 2 * hold) * fps)) + 1
            t = np.arange(n) / fps
            s = np.clip((t - hold) / duration, 0, 1) ** 0.7  # fast start, slow arrival
            ee = start + s[:, None] * (goals[true_goal] - start)
            step = np.r_[0.0, np.linalg.norm(np.diff(ee, axis=0), axis=1)]
            path = np.cumsum(step)
            clip_id = f"{method[:1]}{seed}{k:04d}{rng.integers(1 << 20):05x}"
            clips.append(Clip(
                id=clip_id, file=f"{clip_id}.mp4", method=method, category=category,
                scenario_seed=seed, scenario_index=k, true_goal=true_goal,
                goals_world=goals.tolist(), goals_px=[(100 + 200 * i, 300) for i in range(3)],
                motion_start_s=hold, duration_s=duration, n_frames=n,
                path_length_total=float(path[-1]),
                frames=[Frame(t=float(ti), ee_world=tuple(e.tolist()), ee_px=(0.0, 0.0),
                              path_length=float(p)) for ti, e, p in zip(t, ee, path)]))
    camera = Camera(position=(2.45, 0.75, 1.25), look_at=(1.1, 0.75, 0.5), fovy_deg=45.0,
                    intrinsics={"fx": 579.4, "fy": 579.4, "cx": 320.0, "cy": 240.0})
    info = ClipSet(name=f"synthetic-{seed}", created="1970-01-01T00:00:00+00:00", fps=fps,
                   width=640, height=480, camera=camera, env_config_hash="synthetic",
                   hold_start_s=hold, hold_end_s=hold, seed=seed, per_category=per_method // 3,
                   methods=list(methods))
    return Manifest(clip_set=info, clips=clips)


def make_sessions(manifest: Manifest, participants: int = 15, views_per_participant: int = 45,
                  strokes_per_view: float = 1.6, seed: int = 0
                  ) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """(strokes, views, likert) for simulated participants watching the manifest's clips."""
    rng = np.random.default_rng(seed)
    by_method: dict[str, list[Clip]] = {}
    for c in manifest.clips:
        by_method.setdefault(c.method, []).append(c)
    strokes: list[dict] = []
    views: list[dict] = []
    likert: list[dict] = []
    methods = list(by_method)
    for p in range(participants):
        pid = f"P{p:05d}"
        per_block = max(1, views_per_participant // len(methods))
        for block, method in enumerate(methods, start=1):
            pool = by_method[method]
            for _ in range(per_block):
                clip = pool[int(rng.integers(len(pool)))]
                view = len(views) + 1
                status = "completed" if rng.random() > 0.02 else "interrupted"
                views.append({"participant": pid, "clip": clip.id, "view": view,
                              "block": block, "view_status": status})
                d = clip.duration_s
                settle = float(np.clip(rng.normal(profile(method)[0], 0.2), 0.02, 1.2)) * d
                n = max(1, int(rng.poisson(strokes_per_view)))
                first = float(rng.uniform(0.1, max(0.2, settle)))
                settle = max(settle, first + 0.1)
                ends = np.sort(rng.uniform(first + 0.05, settle, n - 1)) if n > 1 else np.array([])
                goals = [int(rng.choice([g for g in range(3) if g != clip.true_goal]))
                         for _ in ends]
                final = clip.true_goal if rng.random() > 0.05 else goals[-1] if goals else 0
                times = [*ends.tolist(), settle]
                for k, (end, goal) in enumerate(zip(times, [*goals, final]), start=1):
                    start = first if k == 1 else end - 0.3
                    strokes.append({"participant": pid, "clip": clip.id, "view": view,
                                    "stroke": k, "start_s": start, "end_s": end,
                                    "goal": goal, "n_points": 24})
            for item, (_, scale) in enumerate(TABLE_I, start=1):
                value = int(np.clip(round(rng.normal(profile(method)[1], 0.9)), 1, 5))
                likert.append({"participant": pid, "method": method, "item": item,
                               "scale": scale, "value": value})
    return pd.DataFrame(strokes), pd.DataFrame(views), pd.DataFrame(likert)
