"""The method registry (contracts/methods.py): a method is declared once and every part
reads it. The proof is a toy fourth method declared in this file alone, taken through
training, rendering, a four-method study with bots on a live server, the export and the
analysis; no other file knows it."""

import dataclasses
import json
import shutil

import numpy as np
import pandas as pd
import pytest
from server_fixtures import SMALL_RENDER, bot_study
from sqlalchemy import select

from app.db import session_factory
from app.models import Participant
from contracts import methods
from legible.policies import BUNDLED, policy_sources

TOY = "sidestep"


def sidestep_reward(x):
    """The toy's own reward: the margin by which the tool tip is nearer the true goal than
    the nearest other goal, discounted as EffDist is (deliberately not one of the paper's)."""
    rows = np.arange(len(x.true_goal))
    d = np.linalg.norm(x.goals - x.ee[:, None, :], axis=-1)
    d0 = d[rows, x.true_goal]
    d[rows, x.true_goal] = np.inf
    return np.exp(-x.t / x.time_constant) * (d.min(axis=1) - d0)


@pytest.fixture
def toy():
    spec = methods.register(methods.MethodSpec(
        TOY, "SideStep", sidestep_reward, omega=12.5, recipe={"iterations": 2}, default=False))
    yield spec
    methods.unregister(TOY)


def test_the_registry_refuses_a_second_declaration_and_an_unknown_name(toy):
    with pytest.raises(methods.MethodError, match="already registered"):
        methods.register(toy)
    with pytest.raises(methods.MethodError, match="unknown method 'nope'; known: fastapp"):
        methods.get("nope")
    with pytest.raises(methods.MethodError, match="built-in"):
        methods.unregister("effdist")
    assert methods.names()[:3] == ("fastapp", "effdist", "trajdist")
    assert TOY in methods.trained_methods() and TOY not in methods.default_methods()
    assert methods.paper_methods() == ("fastapp", "effdist", "trajdist")


def test_registering_a_method_changes_no_clip_run_or_manifest(clips_root, tmp_path):
    """The identity of an env is its own reward and ω: a fifth method (or a plugin) leaves
    every clip id, every run's identity and a built clip set as they were, and rebuilding
    the set renders nothing and deletes nothing."""
    from server_fixtures import render_test_clips

    from training.config import EnvConfig
    from training.run_dir import run_identity

    shutil.copytree(clips_root, tmp_path / "clips")
    folder = tmp_path / "clips" / "main"
    files = {p.name: p.stat().st_mtime_ns for p in folder.iterdir()}
    manifest = (folder / "manifest.json").read_bytes()
    envs = [EnvConfig(reward=m) for m in methods.trained_methods()]
    hashes = [e.config_hash() for e in envs]
    runs = {m: run_identity(BUNDLED / m) for m in methods.paper_methods()}
    spec = methods.register(methods.MethodSpec(
        TOY, "SideStep", sidestep_reward, omega=12.5, recipe={"iterations": 2}, default=False))
    try:
        assert [EnvConfig(reward=e.reward).config_hash() for e in envs] == hashes
        assert {m: run_identity(BUNDLED / m) for m in runs} == runs
        render_test_clips(tmp_path / "clips")  # the same command again, the toy registered
    finally:
        methods.unregister(spec.name)
    assert (folder / "manifest.json").read_bytes() == manifest
    assert {p.name: p.stat().st_mtime_ns for p in folder.iterdir()} == files


def test_a_run_stored_with_the_old_omega_table_reads_as_its_own_omega(tmp_path):
    """A config.json that carries every method's ω reads as the run's own ω alone (None
    where it is the declared one); its identity, a digest of the file as written, does not
    move."""
    from training.run_dir import read_config, run_digest
    from training.train_config import TrainConfig

    run = tmp_path / "run"
    shutil.copytree(BUNDLED / "effdist", run)
    data = json.loads((run / "config.json").read_text())
    declared = {m: methods.get(m).omega for m in methods.paper_methods()}
    for effdist, omega in ((17.0, 17.0), (declared["effdist"], None)):
        data["env"]["rewards"]["omega"] = {**declared, "effdist": effdist}
        data["env"]["omega"] = None
        (run / "config.json").write_text(json.dumps(data))
        digest = run_digest(run)
        config = read_config(run)
        assert config.env.omega == omega and config.env.legibility_weight == effdist
        assert "omega" not in config.to_dict()["env"]["rewards"]
        assert TrainConfig.from_dict(config.to_dict()) == config
        assert run_digest(run) == digest


