"""Seeded scenarios: determinism, independence, categories, validity."""

import itertools

import mujoco
import numpy as np
import pytest

from training.config import CATEGORIES, EnvConfig, SceneConfig
from training.scenarios import lateral, middle_lateral, scenario, side_of, test_set
from training.scene import SceneIndex, build_model

CFG = EnvConfig()


def test_same_arguments_same_scenario_regardless_of_history():
    first = scenario(7, "different_side", 4)
    for i in range(4):  # drawing others in between changes nothing
        scenario(7, "middle", i)
    again = scenario(7, "different_side", 4)
    np.testing.assert_array_equal(first.start_qpos, again.start_qpos)
    np.testing.assert_array_equal(first.goals, again.goals)
    assert first.true_goal == again.true_goal


def test_different_indices_and_seeds_differ():
    a, b, c = scenario(0, "same_side", 0), scenario(0, "same_side", 1), scenario(1, "same_side", 0)
    assert not np.array_equal(a.goals, b.goals) and not np.array_equal(a.goals, c.goals)


def test_test_set_yields_the_indexed_scenarios_in_order():
    got = list(itertools.islice(test_set(3, "middle"), 3))
    for i, sc in enumerate(got):
        assert sc.index == i
        np.testing.assert_array_equal(sc.start_qpos, scenario(3, "middle", i).start_qpos)


@pytest.mark.parametrize("category", CATEGORIES)
def test_categories_follow_the_paper(category):
    n = CFG.scene.n_goals
    for i in range(15):
        sc = scenario(11, category, i)
        target_side = side_of(sc.goals[sc.true_goal], sc.goals, CFG)
        start_side = side_of(sc.start_ee, sc.goals, CFG)
        assert start_side == sc.start_side
        if category == "middle":
            assert sc.true_goal == n // 2
        else:
            assert sc.true_goal != n // 2
            assert (start_side == target_side) == (category == "same_side")
            # the target lies strictly on one side of the split
            assert lateral(sc.goals[sc.true_goal], CFG) != middle_lateral(sc.goals, CFG)


def test_goals_are_separated_on_the_table_and_ordered_left_to_right():
    s = CFG.scene
    for i in range(20):
        sc = scenario(5, "same_side", i)
        gaps = [np.linalg.norm(a - b) for a, b in itertools.combinations(sc.goals, 2)]
        assert min(gaps) >= s.min_goal_separation
        assert np.allclose(sc.goals[:, 2], s.table_top + s.goal_radius)
        assert (np.diff(lateral(sc.goals, CFG)) > 0).all()


def test_left_is_left_in_the_participants_view():
    # The camera looks along -x from across the table, so its right is world +y.
    p = np.array([[1.3, 0.5, 0.43], [1.3, 1.0, 0.43]])
    assert lateral(p[0], CFG) < lateral(p[1], CFG)


def test_start_is_collision_free_above_the_table_and_away_from_goals():
    model = build_model(CFG)
    idx = SceneIndex(model)
    data = mujoco.MjData(model)
    s = CFG.scene
    for cat in CATEGORIES:
        for i in range(10):
            sc = scenario(2, cat, i)
            data.qpos[idx.qpos_adr] = sc.start_qpos
            mujoco.mj_forward(model, data)
            assert data.ncon == 0
            ee = data.site_xpos[idx.tool_tip]
            np.testing.assert_allclose(ee, sc.start_ee, atol=1e-9)
            assert ee[2] >= s.table_top + s.start_height[0]
            assert np.linalg.norm(sc.goals - ee, axis=1).min() >= s.min_start_goal_distance


@pytest.mark.parametrize("n_goals", [2, 5])
def test_other_goal_counts(n_goals):
    cfg = EnvConfig(scene=SceneConfig(n_goals=n_goals, goal_y=(0.3, 1.2)))
    sc = scenario(0, "different_side", 0, cfg)
    assert sc.goals.shape == (n_goals, 3)
    if n_goals % 2 == 0:
        with pytest.raises(ValueError, match="odd number"):
            scenario(0, "middle", 0, cfg)


def test_unknown_category_is_refused_clearly():
    with pytest.raises(ValueError, match="category must be one of"):
        scenario(0, "diagonal", 0)


def test_block_draws_give_the_scenarios_of_one_draw_at_a_time():
    """The start sampler tests its draws in blocks (training/scenarios.py); every scenario
    equals the one a draw-at-a-time rejection loop gives from the same generator, so clip
    sets and test sets keep their scenes."""
    from training.scenarios import sampler

    config = EnvConfig()
    s = sampler(config)
    scene, m, d, idx = config.scene, s.model, s.data, s.index

    def one_at_a_time(rng, goals, side):
        split = middle_lateral(goals, config)
        while True:
            q = rng.uniform(s.low, s.high)
            d.qpos[idx.qpos_adr] = q
            mujoco.mj_kinematics(m, d)
            ee = d.site_xpos[idx.tool_tip].copy()
            inside = all(lo <= v <= hi for v, (lo, hi) in zip(ee, (
                scene.start_x, scene.start_y, (scene.table_top + scene.start_height[0],
                                              scene.table_top + scene.start_height[1]))))
            if (inside and (lateral(ee, config) < split) == (side == "left")
                    and np.linalg.norm(goals - ee, axis=1).min() >= scene.min_start_goal_distance):
                mujoco.mj_collision(m, d)
                if d.ncon == 0:
                    return q

    for seed in range(12):
        for side in ("left", "right"):
            rng = np.random.default_rng([seed, 7])
            goals = s._goals(rng)
            expected = one_at_a_time(_copy(rng), goals, side)
            np.testing.assert_array_equal(s._start(rng, goals, side)[0], expected)


def _copy(rng: np.random.Generator) -> np.random.Generator:
    """A generator in the same state (drawing from it leaves `rng` where it was)."""
    twin = np.random.Generator(type(rng.bit_generator)())
    twin.bit_generator.state = rng.bit_generator.state
    return twin
