"""The Gymnasium environment on the real MuJoCo scene."""

import dataclasses

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from training import rewards
from training.config import EnvConfig, PhysicsConfig
from training.env import ENV_ID, ReachBatch, ReachEnv, ReachVectorEnv, observation_layout
from training.scenarios import scenario
from training.scene import SceneIndex, build_model


def test_make_with_defaults_and_check_env():
    env = gym.make(ENV_ID)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.unwrapped.config.reward == "fastapp"
    env = gym.make(ENV_ID, reward="effdist", omega=12.0)
    assert env.unwrapped.config.legibility_weight == 12.0
    env.close()


def test_unknown_reward_is_refused():
    with pytest.raises(ValueError, match="reward must be one of"):
        gym.make(ENV_ID, reward="fastest")


def test_observation_layout_matches_the_state():
    env = ReachEnv()
    sc = scenario(0, "different_side", 1)
    obs, _ = env.reset(options={"scenario": sc})
    lay = observation_layout(env.config)
    assert obs.shape == env.observation_space.shape == (lay["encoder_state"].stop,)
    np.testing.assert_allclose(obs[lay["qpos"]], sc.start_qpos, atol=1e-6)
    np.testing.assert_allclose(obs[lay["qvel"]], 0.0)
    hist = obs[lay["ee_history"]].reshape(-1, 3)
    np.testing.assert_allclose(hist, np.repeat(sc.start_ee[None], len(hist), 0), atol=1e-6)
    np.testing.assert_allclose(obs[lay["goal"]], sc.goals[sc.true_goal], atol=1e-6)
    d = np.linalg.norm(sc.goals - sc.start_ee, axis=1)
    others = [i for i in range(len(d)) if i != sc.true_goal]
    np.testing.assert_allclose(obs[lay["distances"]], d[[sc.true_goal, *others]], atol=1e-6)
    # Where each goal lies from the tip, in the reach frame: the true goal straight ahead
    # (no sideways part), at its horizontal distance along x̂; the others keep their distances.
    offsets = obs[lay["goal_offsets"]].reshape(-1, 3)
    true = sc.goals[sc.true_goal] - sc.start_ee
    np.testing.assert_allclose(offsets[0], [np.linalg.norm(true[:2]), 0.0, true[2]], atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=1),
                               np.linalg.norm(sc.goals[[sc.true_goal, *others]] - sc.start_ee,
                                              axis=1), atol=1e-5)
    np.testing.assert_array_equal(obs[lay["encoder_state"]], 0.0)  # no predictor plugged in


def test_reset_is_reproducible_from_the_seed():
    a, b = ReachEnv(), ReachEnv()
    oa, ia = a.reset(seed=42)
    ob, ib = b.reset(seed=42)
    np.testing.assert_array_equal(oa, ob)
    assert ia == ib
    for _ in range(5):
        act = np.full(7, 0.3, np.float32)
        np.testing.assert_array_equal(a.step(act)[0], b.step(act)[0])


def test_rewards_in_info_follow_the_formulas():
    env = ReachEnv(reward="effdist")
    sc = scenario(0, "same_side", 0)
    env.reset(options={"scenario": sc})
    d_prev = np.linalg.norm(sc.start_ee - sc.goals[sc.true_goal])
    obs, reward, term, trunc, info = env.step(np.full(7, 0.2, np.float32))
    ee = env.batch.sim.ee()[0]
    d_now = np.linalg.norm(ee - sc.goals[sc.true_goal])
    assert info["t"] == 1
    assert info["r_fastapp"] == pytest.approx(rewards.fast_app(d_prev, d_now))
    assert info["r_effdist"] == pytest.approx(rewards.eff_dist(ee, sc.goals, sc.true_goal, 1))
    assert "r_trajdist" not in info  # the decoder only runs for TrajDist
    assert reward == pytest.approx(info["r_task"] + 30.0 * info["r_effdist"])

    env = ReachEnv(reward="trajdist")
    env.reset(options={"scenario": sc})
    *_, info = env.step(np.full(7, 0.2, np.float32))
    assert info["r_trajdist"] == pytest.approx(
        rewards.traj_dist(env.batch.predicted[0], sc.goals, sc.true_goal, 1))


