"""The pairs the scene leaves out of collision detection (training/scene/builder.py: APART)
are proven apart, the proof can fail, and the physics without them is the physics with
them, bit for bit, contacts included."""

import mujoco
import numpy as np
import pytest

from training.env import make_config
from training.scene import SceneIndex, build_model, build_spec
from training.scene.builder import APART
from training.scene.separation import PAST_LIMIT, SLACK, prove_apart
from training.sim import ArmSim

CONFIG = make_config()


def _name(body: str) -> str:
    return f"robot0:{body}"


def _random_configurations(index: SceneIndex, n: int, seed: int) -> np.ndarray:
    """Uniform over the limits widened by PAST_LIMIT (whole turns where unlimited)."""
    low, high = index.joint_range[:, 0] - PAST_LIMIT, index.joint_range[:, 1] + PAST_LIMIT
    low[~np.isfinite(low)], high[~np.isfinite(high)] = -np.pi, np.pi
    return np.random.default_rng(seed).uniform(low, high, size=(n, len(low)))


@pytest.mark.parametrize("pair", APART, ids=lambda p: "-".join(p))
def test_every_excluded_pair_is_proven_apart(pair):
    result = prove_apart(build_model(CONFIG), *map(_name, pair))
    assert result.proven, f"{pair}: closest {result.closest:.4f} m in {result.boxes} boxes"
    assert result.closest > 0.001 + SLACK


def test_the_proof_fails_for_a_pair_that_touches():
    """The torso and the shoulder-lift link do collide (the arm swung back): the proof
    says so, and a configuration found by sampling confirms the contact."""
    model = build_spec(CONFIG, exclude_apart=False).compile()
    result = prove_apart(model, _name("torso_lift_link"), _name("shoulder_lift_link"))
    assert not result.proven and result.closest < 0.001 + SLACK
    index, data = SceneIndex(model), mujoco.MjData(model)
    torso, lift = model.body(_name("torso_lift_link")).id, model.body(_name("shoulder_lift_link")).id
    touched = False
    for q in _random_configurations(index, 5000, seed=3):
        data.qpos[index.qpos_adr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        bodies = {frozenset(model.geom_bodyid[c.geom]) for c in data.contact}
        if frozenset((torso, lift)) in bodies:
            touched = True
            break
    assert touched


def test_no_excluded_pair_touches_in_random_configurations():
    """Independent of the proof: on the model that still checks them, 20,000 random
    configurations give contacts of other pairs but never of an excluded one."""
    model = build_spec(CONFIG, exclude_apart=False).compile()
    index, data = SceneIndex(model), mujoco.MjData(model)
    apart = {frozenset((model.body(_name(a)).id, model.body(_name(b)).id)) for a, b in APART}
    with_contacts = 0
    for q in _random_configurations(index, 20_000, seed=7):
        data.qpos[index.qpos_adr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        pairs = {frozenset(model.geom_bodyid[c.geom]) for c in data.contact}
        assert not pairs & apart, f"an excluded pair touches at {q}"
        with_contacts += bool(pairs)
    assert with_contacts > 1000  # the sampling does reach contacts


def _sims(num: int) -> tuple[ArmSim, ArmSim]:
    """The physics as built, and the same with every pair checked."""
    built = ArmSim(CONFIG, num)
    checked = ArmSim(CONFIG, num, model=build_spec(CONFIG, exclude_apart=False).compile())
    assert built.model.nexclude == checked.model.nexclude + len(APART)
    return built, checked


def test_the_physics_is_the_same_without_the_excluded_pairs_contacts_included():
    """16 copies from random configurations (many start touching the table or themselves)
    under random commands, reset after each collision: every substep's state and every
    collision flag agree bit for bit."""
    num, rng = 16, np.random.default_rng(11)
    built, checked = _sims(num)
    index = built.index
    starts = iter(_random_configurations(index, 10_000, seed=5))
    goals = np.tile(np.array([[1.2, 0.7, 0.45]]), (CONFIG.scene.n_goals, 1))

    def reset(i: int) -> None:
        q = next(starts)
        built.reset(i, q, goals)
        checked.reset(i, q, goals)

    for i in range(num):
        reset(i)
    collisions = 0
    for step in range(150):
        if step % 15 == 0:
            desired = rng.uniform(-0.5, 0.5, size=(num, 7))
        a, b = built.step(desired), checked.step(desired)
        assert np.array_equal(a, b), f"collision flags differ at step {step}"
        for i in range(num):
            da, db = built.data(i), checked.data(i)
            assert np.array_equal(da.qpos, db.qpos) and np.array_equal(da.qvel, db.qvel)
            assert np.array_equal(da.act, db.act) and da.ncon == db.ncon
        for i in map(int, np.flatnonzero(a)):
            collisions += 1
            reset(i)
    assert collisions >= 10  # contacts were part of what was compared


def test_the_arm_stays_within_past_limit_of_its_joint_limits():
    """The proof takes limited hinges PAST_LIMIT beyond their limits. Driven at full speed
    against each limit in turn, from a contact-free start as close inside it as one is
    found, the physics keeps far closer until its first contact (where an episode ends;
    the contact is detected before anything past it)."""
    sim = ArmSim(CONFIG, 1)
    index = sim.index
    low, high = index.joint_range[:, 0], index.joint_range[:, 1]
    configurations = _random_configurations(index, 500, seed=13)
    goals = np.tile(np.array([[1.2, 0.7, 0.45]]), (CONFIG.scene.n_goals, 1))
    worst, driven = 0.0, 0
    for j in map(int, np.flatnonzero(np.isfinite(low))):
        for sign in (1.0, -1.0):
            # (the shoulder pan touches the torso near its limits: from further in, the arm
            # drives into a contact before the limit)
            for inside, q in ((i, q.copy()) for i in (0.05, 0.2, 0.5, 1.0) for q in configurations):
                q[j] = high[j] - inside if sign > 0 else low[j] + inside
                sim.reset(0, q, goals)
                if sim.in_collision(0):
                    continue
                desired = np.zeros((1, 7))
                desired[0, j] = 0.5 * sign
                for _ in range(120):  # long enough to reach the limit from 1.0 inside
                    if sim.step(desired)[0]:
                        break
                    q = sim.qpos()[0]
                    worst = max(worst, float(max(q[j] - high[j], low[j] - q[j])))
                driven += 1
                break
    assert driven == 2 * int(np.isfinite(low).sum())  # every limit, both ways
    assert worst < PAST_LIMIT / 10, worst
