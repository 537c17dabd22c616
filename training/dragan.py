"""The `dragan` method: Dragan & Srinivasa's legible trajectory optimisation (RSS 2013),
executed by this arm with the learned policies' limits. No learning.

At an episode's first step, per scenario:

1. the scripted reach (training/controllers.py) plans its collision-checked joint path, and
   its tool tip's path at every control step is the predictable motion ξ₀;
2. training/trajopt.py bends ξ₀ into the most legible tip path inside the trust region κ;
3. a smooth joint path follows it (the reach plus joint offsets in the bend's sine basis,
   fitted by Gauss–Newton on damped least squares); where that path touches the padded
   scene (the planner's own collision model, with its clearance) or a joint limit, the
   bend is shrunk (`shrink`, `shrinks` times) and then given up for the scripted reach;
4. the joint path is timed inside the limiter's velocity and acceleration, with the
   reach's margins: a clamped cubic spline through the waypoints, stretched uniformly in
   time by the smallest factor that fits (legibility and the normalised-time cost are
   unchanged by a uniform stretch).

Each step the arm follows that path as the scripted reach follows its own (feed-forward
plus feedback), and the command passes the residual policies' safety shield against the
scripted reach's command (training/residual.py) and then the env's limiter: the four
methods obey the same physics and limits.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

from contracts.goal_inference import squared_velocity_cost
from training.config import DraganConfig, LimitsConfig, ScriptedConfig
from training.controllers import ScriptedController, _Planner
from training.env import ReachBatch
from training.residual import joint_offsets, shield
from training.sources import Source
from training.trajopt import arc_parameter, motion_legibility, optimise, sine_basis


@dataclass(frozen=True)
class Plan:
    """What the planner did for one scenario: the legibility of the joint path it will
    follow (its tip's, before execution) against the scripted reach's, the share of the
    optimised bend kept (1, `shrink`, `shrink`², … or 0 for the fallback), the time stretch
    and the planning time. Costs are in normalised time (contracts/goal_inference.py)."""

    legibility: float
    base_legibility: float
    #: C[ξ] / C[ξ₀] of the path it will follow (≤ 1 + κ, give or take the fit), and C[ξ₀].
    cost_ratio: float
    base_cost: float
    bend_kept: float
    stretch: float
    seconds: float


class DraganController(ScriptedController):
    """Call `act(batch)` each step: (B, 7) desired joint velocities along the legible path."""

    def __init__(self, config: DraganConfig | None = None, seed: int = 0):
        self.dragan = config or DraganConfig()
        super().__init__(self.dragan.scripted, seed)
        self.base = ScriptedController(self.dragan.scripted, seed)
        #: Plans made so far, by scenario key (the benchmark's report).
        self.plans: dict[str, Plan] = {}

    def _path(self, batch: ReachBatch, i: int) -> NDArray[np.float64]:
        sc = batch.scenarios[i]
        cached = self._paths.get(i)
        if cached is not None and cached[0] is sc:
            return cached[1]
        assert sc is not None, "an episode is planned after its reset"
        began = time.perf_counter()
        base = self.base._path(batch, i)
        path, plan = self._bend(batch, base, sc.goals, int(sc.true_goal))
        self.plans[sc.key()] = dataclasses.replace(plan, seconds=time.perf_counter() - began)
        self._paths[i] = (sc, path)
        return path

    def _bend(self, batch: ReachBatch, base: NDArray[np.float64], goals: NDArray[np.float64],
              true_goal: int) -> tuple[NDArray[np.float64], Plan]:
        c = self.dragan
        planner = self._planner_for(batch)
        dt = batch.config.physics.control_period
        if len(base) < 3:  # no plan (the reach stays still) or nothing to bend
            return base, Plan(0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0)
        tips = _tips(planner, base)
        times = np.arange(len(base), dtype=np.float64) * dt
        u = times / times[-1]
        # never lower than the reach itself goes: below it lies the table
        bend = optimise(tips, times, goals, true_goal, c.kappa, c.beta, c.terms, c.max_offset,
                        floor=float(tips[:, 2].min()))
        # the joint offsets get two terms more than the tip's bend: the arm's kinematics
        # are not linear, so the tip's sines are not quite sines in the joints
        basis = sine_basis(arc_parameter(tips), c.terms + 2)
        for shrunk in range(c.shrinks + 1):
            kept = c.shrink**shrunk
            joints = _follow(planner, base, tips + kept * (bend.points - tips), basis,
                             c.ik_tolerance)
            if joints is not None and _clear(planner, joints):
                path, stretch = _timed(joints, dt, batch.config.limits, c.scripted)
                followed = _tips(planner, joints)
                return path, Plan(
                    motion_legibility(followed, times, goals, true_goal, c.beta),
                    bend.base_legibility, squared_velocity_cost(followed, u) / bend.base_cost,
                    bend.base_cost, kept, stretch, 0.0)
        return base, Plan(bend.base_legibility, bend.base_legibility, 1.0, bend.base_cost, 0.0,
                          1.0, 0.0)

    def act(self, batch: ReachBatch, active: NDArray[np.bool_] | None = None
            ) -> NDArray[np.float64]:
        bent = super().act(batch)
        planned = self.base.act(batch)
        return shield(self.base, batch, bent, planned, self.dragan.residual, active)


def _tips(planner: _Planner, joints: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([planner.tip(q) for q in joints])


def _follow(planner: _Planner, base: NDArray[np.float64], targets: NDArray[np.float64],
            basis: NDArray[np.float64], tolerance: float,
            iterations: int = 4) -> NDArray[np.float64] | None:
    """A smooth joint path whose tip passes through `targets`: the reach plus joint offsets
    in the bend's own sine basis, fitted by Gauss–Newton (per waypoint the damped
    least-squares step to its target, projected onto the basis by least squares). Solving
    each waypoint's IK on its own would leave millimetres of noise between them, which
    under the 0.1 rad/s² acceleration limit costs more time than the bend itself. None if
    the fit stays further than `tolerance` from a target or goes past a joint limit."""
    q = base.copy()
    for step in range(iterations + 1):
        error = targets - _tips(planner, q)
        if np.linalg.norm(error, axis=1).max() < tolerance:
            break
        if step == iterations:
            return None
        jacobians = np.array([planner.jacobian(x) for x in q])
        coef, *_ = np.linalg.lstsq(basis, joint_offsets(jacobians, error, 0.01), rcond=None)
        q = q + basis @ coef
    # out of the joint limits (with the planner's margin) where the reach itself is not:
    # a start sampled near a limit may sit inside the margin, and that is the reach's
    beyond = ((q < planner.low) & (q < base)) | ((q > planner.high) & (q > base))
    return None if beyond.any() else q


def _clear(planner: _Planner, joints: NDArray[np.float64]) -> bool:
    """No contact on the padded scene at any waypoint or halfway between two."""
    return all(planner.path_is_clear(a, b, np.array([0.5, 1.0]))
               for a, b in zip(joints[:-1], joints[1:], strict=True))


def _timed(joints: NDArray[np.float64], dt: float, limits: LimitsConfig,
           scripted: ScriptedConfig) -> tuple[NDArray[np.float64], float]:
    """The waypoints (one per control step of the reach's timing) re-timed inside the
    limiter's velocity and acceleration at the reach's margins: a clamped cubic spline,
    stretched by the smallest uniform factor that fits. Returns the path at every control
    step and the factor."""
    times = np.arange(len(joints)) * dt
    spline = CubicSpline(times, joints, bc_type="clamped")
    fine = np.linspace(0.0, times[-1], 20 * len(times))
    speed = np.abs(spline(fine, 1)).max()
    accel = np.abs(spline(fine, 2)).max()
    v_max = scripted.speed_fraction * limits.max_velocity * limits.command_fraction
    a_max = scripted.accel_fraction * limits.max_acceleration * limits.command_fraction
    stretch = max(1.0, speed / v_max, float(np.sqrt(accel / a_max)))
    steps = int(np.ceil(stretch * times[-1] / dt))
    return spline(np.minimum(np.arange(steps + 1) * dt / stretch, times[-1])), stretch


def dragan_source(method: str = "dragan", seed: int = 0, **overrides: Any) -> Source:
    """The planner as a clip source; `overrides` set DraganConfig fields (e.g. kappa=1.0).
    Its identity names every setting, so a change renders its clips again."""
    known = [f.name for f in dataclasses.fields(DraganConfig)]
    unknown = [k for k in overrides if k not in known]
    if unknown:
        raise ValueError(f"unknown dragan setting {', '.join(unknown)}; known: "
                         f"{', '.join(known)}")
    config = dataclasses.replace(DraganConfig(), **overrides)
    settings = json.dumps(dataclasses.asdict(config), sort_keys=True)
    digest = hashlib.sha256(settings.encode()).hexdigest()[:12]
    return Source(method, f"planner:dragan:{seed}:{digest}",
                  partial(DraganController, config, seed))