def test_a_config_swapped_mid_run_switches_the_reward_and_the_decoder():
    """Training starts every run on FastApp (Algorithm 1) and swaps the batch's config to
    the method's reward from the second iteration on: the reward, its ω and the
    predictor's decoder follow the swap."""
    from training.config import EnvConfig

    env = ReachEnv(reward="fastapp")
    sc = scenario(0, "same_side", 0)
    env.reset(options={"scenario": sc})
    *_, info = env.step(np.full(7, 0.2, np.float32))
    assert "r_trajdist" not in info
    env.batch.config = EnvConfig(reward="trajdist")
    before = env.batch.predicted.copy()
    _, reward, _, _, info = env.step(np.full(7, 0.2, np.float32))
    assert not np.array_equal(env.batch.predicted, before)  # the decoder ran
    assert reward == pytest.approx(info["r_task"] + 30.0 * info["r_trajdist"])


def test_time_limit_truncates():
    env = ReachEnv(max_episode_steps=5)
    env.reset(seed=0)
    for _ in range(5):
        _, _, term, trunc, _ = env.step(np.zeros(7, np.float32))
    assert trunc and not term


def _collision_course(sc, cfg):
    """A configuration on the way down from the start that is provably in contact with the
    table or floor: found by lowering the shoulder on a scratch copy of the model."""
    model = build_model(cfg)
    idx = SceneIndex(model)
    data = mujoco.MjData(model)
    table, floor = model.geom("table").id, model.geom("floor").id
    for lift in np.linspace(0, 3.0, 301):
        q = sc.start_qpos.copy()
        q[1] = sc.start_qpos[1] + lift  # shoulder lift: positive lowers the arm
        data.qpos[idx.qpos_adr] = q
        mujoco.mj_forward(model, data)
        geoms = {g for c in data.contact[:data.ncon] for g in (c.geom1, c.geom2)}
        if geoms & {table, floor}:
            return q
    return None


def _drive_to(env, target, steps=400):
    """Joint-space P-control towards a configuration; returns the last step's results."""
    for _ in range(steps):
        q = env.batch.sim.qpos()[0]
        out = env.step(np.clip(2.0 * (target - q), -0.5, 0.5).astype(np.float32))
        if out[2] or out[3]:
            return out
    return out


def _first_collision_course(cfg):
    """The first scenario whose lowered shoulder meets the table within the joint's range."""
    for i in range(20):
        sc = scenario(0, "same_side", i)
        target = _collision_course(sc, cfg)
        if target is not None and target[1] < 1.5:
            return sc, target
    raise AssertionError("no scenario leads the shoulder into the table")


def test_collision_with_the_table_ends_the_episode_with_the_penalty():
    cfg = EnvConfig()
    sc, target = _first_collision_course(cfg)
    env = ReachEnv(cfg, max_episode_steps=400)
    env.reset(options={"scenario": sc})
    _, reward, term, trunc, info = _drive_to(env, target)
    assert term and info["collision"] and not info["success"]
    assert info["r_task"] == -30.0
    assert reward == pytest.approx(-30.0 + 20.0 * info["r_fastapp"])


def test_contacts_are_detected_at_the_fast_timestep():
    """The 10 ms step finds the same collision as a 2 ms reference, within one control
    step, and before anything has sunk more than a centimetre into the table."""
    results = {}
    for dt in (0.01, 0.002):
        cfg = EnvConfig(physics=dataclasses.replace(PhysicsConfig(), timestep=dt))
        sc, target = _first_collision_course(cfg)
        env = ReachEnv(cfg, max_episode_steps=400)
        env.reset(options={"scenario": sc})
        _, _, term, _, info = _drive_to(env, target)
        d = env.batch.sim.data(0)
        depth = min([c.dist for c in d.contact[:d.ncon]] or [0.0])
        results[dt] = (info["t"], info["collision"], depth)
    assert results[0.01][1] and results[0.002][1]
    assert abs(results[0.01][0] - results[0.002][0]) <= 1
    assert results[0.01][2] > -0.01


