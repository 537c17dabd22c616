"""The joint actor-critic loop (Algorithm 1): short runs, checkpoints, resume, learning."""

import json
import re
import shutil

import numpy as np
import pandas as pd
import pytest
import torch
from click.testing import CliRunner

from contracts import methods
from contracts.manifest import MANIFEST_FILE
from legible.cli import main
from training.config import EnvConfig, RewardConfig
from training.env import ReachBatch
from training.joint import train
from training.policy import TrainedPolicy
from training.recording import record
from training.run_dir import RunError, checkpoints, start_run
from training.scenarios import scenario
from training.train_config import PPOConfig, PredictorTrainingConfig, TrainConfig

TINY = dict(iterations=2, updates_per_iteration=2, envs=4,
            ppo=PPOConfig(n_steps=16, batch_size=32, n_epochs=2, action_repeat=5),
            predictor_training=PredictorTrainingConfig(steps=10))


def tiny_config(reward: str = "fastapp", **overrides) -> TrainConfig:
    return TrainConfig(**{**TINY, "env": EnvConfig(reward=reward), **overrides})


def tiny_run(path, reward: str = "fastapp", **overrides):
    start_run(tiny_config(reward, **overrides), path)
    train(path, progress=False)
    return path


def policy_params(run):
    return TrainedPolicy(run).model.policy.state_dict()


def same_params(a, b):
    return all(torch.equal(a[k], b[k]) for k in a) and a.keys() == b.keys()


@pytest.fixture(scope="module")
def trajdist_run(tmp_path_factory):
    return tiny_run(tmp_path_factory.mktemp("runs") / "trajdist", reward="trajdist")


def test_a_short_run_goes_through_every_part_of_the_loop(trajdist_run):
    run = trajdist_run
    config = json.loads((run / "config.json").read_text())
    assert config["env"]["reward"] == "trajdist"
    assert [c.iteration for c in checkpoints(run)] == [0, 1, 2]
    for name in ("policy.zip", "normalizer.pkl", "predictor.pt", "state.json"):
        assert (run / "checkpoints" / "iter-0002" / name).exists()
    # each checkpoint records the training time so far (a sweep reports it over resumes)
    times = [json.loads((c.path / "state.json").read_text())["train_s"] for c in checkpoints(run)]
    assert times[0] == 0.0 and times[0] < times[1] < times[2]
    df = pd.read_csv(run / "metrics.csv")
    ppo, pred = df[df.kind == "ppo"], df[df.kind == "predictor"]
    assert list(ppo["update"]) == [1, 2, 3, 4]
    assert list(ppo["reward"]) == ["fastapp", "fastapp", "trajdist", "trajdist"]  # iteration 1: FastApp
    assert list(pred["iteration"]) == [1, 2] and (pred.episodes > 0).all()
    assert pred.predictor_val_loss.notna().all() and (pred.predictor_train_loss > 0).all()
    assert ppo.env_steps.is_monotonic_increasing
    assert ((ppo.success_rate >= 0) & (ppo.success_rate <= 1)).all()
    # PPO's own diagnostics (SB3's logger), each row those of the update made on its
    # rollout: the first row has them too, and no row repeats the one before it
    for name in ("approx_kl", "clip_fraction", "entropy_loss", "explained_variance",
                 "value_loss", "policy_gradient_loss", "std"):
        assert ppo[f"ppo_{name}"].notna().all(), name
    assert (ppo.ppo_approx_kl >= 0).all() and ppo.ppo_clip_fraction.between(0, 1).all()
    assert ppo.ppo_value_loss.diff().iloc[1:].ne(0).all()
    assert pred[[c for c in df.columns if c.startswith("ppo_")]].isna().all().all()
    assert (run / "training.png").stat().st_size > 10_000


