"""The participant's view of the scene: the camera that renders their video and its crop.

Only ever rendered or projected, never simulated (the physics and the scenarios use
training.scene's model as it is): the camera height and the tool's drawn thickness of
RenderConfig, the key light and the goals' glow, and `workspace_crop`, the part of the
frame where the motion happens. training/clips.py renders clips with it and
training/view_check.py measures what it shows.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from contracts.manifest import Camera
from training.config import EnvConfig, RenderConfig


def view_env(env: EnvConfig, render: RenderConfig) -> EnvConfig:
    """The scene as the participant sees it (RenderConfig's view: the camera's height, the
    tool's drawn thickness); only ever rendered or projected, never simulated."""
    s = env.scene
    x, y, _ = s.camera_pos
    return dataclasses.replace(env, scene=dataclasses.replace(
        s, camera_pos=(x, y, render.camera_height), tool_radius=render.tool_radius))


def participant_model(env: EnvConfig, render: RenderConfig):
    """The compiled scene whose camera renders the participant's view (its crop, if any),
    lit by the view's key light (a fresh model: the cached physics model is not touched)."""
    from training.scene import SceneIndex, build_spec
    from training.video import cropped_model

    spec = build_spec(view_env(env, render))
    spec.light("key").dir = list(render.light_dir)
    spec.material("goal_mat").emission = render.goal_emission
    spec.visual.quality.offsamples = render.antialias
    model = spec.compile()
    if render.crop is None:
        return model
    return cropped_model(model, SceneIndex(model).camera, participant_camera(env, render))


def participant_camera(env: EnvConfig, render: RenderConfig):
    """The participant camera (training.video.Camera) at the render settings: fixed in the
    world, so one forward pass finds it."""
    import mujoco

    from training.scene import SceneIndex, build_model
    from training.video import camera_from

    model = build_model(view_env(env, render))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return camera_from(model, data, SceneIndex(model).camera, render.width, render.height,
                       render.crop)


def scene_camera(env: EnvConfig, render: RenderConfig) -> Camera:
    """The participant camera's pose and intrinsics, as the manifest records them."""
    return Camera(**participant_camera(env, render).to_json())


def workspace_crop(env: EnvConfig, render: RenderConfig,
                   margin: float = 0.06) -> tuple[float, float, float, float]:
    """The crop (RenderConfig.crop) around where the motion happens: the goal area on the
    table top and the box the tool starts in, each side padded by `margin` of the box,
    widened to the video's aspect ratio about its centre. The rest of the frame (the
    table's front face, the floor, the arm's shoulder) tells a watcher nothing, and leaving
    it out makes the balls bigger on a small screen."""

    s = env.scene
    corners = [(x, y, s.table_top) for x, y in itertools.product(s.goal_x, s.goal_y)]
    corners += [(x, y, s.table_top + h) for x, y, h in
                itertools.product(s.start_x, s.start_y, s.start_height)]
    full = participant_camera(env, dataclasses.replace(render, crop=None))
    px = full.project(np.array(corners, float))
    (x0, y0), (x1, y1) = px.min(axis=0), px.max(axis=0)
    pad = margin * max(x1 - x0, y1 - y0)
    w, h = x1 - x0 + 2 * pad, y1 - y0 + 2 * pad
    aspect = render.width / render.height
    w, h = max(w, h * aspect), max(h, w / aspect)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    box = ((cx - w / 2) / render.width, (cy - h / 2) / render.height,
           (cx + w / 2) / render.width, (cy + h / 2) / render.height)
    return tuple(round(float(v), 6) for v in box)  # type: ignore[return-value]