def test_scripted_reach_succeeds_with_the_arrival_reward():
    from training.controllers import ScriptedController

    env = ReachEnv()
    env.reset(options={"scenario": scenario(0, "middle", 0)})
    ctl = ScriptedController()
    for _ in range(env.config.max_episode_steps):
        _, reward, term, trunc, info = env.step(ctl.act(env.batch)[0].astype(np.float32))
        if term or trunc:
            break
    assert term and info["success"] and info["distance"] < 0.05
    assert info["r_task"] == 300.0


def test_batch_of_many_equals_many_singles():
    cfg = EnvConfig(reward="trajdist")
    scs = [scenario(4, c, 0) for c in ("same_side", "different_side", "middle")]
    batch = ReachBatch(cfg, 3)
    singles = [ReachEnv(cfg) for _ in scs]
    for i, sc in enumerate(scs):
        batch.reset_env(i, sc)
        singles[i].reset(options={"scenario": sc})
    rng = np.random.default_rng(0)
    for _ in range(10):
        acts = rng.uniform(-0.5, 0.5, size=(3, 7)).astype(np.float32)
        r, *_ = batch.step(acts)
        obs = batch.observe()
        for i, env in enumerate(singles):
            o, ri, *_ = env.step(acts[i])
            np.testing.assert_allclose(o, obs[i], rtol=1e-6, atol=1e-6)
            assert ri == pytest.approx(r[i])


def test_vector_env_make_vec_and_autoreset():
    venv = gym.make_vec(ENV_ID, num_envs=4, vectorization_mode="vector_entry_point",
                        max_episode_steps=3)
    assert isinstance(venv, ReachVectorEnv)
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (4, venv.single_observation_space.shape[0])
    for _ in range(3):
        obs, rew, term, trunc, info = venv.step(np.zeros((4, 7), np.float32))
    assert trunc.all() and "final_obs" in info and info["_final_obs"].all()
    assert (venv.unwrapped.batch.t == 0).all()  # reset in the same step
    assert not np.array_equal(info["final_obs"], obs)
    venv.close()


def test_render_returns_the_participant_view():
    env = ReachEnv(render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.std() > 5
    env.close()


def test_the_residual_task_is_the_one_the_policies_train_on_and_ppo_trains_on_it_from_make():
    """`legible/ResidualReach-v0` steps as the training adapter (training/sb3_env.py) does:
    from the same seed, the same scenario, observations and rewards for the same bends; and
    SB3's PPO trains on it with nothing but `gymnasium.make`: its rollouts hold the task's
    rewards and its updates move the policy (whether it learns the task well is the
    training's business, benchmarks/train_fastapp.py)."""
    from stable_baselines3 import PPO

    from training.config import ResidualConfig
    from training.controllers import ScriptedController
    from training.env import RESIDUAL_ENV_ID
    from training.sb3_env import SB3ReachEnv

    env = gym.make(RESIDUAL_ENV_ID)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.action_space.shape == (3,)
    adapter = SB3ReachEnv(ReachBatch(EnvConfig(), 1), action_repeat=10,
                          base=ScriptedController(seed=0), residual=ResidualConfig())
    adapter.seed(11)
    expected = adapter.reset()[0]
    obs, _ = env.reset(seed=11)
    np.testing.assert_allclose(obs, expected)
    bends = np.random.default_rng(0).uniform(-1, 1, (40, 3))
    ended = False
    for bend in bends:
        obs, reward, terminated, truncated, _ = env.step(bend)
        adapter.step_async(bend[None])
        expected, expected_reward, done, _ = adapter.step_wait()
        assert reward == pytest.approx(float(expected_reward[0]), rel=1e-5, abs=1e-6)
        if terminated or truncated:
            assert done[0]
            ended = True
            break
        np.testing.assert_allclose(obs, expected[0], rtol=1e-6, atol=1e-9)
    assert ended  # a whole episode compared
    model = PPO("MlpPolicy", gym.make(RESIDUAL_ENV_ID), n_steps=64, batch_size=32, n_epochs=1,
                seed=0, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(128)
    assert model.num_timesteps == 128
    rewards = model.rollout_buffer.rewards
    assert np.isfinite(rewards).all() and rewards.std() > 0  # the env's own rewards
    assert any(not np.array_equal(b.numpy(), p.detach().numpy())
               for b, p in zip(before, model.policy.parameters()))
    env.close()