def test_checkpoint_round_trip_gives_the_same_actions(trajdist_run):
    a, b = TrainedPolicy(trajdist_run), TrainedPolicy(trajdist_run)
    config = a.config
    sc = [scenario(0, "same_side", i, config) for i in range(3)]
    ep_a, ep_b = record(sc, a, config), record(sc, b, config)
    for x, y in zip(ep_a, ep_b):
        np.testing.assert_array_equal(x.qpos, y.qpos)
    batch = ReachBatch(config, 3, a.predictor)
    for i, s in enumerate(sc):
        batch.reset_env(i, s)
    obs = a.normalizer.normalize_obs(batch.observe())
    expected, _ = a.model.predict(obs, deterministic=True)
    # A residual policy: the scripted reach bent by the action's tip offset.
    from training.residual import command

    np.testing.assert_allclose(a.act(batch), command(a.base, batch, expected,
                                                     a.train_config.residual), atol=1e-8)
    # The encoder state in the observation is a trained predictor's, not zeros: the one the
    # final policy was trained with (iteration 1's), not the one trained after it.
    assert np.abs(batch.encoder_state).sum() > 0
    seen = torch.load(trajdist_run / "checkpoints" / "iter-0001" / "predictor.pt", weights_only=True)
    newest = torch.load(trajdist_run / "checkpoints" / "iter-0002" / "predictor.pt", weights_only=True)
    used = a.predictor.state_dict()["net"]
    assert all(torch.equal(used[k], seen["net"][k]) for k in used)
    assert not all(torch.equal(used[k], newest["net"][k]) for k in used)


def test_same_seed_same_result_and_resume_is_exact(tmp_path, trajdist_run):
    again = tiny_run(tmp_path / "again", reward="trajdist")
    assert same_params(policy_params(again), policy_params(trajdist_run))
    pd.testing.assert_frame_equal(pd.read_csv(again / "metrics.csv"),
                                  pd.read_csv(trajdist_run / "metrics.csv"))

    stopped = tmp_path / "stopped"
    start_run(tiny_config("trajdist"), stopped)
    train(stopped, iterations=1, progress=False)  # as if stopped after iteration 1
    train(stopped, progress=False)                # --resume
    assert same_params(policy_params(stopped), policy_params(trajdist_run))
    pd.testing.assert_frame_equal(pd.read_csv(stopped / "metrics.csv"),
                                  pd.read_csv(trajdist_run / "metrics.csv"))


def test_a_different_seed_gives_a_different_policy(tmp_path, trajdist_run):
    other = tiny_run(tmp_path / "other", reward="trajdist", seed=1)
    assert not same_params(policy_params(other), policy_params(trajdist_run))


def test_loading_refuses_a_mismatched_config(tmp_path, trajdist_run):
    run = tmp_path / "edited"
    shutil.copytree(trajdist_run, run)
    config = json.loads((run / "config.json").read_text())
    config["envs"] = 8
    (run / "config.json").write_text(json.dumps(config))
    with pytest.raises(RunError, match="different config"):
        TrainedPolicy(run)
    with pytest.raises(RunError, match="already holds a run"):
        start_run(TrainConfig(), run)
    config["bogus"] = 1  # an older or hand-edited config: a message, not a traceback
    (run / "config.json").write_text(json.dumps(config))
    with pytest.raises(RunError, match="not a config this version of Legible can read"):
        TrainedPolicy(run)


def test_the_reward_lives_in_one_place():
    """config.json names the run's reward once (env.reward); iteration 1 trains FastApp."""
    config = tiny_config("effdist", env=EnvConfig(reward="effdist", omega=12.0))
    stored = json.loads(json.dumps(config.to_dict()))
    assert "reward" not in stored and "omega" not in stored and "predictor" not in stored
    assert stored["env"]["reward"] == "effdist" and stored["env"]["omega"] == 12.0
    first = config.env_config(1)
    assert first.reward == "fastapp" and first.omega is None
    assert first.legibility_weight == methods.get("fastapp").omega
    assert config.env_config(2) == config.env and config.env_config(2).legibility_weight == 12.0
    assert TrainConfig.from_dict(stored) == config
    # The env's history, horizon and encoder state come from the predictor's shape.
    env = config.env
    assert (env.history_len, env.prediction_len, env.encoder_state_dim) == (10, 20, 16)


