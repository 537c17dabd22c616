"""What a participant can see in a clip, measured by its pixels: how much of the red tool
is visible (the pixels of the frame as rendered that show its red: a part of the arm in
front hides it, unless the view draws the hidden tool over it), whether the key light's
shadow marks the table under the tool, and whether a shadow darkens a goal ball.

The participant's view (RenderConfig: the camera's height, the tool's drawn thickness, the
light, the hidden tool's x-ray) was chosen by these figures (benchmarks/tool_visibility.py);
a test holds the default view to them on study clips.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from training.config import EnvConfig, RenderConfig
from training.tool_xray import ToolXray, tool_red

#: The participant's view before this one (RenderConfig's fields; commit 7f2f438): the
#: scene's camera height, the tool as thick as it is, the light tilted 17 degrees, no glow,
#: no x-ray of the hidden tool. The benchmark's baseline, and the tests' proof that each
#: check can fail.
PREVIOUS_VIEW = dict(camera_height=1.25, tool_radius=0.015, light_dir=(-0.3, 0.0, -1.0),
                     goal_emission=0.0, hidden_tool_opacity=0.0)


@dataclass(frozen=True)
class ClipView:
    """One clip's figures (see ViewCheck.clip)."""

    #: The fewest tool pixels visible in any checked frame of the motion's last fifth.
    tool_px_min: int
    #: The darkest a goal ball gets in any checked frame of the motion: its mean green with
    #: shadows over without (1: no darker); None when rendered without shadows.
    ball_light_min: float | None
    #: The table at the point under the tool tip (the darkest pixel within 4 px of it) with
    #: shadows over without, median over the frames (< 1: the shadow marks where the tool
    #: is); None without shadows.
    under_tool_light: float | None


class ViewCheck:
    """Renders a clip's frames three ways (without shadows, with them, and by segment ids,
    which name the ball or table a pixel belongs to) in the participant's view and measures
    them."""

    def __init__(self, env: EnvConfig, render: RenderConfig):
        import mujoco

        from training.participant_view import participant_camera, participant_model
        from training.scene import SceneIndex

        self.env, self.render = env, render
        self.model = model = participant_model(env, render)
        self.data = mujoco.MjData(model)
        self.index = SceneIndex(model)
        mujoco.mj_forward(model, self.data)
        self.camera = participant_camera(env, render)
        self.balls = [model.geom(f"goal{i}").id for i in range(env.scene.n_goals)]
        self.table = model.geom("table").id
        self.xray = ToolXray(model, render.hidden_tool_opacity)
        self.segment = mujoco.Renderer(model, height=render.height, width=render.width)
        self.segment.enable_segmentation_rendering()
        self.lit = {}
        for shadows in ((False, True) if render.shadows else (False,)):
            renderer = mujoco.Renderer(model, height=render.height, width=render.width)
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
            self.lit[shadows] = renderer

    def _pose(self, goals: NDArray[np.float64], qpos: NDArray[np.float64]) -> None:
        import mujoco

        self.data.mocap_pos[self.index.goal_mocap] = goals
        self.data.qpos[self.index.qpos_adr] = qpos
        mujoco.mj_kinematics(self.model, self.data)

    def _image(self, renderer) -> NDArray:
        renderer.update_scene(self.data, camera=self.index.camera)
        return renderer.render()

    def _frame(self, shadows: bool) -> NDArray[np.uint8]:
        """The frame a participant sees (the hidden tool drawn, as clips draw it)."""
        return self.xray.apply(self._image(self.lit[shadows]), self.data, self.camera)

    def frame(self, goals: NDArray[np.float64], qpos: NDArray[np.float64],
              shading: bool = True) -> dict:
        """One pose's figures: tool pixels (those of the frame without shadows that show
        its red) and, with `shading` (and shadows rendered), each visible ball's light ratio
        and the light ratio of the table under the tool."""
        self._pose(goals, qpos)
        plain_frame = self._frame(False)
        out: dict = {"tool_px": int(tool_red(plain_frame).sum())}
        if not shading or True not in self.lit:
            return out
        ids = self._image(self.segment)[..., 0]
        plain, shaded = plain_frame.astype(float), self._frame(True).astype(float)
        out["balls"] = [float(shaded[m, 1].mean() / plain[m, 1].mean())
                        for m in (ids == b for b in self.balls) if m.sum() >= 20]
        tip = self.data.site_xpos[self.index.tool_tip]
        u, v = np.round(self.camera.project(np.array([[tip[0], tip[1],
                                                       self.env.scene.table_top]]))[0])
        u, v = int(u), int(v)
        patch = (slice(max(v - 4, 0), v + 5), slice(max(u - 4, 0), u + 5))
        table = ids[patch] == self.table
        ratio = shaded[patch][table].mean(axis=-1) / plain[patch][table].mean(axis=-1)
        out["under_tool"] = float(ratio.min()) if table.any() else None
        return out

    def clip(self, goals: NDArray[np.float64], frame_qpos: NDArray[np.float64],
             times: NDArray[np.float64], duration: float, every: int = 6) -> ClipView:
        """The figures of one clip: the tool's over every frame of the motion's last fifth
        (the approach to the goal), the shadows' over every `every`-th frame of all of it
        (the arm passes over the other balls on the way; a shadowed frame costs ~4x)."""
        start = self.render.hold_start_s
        lo, near, hi = (int(i) for i in np.searchsorted(
            times, [start, start + 0.8 * duration, start + duration]))
        hi = min(hi, len(frame_qpos) - 1)
        tool = [self.frame(goals, frame_qpos[i], shading=False)["tool_px"]
                for i in range(near, hi + 1)]
        shaded = [self.frame(goals, frame_qpos[i]) for i in range(lo, hi + 1, every)]
        balls = [b for f in shaded for b in f.get("balls", [])]
        under = [f["under_tool"] for f in shaded if f.get("under_tool") is not None]
        return ClipView(tool_px_min=min(tool),
                        ball_light_min=min(balls) if balls else None,
                        under_tool_light=float(np.median(under)) if under else None)
