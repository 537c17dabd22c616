"""Simulated participants through the real HTTP API of a live server, then the analysis."""

import json
import math

import numpy as np
import pandas as pd
from click.testing import CliRunner
from sqlalchemy import func, select

from app.db import session_factory
from app.models import LikertAnswer, Participant, SessionItem, Stroke
from legible.cli import main


def test_ten_bots_complete_the_study_and_analyze_reads_their_database(live, tmp_path):
    base, settings = live
    runner = CliRunner()
    # the simulation token from the server's key, as on the server's own machine
    r = runner.invoke(main, ["simulate", "--url", base, "--study", "t1", "--participants", "10",
                             "--clips", str(settings.clips_dir), "--observer", "bayes",
                             "--delay", "0.3", "--concurrency", "5"],
                      env={"LEGIBLE_SECRET_KEY": settings.secret_key})
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["participants"] == 10 and summary["views"] == 10 * 7
    with session_factory(settings.database_url)() as s:
        people = s.scalars(select(Participant)).all()
        assert len(people) == 10 and {p.status for p in people} == {"completed"}
        assert sorted(p.external_id for p in people) == [f"bot-{k:04d}" for k in range(10)]
        strokes = s.scalars(select(Stroke)).all()
        assert len(strokes) == summary["strokes"] > 0
        assert all(st.goal == st.client_goal for st in strokes)  # drawn around the named goal
        assert s.scalar(select(func.count()).select_from(LikertAnswer)) == 10 * 2 * 6
        slots = sorted(p.slot for p in people)
        assert slots.count(0) == slots.count(1) == 5  # the Latin square stays balanced
    out = tmp_path / "analysis"
    r = runner.invoke(main, ["analyze", "--db", settings.database_url, "--study", "t1",
                             "--clips", str(settings.clips_dir), "--out", str(out)])
    assert r.exit_code == 0, r.output
    t2 = pd.read_csv(out / "table2.csv")
    assert set(t2.method) == {"fastapp", "effdist"}
    assert (t2[t2.measure == "idle_time_s"].n > 0).all()
    again = runner.invoke(main, ["simulate", "--url", base, "--study", "nope", "--participants",
                                 "1", "--clips", str(settings.clips_dir), "--token", "x"])
    assert again.exit_code == 1 and "welcome page did not come (404)" in again.output
    # where this machine has no server key, the command says how to give the token
    lost = runner.invoke(main, ["simulate", "--url", base, "--study", "t1", "--participants",
                                "1", "--clips", str(settings.clips_dir)],
                         env={"LEGIBLE_SECRET_KEY": None, "LEGIBLE_DATA_DIR": str(tmp_path)})
    assert lost.exit_code == 1 and "pass --token" in lost.output


def test_simulate_says_when_the_server_is_unreachable(tmp_path, clips_root):
    r = CliRunner().invoke(main, ["simulate", "--url", "http://127.0.0.1:9", "--study", "t1",
                                  "--participants", "1", "--clips", str(clips_root),
                                  "--token", "x"])
    assert r.exit_code == 1 and "cannot talk to http://127.0.0.1:9" in r.output


def test_careless_dropping_out_and_shaky_bots_exercise_the_exclusions(live):
    """A mix of observers, shaky hands, careless bots and dropouts, through the real API."""
    import asyncio

    from study.bots import simulate
    from study.config import BotConfig, PersonNoise

    base, settings = live
    config = BotConfig(observers=("bayes", "nearest"), person=PersonNoise(motor_noise_px=12.0),
                       careless=0.5, dropout=0.5, seed=3)
    token = settings.simulation_token("t1")
    results = asyncio.run(simulate(base, "t1", 12, settings.clips_dir, config, token,
                                   concurrency=4))
    assert [r.observer for r in results] == ["bayes", "nearest"] * 6
    left = [r for r in results if not r.finished]
    assert 2 <= len(left) <= 10 and all(r.views < 7 for r in left)
    with session_factory(settings.database_url)() as s:
        people = {p.external_id: p for p in s.scalars(select(Participant))}
        assert {people[r.bot].status for r in left} == {"in_progress"}
        assert {people[r.bot].status for r in results if r.finished} == {"completed"}
        strokes = s.scalars(select(Stroke)).all()
        assert all(st.goal == st.client_goal for st in strokes)  # the page's resolution
        # a shaky hand: circles land off their ball, and some nearer another one
        off = [min(math.dist(np.mean(st.points, axis=0)[:2], g) for g in item.clip.goals_px)
               for st in strokes for item in [s.get(SessionItem, st.item_id)]]
        assert np.median(off) > 3.0
    # a rerun of the same bots resumes their sessions: the finished ones have nothing to do
    again = asyncio.run(simulate(base, "t1", 12, settings.clips_dir,
                                 BotConfig(observers=("bayes",), seed=3), token, concurrency=4))
    assert all(r.finished for r in again)
    done_before = {r.bot for r in results if r.finished}
    assert all(r.views == 0 for r in again if r.bot in done_before)
    with session_factory(settings.database_url)() as s:
        assert {p.status for p in s.scalars(select(Participant))} == {"completed"}


def test_bot_options_are_checked():
    import pytest

    from study.config import BotConfig

    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        BotConfig(careless=1.5)
    r = CliRunner().invoke(main, ["simulate", "--url", "http://127.0.0.1:9", "--study", "t1",
                                  "--clips", ".", "--observer", "bayes,psychic"])
    assert r.exit_code == 2 and "psychic: the observers are nearest, bayes, seq2seq" in r.output
