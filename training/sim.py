"""B copies of the scene advanced in lockstep: the physics under both env forms.

One compiled `MjModel` is shared; the copies are the simulations of one `mujoco.batch.Batch`
(goals are mocap bodies, so they live in each copy's state). A control step applies the
limits of `control.py`, writes the command to the `intvelocity` actuators and advances
`substeps` physics steps per copy, checking contacts at every substep so that a brief touch
inside the control period counts.

The batch steps every copy in C, one call per substep, where a loop over one `MjData` per
copy made a Python call (and a fancy-indexed control write) per copy and substep; its
results are MuJoCo's own, bit for bit those of that loop (tests/test_sim.py). The batch is
persistent (one `MjData` per copy), so `data(i)` gives a copy's whole state, contacts
included, for rendering and inspection.
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco.batch import Batch
from numpy.typing import NDArray

from training.config import ARM_JOINTS, EnvConfig
from training.control import limit_velocity
from training.scene import SceneIndex, build_model

_NONE = mujoco.mjtStage.mjSTAGE_NONE.value
_POSITION = mujoco.mjtStage.mjSTAGE_POS.value


class ArmSim:
    """Physics state of `num` environments; every array has a leading axis of size num.

    `model` replaces the scene's compiled model (a test compares the physics of two)."""

    def __init__(self, config: EnvConfig, num: int, model: mujoco.MjModel | None = None):
        self.config = config
        self.model = build_model(config) if model is None else model
        self.index = SceneIndex(self.model)
        # One thread: a sweep gives each trial its own CPUs, and a training its envs' thread.
        self.batch = Batch(self.model, num, nthread=1, persistent=True)
        bind = self.batch.bind
        self._qpos, self._qvel, self._act = bind("qpos"), bind("qvel"), bind("act")
        self._ctrl, self._mocap = bind("ctrl"), bind("mocap_pos")
        self._ncon, self._site_xpos = bind("ncon"), bind("site_xpos")
        self.num = num
        self.substeps = config.physics.substeps
        self.dt = config.physics.control_period
        self.command = np.zeros((num, len(ARM_JOINTS)))
        # The command ramps linearly across the substeps, so the set-point's acceleration is
        # bounded (a step would be an impulse, and its kick would couple into other joints).
        self._ramp = (np.arange(1, self.substeps + 1) / self.substeps)[:, None, None]
        self._all = np.arange(num)

    # -- state -------------------------------------------------------------------------
    def reset(self, i: int, qpos: NDArray[np.float64], goals: NDArray[np.float64]) -> None:
        """Put copy i at rest in joint configuration qpos with the given goal positions."""
        idx, ids = self.index, [i]
        self.batch.reset(ids, stage=_NONE)  # mj_resetData; the writes below follow it
        self._qpos[i, idx.qpos_slice] = qpos
        self._act[i, idx.act_slice] = qpos  # the servos' integrated set-points start at the pose
        self._mocap[i, idx.goal_mocap] = goals
        self.command[i] = 0.0
        self.batch.forward(ids)  # mj_forward

    def qpos(self) -> NDArray[np.float64]:
        return self._qpos[:, self.index.qpos_slice].copy()

    def qvel(self) -> NDArray[np.float64]:
        return self._qvel[:, self.index.dof_slice].copy()

    def setpoints(self) -> NDArray[np.float64]:
        return self._act[:, self.index.act_slice].copy()

    def ee(self) -> NDArray[np.float64]:
        """Tool-tip positions ζᴱ, (num, 3)."""
        return self._site_xpos[:, self.index.tool_tip].copy()

    def in_collision(self, i: int) -> bool:
        """Any contact is a collision: the scene admits no other kind (see builder.py)."""
        return bool(self._ncon[i] > 0)

    def data(self, i: int) -> mujoco.MjData:
        """A copy of copy i's whole `MjData` (positions, contacts): to render or inspect."""
        return self.batch.get_data(i)

    def tip_jacobians(self) -> NDArray[np.float64]:
        """(num, 3, 7) the tool tip's positional Jacobian over the arm joints at each copy's
        state: mj_jac at the tip, as mj_jacSite computes it, on kinematics the batch
        recomputes from the same positions."""
        idx = self.index
        jacp, _ = self.batch.jac(self.model.site_bodyid[idx.tool_tip],
                                 self._site_xpos[:, idx.tool_tip])
        return jacp[:, :, idx.dof_slice]

    # -- dynamics ----------------------------------------------------------------------
    def step(self, desired: NDArray[np.float64],
             active: NDArray[np.bool_] | None = None) -> NDArray[np.bool_]:
        """Advance one control period; returns which copies collided during it.

        desired is (num, 7) joint velocities; copies where active is False are left alone.
        """
        command = limit_velocity(np.asarray(desired, dtype=float), self.command,
                                 self.setpoints(), self.index.joint_range,
                                 self.config.limits, self.dt)
        ids = self._all if active is None else self._all[active]
        controls = self.command + self._ramp * (command - self.command)
        self.command[ids] = command[ids]
        collided = np.zeros(self.num, dtype=bool)
        if not len(ids):
            return collided
        act, moving = self.index.act_slice, ids
        for ctrl in controls:
            self._ctrl[moving, act] = ctrl[moving]
            self.batch.step(moving)
            # mj_step's contacts are those of the state it started from: a copy that
            # touched stops here ...
            touched = self._ncon[moving] > 0
            if touched.any():
                collided[moving[touched]] = True
                moving = moving[~touched]
                if not len(moving):
                    break
        # ... and positions (site_xpos) and contacts are brought up to the final state.
        self.batch.forward(ids, stage=_POSITION)
        collided[ids] |= self._ncon[ids] > 0
        return collided
