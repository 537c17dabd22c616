"""Residual control: the policy bends a base controller's reach by offsetting its tool tip.

Residual reinforcement learning (Johannink et al., ICRA 2019; Silver et al., 2018) lets PPO
start from a controller that already reaches the goal: the policy's output, zero at
initialisation, corrects the base's command, and the sum goes through the same limiter
(control.py) as any command. The paper's rewards then only have to teach *how* to reach
(legibly), not *that* reaching is possible, which from scratch costs millions of steps under
the 0.1 rad/s² acceleration limit. The base is the collision-checked scripted reach
(controllers.py): deterministic per scenario, so training, evaluation and the clips all see
the same base motion for the same scenario.

The correction lives in task space (`ResidualConfig`): the action a ∈ [−1, 1]³ is the offset
(scale · a metres, in the episode's reach frame, `training.env.reach_frame`: along the
reach, to its left, up) at which the tool tip should follow the base's planned path, faded
by the fraction of that path still ahead. Damped least squares on the tip Jacobian
turns it into the minimum-norm joint offset Δq, and the arm is pulled towards q_ref + Δq at
`gain`. Three things follow: legibility, which is a property of the tip's path, is what the
action controls; exploration noise of a few centimetres at the tip stays a few centimetres
(joint noise is multiplied along a 7-joint arm); and at the end of the base's path the
offset is zero, so the reach still ends where the base plans it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from training.config import ResidualConfig, ScriptedConfig
from training.controllers import ScriptedController
from training.env import ReachBatch


def base_controller(name: str | None, seed: int,
                    config: ScriptedConfig | None = None) -> ScriptedController | None:
    """The base controller a TrainConfig names (None: no base, the policy acts alone),
    with the run's planner settings."""
    if name is None:
        return None
    if name == "scripted":
        return ScriptedController(config, seed=seed)
    raise ValueError(f"unknown base controller {name!r}")


def residual_action_space() -> gym.spaces.Box:
    """The policy's action on a base: a tip offset in units of `ResidualConfig.scale`."""
    return gym.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)


def joint_offsets(jacobians: NDArray[np.float64], offsets: NDArray[np.float64],
                  damping: float) -> NDArray[np.float64]:
    """Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ Δx per copy: (B, 3, 7), (B, 3) → (B, 7).

    The damped least-squares step: the smallest joint change that moves the tip by Δx, and
    bounded near singular poses, where a plain pseudo-inverse would ask for huge joint
    motions."""
    jjt = jacobians @ jacobians.transpose(0, 2, 1) + damping**2 * np.eye(3)
    return (jacobians.transpose(0, 2, 1) @ np.linalg.solve(jjt, offsets[..., None]))[..., 0]


def command(base: ScriptedController | None, batch: ReachBatch, action: NDArray[np.float64],
            config: ResidualConfig, active: NDArray[np.bool_] | None = None
            ) -> NDArray[np.float64]:
    """The desired joint velocities of this control step.

    Without a base the action is the joint velocities themselves (the paper's bare policy).
    With one, the base's command plus `gain` · Δq, where Δq moves the tip by the action's
    offset times the fraction of the base's timed path still ahead (see the module
    docstring): a constant offset against the base's position feedback would leave the tip
    short of the goal, and legibility is about the early part of the motion, where the
    offset keeps its full authority. `active`: the copies the step will move (the others'
    commands are not used, so the shield does not check them)."""
    if base is None:
        return action
    local = config.scale * base.remaining(batch)[:, None] * np.clip(action, -1.0, 1.0)
    offsets = np.einsum("bji,bj->bi", batch.frames, local)  # reach frame → world
    planned = base.act(batch)
    bent = planned + config.gain * joint_offsets(batch.sim.tip_jacobians(), offsets,
                                                    config.damping)
    return shield(base, batch, bent, planned, config, active)


def shield(base: ScriptedController, batch: ReachBatch, bent: NDArray[np.float64],
           planned: NDArray[np.float64], config: ResidualConfig,
           active: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
    """The bent command where it is safe, the base's where it is not: a short look-ahead
    (the bent velocity held for `shield_lookahead_s`) on the base's padded collision model.
    The policy keeps full authority away from contacts; near them the collision-checked
    reach takes over for as long as the bend would hit something.

    Only copies whose choice matters are checked: not those the step leaves alone
    (`active` False), nor those whose bend is exactly nothing (the offset fades to zero at
    the end of the base's path), where both choices are the same command."""
    if config.shield_lookahead_s <= 0:
        return bent
    q = batch.sim.qpos()
    out = bent.copy()
    undecided = (bent != planned).any(axis=1)
    if active is not None:
        undecided &= active
    for i in map(int, np.flatnonzero(undecided)):
        ahead = q[i] + bent[i] * config.shield_lookahead_s
        if base.segment_collides(batch, q[i], ahead, config.shield_checks):
            out[i] = planned[i]
    return out


@dataclass
class Decision:
    """What one policy decision did to each episode of a batch (`held_step`)."""

    #: The rewards of the control steps it moved each episode, summed.
    reward: NDArray[np.float64]
    terminated: NDArray[np.bool_]
    truncated: NDArray[np.bool_]
    #: Each step-info value at the last step that moved the episode (where it ended, if it
    #: did): an episode that ends inside the repeat is frozen from then on.
    info: dict[str, NDArray]
    #: Control steps simulated, over all episodes.
    steps: int


def held_step(batch: ReachBatch, base: ScriptedController | None, action: NDArray[np.float64],
              config: ResidualConfig, repeat: int,
              each_step: Callable[[NDArray[np.bool_], dict[str, NDArray]], None] | None = None
              ) -> Decision:
    """One decision of the policy: `action` held for `repeat` control steps (frame skip,
    training/sb3_env.py says why), each step's command made by `command`. An episode that
    ends inside the repeat stops there (the batch's `active` mask freezes it until the
    others finish the decision). `each_step(active, info)`: called after every control
    step, with the episodes it moved (the training log's per-step bookkeeping). The one
    step of the residual task, whether one episode (training.residual_env) or a batch
    (training.sb3_env) takes it."""
    n = batch.num
    total = np.zeros(n)
    active = np.ones(n, bool)
    terminated, truncated = np.zeros(n, bool), np.zeros(n, bool)
    last: dict[str, NDArray] = {}
    steps = 0
    for _ in range(repeat):
        desired = command(base, batch, action, config, active)
        reward, term, trunc, info = batch.step(desired, active)
        steps += int(active.sum())
        total[active] += reward[active]
        for key, value in info.items():
            last.setdefault(key, np.zeros_like(value))[active] = value[active]
        if each_step is not None:
            each_step(active, info)
        ended = active & (term | trunc)
        terminated |= ended & term
        truncated |= ended & trunc
        active &= ~ended
        if not active.any():
            break
    return Decision(total, terminated, truncated, last, steps)
