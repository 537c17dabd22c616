"""Legible trajectory optimisation (Dragan & Srinivasa, "Generating Legible Motion", RSS
2013), on the tool tip's path: pure numpy and scipy, no simulator.

Given the predictable motion ξ₀ (the points and times of the reach this arm makes anyway),
find the bent motion

    ξ_w(u) = ξ₀(u) + Σₖ wₖ sin(kπu),   u ∈ [0, 1] the arc-length parameter of ξ₀,

that maximises the legibility L[ξ_w] (contracts/goal_inference.py: the observer's goal
inference, f(t) = T − t) inside their trust region C[ξ_w] ≤ (1 + κ) C[ξ₀], C the squared
velocity over normalised time. The sine basis keeps both ends where ξ₀ has them (the bend is
zero at the start and at the goal), and `terms` of them per axis are the path's degrees of
freedom. The basis runs in ξ₀'s arc length, not in time, so the bend moves as ξ₀ does: where
ξ₀ starts and stops at rest, so does ξ_w (a bend in time would start at speed). Outside
the trust region the motion looks unnatural to people (their study), so κ is the knob:
κ = 0 leaves ξ₀ as it is when ξ₀ is the cheapest path (a straight line at constant speed),
and a larger κ buys legibility with length.

The solver is scipy's SLSQP (a sequential quadratic program with the cost as an inequality
constraint and the offsets boxed by `max_offset`), from the unbent path and from a bend away
from each other goal; the best feasible result wins. With a handful of parameters this is
milliseconds per motion, where Dragan's functional gradient needs a step size and a
projection onto the trust region written by hand.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from contracts.goal_inference import goal_posterior, legibility_score, squared_velocity_cost


@dataclass(frozen=True)
class Bend:
    """An optimised motion: its points, the sine weights (terms, dims) that bend ξ₀ into
    it, its legibility and cost, and ξ₀'s."""

    points: NDArray[np.float64]
    weights: NDArray[np.float64]
    legibility: float
    base_legibility: float
    cost: float
    base_cost: float

    @property
    def cost_ratio(self) -> float:
        """C[ξ] / C[ξ₀]: at most 1 + κ."""
        return self.cost / self.base_cost if self.base_cost > 0 else 1.0


def sine_basis(u: NDArray[np.float64], terms: int) -> NDArray[np.float64]:
    """(F, terms): sin(kπu), k = 1..terms, zero at u = 0 and u = 1."""
    return np.sin(np.pi * np.outer(u, np.arange(1, terms + 1)))


def arc_parameter(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """(F,) the share of the polyline's length travelled at each point, in [0, 1]."""
    length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    return length / length[-1] if length[-1] > 0 else np.linspace(0.0, 1.0, len(points))


def motion_legibility(points: NDArray[np.float64], times: NDArray[np.float64],
                      goals: NDArray[np.float64], true_goal: int, beta: float) -> float:
    """L[ξ] of the motion through `points` at `times` (contracts/goal_inference.py)."""
    return legibility_score(goal_posterior(points, goals, beta)[:, true_goal], times)


def optimise(points: NDArray[np.float64], times: NDArray[np.float64],
             goals: NDArray[np.float64], true_goal: int, kappa: float, beta: float,
             terms: int = 3, max_offset: float = 0.25, dims: int | None = None,
             floor: float | None = None) -> Bend:
    """The most legible bend of ξ₀ = (`points` (F, D) at `times` (F,)) inside the trust
    region of `kappa`. `dims`: bend only the first `dims` axes (default all D). `floor`: no
    point's last coordinate below it (the tabletop: a bend into the table is no motion)."""
    points, times = np.asarray(points, float), np.asarray(times, float)
    span = times[-1] - times[0]
    u = (times - times[0]) / span if span > 0 else np.zeros_like(times)  # normalised time
    basis = sine_basis(arc_parameter(points), terms)
    d = points.shape[1] if dims is None else dims
    budget = (1.0 + kappa) * squared_velocity_cost(points, u)
    base_l = motion_legibility(points, times, goals, true_goal, beta)

    def bent(w: NDArray[np.float64]) -> NDArray[np.float64]:
        out = points.copy()
        out[:, :d] += basis @ w.reshape(terms, d)
        return out

    def objective(w: NDArray[np.float64]) -> float:
        return -motion_legibility(bent(w), times, goals, true_goal, beta)

    def slack(w: NDArray[np.float64]) -> float:  # ≥ 0 inside the trust region
        return (budget - squared_velocity_cost(bent(w), u)) / max(budget, 1e-12)

    constraints = [{"type": "ineq", "fun": slack}]
    if floor is not None:
        constraints.append({"type": "ineq", "fun": lambda w: bent(w)[:, -1] - floor})

    def feasible(w: NDArray[np.float64]) -> bool:
        return slack(w) >= -1e-6 and (floor is None or bent(w)[:, -1].min() >= floor - 1e-6)

    best = np.zeros(terms * d)
    best_l = base_l if feasible(best) else -np.inf
    for w0 in _starts(points, goals, true_goal, terms, d, max_offset):
        result = minimize(objective, w0, method="SLSQP",
                          bounds=[(-max_offset, max_offset)] * (terms * d),
                          constraints=constraints,
                          options={"maxiter": 100, "ftol": 1e-7})
        if feasible(result.x) and -result.fun > best_l:
            best, best_l = result.x, -float(result.fun)
    path = bent(best)
    return Bend(points=path, weights=best.reshape(terms, d),
                legibility=motion_legibility(path, times, goals, true_goal, beta),
                base_legibility=base_l, cost=squared_velocity_cost(path, u),
                base_cost=squared_velocity_cost(points, u))


def _starts(points: NDArray[np.float64], goals: NDArray[np.float64], true_goal: int,
            terms: int, d: int, max_offset: float) -> list[NDArray[np.float64]]:
    """The unbent path, and a small first-term bend away from each other goal (the
    direction legibility pulls in; SLSQP from zero alone can stall where L is flat)."""
    starts = [np.zeros(terms * d)]
    mid = points[len(points) // 2, :d]
    for g, goal in enumerate(goals):
        if g == true_goal:
            continue
        away = mid - goal[:d]
        norm = np.linalg.norm(away)
        if norm > 0:
            w = np.zeros((terms, d))
            w[0] = 0.2 * max_offset * away / norm
            starts.append(w.ravel())
    return starts
