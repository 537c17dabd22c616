"""Turning a desired joint velocity into one the arm may execute (paper §III-C2).

Three limits, applied in this order of priority to every joint of every environment:

1. the acceleration limit: the command changes by at most a·Δt per control step;
2. the velocity limit: |v| ≤ v_max;
3. the joint-range governor: towards a limited joint's end the velocity is capped so that
   the arm can still stop, at the acceleration limit, before it reaches the end. Without it
   an adversarial policy could drive a joint into its stop at full speed, and the stop would
   break the acceleration limit. Where the governor and the acceleration limit disagree
   (a start already too close to an end for its speed, which a reset from rest never
   produces) the acceleration limit wins and the servo's range clamps the set-point.

Each limit is commanded at `LimitsConfig.command_fraction` of its value, so that the servo's
tracking error cannot carry the measured motion past it. Pure functions of arrays.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from training.config import LimitsConfig


def braking_speed(distance: NDArray[np.float64], max_acceleration: float,
                  dt: float) -> NDArray[np.float64]:
    """The largest speed v ≥ 0 from which a joint stops within `distance`.

    Discrete motion: the speed v is held for one step, then falls by a·Δt per step. The
    distance covered is at most v·Δt + v²/(2a) + v·Δt (the last term bounds the
    staircase's excess over the continuous ramp), and this solves that bound for v.
    """
    d = np.maximum(distance, 0.0)
    a = max_acceleration
    return a * (-2.0 * dt + np.sqrt(4.0 * dt * dt + 2.0 * d / a))


def limit_velocity(desired: NDArray[np.float64], previous: NDArray[np.float64],
                   setpoint: NDArray[np.float64], joint_range: NDArray[np.float64],
                   limits: LimitsConfig, dt: float) -> NDArray[np.float64]:
    """The executable command given the desired one, last step's command and the set-point.

    joint_range is (7, 2) with ±inf for unlimited joints.
    """
    accel = limits.max_acceleration * limits.command_fraction
    speed = limits.max_velocity * limits.command_fraction
    step = accel * dt
    low = np.maximum(previous - step, -speed)
    high = np.minimum(previous + step, speed)
    to_upper = braking_speed(joint_range[:, 1] - setpoint, accel, dt)
    to_lower = braking_speed(setpoint - joint_range[:, 0], accel, dt)
    # The governor narrows [low, high] but never past the acceleration-limited interval.
    high = np.clip(np.minimum(high, to_upper), previous - step, None)
    low = np.clip(np.maximum(low, -to_lower), None, previous + step)
    low = np.minimum(low, high)
    return np.clip(desired, low, high)
