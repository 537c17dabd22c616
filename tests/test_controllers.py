"""The scripted functional controller solves the scene (issue: ≥ 95 % per category)."""

import numpy as np
import pytest

from training.config import CATEGORIES, EnvConfig
from training.controllers import ScriptedController, _timed_path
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
