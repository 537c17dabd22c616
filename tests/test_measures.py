"""Objective measures on hand-worked responses (the arithmetic is in each comment)."""

import pytest

from study.analysis.measures import Stroke, correct_time, idle_time, response_measures

TIMES = [0.0, 1.0, 2.0, 3.0, 4.0]
UNIFORM = [0.0, 0.1, 0.2, 0.3, 0.4]  # constant speed: 0.1 m/s
D = 4.0
TRUE = 2


def measure(strokes, path=UNIFORM, **kw):
    return response_measures(strokes, TRUE, D, TIMES, path, **kw)


def test_single_correct_guess():
    m = measure([Stroke(0.5, 1.0, 2)])
    assert m.idle_time_s == 0.5 and m.correct_s == 1.0
    assert m.time_ratio == pytest.approx(1.0 / 4.0)  # 0.25
    assert m.trajectory_ratio == pytest.approx(1 - 0.1 / 0.4)  # 0.75
    assert m.effective and m.exclusion_reason is None and m.final_goal == 2


def test_wrong_then_right():
    m = measure([Stroke(0.5, 1.0, 0), Stroke(1.5, 2.0, 2)])
    assert m.idle_time_s == 0.5  # the first stroke, although wrong
    assert m.correct_s == 2.0
    assert m.time_ratio == pytest.approx(0.5)  # 2 / 4
    assert m.trajectory_ratio == pytest.approx(0.5)  # 1 - 0.2 / 0.4


def test_right_then_wrong_then_right_counts_from_the_last_switch():
    m = measure([Stroke(0.2, 0.6, 2), Stroke(1.0, 1.4, 0), Stroke(2.5, 3.0, 2)])
    assert m.correct_s == 3.0
    assert m.time_ratio == pytest.approx(0.75)  # 3 / 4
    assert m.trajectory_ratio == pytest.approx(0.25)  # 1 - 0.3 / 0.4


def test_repeated_correct_guesses_keep_the_first_of_the_run():
    assert correct_time([Stroke(0, 1.0, 2), Stroke(1.2, 2.0, 2)], TRUE) == 1.0


def test_guess_after_the_video_ended():
    m = measure([Stroke(4.5, 5.0, 2)])
    assert m.correct_s == 5.0
    assert m.time_ratio == 1.0  # min(5, 4) / 4
    assert m.trajectory_ratio == pytest.approx(0.0)  # nothing of the path remained
    assert m.effective


def test_no_guess():
    m = measure([])
    assert m.idle_time_s is None and m.correct_s is None and m.final_goal is None
    assert m.time_ratio is None and m.trajectory_ratio is None
    assert not m.effective and m.exclusion_reason == "no_guess"


def test_wrong_final_guess_is_not_effective():
    m = measure([Stroke(0.3, 0.9, 2), Stroke(2.0, 2.5, 1)])
    assert m.final_goal == 1 and m.correct_s is None
    assert m.exclusion_reason == "incorrect"


def test_interrupted_and_practice_views_are_excluded_first():
    assert measure([Stroke(0.5, 1.0, 2)], view_status="interrupted").exclusion_reason == "interrupted"
    assert measure([], practice=True).exclusion_reason == "practice"


def test_a_stroke_that_resolved_to_no_goal_is_no_guess_but_counts_for_idle_time():
    m = measure([Stroke(0.4, 0.8, None), Stroke(1.0, 1.5, 2)])
    assert m.idle_time_s == 0.4 and m.correct_s == 1.5


def test_non_uniform_speed_separates_time_and_trajectory_ratio():
    fast_start = [0.0, 0.3, 0.35, 0.38, 0.4]  # covers 3/4 of its path in the first second
    m = measure([Stroke(0.5, 1.0, 2)], path=fast_start)
    assert m.time_ratio == pytest.approx(0.25)  # the same quarter of the time ...
    assert m.trajectory_ratio == pytest.approx(1 - 0.3 / 0.4)  # ... but only 0.25 of the path left
    uniform = measure([Stroke(0.5, 1.0, 2)])
    assert uniform.trajectory_ratio == pytest.approx(0.75)
    # between frames L is interpolated: L(1.5) = 0.3 + 0.5 * 0.05 = 0.325
    m = measure([Stroke(1.0, 1.5, 2)], path=fast_start)
    assert m.trajectory_ratio == pytest.approx(1 - 0.325 / 0.4)


def test_guesses_are_ordered_by_their_end_time():
    # the second stroke listed ended first: the later one (goal 2) is the final guess
    m = measure([Stroke(1.0, 3.0, 2), Stroke(1.5, 2.0, 0)])
    assert m.final_goal == 2 and m.correct_s == 3.0
    assert idle_time([Stroke(1.0, 3.0, 2), Stroke(1.5, 2.0, 0)]) == 1.0
