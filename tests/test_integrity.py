"""Study integrity and hardening (the findings of an attacker's and a flaky network's probe),
through HTTP on real SQLite and PostgreSQL: what a participant can learn, rewrite or break."""

from __future__ import annotations

import datetime as dt
import http.client
import os
import stat
import subprocess
import sys
import time
import uuid

import httpx
import numpy as np
import pytest
from click.testing import CliRunner
from server_fixtures import (
    PASSWORD,
    await_server,
    circle,
    client,
    complete_session,
    draw,
    free_port,
    login,
    past_practice,
    start,
    study_config,
    view_of,
)
from sqlalchemy import func, select, text, update

from app.config import Settings
from app.db import session_factory, upgrade
from app.models import (
    EnrolmentAttempt,
    LoginAttempt,
    Participant,
    SessionItem,
    Stroke,
    Study,
    StudyClip,
)
from app.services.accounts import create_user, hash_token
from app.services.streaming import RangeRefused, StreamPolicy, byte_range
from app.services.studies import StudyError, create_study
from app.statuses import ItemStatus
from legible.cli import main
from study.protocol import StudyConfig, plan_blocks


def with_settings(settings: Settings, **changes) -> Settings:
    return settings.model_copy(update=changes)


def backdate(settings, key: str, seconds: float) -> None:
    """Move a view's page time (and its video's first request, where there was one) into
    the past, as if the participant had watched that long."""
    with session_factory(settings.database_url)() as s:
        item = s.scalar(select(SessionItem).where(SessionItem.key == key))
        item.started_at = item.started_at - dt.timedelta(seconds=seconds)
        for moment in ("video_at", "playing_at"):
            if getattr(item, moment) is not None:
                setattr(item, moment, getattr(item, moment) - dt.timedelta(seconds=seconds))
        s.commit()


def stroke(view, points, **extra) -> dict:
    return {"uuid": str(uuid.uuid4()), "points": points,
            "display": [view["width"], view["height"]], **extra}


# -- ground truth: the video ----------------------------------------------------------------
def test_stream_allowance_follows_playback():
    policy = StreamPolicy(head_bytes=1000, lead_s=1.0)
    assert policy.allowance(100_000, 10.0, 0.0) == 1000 + 10_000  # head + 1 s of lead
    assert policy.allowance(100_000, 10.0, 4.0) == 1000 + 50_000
    assert policy.allowance(100_000, 10.0, 60.0) == 100_000
    assert policy.wait(5_000, 100_000, 10.0, 0.0) == 0.0
    # byte 51,000 (head + half the clip) is servable once 5 s less the 1 s lead have passed
    assert policy.wait(50_999, 100_000, 10.0, 0.0) == pytest.approx(4.0, abs=1e-3)
    assert policy.wait(50_999, 100_000, 10.0, 3.5) == pytest.approx(0.5, abs=1e-3)
    assert byte_range(None, 500) == (0, 499)
    assert byte_range("bytes=100-", 500) == (100, 499)
    assert byte_range("bytes=100-9999", 500) == (100, 499)
    for refused in ("bytes=-100", "bytes=0-1,5-9", "bytes=600-", "items=0-1", "bytes=9-3"):
        with pytest.raises(RangeRefused):
            byte_range(refused, 500)


