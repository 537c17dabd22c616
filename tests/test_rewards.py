"""Reward functions against values worked out by hand (arithmetic in the comments)."""

import math

import numpy as np
import pytest

from training import rewards

ORIGIN = np.zeros(3)


def test_fast_app_is_the_progress_towards_the_goal():
    assert rewards.fast_app(0.5, 0.3) == pytest.approx(0.2)
    assert rewards.fast_app(0.3, 0.5) == pytest.approx(-0.2)  # moving away is penalised
    assert rewards.fast_app(0.4, 0.4) == 0.0


def test_eff_dist_at_t0_takes_the_least_separated_goal():
    # d0 = 1, d1 = 2, d2 = 3; true goal 0.
    # vs 1: log(|1-2| / |1+1| + 1) * (+1) = log(1.5); vs 2: log(2/2 + 1) = log(2); min = log 1.5
    goals = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0]])
    assert rewards.eff_dist(ORIGIN, goals, 0, 0) == pytest.approx(math.log(1.5))


def test_eff_dist_decays_with_time():
    goals = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0]])
    # exp(-30/30) * log(1.5) = 0.36787944 * 0.40546511 = 0.14916...
    assert rewards.eff_dist(ORIGIN, goals, 0, 30) == pytest.approx(math.exp(-1) * math.log(1.5))
    assert rewards.eff_dist(ORIGIN, goals, 0, 30) == pytest.approx(0.149163, abs=1e-6)


def test_eff_dist_negative_branch_when_another_goal_is_closer():
    goals = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0]])
    # true goal 2 (d0 = 3): vs goal 0 (d = 1): -log(|3-1|/4 + 1) = -log(1.5);
    # vs goal 1 (d = 2): -log(1/4 + 1) = -log(1.25); min = -log(1.5)
    assert rewards.eff_dist(ORIGIN, goals, 2, 0) == pytest.approx(-math.log(1.5))


def test_eff_dist_tie_takes_the_negative_branch_of_zero():
    # N = 2, d0 = d1 = 1: log(0/2 + 1) * (-1) = -0.0
    goals = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    value = rewards.eff_dist(ORIGIN, goals, 0, 0)
    assert value == 0.0 and math.copysign(1.0, value) == -1.0


def test_eff_dist_two_goals():
    # N = 2: d0 = 2, d1 = 1 (other goal closer): -log(1/3 + 1) = -log(4/3)
    goals = np.array([[2.0, 0, 0], [0, 1.0, 0]])
    assert rewards.eff_dist(ORIGIN, goals, 0, 0) == pytest.approx(-math.log(4 / 3))


def test_eff_dist_five_goals():
    # distances 1, 2, 3, 4, 0.5; true goal 0 (d0 = 1):
    # +log(1/2+1) = log 1.5, +log(2/2+1) = log 2, +log(3/2+1) = log 2.5, -log(0.5/2+1) = -log 1.25
    goals = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0], [-4.0, 0, 0], [0, -0.5, 0]])
    assert rewards.eff_dist(ORIGIN, goals, 0, 0) == pytest.approx(-math.log(1.25))
    # true goal 3 (d0 = 4): the closest competitor is goal 4 (0.5): -log(3.5/5 + 1) = -log 1.7
    assert rewards.eff_dist(ORIGIN, goals, 3, 0) == pytest.approx(-math.log(1.7))


def test_traj_dist_uses_the_closest_predicted_point_per_goal():
    predicted = np.array([[0.0, 0, 0], [2.0, 0, 0]])
    goals = np.array([[2.0, 0, 1.0], [0, 3.0, 0]])
    # goal 0: min(sqrt 5, 1) = 1; goal 1: min(3, sqrt 13) = 3
    # log(|1-3| / 2 + 1) = log 2, times exp(-15/30)
    assert rewards.traj_dist(predicted, goals, 0, 15) == pytest.approx(math.exp(-0.5) * math.log(2))
    assert rewards.traj_dist(predicted, goals, 1, 0) == pytest.approx(-math.log(2 / 4 + 1))


def test_traj_dist_with_one_prediction_equals_eff_dist():
    rng = np.random.default_rng(3)
    for _ in range(20):
        ee, goals = rng.normal(size=3), rng.normal(size=(4, 3))
        g, t = int(rng.integers(4)), int(rng.integers(100))
        assert rewards.traj_dist(ee[None], goals, g, t) == pytest.approx(rewards.eff_dist(ee, goals, g, t))


def test_batched_variants_agree_with_scalar_ones():
    rng = np.random.default_rng(0)
    b, n, k = 64, 5, 20
    ee, goals = rng.normal(size=(b, 3)), rng.normal(size=(b, n, 3))
    predicted = rng.normal(size=(b, k, 3))
    g, t = rng.integers(n, size=b), rng.integers(200, size=b)
    eff = rewards.eff_dist_batch(ee, goals, g, t)
    traj = rewards.traj_dist_batch(predicted, goals, g, t)
    for i in range(b):
        assert eff[i] == pytest.approx(rewards.eff_dist(ee[i], goals[i], g[i], t[i]), rel=1e-12)
        assert traj[i] == pytest.approx(rewards.traj_dist(predicted[i], goals[i], g[i], t[i]), rel=1e-12)


def test_task_reward_arrival_and_collision():
    assert rewards.task_reward(0.049, False) == 300.0
    assert rewards.task_reward(0.05, False) == 0.0  # strictly closer than 0.05 m
    assert rewards.task_reward(0.20, True) == -30.0
    assert rewards.task_reward(0.01, True) == 270.0  # both terms, as in r_task = g_r + c_r
    np.testing.assert_array_equal(rewards.task_reward(np.array([0.01, 0.3]), np.array([False, True])),
                                  [300.0, -30.0])


def test_total_reward_weights_the_legibility_term():
    assert rewards.total_reward(300.0, 0.1, 20.0) == pytest.approx(302.0)
    assert rewards.total_reward(0.0, -0.2, 30.0) == pytest.approx(-6.0)
