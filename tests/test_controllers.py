"""The scripted functional controller solves the scene (issue: ≥ 95 % per category)."""

import numpy as np
import pytest

from training.config import CATEGORIES, EnvConfig, ScriptedConfig
from training.controllers import (
    ScriptedController,
    _Planner,
    _solve,
    _timed_path,
    reference_ik,
)
from training.env import ReachBatch
from training.scenarios import scenario


def test_timed_path_respects_speed_and_acceleration():
    start, end = np.zeros(7), np.array([1.0, -0.5, 0.2, 0, 0, 0, 0.9])
    path = _timed_path(start, end, speed=0.36, accel=0.072, dt=0.1)
    v = np.diff(path, axis=0) / 0.1
    np.testing.assert_allclose(path[0], start)
    np.testing.assert_allclose(path[-1], end, atol=1e-9)
    assert np.abs(v).max() <= 0.36 + 1e-9
    assert np.abs(np.diff(v, axis=0)).max() <= 0.072 * 0.1 * 2 + 1e-9  # sampled trapezoid


def run_category(category, n, seed=0):
    batch = ReachBatch(EnvConfig(), n)
    for i in range(n):
        batch.reset_env(i, scenario(seed, category, i))
    ctl = ScriptedController()
    active = np.ones(n, bool)
    success = np.zeros(n, bool)
    while active.any():
        _, term, trunc, info = batch.step(ctl.act(batch), active)
        success |= active & info["success"]
        active &= ~(term | trunc)
    return success.mean()


@pytest.mark.slow
@pytest.mark.parametrize("category", CATEGORIES)
def test_scripted_controller_reaches_95_percent_of_200_scenarios(category):
    assert run_category(category, 200) >= 0.95


def test_the_fast_planner_is_the_plain_one_bit_for_bit():
    """Every trained run's base plans with this code: the fast loops must give the very
    numbers the plain formulation gives (a training is reproduced from its seed), on the
    IK of every seed of 45 scenarios and on the shield's segment checks along their paths."""
    env, config = EnvConfig(), ScriptedConfig()
    planner = _Planner(env, config)
    rng = np.random.default_rng(5)
    for category in CATEGORIES:
        for i in range(15):
            sc = scenario(123, category, i, env)
            goal = sc.goals[sc.true_goal] + [0.0, 0.0, config.aim_offset]
            for k in range(4):
                seed = np.clip(sc.start_qpos + rng.uniform(-1, 1, 7) * config.seed_spread * k,
                               planner.low, planner.high)
                fast, plain = planner.ik(seed, goal), reference_ik(planner, seed, goal)
                assert (fast is None) == (plain is None)
                if fast is not None:
                    assert np.array_equal(fast, plain)
                    end = fast
            fractions = np.linspace(0.0, 1.0, 9)[1:]
            for s in np.linspace(0.0, 1.0, 6):
                start = sc.start_qpos + s * (end - sc.start_qpos)
                plain_clear = not any(planner.collides(start + f * (end - start))
                                      for f in fractions)
                assert planner.path_is_clear(start, end, fractions) == plain_clear
    a = rng.normal(size=(200, 3, 7))
    for j, b in zip(a, rng.normal(size=(200, 3))):
        m = j @ j.T + planner.damping
        assert np.array_equal(_solve(m, b), np.linalg.solve(m, b))