def test_a_video_streams_only_while_its_view_is_current_and_no_faster_than_it_plays(
        settings, study_id):
    slow = with_settings(settings, video_head_bytes=1000, video_lead_s=0.5)
    c = client(slow)
    view = view_of(start(c).text)
    whole = c.get(view["video"])
    size = int(whole.headers["content-range"].rsplit("/", 1)[1])
    assert whole.status_code == 206 and len(whole.content) < size  # not the whole clip at t = 0
    assert c.get(view["video"], headers={"Range": "bytes=-3000"}).status_code == 416
    # bytes ahead of playback come when playback gets there, not before
    began = time.perf_counter()
    ahead = len(whole.content) + 2000
    r = c.get(view["video"], headers={"Range": f"bytes={ahead}-"})
    assert r.status_code == 206 and time.perf_counter() - began > 0.1
    assert r.headers["content-range"].startswith(f"bytes {ahead}-")
    assert r.headers["cache-control"] == "no-store"
    backdate(settings, view["key"], 60)
    assert len(c.get(view["video"], headers={"Range": "bytes=0-"}).content) == size
    assert draw(c, view, 0).status_code == 200
    assert c.post(f"/api/views/{view['key']}/complete").status_code == 200
    gone = c.get(view["video"])
    assert gone.status_code == 410 and "over" in gone.json()["detail"]
    # a later view's video is not served before its page: the first study clip's page plans
    # the session, and the clips after it wait, pending, for theirs
    current = view_of(c.get(view["next"]).text)
    with session_factory(settings.database_url)() as s:
        later = s.scalars(select(SessionItem.key).where(SessionItem.kind == "clip",
                                                        SessionItem.status == "pending")).all()
    assert later and current["key"] not in later
    assert all(c.get(f"/v/{key}").status_code == 404 for key in later)
    assert c.get(current["video"]).status_code == 206


def test_blinded_labels_are_drawn_at_random_per_study_and_stored(settings):
    drawn = {StudyConfig.model_validate({"name": "x", "clip_sets": ["main"],
                                         "methods": ["fastapp", "effdist", "trajdist"]}
                                        ).labels["fastapp"] for _ in range(40)}
    assert drawn == {"Robot A", "Robot B", "Robot C"}  # (chance of a miss: 3 x (2/3)^40)
    config = StudyConfig.model_validate({**study_config().model_dump(exclude={"labels"}),
                                         "name": "t2", "methods": ["fastapp", "effdist"]})
    with session_factory(settings.database_url)() as s:
        study = create_study(s, config, settings.clips_dir)
        s.commit()
        assert StudyConfig.model_validate(study.config).labels == config.labels
    with pytest.raises(ValueError, match="either labels"):
        StudyConfig.model_validate({"name": "x", "clip_sets": ["m"], "methods": ["a"],
                                    "labels": {"a": "Robot A"}})


# -- study design: no scene twice ---------------------------------------------------------------
def test_plan_blocks_never_repeats_a_scene_and_balances_pairs():
    clips = {m: [{"id": f"{m}-{c}-{k}", "category": c, "scenario": f"{c}{k}"}
                 for c in ("a", "b") for k in range(6)] for m in ("x", "y", "z")}
    shown: dict[str, int] = {}
    rng = np.random.default_rng(0)
    for _ in range(60):
        blocks = plan_blocks(clips, ["x", "y", "z"], 2, ["a", "b"], shown, rng)
        scenes = [cid.split("-", 1)[1] for block in blocks for cid in block]
        assert len(scenes) == 12 and len(set(scenes)) == 12
        for block in blocks:
            for cid in block:
                shown[cid] = shown.get(cid, 0) + 1
    # within two: later blocks choose among the scenes the earlier ones left
    assert len(shown) == 36 and max(shown.values()) - min(shown.values()) <= 2
    with pytest.raises(ValueError, match="scenes per category"):
        plan_blocks(clips, ["x", "y", "z"], 3, ["a", "b"], {}, rng)


def test_a_study_needing_more_scenes_than_the_clip_set_has_is_refused(settings):
    # two blocks of two clips per category need four scenes per category; the set has two
    # the refusal says what would work
    with session_factory(settings.database_url)() as s, \
            pytest.raises(StudyError, match="scenes per category.*clips_per_category = 1 works"):
        create_study(s, study_config(name="t3", clips_per_category=2), settings.clips_dir)
    with session_factory(settings.database_url)() as s, \
            pytest.raises(StudyError, match="has 2 same_side clips; each block needs 5 per "
                                            "category: with these clip sets, "
                                            "clips_per_category = 1 works"):
        create_study(s, study_config(name="t4", clips_per_category=5), settings.clips_dir)


# -- answers ------------------------------------------------------------------------------------
@pytest.fixture
def refusing_study(settings) -> str:
    with session_factory(settings.database_url)() as s:
        create_study(s, study_config(name="t1", fast_completion="refuse"), settings.clips_dir)
        s.commit()
    return "t1"


