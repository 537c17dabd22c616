"""B copies of the scene advanced in lockstep: the physics under both env forms.

One compiled `MjModel` is shared, each copy has its own `MjData` (goals are mocap bodies, so
they live in the data). A control step applies the limits of `control.py`, writes the
command to the `intvelocity` actuators and advances `substeps` physics steps per copy,
checking contacts at every substep so that a brief touch inside the control period counts.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from training.config import EnvConfig
from training.control import limit_velocity
from training.scene import SceneIndex, build_model


class ArmSim:
    """Physics state of `num` environments; every array has a leading axis of size num."""

    def __init__(self, config: EnvConfig, num: int):
        self.config = config
        self.model = build_model(config)
        self.index = SceneIndex(self.model)
        self.datas = [mujoco.MjData(self.model) for _ in range(num)]
        self.num = num
        self.substeps = config.physics.substeps
        self.dt = config.physics.control_period
        self.command = np.zeros((num, len(self.index.qpos_adr)))

    # -- state -------------------------------------------------------------------------
    def reset(self, i: int, qpos: NDArray[np.float64], goals: NDArray[np.float64]) -> None:
        """Put copy i at rest in joint configuration qpos with the given goal positions."""
        m, d, idx = self.model, self.datas[i], self.index
        mujoco.mj_resetData(m, d)
        d.qpos[idx.qpos_adr] = qpos
        d.act[idx.act_adr] = qpos  # the servos' integrated set-points start at the pose
        d.mocap_pos[idx.goal_mocap] = goals
        self.command[i] = 0.0
        mujoco.mj_forward(m, d)

    def qpos(self) -> NDArray[np.float64]:
        return np.stack([d.qpos[self.index.qpos_adr] for d in self.datas])

    def qvel(self) -> NDArray[np.float64]:
        return np.stack([d.qvel[self.index.dof_adr] for d in self.datas])

    def setpoints(self) -> NDArray[np.float64]:
        return np.stack([d.act[self.index.act_adr] for d in self.datas])

    def ee(self) -> NDArray[np.float64]:
        """Tool-tip positions ζᴱ, (num, 3)."""
        return np.stack([d.site_xpos[self.index.tool_tip] for d in self.datas])

    def in_collision(self, i: int) -> bool:
        """Any contact is a collision: the scene admits no other kind (see builder.py)."""
        return self.datas[i].ncon > 0

    # -- dynamics ----------------------------------------------------------------------
    def step(self, desired: NDArray[np.float64],
             active: NDArray[np.bool_] | None = None) -> NDArray[np.bool_]:
        """Advance one control period; returns which copies collided during it.

        desired is (num, 7) joint velocities; copies where active is False are left alone.
        """
        command = limit_velocity(np.asarray(desired, dtype=float), self.command,
                                 self.setpoints(), self.index.joint_range,
                                 self.config.limits, self.dt)
        collided = np.zeros(self.num, dtype=bool)
        m, act = self.model, self.index.act_adr
        # The command ramps linearly across the substeps, so the set-point's acceleration is
        # bounded (a step would be an impulse, and its kick would couple into other joints).
        ramp = np.arange(1, self.substeps + 1)[:, None] / self.substeps
        for i, d in enumerate(self.datas):
            if active is not None and not active[i]:
                continue
            controls = self.command[i] + ramp * (command[i] - self.command[i])
            self.command[i] = command[i]
            for ctrl in controls:
                d.ctrl[act] = ctrl
                # mj_step's contacts are those of the state it started from ...
                mujoco.mj_step(m, d)
                if d.ncon:
                    collided[i] = True
                    break
            # ... so bring positions (site_xpos) and contacts up to the final state.
            mujoco.mj_fwdPosition(m, d)
            collided[i] |= d.ncon > 0
        return collided
