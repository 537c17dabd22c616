"""Clip rendering speed: the whole pipeline (replay + render + H.264 encode) against a bare
`mujoco.Renderer` loop at the same resolution, in the same run; and a clip set end to end.

Target: the pipeline at >= 0.8x the bare renderer per worker. With `--full` it also
renders a full-size set (3 method labels x 3 categories x 30 scripted clips = 270 clips at
640x480) with the given workers and reports the wall time (target <= 15 min on 2 cores).

    python benchmarks/render.py [--clips 3] [--workers 2] [--full] [--crop] [--shadows]

`--crop` renders the workspace crop (`legible render --crop workspace`) in both loops,
`--shadows` with the key light's shadows (`legible render --shadows`); each way keeps its
own file (results/benchmarks/render[_crop][_shadows].json).
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
import time
from pathlib import Path

import numpy as np
from record import emit  # benchmarks/record.py

from training.video import select_gl_backend

select_gl_backend()

import mujoco  # noqa: E402

from training.clips import (  # noqa: E402
    _frame_qpos,
    build_clip_set,
    clip_frames,
    make_job,
    render_clip,
)
from training.config import EnvConfig, RenderConfig  # noqa: E402
from training.participant_view import participant_model, workspace_crop  # noqa: E402
from training.scene import SceneIndex  # noqa: E402
from training.sources import scripted_source, select  # noqa: E402


class BareLoop:
    """A bare Renderer loop over a clip's frames (same poses, goals and resolution)."""

    def __init__(self, env: EnvConfig, render: RenderConfig):
        self.env, self.render = env, render
        self.model = participant_model(env, render)
        self.data = mujoco.MjData(self.model)
        self.idx = SceneIndex(self.model)
        self.renderer = mujoco.Renderer(self.model, height=render.height, width=render.width)
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = render.shadows

    def seconds(self, episode) -> tuple[float, int]:
        m, d, idx = self.model, self.data, self.idx
        qs = _frame_qpos(episode.qpos, self.env.physics.control_period, self.render)[1]
        d.mocap_pos[idx.goal_mocap] = episode.scenario.goals
        d.qpos[idx.qpos_adr] = qs[0]
        mujoco.mj_forward(m, d)  # places the camera (mj_kinematics alone does not)
        start = time.perf_counter()
        for q in qs:
            d.qpos[idx.qpos_adr] = q
            mujoco.mj_kinematics(m, d)
            self.renderer.update_scene(d, camera=idx.camera)
            self.renderer.render()
        return time.perf_counter() - start, len(qs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--full", action="store_true")
    parser.add_argument("--crop", action="store_true", help="render the workspace crop")
    parser.add_argument("--shadows", action="store_true", help="render with shadows")
    parser.add_argument("--frame", type=Path, metavar="PNG",
                        help="also save the first clip's frame at 80 %% of its motion (the "
                             "tool near its goal), for the clips page's frames")
    args = parser.parse_args()
    env, render = EnvConfig(), RenderConfig(shadows=args.shadows)
    if args.crop:
        render = RenderConfig(crop=workspace_crop(env, render), shadows=args.shadows)
    source = scripted_source()
    episodes, _ = select(source, env, seed=0, per_category=max(1, args.clips // 3 + 1))
    episodes = episodes[:args.clips]
    result = {"benchmark": "render", "width": render.width, "height": render.height,
              "shadows": render.shadows, "crop": render.crop}
    with tempfile.TemporaryDirectory() as tmp:
        t, duration, _, _, frames = clip_frames(make_job(source, episodes[0], env, render,
                                                         Path(tmp)))
        if args.frame:  # the frame at 80 % of the motion (t in video time)
            from matplotlib.image import imsave

            at = int(np.searchsorted(t, render.hold_start_s + 0.8 * duration))
            imsave(args.frame, next(itertools.islice(frames, at, None)))
        else:
            next(frames)  # warm up
        bare = BareLoop(env, render)
        bare.seconds(episodes[0])
        # Interleaved, clip by clip, so that both see the same machine load.
        t_bare = t_pipe = 0.0
        frames = 0
        for ep in episodes:
            seconds, n = bare.seconds(ep)
            t_bare += seconds
            start = time.perf_counter()
            frames += render_clip(make_job(source, ep, env, render, Path(tmp))).n_frames
            t_pipe += time.perf_counter() - start
        pipeline, bare_rate = frames / t_pipe, frames / t_bare
        result.update(pipeline_fps=round(pipeline, 1), bare_renderer_fps=round(bare_rate, 1),
                      ratio=round(pipeline / bare_rate, 3), target_ratio=0.8, frames=frames)
        if args.full:
            sources = [scripted_source(m) for m in ("a", "b", "c")]
            start = time.perf_counter()
            manifest = build_clip_set(sources, "full", tmp, per_category=30, render=render,
                                      workers=args.workers)
            result.update(full_set_clips=len(manifest.clips), full_set_workers=args.workers,
                          full_set_minutes=round((time.perf_counter() - start) / 60, 2),
                          target_minutes=15)
    emit(result, name="render" + ("_crop" if args.crop else "") + ("_shadows" if args.shadows
                                                                    else ""))


if __name__ == "__main__":
    main()