def test_cli_train_resume_and_evaluate(tmp_path, trajdist_run):
    out = tmp_path / "cli"
    shutil.copytree(trajdist_run, out)
    runner = CliRunner()
    clash = runner.invoke(main, ["train", "--resume", "--out", str(out), "--reward", "effdist"])
    assert clash.exit_code == 1 and "was made with env.reward='trajdist'" in clash.output
    fresh = runner.invoke(main, ["train", "--out", str(out)])
    assert fresh.exit_code == 1 and "already holds a run" in fresh.output
    result = runner.invoke(main, ["evaluate", str(out), "--episodes", "6", "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["episodes"] == 6
    for key in ("success_rate", "collision_rate", "length_ratio_mean", "length_ratio_sd"):
        assert key in summary
    assert json.loads((out / "evaluation.json").read_text()) == summary
    missing = runner.invoke(main, ["evaluate", str(tmp_path / "nope"), "--episodes", "1"])
    assert missing.exit_code == 1 and "not a training run" in missing.output


def test_compare_draws_the_three_methods(tmp_path, trajdist_run):
    figure = tmp_path / "fig6.png"
    result = CliRunner().invoke(main, ["evaluate", "--compare", str(trajdist_run),
                                       str(trajdist_run), str(trajdist_run),
                                       "--figure", str(figure)])
    assert result.exit_code == 0, result.output
    assert figure.stat().st_size > 20_000


@pytest.mark.slow
def test_ppo_learns_an_easy_reach(tmp_path):
    """From scratch (no base), goals counting as reached at 15 cm: within ~75k env steps the
    task return that PPO maximises climbs clearly and collisions fall. Measured on this
    machine, last 10 vs first 10 updates: seeds 0-2 gain 8-13 in task reward and lose 7-12
    points of collisions; with the learning rate at 1e-12 the task reward fell by 2 and
    collisions stayed put. (Success itself moves only a few points this early and, run to run
    on other CPUs, not always upwards: it was this test's measure until a machine where seed 0
    went 4.5 % -> 7.0 %.)"""
    easy = EnvConfig(rewards=RewardConfig(arrival_distance=0.15), max_episode_steps=100)
    config = TrainConfig(iterations=1, updates_per_iteration=30, envs=16, env=easy,
                         ppo=PPOConfig(n_steps=32, batch_size=256, action_repeat=5),
                         curriculum=None, base=None)
    start_run(config, tmp_path / "easy")
    train(tmp_path / "easy", progress=False)
    df = pd.read_csv(tmp_path / "easy" / "metrics.csv")
    ppo = df[df.kind == "ppo"]
    first, last = ppo.iloc[:10], ppo.iloc[-10:]
    assert last.task_reward.mean() > first.task_reward.mean() + 4, ppo.task_reward.to_numpy()
    assert last.collision_rate.mean() < first.collision_rate.mean() - 0.03, \
        ppo.collision_rate.to_numpy()


def test_render_takes_runs_and_says_when_a_policy_cannot_fill_a_set(tmp_path):
    # Untrained and without the scripted base, the policy drifts into a goal now and then
    # (3 of 900 scenarios over three seeds): three per category in 80 tries is out of its
    # reach on any seed. The seed is fixed so that the test is the same on every run (a
    # drawn seed once filled one clip per category).
    alone = tiny_run(tmp_path / "alone", base=None)
    result = CliRunner().invoke(main, ["render", "--run", f"td={alone}", "--set", "t",
                                       "--seed", "11", "--per-category", "3",
                                       "--out", str(tmp_path)])
    assert result.exit_code == 1, result.output
    assert re.search(r"td succeeded on only [0-2] of 80 \w+ scenarios; wanted 3", result.output)
    assert not (tmp_path / "t" / MANIFEST_FILE).exists()  # nothing half-built is left
    bad = CliRunner().invoke(main, ["render", "--run", str(tmp_path / "none"), "--set", "t",
                                    "--out", str(tmp_path)])
    assert bad.exit_code == 2 and "not a training run" in bad.output


def test_analyze_with_the_seq2seq_observer_of_a_run(tmp_path, trajdist_run):
    from study.synthetic import make_clips

    (tmp_path / "clips").mkdir()
    make_clips(per_method=4, seed=2).write(tmp_path / "clips")
    result = CliRunner().invoke(main, ["analyze", "--observer", "seq2seq", "--predictor",
                                       str(trajdist_run), "--clips", str(tmp_path / "clips"),
                                       "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    t2 = pd.read_csv(tmp_path / "out" / "table2.csv")
    assert set(t2.method) == {"fastapp", "effdist", "trajdist"}


def test_a_residual_policy_offsets_the_tool_tip_of_the_scripted_reach(trajdist_run):
    from training.config import ResidualConfig
    from training.controllers import ScriptedController
    from training.residual import base_controller, command, joint_offsets

    policy = TrainedPolicy(trajdist_run)
    config = policy.config
    scenarios = [scenario(3, c, i, config) for c in ("same_side", "middle") for i in range(2)]
    batch = ReachBatch(config, len(scenarios), policy.predictor)
    for i, sc in enumerate(scenarios):
        batch.reset_env(i, sc)
    base = ScriptedController(seed=policy.train_config.seed)
    residual = ResidualConfig(shield_lookahead_s=0.0)  # the shield has a test of its own
    zero = np.zeros((len(scenarios), 3))
    np.testing.assert_array_equal(command(base, batch, zero, residual), base.act(batch))
    bare = np.zeros((len(scenarios), 7)) + 0.3
    np.testing.assert_array_equal(command(None, batch, bare, residual), bare)
    # The joint offset moves the tip by the asked offset (to first order): J Δq ≈ Δx.
    jac = batch.sim.tip_jacobians()
    dx = np.array([[0.05, 0.0, 0.0], [0.0, -0.05, 0.0], [0.0, 0.0, 0.05], [0.03, 0.03, 0.0]])
    dq = joint_offsets(jac, dx, residual.damping)
    np.testing.assert_allclose(np.einsum("bij,bj->bi", jac, dq), dx, atol=0.01)
    # ... and is the minimum-norm one: nothing of it lies in the Jacobian's null space.
    for j, q in zip(jac, dq):
        null = np.eye(7) - np.linalg.pinv(j) @ j
        assert np.linalg.norm(null @ q) < 1e-6 * max(1.0, np.linalg.norm(q))
    # Pushing the tip to the left of the reach (the reach frame's ŷ) at full authority moves
    # it to the left of the base's path.
    push = np.tile([0.0, 1.0, 0.0], (len(scenarios), 1))
    ref, bent = ReachBatch(config, len(scenarios)), ReachBatch(config, len(scenarios))
    for b in (ref, bent):
        for i, sc in enumerate(scenarios):
            b.reset_env(i, sc)
    for _ in range(20):
        ref.step(command(base, ref, zero, residual))
        bent.step(command(base, bent, push, residual))
    left = bent.frames[:, 1]  # ŷ of each episode in world coordinates
    assert (np.einsum("bi,bi->b", bent.sim.ee() - ref.sim.ee(), left)).min() > 0.02
    assert base_controller(None, 0) is None
    with pytest.raises(ValueError, match="base must be one of scripted"):
        TrainConfig(base="rrt")
    # A fresh residual run reaches like its base: the policy starts from a near-zero action.
    episodes = record(scenarios, policy, config)
    assert [e.outcome for e in episodes] == ["success"] * len(scenarios)


def test_cli_train_takes_the_base_and_the_curriculum(tmp_path):
    out = tmp_path / "scratch"
    result = CliRunner().invoke(main, ["train", "--base", "none", "--curriculum", "--iterations",
                                       "1", "--updates-per-iteration", "1", "--envs", "2",
                                       "--quiet", "--out", str(out)])
    assert result.exit_code == 0, result.output
    config = json.loads((out / "config.json").read_text())
    assert config["base"] is None and config["curriculum"]["start"] == 0.35
    assert TrainConfig.from_dict(config).sde and not TrainConfig().sde  # gSDE without a base
    clash = CliRunner().invoke(main, ["train", "--resume", "--base", "scripted", "--out", str(out)])
    assert clash.exit_code == 1 and "base=None" in clash.output


def test_curriculum_tightens_to_the_task_radius_and_no_further():
    from training.joint import Curriculum
    from training.train_config import CurriculumConfig

    config = TrainConfig(curriculum=CurriculumConfig(start=0.1, target=0.5, factor=0.5))
    c = Curriculum(config)
    assert c.radius == 0.1
    assert not c.update(0.5)  # at the target is not above it
    assert c.update(0.9) and c.radius == pytest.approx(0.05)  # 0.05 = the task's radius
    assert not c.update(1.0) and c.radius == pytest.approx(0.05)
    env = c.apply(config.env_config(2))
    assert env.rewards.arrival_distance == pytest.approx(0.05) and env.reward == "fastapp"
    assert Curriculum(TrainConfig(curriculum=None)).radius == 0.05
    assert Curriculum(config, radius=0.07).radius == 0.07  # restored from a checkpoint


def _legibility_return(policy: TrainedPolicy, scenarios) -> np.ndarray:
    """Each episode's undiscounted EffDist sum Σ r_legible, the policy acting deterministically."""
    batch = ReachBatch(policy.config, len(scenarios), policy.predictor)
    for i, sc in enumerate(scenarios):
        batch.reset_env(i, sc)
    total, active = np.zeros(len(scenarios)), np.ones(len(scenarios), bool)
    while active.any():
        _, term, trunc, info = batch.step(policy.act(batch), active)
        total[active] += info["r_effdist"][active]
        active &= ~(term | trunc)
    return total


def test_a_short_effdist_run_raises_the_legibility_return(tmp_path):
    """Iteration 1 trains FastApp, iteration 2 EffDist (Algorithm 1): on the same held-out
    scenarios the EffDist return of iteration 2's policy beats iteration 1's, and its path
    is longer: the task-space residual lets the paper's reward bend the reach."""
    config = TrainConfig(iterations=2, updates_per_iteration=12, envs=16, seed=0,
                         env=EnvConfig(reward="effdist"),
                         ppo=PPOConfig(n_steps=16, batch_size=256),
                         predictor_training=PredictorTrainingConfig(steps=50))
    run = tmp_path / "effdist"
    start_run(config, run)
    train(run, progress=False)
    scenarios = [scenario(99, c, i) for c in ("same_side", "different_side", "middle")
                 for i in range(8)]
    before = _legibility_return(TrainedPolicy(run, iteration=1), scenarios)
    after = _legibility_return(TrainedPolicy(run, iteration=2), scenarios)
    assert after.mean() > before.mean() + 0.05, (before.mean(), after.mean())


def test_the_shield_keeps_safe_bends_and_replaces_unsafe_ones():
    """A bend that would drive the tip down through the table within the look-ahead is
    replaced by the base's command; a small one in the open air is kept."""
    from training.config import ResidualConfig
    from training.controllers import ScriptedController
    from training.residual import joint_offsets, shield

    config = EnvConfig()
    scenarios = [scenario(5, c, i, config) for c in ("same_side", "middle") for i in range(2)]
    batch = ReachBatch(config, len(scenarios))
    for i, sc in enumerate(scenarios):
        batch.reset_env(i, sc)
    base, residual = ScriptedController(seed=0), ResidualConfig()
    planned = base.act(batch)
    jac = batch.sim.tip_jacobians()

    def bent(dz: float):
        dx = np.tile([0.0, 0.0, dz], (len(scenarios), 1))
        return planned + joint_offsets(jac, dx, residual.damping)  # dz metres in 1 s

    down, up = bent(-1.0), bent(0.01)
    np.testing.assert_array_equal(shield(base, batch, down, planned, residual), planned)
    np.testing.assert_array_equal(shield(base, batch, up, planned, residual), up)
    off = ResidualConfig(shield_lookahead_s=0.0)
    np.testing.assert_array_equal(shield(base, batch, down, planned, off), down)


def test_the_shield_checks_only_the_copies_whose_choice_matters():
    """The look-ahead is the step's costliest part after the physics: it is skipped for
    copies the step leaves alone and for those whose bend is exactly the base's command,
    and every copy it does check gets the same command as with every copy checked."""
    from training.config import ResidualConfig
    from training.controllers import ScriptedController
    from training.residual import joint_offsets, shield

    class CountingBase(ScriptedController):
        """The real base, counting the look-ahead checks it is asked for."""

        checks = 0

        def segment_collides(self, batch, start, end, checks):
            self.checks += 1
            return super().segment_collides(batch, start, end, checks)

    config = EnvConfig()
    scenarios = [scenario(6, c, i, config) for c in ("same_side", "different_side", "middle")
                 for i in range(2)]
    batch = ReachBatch(config, len(scenarios))
    for i, sc in enumerate(scenarios):
        batch.reset_env(i, sc)
    base, residual = CountingBase(seed=0), ResidualConfig()
    planned = base.act(batch)
    dz = np.array([-1.0, 0.01, -1.0, 0.01, -1.0, 0.0])[:, None] * [0.0, 0.0, 1.0]
    bent = planned + joint_offsets(batch.sim.tip_jacobians(), dz, residual.damping)
    bent[5] = planned[5]  # no bend at all
    everything = shield(base, batch, bent, planned, residual)
    assert base.checks == 5  # the copy without a bend is not checked
    base.checks = 0
    active = np.array([True, True, False, True, False, True])
    some = shield(base, batch, bent, planned, residual, active)
    assert base.checks == 3
    np.testing.assert_array_equal(some[active], everything[active])
    np.testing.assert_array_equal(everything[[0, 2, 4, 5]], planned[[0, 2, 4, 5]])  # down: base
    np.testing.assert_array_equal(everything[[1, 3]], bent[[1, 3]])  # up a little: kept


def test_every_config_refuses_an_unknown_key():
    """Each config dataclass, the planner's too, refuses a key it does not have when read
    from a dict (a recipe, a config.json): a misspelt setting is an error, not a default."""
    from pydantic import TypeAdapter, ValidationError

    from training.config import CONFIG_KINDS, DraganConfig
    from training.train_config import TRAIN_CONFIG_KINDS, TrainConfig

    kinds = CONFIG_KINDS + TRAIN_CONFIG_KINDS
    assert DraganConfig in kinds and TrainConfig in kinds and len(kinds) >= 14
    for kind in kinds:
        with pytest.raises(ValidationError, match="Unexpected keyword argument"):
            TypeAdapter(kind).validate_python({"no_such_setting": 1})


def test_each_training_option_is_declared_once_on_its_field():
    """The options `legible train`, the recipes and the sweeps take come from the config
    fields that declare one: each names a field that exists, and every flag is in --help
    with the field's default."""
    from training.train_config import TRAIN_OPTIONS, TrainConfig, get_field

    assert {"reward", "omega", "iterations", "seed", "shield_lookahead",
            "predictor_steps"} <= set(TRAIN_OPTIONS)
    help_text = CliRunner().invoke(main, ["train", "--help"]).output
    for name, o in TRAIN_OPTIONS.items():
        default = get_field(TrainConfig(), o.path)
        assert default is None or isinstance(default, o.kind), name
        assert (f"--{name.replace('_', '-')}" in help_text) == o.spec.cli, name
