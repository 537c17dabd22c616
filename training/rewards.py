"""The paper's reward functions (§III-B, §III-C3), as pure numpy functions.

Notation follows the paper: d⁰ is the distance from the end-effector ζᴱ to the true goal
g₀, dⁱ the distance to goal i, t the control-step index. The scalar functions have the
signatures the rest of the project calls; each has a batched twin (`*_batch`) over a leading
axis, and both go through one shared core (`legibility_from_distances`), so they cannot
disagree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

TIME_CONSTANT = 30.0


def fast_app(d_prev: float, d_now: float) -> float:
    """FastApp: r = d⁰(t−1) − d⁰(t), the progress towards the true goal in this step."""
    return float(d_prev - d_now)


def goal_distances(points: ArrayLike, goals: ArrayLike) -> NDArray[np.float64]:
    """‖p − p_gᵢ‖ for points (..., 3) and goals (..., N, 3) → (..., N)."""
    points = np.asarray(points, dtype=float)
    goals = np.asarray(goals, dtype=float)
    return np.linalg.norm(goals - points[..., None, :], axis=-1)


def min_goal_distances(predicted: ArrayLike, goals: ArrayLike) -> NDArray[np.float64]:
    """d̃ⁱ = min over predicted positions of ‖ζᴱ − p_gᵢ‖: predicted (..., K, 3) → (..., N)."""
    predicted = np.asarray(predicted, dtype=float)
    goals = np.asarray(goals, dtype=float)
    diff = predicted[..., None, :, :] - goals[..., :, None, :]  # (..., N, K, 3)
    return np.linalg.norm(diff, axis=-1).min(axis=-1)


def legibility_from_distances(distances: ArrayLike, goal_index: ArrayLike, t: ArrayLike,
                              time_constant: float = TIME_CONSTANT) -> NDArray[np.float64]:
    """Equation 1 from goal distances (B, N), true-goal indices (B,) and steps (B,) → (B,).

    r = exp(−t/τ) · min_{i≠0} log(|d⁰ − dⁱ| / |d⁰ + 1| + 1) · s,  s = +1 if d⁰ < dⁱ else −1.

    The sign follows the paper's indicator literally: equal distances (a tie) take the
    negative branch, which contributes −log(1) = 0 anyway. The minimum runs over the goals
    other than the true one, so the reward is the margin to the most confusable alternative.
    """
    d = np.asarray(distances, dtype=float)
    goal_index = np.asarray(goal_index, dtype=int)
    rows = np.arange(d.shape[0])
    d0 = d[rows, goal_index][:, None]
    term = np.log(np.abs(d0 - d) / np.abs(d0 + 1.0) + 1.0)
    term = np.where(d0 < d, term, -term)
    term[rows, goal_index] = np.inf  # only the other goals compete
    return np.exp(-np.asarray(t, dtype=float) / time_constant) * term.min(axis=1)


def eff_dist(ee: ArrayLike, goals: ArrayLike, goal_index: int, t: int,
             time_constant: float = TIME_CONSTANT) -> float:
    """EffDist (Eq. 1) for one end-effector position ee (3,) and goals (N, 3)."""
    return float(eff_dist_batch(np.asarray(ee)[None], np.asarray(goals)[None],
                                np.array([goal_index]), np.array([t]), time_constant)[0])


def traj_dist(predicted: ArrayLike, goals: ArrayLike, goal_index: int, t: int,
              time_constant: float = TIME_CONSTANT) -> float:
    """TrajDist: Eq. 1 with every distance replaced by d̃ⁱ over the K predicted positions."""
    return float(traj_dist_batch(np.asarray(predicted)[None], np.asarray(goals)[None],
                                 np.array([goal_index]), np.array([t]), time_constant)[0])


def eff_dist_batch(ee: ArrayLike, goals: ArrayLike, goal_index: ArrayLike, t: ArrayLike,
                   time_constant: float = TIME_CONSTANT) -> NDArray[np.float64]:
    """EffDist over a batch: ee (B, 3), goals (B, N, 3), goal_index (B,), t (B,) → (B,)."""
    return legibility_from_distances(goal_distances(ee, goals), goal_index, t, time_constant)


def traj_dist_batch(predicted: ArrayLike, goals: ArrayLike, goal_index: ArrayLike,
                    t: ArrayLike, time_constant: float = TIME_CONSTANT) -> NDArray[np.float64]:
    """TrajDist over a batch: predicted (B, K, 3), goals (B, N, 3) → (B,)."""
    return legibility_from_distances(min_goal_distances(predicted, goals), goal_index, t,
                                     time_constant)


@dataclass(frozen=True)
class RewardInputs:
    """What the env knows at a control step, for B envs: the one argument of every
    method's reward (contracts/methods.py), so a new reward needs no change to the env."""

    #: Tool-tip position (B, 3), goals (B, N, 3), true-goal index (B,), step index (B,).
    ee: NDArray[np.float64]
    goals: NDArray[np.float64]
    true_goal: NDArray[np.int_]
    t: NDArray[np.int_]
    #: Distance to the true goal before and after this step (B,).
    d_prev: NDArray[np.float64]
    d_now: NDArray[np.float64]
    time_constant: float = TIME_CONSTANT
    #: The predictor's K forecast positions (B, K, 3); None unless the method needs them.
    predicted: NDArray[np.float64] | None = None


def fast_app_step(x: RewardInputs) -> NDArray[np.float64]:
    """FastApp's per-step reward over a batch."""
    return x.d_prev - x.d_now


def eff_dist_step(x: RewardInputs) -> NDArray[np.float64]:
    """EffDist's per-step reward over a batch."""
    return eff_dist_batch(x.ee, x.goals, x.true_goal, x.t, x.time_constant)


def traj_dist_step(x: RewardInputs) -> NDArray[np.float64]:
    """TrajDist's per-step reward over a batch (it needs the predictor's forecast)."""
    if x.predicted is None:
        raise ValueError("TrajDist needs the predictor's forecast (needs_predictions)")
    return traj_dist_batch(x.predicted, x.goals, x.true_goal, x.t, x.time_constant)


def task_reward(distance: ArrayLike, collided: ArrayLike, arrival_distance: float = 0.05,
                arrival_reward: float = 300.0, collision_reward: float = -30.0):
    """r_task = g_r + c_r: +arrival when ‖ζᴱ − p_g0‖ < 0.05 m, + collision when in collision.

    Both terms are added as in the paper's formula; works on scalars and arrays alike.
    """
    distance = np.asarray(distance, dtype=float)
    arrived = distance < arrival_distance
    r = np.where(arrived, arrival_reward, 0.0) + np.where(collided, collision_reward, 0.0)
    return float(r) if r.ndim == 0 else r


def total_reward(r_task: ArrayLike, r_legible: ArrayLike, omega: float):
    """r = r_task + ω · r_legible (ω = 20 FastApp, 30 EffDist, 30 TrajDist in the paper)."""
    r = np.asarray(r_task, dtype=float) + omega * np.asarray(r_legible, dtype=float)
    return float(r) if r.ndim == 0 else r
