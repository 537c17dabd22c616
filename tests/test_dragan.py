"""The `dragan` method (training/trajopt.py, training/dragan.py): Dragan & Srinivasa's
legible trajectory optimisation, checked where the answer is known (a symmetric 2-D toy, a
hand-worked legibility), then on the real scene: the planned path inside the arm's limits,
the trust region, and a four-method study with it on the live server."""

import math

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from server_fixtures import SMALL_RENDER, bot_study

from contracts import methods
from contracts.goal_inference import goal_posterior, legibility_score, squared_velocity_cost
from legible.cli import main
from training.config import DraganConfig, EnvConfig
from training.dragan import DraganController, dragan_source
from training.recording import record
from training.scenarios import scenario
from training.trajopt import motion_legibility, optimise

# a 2-D toy: start at the origin, the true goal ahead and to the right, the other mirrored
GOALS = np.array([[0.2, 1.0], [-0.2, 1.0]])
TIMES = np.linspace(0.0, 4.0, 41)
STRAIGHT = (TIMES / TIMES[-1])[:, None] * GOALS[0]  # constant speed: C's minimiser


def test_with_kappa_zero_the_straight_line_stays_straight():
    bend = optimise(STRAIGHT, TIMES, GOALS, 0, kappa=0.0, beta=10.0)
    np.testing.assert_allclose(bend.points, STRAIGHT, atol=1e-4)
    assert bend.cost_ratio <= 1.0 + 1e-6


def test_the_path_bends_away_from_the_other_goal_more_as_kappa_grows():
    previous = motion_legibility(STRAIGHT, TIMES, GOALS, 0, 10.0)
    for kappa in (0.1, 0.3, 1.0):
        bend = optimise(STRAIGHT, TIMES, GOALS, 0, kappa=kappa, beta=10.0)
        middle = bend.points[20]
        assert middle[0] > STRAIGHT[20, 0] + 0.05  # to the right: away from the other goal
        assert bend.cost_ratio <= 1.0 + kappa + 1e-6  # the trust region
        assert bend.legibility > previous  # more room, more legible
        np.testing.assert_allclose(bend.points[[0, -1]], STRAIGHT[[0, -1]], atol=1e-12)
        previous = bend.legibility
    # by symmetry, the other goal's bend is this one mirrored
    mirrored = optimise(STRAIGHT * [-1, 1], TIMES, GOALS, 1, kappa=0.3, beta=10.0)
    again = optimise(STRAIGHT, TIMES, GOALS, 0, kappa=0.3, beta=10.0)
    np.testing.assert_allclose(mirrored.points * [-1, 1], again.points, atol=2e-3)


def test_legibility_on_a_hand_worked_motion():
    """Goals at x = ±1, a motion along +x through (0.5, 0) to (1, 0) at t = 0, 1, 2, β = 1:
    the posteriors are ½, σ(1) and σ(2) (the other goal's logit is 1 and 2 lower), and
    L = ∫ p f / ∫ f with f = T − t = 2, 1, 0 by the trapezoidal rule: (1 + 2σ(1)) / 4."""
    points = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]])
    goals = np.array([[1.0, 0.0], [-1.0, 0.0]])
    sigma = lambda x: 1 / (1 + math.exp(-x))  # noqa: E731
    p = goal_posterior(points, goals, beta=1.0)[:, 0]
    np.testing.assert_allclose(p, [0.5, sigma(1), sigma(2)], rtol=1e-12)
    times = np.array([0.0, 1.0, 2.0])
    assert legibility_score(p, times) == pytest.approx((1 + 2 * sigma(1)) / 4, rel=1e-12)
    # C in normalised time: two steps of 0.5 over Δτ = ½ each
    assert squared_velocity_cost(points, times / 2) == pytest.approx(1.0)


def test_the_planned_path_fits_the_limits_and_the_arm_executes_it():
    env = EnvConfig()
    config = DraganConfig()
    controller = DraganController(config)
    scenes = [scenario(11, c, i, env) for c in ("same_side", "different_side", "middle")
              for i in range(3)]
    episodes = record(scenes, controller, env)
    baseline = record(scenes, controller.base, env)
    dt = env.physics.control_period
    lim = env.limits
    v_max = config.scripted.speed_fraction * lim.max_velocity * lim.command_fraction
    a_max = config.scripted.accel_fraction * lim.max_acceleration * lim.command_fraction
    kept = 0
    for i, sc in enumerate(scenes):
        path = controller._paths[i][1] if controller._paths[i][0] is sc else None
        plan = controller.plans[sc.key()]
        kept += plan.bend_kept > 0
        assert plan.cost_ratio <= (1 + config.kappa) * 1.05  # the trust region, give or take the fit
        if path is not None:
            velocity = np.diff(path, axis=0) / dt
            assert np.abs(velocity).max() <= v_max * 1.01
            assert np.abs(np.diff(velocity, axis=0) / dt).max() <= a_max * 1.05
    # the executed joint motion obeys the limiter (what every method's commands pass)
    for e in episodes:
        assert np.abs(np.diff(e.qpos, axis=0) / dt).max() <= lim.max_velocity * 1.01
    assert kept >= 6  # most bends survive the collision and joint-limit checks
    assert sum(e.outcome == "success" for e in episodes) >= 8
    assert all(e.outcome != "collision" for e in episodes)

    from study.analysis.legibility import episode_track
    from study.analysis.legibility import motion_legibility as measured

    legible = np.mean([measured(episode_track(e, "dragan", dt)) for e in episodes])
    scripted = np.mean([measured(episode_track(e, "scripted", dt)) for e in baseline])
    assert legible > scripted + 0.03  # the executed motion is more legible than the reach