def test_a_view_completed_faster_than_its_clip_runs_is_refused_or_flagged(settings, refusing_study):
    """The time that counts is the server's since the video's first request: a page served
    long ago whose video was never asked for has not been watched."""
    c = client(settings)
    view = view_of(start(c, simulated=False).text)
    assert draw(c, view, 0).status_code == 200
    backdate(settings, view["key"], 30)  # the page, long ago; the video never requested
    r = c.post(f"/api/views/{view['key']}/complete")
    assert r.status_code == 409 and "watch the video" in r.json()["detail"]
    c.get(view["video"], headers={"Range": "bytes=0-99"})
    r = c.post(f"/api/views/{view['key']}/complete")
    assert r.status_code == 409 and "watch the video" in r.json()["detail"]
    backdate(settings, view["key"], 30)
    assert c.post(f"/api/views/{view['key']}/complete").status_code == 200
    with session_factory(settings.database_url)() as s:
        s.execute(update(Study).values(config=study_config(fast_completion="flag")
                                       .model_dump(mode="json")))
        s.commit()
    view = view_of(c.get(view["next"]).text)
    draw(c, view, 1)
    assert c.post(f"/api/views/{view['key']}/complete").status_code == 200
    with session_factory(settings.database_url)() as s:
        flags = dict(s.execute(select(SessionItem.key, SessionItem.too_fast)
                               .where(SessionItem.kind != "likert",
                                      SessionItem.status == "completed")).all())
    assert flags == {view["key"]: True, **{k: False for k in flags if k != view["key"]}}


def test_a_tap_is_not_a_guess(settings, study_id):
    c = client(settings)
    view = view_of(start(c).text)
    assert view["min_stroke_px"] == 12
    gx, gy = view["goals"][0]
    tap = stroke(view, [[gx, gy, 0.5, 1.7e12], [gx + 3, gy + 2, 0.6, 1.7e12 + 40]], client_goal=0)
    r = c.post(f"/api/views/{view['key']}/strokes", json=tap)
    assert r.status_code == 200 and r.json()["goal"] is None and r.json()["created"]
    assert c.post(f"/api/views/{view['key']}/complete").status_code == 409  # still no guess
    assert draw(c, view, 0).json()["goal"] == 0
    with session_factory(settings.database_url)() as s:
        assert s.scalar(select(func.count()).select_from(Stroke)) == 2  # the tap is kept


@pytest.mark.parametrize("change, expect", [
    ({"t": 9999.0}, "within the clip"),
    ({"order": "backwards"}, "forward in time"),
    ({"wall": -1e300}, "wall clock"),
    ({"client_goal": 50}, "goals"),
    ({"client_goal": 1.0}, "client_goal"),
    ({"as_string": True}, "points"),
    ({"uuid": "-" * 16}, "uuid"),
    ({"uuid": "0" * 32}, "uuid"),
    ({"client_time": "2026\x00"}, "client_time"),
    ({"extra": 1}, "extra"),
])
def test_implausible_strokes_are_refused(settings, study_id, change, expect):
    c = client(settings)
    view = view_of(start(c).text)
    gx, gy = view["goals"][0]
    points = circle(gx, gy)
    if "t" in change:
        points[-1][2] = change["t"]
    if change.get("order") == "backwards":
        points[5][2], points[-1][2] = 3.0, 0.1
    if "wall" in change:
        points[0][3] = change["wall"]
    if change.get("as_string"):
        points[0][0] = str(points[0][0])
    body = stroke(view, points)
    for key in ("client_goal", "uuid", "client_time", "extra"):
        if key in change:
            body[key] = change[key]
    r = c.post(f"/api/views/{view['key']}/strokes", json=body)
    assert r.status_code == 422 and expect in r.json()["detail"], r.text
    with session_factory(settings.database_url)() as s:
        assert s.scalar(select(func.count()).select_from(Stroke)) == 0


