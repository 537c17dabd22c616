"""Goal inference from a partial motion, and Dragan & Srinivasa's legibility score (pure).

One model of an observer who infers the goal from the motion so far (Dragan & Srinivasa,
"Generating Legible Motion", RSS 2013, eq. 3): with C the cost of a path and C*(A→B) the
cheapest path's,

    P(G | ξ_S→Q) ∝ exp(−β (C(ξ_S→Q) + C*(Q→G))) / exp(−β C*(S→G)),

the cost being path length (so C* is the straight distance) and β the observer's rationality
in 1/m. The `bayes` machine observer (study/analysis/observers.py), the motion-legibility
measure of every clip and the `dragan` planner (training/trajopt.py), which maximises it,
all read these two functions, so the planner optimises exactly what is measured.

It lives in `contracts` (numpy only): the planner (training/), the observers and the
calibration (study/) and the dashboard's agreement view (app/, which never imports
training/) all read it, and contracts/ is what every part may import (docs/architecture.md,
"Layers"). It lived in training/ until the server needed it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def detours(points: NDArray[np.float64], goals: NDArray[np.float64],
            path: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """(F, N): C(ξ_S→Q) + C*(Q→G) − C*(S→G) at each of F points of a motion (F, 3) for each
    of the N goals (N, 3): how much longer than the straight path the motion so far makes
    the way to G. The posterior is softmax(−β · this), so everything but β is here, once
    (a calibration evaluates many β on one motion). `path`: the length travelled at each
    point, when it was measured more finely than the points (a clip's frames); by default
    the polyline's."""
    points = np.asarray(points, float)
    if path is None:
        path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    to_goal = np.linalg.norm(points[:, None] - goals[None], axis=-1)  # C*(Q→G)
    from_start = np.linalg.norm(goals - points[0], axis=-1)  # C*(S→G)
    return path[:, None] - path[0] + to_goal - from_start[None]


def softmax_confidence(costs: NDArray[np.float64], beta: float) -> NDArray[np.float64]:
    """(F, N) probabilities ∝ exp(−β · cost) per frame of (F, N) goal costs: the posterior
    of the detours (`goal_posterior`), and the seq2seq observer's confidence of its
    forecast's misses (study/analysis/observers.py)."""
    logit = -beta * costs
    logit -= logit.max(axis=1, keepdims=True)
    p = np.exp(logit)
    return p / p.sum(axis=1, keepdims=True)


def goal_posterior(points: NDArray[np.float64], goals: NDArray[np.float64], beta: float,
                   path: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """(F, N): at each of F points of a motion (F, 3), P(G | the motion up to there) over
    the N goals (N, 3), uniform prior (`path` as in `detours`)."""
    return softmax_confidence(detours(points, goals, path), beta)


def legibility_score(p_true: NDArray[np.float64], times: NDArray[np.float64]) -> float:
    """Dragan & Srinivasa's legibility (RSS 2013, eq. 6) of a motion whose true goal has
    posterior `p_true` at `times`:

        L[ξ] = ∫ P(G* | ξ_S→ξ(t)) f(t) dt / ∫ f(t) dt,   f(t) = T − t,

    so early confidence counts most. In [0, 1]; 1/N for a motion that never tells the N
    goals apart. Trapezoidal rule over the samples."""
    f = times[-1] - times
    den = np.trapezoid(f, times)
    return float(np.trapezoid(p_true * f, times) / den) if den > 0 else float(p_true[0])


def squared_velocity_cost(points: NDArray[np.float64], tau: NDArray[np.float64]) -> float:
    """C[ξ] = ∫ ‖dξ/dτ‖² dτ over normalised time τ ∈ [0, 1] (finite differences): the
    trust region's cost. In normalised time, so that executing the same path more slowly
    (to stay inside the arm's limits) does not change it."""
    step = np.diff(points, axis=0)
    dtau = np.diff(tau)
    keep = dtau > 0
    return float(np.sum(np.sum(step[keep] ** 2, axis=1) / dtau[keep]))