def test_the_planners_settings_are_its_identity_and_a_typo_is_refused():
    assert dragan_source().identity != dragan_source(kappa=0.25).identity
    assert dragan_source().identity == dragan_source(kappa=DraganConfig.kappa).identity
    assert "dragan" in methods.planner_methods() and "dragan" not in methods.default_methods()
    r = CliRunner().invoke(main, ["evaluate", "--controller", "dragan:kapa=1", "--episodes", "2"])
    assert r.exit_code == 2 and "unknown dragan setting kapa; known: kappa" in r.output
    r = CliRunner().invoke(main, ["sweep", "--out", "x", "--methods", "fastapp,dragan"])
    assert r.exit_code == 2 and "unknown: dragan" in r.output  # a planner is not trained


def test_a_four_method_study_with_the_planner(tmp_path):
    """The paper's three and `dragan`: rendered, a study whose definition names four
    methods (a Latin square over four blocks), bots on the live server, the export,
    Table II with four rows, Table III over six pairs with Holm, the power planner and the
    dashboard's results; no code knows the study has four."""
    from app.db import session_factory
    from legible.policies import BUNDLED, policy_sources
    from training.clips import build_clip_set, build_practice_set

    four = (*methods.paper_methods(), "dragan")
    clips = tmp_path / "clips"
    manifest = build_clip_set(policy_sources(BUNDLED, four), "four", clips, per_category=4,
                              seed=0, render=SMALL_RENDER, workers=2)
    assert manifest.clip_set.methods == list(four)
    build_practice_set(clips, seed=1000, render=SMALL_RENDER)
    url, config, export, out = bot_study(tmp_path, clips, "four", list(four), bots=4, seed=5)
    t2 = pd.read_csv(out / "table2.csv")
    assert list(dict.fromkeys(t2.method)) == list(four)
    t3 = pd.read_csv(out / "table3.csv")
    assert (t3.groupby("measure").size() == 6).all()
    for _, group in t3.groupby("measure"):  # Holm over the six pairs: never below the raw p
        assert (group.p_holm.dropna() >= group.p.dropna() - 1e-12).all()
    assert "Dragan" in (out / "report.md").read_text()
    r = CliRunner().invoke(main, ["power", "--responses", str(export / "responses.csv"),
                                  "--likert", str(export / "likert.csv"), "--simulations",
                                  "20", "--out", str(tmp_path / "power.csv")])
    assert r.exit_code == 0, r.output
    power = pd.read_csv(tmp_path / "power.csv")
    pairs = set(zip(power.method_a, power.method_b, strict=True))
    assert len(pairs) == 6 and any("dragan" in pair for pair in pairs)

    # the dashboard's live results and its "you need N more", from the same services
    from app.services.exports import study_named
    from app.services.live_results import live_results, power_now

    with session_factory(url)() as session:
        analysis = live_results(session, study_named(session, "four"), clips)
        assert list(analysis.methods) == list(four)
        needed = power_now(analysis, config)
    assert len(set(zip(needed.method_a, needed.method_b, strict=True))) == 6


def test_legible_render_takes_the_planner_by_name(tmp_path):
    r = CliRunner().invoke(main, ["render", "--methods", "fastapp,dragan", "--controller",
                                  "gentle=dragan:kappa=0.25", "--set", "s", "--per-category",
                                  "1", "--seed", "3", "--width", "160", "--height", "120",
                                  "--antialias", "0", "--workers", "1", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    from contracts.manifest import Manifest

    manifest = Manifest.read(Manifest.path(tmp_path / "s"))
    assert manifest.clip_set.methods == ["fastapp", "dragan", "gentle"]
    ids = {c.method: c.id for c in manifest.clips if c.category == "middle"}
    assert len(set(ids.values())) == 3  # κ is in the clip's identity