def test_one_uuid_in_two_cases_is_one_stroke_and_a_taken_uuid_says_nothing_of_its_owner(
        settings, study_id):
    c, other = client(settings), client(settings)
    view = view_of(start(c).text)
    theirs = view_of(start(other, pid="B").text)
    uid = str(uuid.uuid4())
    assert draw(c, view, 0, uid=uid.upper()).json()["created"] is True
    again = draw(c, view, 0, uid=uid)
    assert again.status_code == 200 and again.json()["created"] is False
    with session_factory(settings.database_url)() as s:
        assert s.scalars(select(Stroke.uuid)).all() == [uid]
    taken = draw(other, theirs, 0, uid=uid)
    assert taken.status_code == 409 and "taken" in taken.json()["detail"]
    assert "another view" not in taken.text


# -- denial of service --------------------------------------------------------------------------
def test_request_bodies_are_capped_before_they_are_read(settings, study_id):
    small = with_settings(settings, max_stroke_bytes=20_000, max_form_bytes=2_000)
    c = client(small)
    view = view_of(start(c).text)
    url = f"/api/views/{view['key']}/strokes"
    big = {"uuid": str(uuid.uuid4()), "display": [100, 100],
           "points": [[1.0, 2.0, 0.5, 1.7e12]] * 2000}
    r = c.post(url, json=big)
    assert r.status_code == 413 and "too large" in r.json()["detail"]

    def chunks():  # no Content-Length: refused once the limit is passed
        yield b'{"uuid": "' + b"0" * 30_000

    r = c.post(url, content=chunks(), headers={"Content-Type": "application/json"})
    assert r.status_code == 413
    # without a cookie the same (the size is checked before anything else)
    assert client(small).post(url, json=big).status_code == 413
    form = c.post("/s/t1/likert", data={"key": "k", "q1": "x" * 5000})
    assert form.status_code == 413 and "too large" in form.text
    upload = c.post("/s/t1/consent", files={"decision": ("a.txt", b"agree")})
    assert upload.status_code == 415
    assert c.get("/api/health").json() == {"ok": True}
    with session_factory(settings.database_url)() as s:
        assert s.scalar(select(func.count()).select_from(Stroke)) == 0


def test_enrolments_are_limited_per_address_and_rows_go_to_those_who_reach_a_clip(
        settings, study_id):
    limited = with_settings(settings, enrol_max_per_client=3)
    people = [client(limited) for _ in range(4)]
    for k, c in enumerate(people[:3]):
        r = c.post("/s/t1/consent", data={"decision": "agree", "PROLIFIC_PID": f"F{k}"})
        assert "About you" in r.text
    r = people[3].post("/s/t1/consent", data={"decision": "agree", "PROLIFIC_PID": "F3"})
    assert r.status_code == 429 and "try again in a few minutes" in r.text
    with session_factory(settings.database_url)() as s:
        assert s.scalar(select(func.count()).select_from(Participant)) == 3
        assert s.scalars(select(Participant.slot)).all() == [None] * 3  # nobody at a clip yet
        clients = s.scalars(select(EnrolmentAttempt.client)).all()
        assert len(clients) == 3 and "testclient" not in clients  # only an HMAC is stored
    c = client(settings)
    past_practice(c, start(c, pid="G1"))
    with session_factory(settings.database_url)() as s:
        assert s.scalar(select(Participant.slot).where(Participant.external_id == "g1")) in (0, 1)



def test_failed_logins_slow_one_address_down_without_locking_the_account(settings, study_id):
    from fastapi.testclient import TestClient

    from app.main import create_app

    with session_factory(settings.database_url)() as s:
        create_user(s, "alice", PASSWORD)
    app = create_app(settings)
    guesser = TestClient(app, follow_redirects=True, client=("203.0.113.9", 4000))
    for _ in range(5):
        assert login(guesser, password="wrong password!").status_code == 401
    r = login(guesser)
    assert r.status_code == 429 and "try again in 1 s" in r.text
    # the researcher elsewhere is not locked out
    researcher = TestClient(app, follow_redirects=True, client=("198.51.100.7", 4000))
    assert login(researcher).status_code == 200
    time.sleep(1.1)  # the wait after one failure over the limit is 1 s
    assert login(guesser, password="wrong again!!").status_code == 401
    assert "try again in 2 s" in login(guesser).text  # and it doubles
    r = CliRunner().invoke(main, ["admin", "unlock", "alice", "--db", settings.database_url])
    assert r.exit_code == 0 and "6 failed login(s)" in r.output
    assert login(guesser).status_code == 200
    for _ in range(6):
        login(guesser, password="wrong password!")
    reset = CliRunner().invoke(main, ["admin", "reset-password", "alice", "--password-stdin",
                                      "--db", settings.database_url], input=PASSWORD + "\n")
    assert reset.exit_code == 0
    assert login(guesser).status_code == 200  # a new password clears the failures too


