"""The limiter on its own (pure function) and on the simulated arm (what the arm does)."""

import numpy as np
import pytest

from training.config import EnvConfig, LimitsConfig
from training.control import braking_speed, limit_velocity
from training.env import ReachBatch
from training.scenarios import scenario

LIMITS = LimitsConfig()
DT = 0.1
RANGE = np.array([[-1.0, 1.0]] * 6 + [[-np.inf, np.inf]])


def test_command_is_rate_and_speed_limited():
    frac = LIMITS.command_fraction
    wide = np.array([[-10.0, 10.0]] * 7)  # far from any joint end: the governor stays out
    v = limit_velocity(np.full(7, 0.5), np.zeros(7), np.zeros(7), wide, LIMITS, DT)
    np.testing.assert_allclose(v, 0.1 * DT * frac)  # one step of 0.1 rad/s² from rest
    v = limit_velocity(np.full(7, 5.0), np.full(7, 0.5 * frac), np.zeros(7), wide, LIMITS, DT)
    np.testing.assert_allclose(v, 0.5 * frac)
    v = limit_velocity(np.full(7, -5.0), np.full(7, 0.2), np.zeros(7), wide, LIMITS, DT)
    np.testing.assert_allclose(v, 0.2 - 0.1 * DT * frac)


def test_braking_speed_stops_within_the_distance():
    a = 0.08
    for dist in [0.0, 0.001, 0.05, 0.3, 1.0]:
        v = float(braking_speed(np.array(dist), a, DT))
        covered, speed = 0.0, v  # simulate the staircase: hold v, then lose a·dt per step
        while speed > 0:
            covered += speed * DT
            speed -= a * DT
        assert covered <= dist + 1e-12


def test_governor_caps_speed_near_a_joint_end():
    # 1 rad from the end: braking speed 0.08 (-0.2 + sqrt(0.04 + 2/0.08)) = 0.3843 < 0.4
    v = limit_velocity(np.full(7, 0.5), np.full(7, 0.4), np.zeros(7), RANGE, LIMITS, DT)
    np.testing.assert_allclose(v[:6], 0.4 - 0.008)  # decelerates at the acceleration limit
    assert v[6] == pytest.approx(0.4)


def test_governor_brakes_before_a_joint_end():
    q, v = np.zeros(7), np.zeros(7)
    for _ in range(600):  # push every joint towards its upper end for a minute
        v = limit_velocity(np.full(7, 0.5), v, q, RANGE, LIMITS, DT)
        q = q + v * DT
    assert (q[:6] <= 1.0 + 1e-12).all()
    assert q[6] > 1.0  # the unlimited roll joint keeps turning


def _drive(actions_for, steps=150, num=6, seed=0):
    """Run a batch under an action generator; yield per-step qvel of live envs."""
    cfg = EnvConfig()
    batch = ReachBatch(cfg, num)
    for i in range(num):
        batch.reset_env(i, scenario(seed, "same_side", i))
    rng = np.random.default_rng(seed)
    active = np.ones(num, bool)
    prev = batch.sim.qvel()
    worst_v, worst_dv, outside = 0.0, 0.0, False
    for k in range(steps):
        _, term, trunc, info = batch.step(actions_for(k, rng, num), active)
        v = batch.sim.qvel()
        live = active & ~info["collision"]  # an impact ends the episode; it is no command
        if live.any():
            worst_v = max(worst_v, np.abs(v[live]).max())
            worst_dv = max(worst_dv, np.abs(v[live] - prev[live]).max())
        q = batch.sim.qpos()
        rng_ = batch.sim.index.joint_range
        outside |= bool(((q < rng_[:, 0] - 1e-3) | (q > rng_[:, 1] + 1e-3))[active].any())
        active &= ~(term | trunc)
        prev = v
        if not active.any():
            break
    return worst_v, worst_dv, outside


@pytest.mark.parametrize("mode", ["uniform", "bang_bang", "switching", "push_to_ends"])
def test_measured_joint_motion_never_exceeds_the_limits(mode):
    def actions(k, rng, n):
        if mode == "uniform":
            return rng.uniform(-2, 2, size=(n, 7))
        if mode == "bang_bang":
            return rng.choice([-0.5, 0.5], size=(n, 7))
        if mode == "switching":  # full reversal every 10 steps: the hardest case for a servo
            return np.full((n, 7), 0.5 if (k // 10) % 2 == 0 else -0.5)
        return np.full((n, 7), 0.5)

    worst_v, worst_dv, outside = _drive(actions)
    assert worst_v <= LIMITS.max_velocity
    assert worst_dv <= LIMITS.max_acceleration * DT
    assert not outside
