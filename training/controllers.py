"""A scripted "functional" controller: a collision-checked joint-space reach.

It proves that the scene is solvable under the paper's limits, gives clips before any policy
is trained, and is a non-learned baseline (the classic "shortest in joint space" motion that
legibility work compares against). At the first step of an episode it plans:

1. inverse kinematics (damped least squares, from the start and from perturbed seeds) for a
   configuration that puts the tool tip just above the true goal;
2. of those, the one closest to the start whose straight joint-space path stays clear of
   the table, the floor and the robot itself (checked at many points along the path, with
   a clearance margin around the table and floor);
3. a time-scaling of that path at the limiter's own velocity and acceleration, so every
   joint moves in proportion and the command is always executable.

Each step it then commands the velocity that follows the timed path, with a little feedback
on the tracking error; the commands pass through the same limiter as a policy's. It reads
the physics state it steers, so it takes the `ReachBatch` rather than an observation.
"""

from __future__ import annotations

import functools
import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from training.config import EnvConfig, ScriptedConfig
from training.env import ReachBatch
from training.scene import SceneIndex, build_padded_model


def solve_spd3(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """x with a x = b, for a symmetric positive definite 3 × 3 `a` (the IK's J Jᵀ + λ² I,
    never singular), by its adjugate on Python floats: a third of an IK iteration went to
    `np.linalg.solve`'s wrapper, and this costs what its bare LAPACK kernel does
    (benchmarks/controller_speed.py)."""
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = a.tolist()
    x, y, z = b.tolist()
    c00, c01, c02 = a11 * a22 - a12 * a12, a02 * a12 - a01 * a22, a01 * a12 - a02 * a11
    c11, c12, c22 = a00 * a22 - a02 * a02, a01 * a02 - a00 * a12, a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02
    return np.array([(c00 * x + c01 * y + c02 * z) / det, (c01 * x + c11 * y + c12 * z) / det,
                     (c02 * x + c12 * y + c22 * z) / det])


#: The IK's 3 × 3 solve, named once so that benchmarks/controller_speed.py can time it
#: against numpy's own.
_solve = solve_spd3


class _Planner:
    """IK and path checks on a private padded copy of the scene (never the live data)."""

    def __init__(self, env_config: EnvConfig, config: ScriptedConfig):
        self.config = config
        m = build_padded_model(env_config, config.clearance)
        self.model, self.data, self.index = m, mujoco.MjData(m), SceneIndex(m)
        rng = self.index.joint_range
        self.low = np.where(np.isfinite(rng[:, 0]), rng[:, 0] + 0.02, -np.inf)
        self.high = np.where(np.isfinite(rng[:, 1]), rng[:, 1] - 0.02, np.inf)
        self.jac = np.zeros((3, m.nv))
        self.damping = config.ik_damping**2 * np.eye(3)  # built once, not per IK iteration

    def _pose(self, q: NDArray[np.float64]) -> None:
        self.data.qpos[self.index.qpos_slice] = q
        mujoco.mj_kinematics(self.model, self.data)

    def collides(self, q: NDArray[np.float64]) -> bool:
        self._pose(q)
        mujoco.mj_collision(self.model, self.data)
        return self.data.ncon > 0

    def tip(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """The tool tip's position at `q`."""
        self._pose(q)
        return self.data.site_xpos[self.index.tool_tip].copy()

    def jacobian(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """(3, 7) the tool tip's positional Jacobian over the arm joints at `q`."""
        self._pose(q)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_jacSite(self.model, self.data, self.jac, None, self.index.tool_tip)
        return self.jac[:, self.index.dof_adr].copy()

    def ik(self, q: NDArray[np.float64], target: NDArray[np.float64],
           tolerance: float | None = None) -> NDArray | None:
        """Damped least squares from `q` to a configuration whose tip is within
        `tolerance` (default the reach's) of `target`, inside the joint limits; None if
        it does not converge."""
        c, m, d, idx = self.config, self.model, self.data, self.index
        tolerance = c.ik_tolerance if tolerance is None else tolerance
        q = q.copy()
        # The hot loop of planning (16 seeds an episode, up to `ik_iterations` each):
        # sqrt(e·e) is np.linalg.norm's own formula and minimum(maximum(·)) np.clip's,
        # without their Python wrappers (the same bits).
        for _ in range(c.ik_iterations):
            self._pose(q)
            error = target - d.site_xpos[idx.tool_tip]
            if math.sqrt(error @ error) < tolerance:
                return q
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, self.jac, None, idx.tool_tip)
            j = self.jac[:, idx.dof_adr]
            step = j.T @ _solve(j @ j.T + self.damping, error)
            q = np.minimum(np.maximum(q + np.minimum(np.maximum(step, -0.2), 0.2), self.low),
                           self.high)
        return None

    def path_is_clear(self, start: NDArray[np.float64], end: NDArray[np.float64],
                      fractions: NDArray[np.float64] | None = None) -> bool:
        """No contact at the given fractions of the straight segment start → end (by
        default `path_checks` points, both ends included)."""
        if fractions is None:
            fractions = np.linspace(0.0, 1.0, self.config.path_checks)
        return not any(self.collides(start + s * (end - start)) for s in fractions)

    def plan(self, start: NDArray[np.float64], target: NDArray[np.float64],
             rng: np.random.Generator) -> NDArray[np.float64] | None:
        """The clear IK solution nearest to the start (joint-space ∞-norm), or None."""
        seeds = [start] + [start + rng.uniform(-1, 1, len(start)) * self.config.seed_spread
                           for _ in range(self.config.ik_seeds - 1)]
        solutions = [q for q in (self.ik(np.clip(s, self.low, self.high), target) for s in seeds)
                     if q is not None]
        for q in sorted(solutions, key=lambda q: np.abs(q - start).max()):
            if not self.collides(q) and self.path_is_clear(start, q):
                return q
        return None


@functools.cache
def _ahead(checks: int) -> NDArray[np.float64]:
    """`checks` evenly spaced fractions of a segment from where the arm is, onwards: the
    shield's per copy and step, made once (np.linspace costs more than a collision check)."""
    fractions = np.linspace(0.0, 1.0, checks + 1)[1:]
    fractions.flags.writeable = False
    return fractions


def _timed_path(start: NDArray, end: NDArray, speed: float, accel: float,
                dt: float) -> NDArray[np.float64]:
    """Positions at every control step of a rest-to-rest straight joint path.

    The largest joint displacement follows a trapezoidal (or triangular) profile at the given
    speed and acceleration; the other joints move in proportion, so none exceeds them.
    """
    span = np.abs(end - start).max()
    if span < 1e-9:
        return start[None].copy()
    t_acc = speed / accel
    if accel * t_acc**2 >= span:  # triangular: never reaches full speed
        t_acc = np.sqrt(span / accel)
        speed = accel * t_acc
    total = 2 * t_acc + (span - accel * t_acc**2) / speed
    t = np.arange(0.0, total + dt, dt)
    s = np.where(t < t_acc, 0.5 * accel * t**2,
                 np.where(t < total - t_acc, 0.5 * accel * t_acc**2 + speed * (t - t_acc),
                          span - 0.5 * accel * np.clip(total - t, 0, None) ** 2))
    return start + np.clip(s / span, 0, 1)[:, None] * (end - start)


class ScriptedController:
    """Call `act(batch)` each step: (B, 7) desired joint velocities."""

    def __init__(self, config: ScriptedConfig | None = None, seed: int = 0):
        self.config = config or ScriptedConfig()
        self.seed = seed
        self._planner: _Planner | None = None
        self._paths: dict[int, tuple[object, NDArray[np.float64]]] = {}
        self.predictor = None  # it plans in joint space and needs no motion predictor

    def _planner_for(self, batch: ReachBatch) -> _Planner:
        """The planner on its padded model, built at first use (it compiles a model)."""
        if self._planner is None:
            self._planner = _Planner(batch.config, self.config)
        return self._planner

    def _path(self, batch: ReachBatch, i: int) -> NDArray[np.float64]:
        sc = batch.scenarios[i]
        assert sc is not None, "an episode is planned after its reset"
        cached = self._paths.get(i)
        if cached is not None and cached[0] is sc:
            return cached[1]
        goal = sc.goals[sc.true_goal] + [0.0, 0.0, self.config.aim_offset]
        rng = np.random.default_rng([self.seed, sc.seed, sc.index])
        end = self._planner_for(batch).plan(sc.start_qpos, goal, rng)
        limits = batch.config.limits
        speed = self.config.speed_fraction * limits.max_velocity * limits.command_fraction
        accel = self.config.accel_fraction * limits.max_acceleration * limits.command_fraction
        dt = batch.config.physics.control_period
        path = (_timed_path(sc.start_qpos, end, speed, accel, dt) if end is not None
                else sc.start_qpos[None].copy())  # no clear plan: stay still (a timeout)
        self._paths[i] = (sc, path)
        return path

    def segment_collides(self, batch: ReachBatch, start: NDArray[np.float64],
                         end: NDArray[np.float64], checks: int) -> bool:
        """Whether the straight joint-space segment start → end touches anything on the
        planner's padded model (the clearance it plans its own paths with)."""
        return not self._planner_for(batch).path_is_clear(start, end, _ahead(checks))

    def remaining(self, batch: ReachBatch) -> NDArray[np.float64]:
        """(B,) the fraction of each planned path still ahead: 1 at the start, 0 once the
        timed path has ended (and for an episode without a plan)."""
        out = np.zeros(batch.num)
        for i in range(batch.num):
            steps = len(self._path(batch, i)) - 1
            if steps > 0:
                out[i] = max(0.0, 1.0 - batch.t[i] / steps)
        return out

    def act(self, batch: ReachBatch, active: NDArray[np.bool_] | None = None
            ) -> NDArray[np.float64]:
        """Every copy's command (`active` is the `Controller` protocol's; following the
        cached path costs next to nothing, so every row is computed)."""
        dt = batch.config.physics.control_period
        q = batch.sim.qpos()
        out = np.zeros_like(q)
        for i in range(batch.num):
            path = self._path(batch, i)
            k = min(int(batch.t[i]) + 1, len(path) - 1)
            feedforward = (path[k] - path[k - 1]) / dt if k > 0 else 0.0
            out[i] = feedforward + self.config.tracking_gain * (path[k - 1 if k else 0] - q[i])
        return out