def test_the_server_trusts_no_forwarded_header_and_logs_no_recruitment_id(settings, study_id,
                                                                          tmp_path):
    with session_factory(settings.database_url)() as s:
        create_user(s, "alice", PASSWORD)
    port = free_port()
    env = {**os.environ, "LEGIBLE_DATABASE_URL": settings.database_url,
           "LEGIBLE_CLIPS_DIR": str(settings.clips_dir), "LEGIBLE_DATA_DIR": str(tmp_path),
           "LEGIBLE_SECRET_KEY": "test"}
    log = tmp_path / "server.log"
    with log.open("w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "legible.cli", "serve", "--port", str(port)],
                                env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        await_server(proc, port)
        base = f"http://127.0.0.1:{port}"
        with httpx.Client(base_url=base, headers={"X-Forwarded-For": "192.0.2.55"}) as c:
            assert c.get("/s/t1", params={"PROLIFIC_PID": "SECRET-PID-77"}).status_code == 200
            assert login(c, password="wrong password!").status_code == 401
    finally:
        proc.terminate()
        proc.wait(10)
    with session_factory(settings.database_url)() as s:
        # the connection's address, not the forwarded one, and stored only as its HMAC
        from app.services.participants import client_key

        assert s.scalars(select(LoginAttempt.client)).all() == [client_key("test", "127.0.0.1")]
    written = log.read_text()
    assert "GET /s/t1 " in written and "SECRET-PID-77" not in written


# -- errors and small leaks -----------------------------------------------------------------------
def test_bad_identifiers_get_a_4xx_with_a_message(settings, study_id):
    c = client(settings)
    long_pid = "P" * 150
    r = c.get("/s/t1", params={"PROLIFIC_PID": long_pid})
    assert r.status_code == 400 and "not a valid ID" in r.text
    r = c.post("/s/t1/consent", data={"decision": "agree", "PROLIFIC_PID": long_pid})
    assert r.status_code == 400
    assert c.get("/s/t1%00x").status_code == 400
    assert c.get("/s/t1", params={"STUDY_ID": "a\x00b"}).status_code == 400
    assert c.post("/s/t1/consent", data={"decision": "agree", "PROLIFIC_PID": "a\x00"}
                  ).status_code == 400
    assert c.post("/admin/login", data={"csrf": "x", "username": "a\x00", "password": "p"}
                  ).status_code == 400
    with session_factory(settings.database_url)() as s:
        assert s.scalar(select(func.count()).select_from(Participant)) == 0


def test_a_500_page_has_the_security_headers_and_keeps_the_connection(settings, study_id,
                                                                       tmp_path):
    from server_fixtures import start_server

    if not settings.database_url.startswith("sqlite"):
        pytest.skip("breaks the database on purpose: SQLite is enough")
    port = free_port()
    proc = start_server(settings, port)
    try:
        with session_factory(settings.database_url)() as s:
            s.execute(text("DROP TABLE declines"))
            s.commit()
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        conn.request("POST", "/s/t1/consent", body="decision=decline",
                     headers={"Content-Type": "application/x-www-form-urlencoded"})
        r = conn.getresponse()
        body = r.read().decode()
        assert r.status == 500 and "answers so far are saved" in body and "Traceback" not in body
        assert r.getheader("X-Content-Type-Options") == "nosniff"
        assert "frame-ancestors" in r.getheader("Content-Security-Policy")
        assert r.getheader("Connection") != "close"
        conn.request("GET", "/api/health")  # the same connection still answers
        assert conn.getresponse().status == 200
        conn.close()
    finally:
        proc.terminate()
        proc.wait(10)


def test_participant_tokens_are_stored_hashed_and_the_database_file_is_private(settings,
                                                                                study_id):
    c = client(settings)
    start(c, pid="PID9")
    cookie = c.cookies.get("legible_t1")
    with session_factory(settings.database_url)() as s:
        p = s.scalar(select(Participant))
        salt, token = cookie.split(".")
        assert salt == p.token_salt and p.token_hash == hash_token(token)
        assert token not in str(p.__dict__)
        if settings.database_url.startswith("sqlite"):
            assert s.execute(text("PRAGMA synchronous")).scalar() == 2  # FULL
    # the same person in a new browser (every recruitment parameter and the secret
    # matching) is resumed
    fresh = client(settings)
    r = fresh.get("/s/t1", params={"PROLIFIC_PID": "PID9", "STUDY_ID": "S1",
                                   "SESSION_ID": "PID9-s"})
    assert 'id="view-data"' in r.text and fresh.cookies.get("legible_t1") == cookie
    if settings.database_url.startswith("sqlite"):
        path = settings.database_url.removeprefix("sqlite:///")
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o600


def test_a_new_sqlite_database_is_created_private(tmp_path):
    url = f"sqlite:///{tmp_path / 'fresh' / 'study.db'}"
    upgrade(url)
    assert stat.S_IMODE(os.stat(tmp_path / "fresh" / "study.db").st_mode) == 0o600


def test_tokens_of_views_after_completion_do_not_take_strokes(settings, study_id):
    """A completed view is final; the stroke path and the video path both say so."""
    c = client(settings)
    view = view_of(start(c).text)
    draw(c, view, 0)
    assert c.post(f"/api/views/{view['key']}/complete").status_code == 200
    late = draw(c, view, 1)
    assert late.status_code == 409 and "finished" in late.json()["detail"]
    with session_factory(settings.database_url)() as s:
        item = s.scalar(select(SessionItem).where(SessionItem.key == view["key"]))
        assert item.status == ItemStatus.COMPLETED


def test_the_welcome_page_takes_its_texts_and_duration_from_the_study(settings):
    from study.protocol import estimated_minutes

    # 90 s of pages + 46 clips of 6 s + 4 s each + 3 questionnaires of 30 s: 10.7 min -> 11
    assert estimated_minutes(46, 3, 6.0) == 11
    assert estimated_minutes(1, 1, 5.0) == 3
    with session_factory(settings.database_url)() as s:
        create_study(s, study_config(name="t1"), settings.clips_dir)
        create_study(s, study_config(name="t4", duration_minutes=25, contact="ada@example.org",
                                     withdrawal_text="Stop whenever you like."),
                     settings.clips_dir)
        s.commit()
        mean = s.scalar(select(func.avg(StudyClip.video_s)).where(~StudyClip.practice))
    c = client(settings)
    page = c.get("/s/t1").text
    expected = estimated_minutes(1 + 2 * 3, 2, mean)
    assert f"It takes about {expected} minutes" in page and "You may stop at any time" in page
    page = c.get("/s/t4").text
    assert "about 25 minutes" in page and "ada@example.org" in page
    assert "Stop whenever you like." in page
    # once five people have completed it, the median of their sessions is announced; bots
    # and pilots do not count (the sessions are a bot's, stored then as a person's, a pilot's
    # or left a bot's, each of a set duration)
    sessions = [("person", 200), ("person", 250), ("pilot", 3000), ("person", 250),
                ("bot", 3000), ("person", 610), ("person", 900)]
    for k, (who, seconds) in enumerate(sessions):
        assert f"It takes about {expected} minutes" in c.get("/s/t1").text
        complete_session(client(settings), f"SESSION{k}")
        with session_factory(settings.database_url)() as s:
            done = s.scalar(select(Participant).where(Participant.external_id == f"session{k}"))
            done.simulated, done.pilot = who == "bot", who == "pilot"
            done.created_at = done.completed_at - dt.timedelta(seconds=seconds)
            s.commit()
    assert "It takes about 5 minutes" in c.get("/s/t1").text  # the people's median: 250 s