def test_the_env_rewards_a_registered_method_by_its_own_function(toy):
    """The env reads reward, ω and the predictor flag from the declaration: one step's
    reward is r_task + ω · the toy's value, computed here independently of the env."""
    from training.config import EnvConfig
    from training.env import ReachBatch
    from training.scenarios import scenario

    config = EnvConfig(reward=TOY)
    assert config.legibility_weight == 12.5 and config.omega is None
    batch = ReachBatch(config, 2)
    for i in range(2):
        batch.reset_env(i, scenario(5, "same_side", i, config))
    before = batch.sim.ee().copy()
    reward, _, _, info = batch.step(np.full((2, 7), 0.1))
    ee = batch.sim.ee()
    goals, true_goal = batch.goals, batch.true_goal
    d = np.linalg.norm(goals - ee[:, None], axis=-1)
    d0 = d[[0, 1], true_goal]
    others = np.where(np.arange(d.shape[1]) == true_goal[:, None], np.inf, d).min(axis=1)
    expected = np.exp(-1 / 30.0) * (others - d0)
    assert not np.allclose(ee, before)
    np.testing.assert_allclose(info[f"r_{TOY}"], expected)
    np.testing.assert_allclose(reward, info["r_task"] + 12.5 * expected)
    assert "r_trajdist" not in info  # the decoder runs only for a method that needs it


@pytest.mark.slow
def test_a_fourth_method_goes_from_training_to_the_analysis(toy, tmp_path):
    from training.clips import build_clip_set, build_practice_set
    from training.joint import train
    from training.policy import TrainedPolicy, run_source
    from training.run_dir import read_config, start_run
    from training.train_config import train_config

    # training (tiny): Algorithm 1's second iteration trains with the toy's reward
    run = tmp_path / "runs" / TOY
    start_run(train_config({"reward": TOY, **toy.recipe, "updates_per_iteration": 1,
                            "envs": 2, "n_steps": 8, "predictor_steps": 5, "seed": 3}), run)
    train(run, progress=False, threads=1)
    stored = json.loads((run / "config.json").read_text())
    assert stored["env"]["reward"] == TOY and "omega" not in stored["env"]["rewards"]
    assert read_config(run).env_config(2).legibility_weight == 12.5
    metrics = pd.read_csv(run / "metrics.csv")
    assert (metrics[metrics.kind == "ppo"].iteration == 2).any()
    assert TrainedPolicy(run).method == TOY

    # rendering: four methods, two spawned render workers (they are given the toy)
    clips = tmp_path / "clips"
    sources = [*policy_sources(BUNDLED, methods.paper_methods()), run_source(run)]
    manifest = build_clip_set(sources, "four", clips, per_category=4, seed=0, render=SMALL_RENDER,
                              workers=2)
    assert manifest.clip_set.methods == [*methods.paper_methods(), TOY]
    assert {c.method for c in manifest.clips} == set(manifest.clip_set.methods)
    assert len(manifest.clips) == 4 * 3 * 4
    build_practice_set(clips, seed=1000, render=SMALL_RENDER)

    # a four-method study: its definition names the methods, nothing else changes
    url, _, export, out = bot_study(tmp_path, clips, "four", list(manifest.clip_set.methods),
                                    bots=4, seed=4)
    with session_factory(url)() as session:
        people = session.scalars(select(Participant)).all()
        # the Latin square over four blocks: each of its four rows used once
        assert sorted(p.slot for p in people) == [0, 1, 2, 3]
    responses = pd.read_csv(export / "responses.csv")
    assert set(responses.method) == set(manifest.clip_set.methods)
    t2 = pd.read_csv(out / "table2.csv")
    assert list(dict.fromkeys(t2.method)) == [*methods.paper_methods(), TOY]
    t3 = pd.read_csv(out / "table3.csv")
    per_measure = t3.groupby("measure").size()
    assert (per_measure == 6).all(), per_measure  # every pair of four methods
    assert "SideStep" in (out / "report.md").read_text()


def test_an_unregistered_reward_is_refused_with_the_known_names():
    from training.config import EnvConfig

    with pytest.raises(ValueError, match="reward must be one of fastapp, effdist, trajdist"):
        EnvConfig(reward=TOY)
    assert dataclasses.replace(EnvConfig(), reward="effdist").legibility_weight == 30.0
