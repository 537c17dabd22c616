"""The batched physics (training/sim.py, one `mujoco.batch.Batch` stepped in C) against the
plain loop it replaced, written out here as the reference: one `MjData` per copy, a Python
`mj_step` per copy and substep, stopping a copy at its first contact."""

from __future__ import annotations

import mujoco
import numpy as np

from training.config import EnvConfig
from training.control import limit_velocity
from training.env import random_scenario
from training.sim import ArmSim

CONFIG = EnvConfig()


class _LoopSim:
    """The reference: the same control step, one MjData per copy."""

    def __init__(self, sim: ArmSim):
        self.sim, self.model, idx = sim, sim.model, sim.index
        self.idx = idx
        self.datas = [mujoco.MjData(sim.model) for _ in range(sim.num)]
        self.command = np.zeros((sim.num, 7))

    def reset(self, i: int, qpos: np.ndarray, goals: np.ndarray) -> None:
        d = self.datas[i]
        mujoco.mj_resetData(self.model, d)
        d.qpos[self.idx.qpos_adr] = qpos
        d.act[self.idx.act_adr] = qpos
        d.mocap_pos[self.idx.goal_mocap] = goals
        self.command[i] = 0.0
        mujoco.mj_forward(self.model, d)

    def step(self, desired: np.ndarray, active: np.ndarray) -> np.ndarray:
        sim, idx = self.sim, self.idx
        setpoints = np.stack([d.act[idx.act_adr] for d in self.datas])
        command = limit_velocity(desired, self.command, setpoints, idx.joint_range,
                                 sim.config.limits, sim.dt)
        ramp = np.arange(1, sim.substeps + 1)[:, None] / sim.substeps
        collided = np.zeros(sim.num, dtype=bool)
        for i, d in enumerate(self.datas):
            if not active[i]:
                continue
            controls = self.command[i] + ramp * (command[i] - self.command[i])
            self.command[i] = command[i]
            for ctrl in controls:
                d.ctrl[idx.act_adr] = ctrl
                mujoco.mj_step(self.model, d)
                if d.ncon:
                    collided[i] = True
                    break
            mujoco.mj_fwdPosition(self.model, d)
            collided[i] |= d.ncon > 0
        return collided


def test_the_batched_physics_is_the_per_copy_loop_bit_for_bit():
    """12 copies under random commands, some of them idle at each step, reset after each
    collision: states, tool tips, contacts, collision flags and tip Jacobians agree bit for
    bit at every step, and collisions (a copy stopped mid-period) were part of it."""
    num, rng = 12, np.random.default_rng(3)
    sim = ArmSim(CONFIG, num)
    ref = _LoopSim(sim)
    idx = sim.index

    def reset(i: int) -> None:
        sc = random_scenario(rng, CONFIG)
        sim.reset(i, sc.start_qpos, sc.goals)
        ref.reset(i, sc.start_qpos, sc.goals)

    for i in range(num):
        reset(i)
    collisions, jac = 0, np.zeros((3, sim.model.nv))
    for step in range(200):
        if step % 10 == 0:
            desired = rng.uniform(-0.5, 0.5, size=(num, 7))
        active = rng.random(num) > 0.2
        a, b = sim.step(desired, active), ref.step(desired, active)
        assert np.array_equal(a, b), f"collision flags differ at step {step}"
        assert np.array_equal(sim.qpos(), np.stack([d.qpos for d in ref.datas]))
        assert np.array_equal(sim.qvel(), np.stack([d.qvel for d in ref.datas]))
        assert np.array_equal(sim.setpoints(), np.stack([d.act for d in ref.datas]))
        assert np.array_equal(sim.ee(), np.stack([d.site_xpos[idx.tool_tip] for d in ref.datas]))
        jacobians = sim.tip_jacobians()
        for i, d in enumerate(ref.datas):
            assert sim.in_collision(i) == (d.ncon > 0)
            mujoco.mj_jacSite(sim.model, d, jac, None, idx.tool_tip)
            assert np.array_equal(jacobians[i], jac[:, idx.dof_adr])
        for i in map(int, np.flatnonzero(a)):
            collisions += 1
            reset(i)
    assert collisions >= 5


def test_a_copys_data_holds_its_contacts():
    """`data(i)` is the copy's whole state: a copy driven into a contact holds it, the copy
    left at rest none."""
    sim = ArmSim(CONFIG, 2)
    sc = random_scenario(np.random.default_rng(0), CONFIG)
    for i in range(2):
        sim.reset(i, sc.start_qpos, sc.goals)
    down = np.zeros((2, 7))
    down[0, 1] = -0.5  # the shoulder lift, until the arm touches something
    for _ in range(300):
        if sim.step(down)[0]:
            break
    assert sim.in_collision(0) and not sim.in_collision(1)
    d = sim.data(0)
    assert d.ncon > 0 and np.array_equal(d.qpos, sim.qpos()[0])
    assert sim.data(1).ncon == 0
