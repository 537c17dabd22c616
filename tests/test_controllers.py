"""The scripted functional controller solves the scene (≥ 95 % per category)."""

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


def test_the_ik_solve_is_the_linear_solution():
    """The IK's 3 × 3 solve (the adjugate on floats) solves J Jᵀ + λ² I x = e as LAPACK does,
    to rounding, on the damped systems the IK meets and on a hand-checked one."""
    from training.controllers import solve_spd3

    rng = np.random.default_rng(3)
    for _ in range(200):
        j = rng.normal(size=(3, 7)) * rng.uniform(0.01, 1.0)
        a = j @ j.T + 0.05**2 * np.eye(3)
        e = rng.normal(size=3)
        np.testing.assert_allclose(solve_spd3(a, e), np.linalg.solve(a, e), rtol=1e-9,
                                   atol=1e-12)
    a = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]])  # det 18
    np.testing.assert_allclose(solve_spd3(a, np.array([5.0, 5.0, 3.0])), [1.0, 1.0, 1.0])
