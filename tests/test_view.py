"""The participant's view, checked by its pixels (training/view_check.py): the tool stays
visible on the approach to the goal, the key light's shadow marks the table under the tool,
and a shadow passing over a goal ball does not darken it. Each check is shown failing on the
view before this one (training.view_check.PREVIOUS_VIEW) on the same clip, so it can fail.
The measure itself (the tool's red, training/tool_xray.py) is checked against segmentation
rendering, and the hidden tool's outline against the tool rendered alone."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.ndimage import binary_erosion

from legible.policies import BUNDLED, policy_sources
from training.clips import _frame_qpos
from training.config import EnvConfig, RenderConfig
from training.participant_view import participant_camera, participant_model
from training.recording import record
from training.scenarios import scenario
from training.scene import SceneIndex
from training.sources import scripted_source
from training.tool_xray import ToolXray, overlay, silhouette, tool_red
from training.view_check import PREVIOUS_VIEW as BEFORE
from training.view_check import ViewCheck

ENV = EnvConfig()


@pytest.fixture(scope="module")
def far_reach():
    """The scripted reach to the far goal of scenario 7/middle/2, where the scene's camera
    saw the forearm cover the tool at the goal (found in benchmarks/tool_visibility.py's
    sweep of seed 7: the one clip of 30 under 150 px)."""
    (episode,) = record([scenario(7, "middle", 2, ENV)], scripted_source().make_controller(), ENV)
    assert episode.outcome == "success"
    return episode


@pytest.fixture(scope="module")
def wrist_over_goal():
    """The bundled EffDist policy's reach to the far goal of scenario 4242/middle/2, which
    ends with the wrist between the camera and the goal: the gripper hid the whole tool in
    its last frames (benchmarks/tool_visibility.py's worst clip of seed 4242)."""
    effdist = next(s for s in policy_sources(BUNDLED) if s.method == "effdist")
    (episode,) = record([scenario(4242, "middle", 2, ENV)], effdist.make_controller(), ENV)
    assert episode.outcome == "success"
    return episode


def _view(episode, render: RenderConfig):
    t, q, duration = _frame_qpos(episode.qpos, ENV.physics.control_period, render)
    return ViewCheck(ENV, render).clip(episode.scenario.goals, q, t, duration)


def test_the_tool_stays_visible_on_the_way_into_the_goal(far_reach):
    before = _view(far_reach, RenderConfig(**BEFORE))
    now = _view(far_reach, RenderConfig())
    assert before.tool_px_min < 20  # hidden behind the forearm
    assert now.tool_px_min >= 150  # a 640x480 frame: over 12 x 12 px of red in every frame


def test_the_tool_drawn_through_the_wrist_stays_visible(wrist_over_goal):
    hidden = _view(wrist_over_goal, RenderConfig(hidden_tool_opacity=0.0))
    now = _view(wrist_over_goal, RenderConfig())
    assert hidden.tool_px_min < 20  # behind the gripper and the wrist
    assert now.tool_px_min >= 150


def test_only_the_tool_is_red(far_reach, wrist_over_goal):
    """The measure counts the tool and nothing else: with the tool drawn opaque and not
    x-rayed, its red pixels are the pixels segmentation rendering gives the tool (but for
    the anti-aliased rim), and with the tool not drawn at all no pixel is red, over whole
    clips (the arm crosses the balls, the table and the robot's body)."""
    render = RenderConfig(hidden_tool_opacity=0.0)
    check = ViewCheck(ENV, render)
    tool = [check.model.geom(name).id for name in ("tool", "tool_tip")]
    for episode in (far_reach, wrist_over_goal):
        _, q, _ = _frame_qpos(episode.qpos, ENV.physics.control_period, render)
        for qpos in q[::8]:
            check._pose(episode.scenario.goals, qpos)
            red = tool_red(check._frame(False))
            ids = check._image(check.segment)[..., 0]
            segmented = np.isin(ids, tool)
            # the rim's pixels, half tool and half what is behind, go either way: nearly
            # nothing red outside the tool, and every pixel inside its rim red (a sliver of
            # tool passing behind the wrist is nearly all rim, so a share of all its pixels
            # would not do)
            assert (red & ~segmented).sum() <= 0.03 * max(segmented.sum(), 50)
            inside = binary_erosion(segmented)
            assert (red & inside).sum() == inside.sum()
    check.model.geom_rgba[tool, 3] = 0.0
    check.model.mat_rgba[check.model.geom_matid[tool[0]], 3] = 0.0
    for episode in (far_reach, wrist_over_goal):
        _, q, _ = _frame_qpos(episode.qpos, ENV.physics.control_period, render)
        for qpos in q[::8]:
            check._pose(episode.scenario.goals, qpos)
            assert tool_red(check._frame(False)).sum() == 0


def test_the_hidden_tools_outline_is_the_tool(wrist_over_goal):
    """The x-ray's outline (the hull of the tool's projected end rings and tip) covers the
    pixels of the tool rendered alone, at every 8th frame of a clip."""
    import mujoco

    render = RenderConfig()
    model = participant_model(ENV, render)
    tool = [model.geom(name).id for name in ("tool", "tool_tip")]
    model.geom_group[tool] = 5
    alone = mujoco.MjvOption()
    alone.geomgroup[:] = 0
    alone.geomgroup[5] = 1
    data, index = mujoco.MjData(model), SceneIndex(model)
    mujoco.mj_forward(model, data)
    camera = participant_camera(ENV, render)
    xray = ToolXray(model, render.hidden_tool_opacity)
    renderer = mujoco.Renderer(model, height=render.height, width=render.width)
    renderer.enable_segmentation_rendering()
    _, q, _ = _frame_qpos(wrist_over_goal.qpos, ENV.physics.control_period, render)
    for qpos in q[::8]:
        data.qpos[index.qpos_adr] = qpos
        mujoco.mj_kinematics(model, data)
        renderer.update_scene(data, camera=index.camera, scene_option=alone)
        drawn = renderer.render()[..., 0] >= 0
        window, inside = silhouette(camera.project(xray.outline(data)), render.width,
                                    render.height)
        outline = np.zeros_like(drawn)
        outline[window] = inside
        union = (drawn | outline).sum()
        assert (drawn & outline).sum() >= 0.9 * union, "outline and tool differ"


def test_silhouette_and_overlay_by_hand():
    window, inside = silhouette(np.array([[1.0, 1.0], [3.0, 1.0], [3.0, 3.0], [1.0, 3.0]]),
                                width=8, height=6)
    mask = np.zeros((6, 8), bool)
    mask[window] = inside
    assert np.argwhere(mask).tolist() == [[1, 1], [1, 2], [2, 1], [2, 2]]
    window, inside = silhouette(np.array([[-9.0, -9.0], [-5.0, -9.0], [-5.0, -5.0]]), 8, 6)
    assert inside.size == 0  # off screen
    pixels = np.array([[[0, 0, 255], [10, 20, 30]]], np.uint8)
    overlay(pixels, np.array([[True, False]]), np.array([200.0, 0.0, 0.0]), 0.6)
    assert pixels.tolist() == [[[120, 0, 102], [10, 20, 30]]]


def test_the_shadow_marks_the_tool_and_spares_the_balls(far_reach):
    before = _view(far_reach, RenderConfig(shadows=True, **BEFORE))
    now = _view(far_reach, RenderConfig(shadows=True))
    assert before.ball_light_min < 0.8  # the tilted light's arm shadow darkened a ball
    assert now.ball_light_min >= 0.9
    assert now.under_tool_light < 0.9  # the table right under the tool is in its shadow
    assert before.under_tool_light > now.under_tool_light


def test_the_view_keeps_the_scene_left_and_right():
    """The lower camera stands where the scene's does on the floor and looks at the same
    point: the categories (left/right of the middle goal as the participant sees it) are
    the scene's, and the manifest's camera is the one the video was rendered with."""
    scene_camera = participant_camera(ENV, RenderConfig(**BEFORE))
    camera = participant_camera(ENV, RenderConfig())
    assert camera.position[:2] == pytest.approx(scene_camera.position[:2])
    assert camera.position[2] == pytest.approx(RenderConfig().camera_height)
    assert ENV.scene.camera_pos[2] == pytest.approx(BEFORE["camera_height"])


@pytest.mark.parametrize("bad", [dict(camera_height=0.0), dict(tool_radius=-0.01),
                                 dict(light_dir=(0.0, 0.0, 1.0)),
                                 dict(hidden_tool_opacity=1.5)])
def test_a_view_that_cannot_render_is_refused(bad):
    with pytest.raises(ValueError):
        dataclasses.replace(RenderConfig(), **bad)
