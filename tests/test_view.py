"""The participant's view, checked by its pixels (training/view_check.py): the tool stays
visible on the approach to the goal, the key light's shadow marks the table under the tool,
and a shadow passing over a goal ball does not darken it. Each check is shown failing on the
view before this one (training.view_check.PREVIOUS_VIEW) on the same clip, so it can fail."""

from __future__ import annotations

import dataclasses

import pytest

from training.clips import _frame_qpos, participant_camera
from training.config import EnvConfig, RenderConfig
from training.recording import record
from training.scenarios import scenario
from training.sources import scripted_source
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


def _view(episode, render: RenderConfig):
    t, q, duration = _frame_qpos(episode.qpos, ENV.physics.control_period, render)
    return ViewCheck(ENV, render).clip(episode.scenario.goals, q, t, duration)


def test_the_tool_stays_visible_on_the_way_into_the_goal(far_reach):
    before = _view(far_reach, RenderConfig(**BEFORE))
    now = _view(far_reach, RenderConfig())
    assert before.tool_px_min < 20  # hidden behind the forearm
    assert now.tool_px_min >= 150  # a 640x480 frame: over 12 x 12 px of red in every frame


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
                                 dict(light_dir=(0.0, 0.0, 1.0))])
def test_a_view_that_cannot_render_is_refused(bad):
    with pytest.raises(ValueError):
        dataclasses.replace(RenderConfig(), **bad)
