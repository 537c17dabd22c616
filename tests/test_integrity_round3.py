"""Study integrity: no completion without watching, no forged time or idle
time, no takeover by recruitment ID, no 500 under races (SQLite and PostgreSQL), no
formula in an export, no store a client can grow. Each attack of the probe that found them
is replayed here and shown refused, or flagged and left out of the analysis."""

from __future__ import annotations

import datetime as dt
import io
import threading
import uuid
import zipfile
from concurrent.futures import ThreadPoolExecutor

import httpx
import pandas as pd
import pytest
from server_fixtures import (
    PASSWORD,
    circle,
    client,
    draw,
    free_port,
    login,
    past_practice,
    start,
    start_server,
    view_of,
)
from sqlalchemy import func, select

from app.db import session_factory
from app.models import (
    AuditEntry,
    LikertAnswer,
    LoginAttempt,
    Participant,
    SessionItem,
    Stroke,
    Study,
)
from app.services.accounts import create_user
from app.services.clock import ClockFlag, clock_check
from app.services.exports import Exporter
from study.analysis.report import counted_likert
from study.bots import page_json

WALL = 1_700_000_000_000


def _config(settings, study_id: int, **fields) -> None:
    with session_factory(settings.database_url)() as s:
        study = s.get_one(Study, study_id)
        study.config = {**study.config, **fields}
        s.commit()


def _rewind(settings, key: str, seconds: float) -> None:
    """As if the view's page, its video's first request and its playback's start were
    `seconds` ago."""
    with session_factory(settings.database_url)() as s:
        item = s.scalar(select(SessionItem).where(SessionItem.key == key))
        item.started_at -= dt.timedelta(seconds=seconds)
        for moment in ("video_at", "playing_at"):
            if getattr(item, moment) is not None:
                setattr(item, moment, getattr(item, moment) - dt.timedelta(seconds=seconds))
        s.commit()


def _points(times: list[float], wall_ms: list[float], x: float = 50.0) -> list[list[float]]:
    return [[x + 10 * k, 40.0 + (k % 2) * 20, t, w]
            for k, (t, w) in enumerate(zip(times, wall_ms))]


# -- the clock, by numbers ------------------------------------------------------------------
def test_clock_check_by_numbers():
    clip = 8.0
    ok = _points([2.0, 2.5, 3.0], [WALL, WALL + 500, WALL + 1000])
    assert clock_check(ok, clip, elapsed_s=3.2, tolerance_s=1.0) == (None, pytest.approx(0.2))
    # the probe's back-dated guess: sent after the clip ended, claiming 0.60 s
    late = _points([0.4, 0.5, 0.6], [WALL, WALL + 100, WALL + 200])
    assert clock_check(late, clip, 12.0, 1.0) == (ClockFlag.BACKDATED, pytest.approx(7.4))
    # drawn after the video ended: its time stands at the end, which is no back-dating
    after = _points([8.0, 8.0, 8.0], [WALL, WALL + 400, WALL + 800])
    assert clock_check(after, clip, 11.0, 1.0)[0] is None
    # a time the video had not reached
    ahead = _points([2.0, 4.0, 5.5], [WALL, WALL + 2000, WALL + 3500])
    assert clock_check(ahead, clip, 3.0, 1.0)[0] == ClockFlag.AHEAD
    # a first point dated early (idle time): 2 s of video in 0.1 s of drawing
    early = _points([1.0, 2.9, 3.0], [WALL, WALL + 50, WALL + 100])
    assert clock_check(early, clip, 3.1, 1.0)[0] == ClockFlag.SPAN
    # the video's time standing still mid-clip while the hand drew for 3 s
    still = _points([3.0, 3.0, 3.0], [WALL, WALL + 1500, WALL + 3000])
    assert clock_check(still, clip, 3.1, 1.0)[0] == ClockFlag.SPAN
    assert clock_check(ok, clip, None, 1.0) == (ClockFlag.UNPLAYED, None)


# -- completion without watching ------------------------------------------------------------
def test_a_script_reloading_the_step_reaches_no_completion_code(settings, study_id):
    """The probe's script: reload /step until the end page. Now a reload changes nothing,
    the page's own replay ends the session after the allowed interruptions, and the end
    page it gets has no completion code; submissions.csv says why."""
    _config(settings, study_id, max_interruptions=2, interrupted_code="ENDED-7")
    c = client(settings)
    page = past_practice(c, start(c, "SKIPPER", simulated=False))
    view = view_of(page.text)
    pages = [page_json(c.get("/s/t1/step").text)["page-data"] for _ in range(20)]
    assert {p["page"] for p in pages} == {"replay"} and {p["key"] for p in pages} == {view["key"]}
    for showing in range(3):
        r = c.post("/s/t1/replay", data={"key": view["key"], "showing": str(showing)})
    assert "DONE-42" not in r.text and "ENDED-7" in r.text
    with session_factory(settings.database_url)() as s:
        study = s.get_one(Study, study_id)
        rows = "".join(Exporter(s, study, settings.clips_dir).submissions())
        assert "skipper" in rows and ",interrupted" in rows
        p = s.scalar(select(Participant))
        assert p.status != "completed" and p.completed_at is None
        assert s.scalar(select(func.count(LikertAnswer.id))) == 0


def test_a_completion_needs_the_video_played_by_the_servers_clock(settings, study_id):
    _config(settings, study_id, fast_completion="refuse")
    c = client(settings)
    view = view_of(past_practice(c, _watched_practice(c, settings)).text)
    draw(c, view, 0)
    _rewind(settings, view["key"], 60)  # the page long ago, its video never asked for
    refused = c.post(f"/api/views/{view['key']}/complete")
    assert refused.status_code == 409 and "watch the video" in refused.json()["detail"]
    c.get(view["video"], headers={"Range": "bytes=0-99"})
    assert c.post(f"/api/views/{view['key']}/complete").status_code == 409
    _rewind(settings, view["key"], 60)
    assert c.post(f"/api/views/{view['key']}/complete").status_code == 200


def _watched_practice(c, settings):
    """A person's session at its practice clip, with the practice's video played (so that
    `past_practice` can complete it under the server's clock)."""
    page = start(c, f"P-{uuid.uuid4().hex[:6]}", simulated=False)
    view = view_of(page.text)
    c.get(view["video"], headers={"Range": "bytes=0-99"})
    _rewind(settings, view["key"], 60)
    return page


def test_a_block_with_an_unwatched_clip_leaves_its_questionnaire_out():
    responses = pd.DataFrame({
        "participant": ["P1", "P1", "P2", "P2", "P3"],
        "method": ["fastapp", "effdist", "fastapp", "effdist", "fastapp"],
        "exclusion_reason": [None, "unwatched", "interrupted", "replayed", "failed_attention"]})
    likert = pd.DataFrame({"participant": ["P1", "P1", "P2", "P2", "P3"],
                           "method": ["fastapp", "effdist", "fastapp", "effdist", "fastapp"],
                           "item": 1, "scale": "legibility", "value": 4})
    kept = counted_likert(responses, likert)
    # a replayed clip was watched (twice): its block counts; failed attention: nothing does
    assert list(zip(kept.participant, kept.method)) == [("P1", "fastapp"), ("P2", "effdist")]


# -- time from the server ---------------------------------------------------------------------
def test_forged_times_are_refused_or_flagged_and_left_out_of_the_analysis(settings, study_id):
    """The probe's three forgeries, by a person's session (not simulated): a guess sent
    after the clip ended claiming video time 0.60 s; a first point at video time -1.0 s; a
    stroke whose video time runs ahead of its wall clock. The first and last are kept and
    flagged, the negative time refused; the views they were drawn on are left out."""
    _config(settings, study_id, fast_completion="flag")
    c = client(settings)
    page = past_practice(c, _watched_practice(c, settings))
    views = []
    for forge in ("late", "negative", "span"):
        view = view_of(page.text)
        views.append(view)
        c.get(view["video"], headers={"Range": "bytes=0-99"})
        gx, gy = view["goals"][0]
        if forge == "late":
            _rewind(settings, view["key"], 30)  # the clip is long over
            points = circle(gx, gy, t0=0.45, t1=0.60)
        elif forge == "negative":
            points = circle(gx, gy, t0=-1.0, t1=0.3)
        else:
            # 2.5 s of video drawn in 16 ms of the participant's clock
            points = circle(gx, gy, t0=0.0, t1=2.5)
            _rewind(settings, view["key"], 2.5)
        r = c.post(f"/api/views/{view['key']}/strokes", json={
            "uuid": str(uuid.uuid4()), "points": points,
            "display": [view["width"], view["height"]], "client_goal": 0})
        if forge == "negative":
            assert r.status_code == 422 and "0 to" in r.json()["detail"]
            draw(c, view, 0, t0=0.1, t1=0.2)  # a stroke that fits comes after it
        else:
            assert r.status_code == 200
        _rewind(settings, view["key"], 30)
        assert c.post(f"/api/views/{view['key']}/complete").status_code == 200
        page = c.get(view["next"])
    with session_factory(settings.database_url)() as s:
        clocks = {k: sorted(str(st.clock) for st in s.scalars(
            select(Stroke).join(SessionItem).where(SessionItem.key == v["key"])))
            for k, v in zip(("late", "negative", "span"), views)}
        exporter = Exporter(s, s.get_one(Study, study_id), settings.clips_dir)
        responses = exporter.frame("responses")
    assert clocks["late"] == ["backdated"] and clocks["span"] == ["span"]
    assert clocks["negative"] == ["None"]  # only the stroke that fits was stored
    reasons = list(responses.exclusion_reason[:3])
    assert reasons[0] == "backdated" and reasons[2] == "backdated"
    assert pd.isna(reasons[1]) or reasons[1] == "incorrect"  # an answer, whatever its guess
    assert not responses.effective[0] and not responses.effective[2]


def test_the_clock_starts_when_the_video_plays_within_the_startup_window(settings, study_id):
    """A browser buffers before it plays (Chromium: about 2.4 s after the first request):
    the page's report of the start sets the clock, held within clock_startup_s of the
    first request. So a stroke drawn 0.5 s into playback that began 3 s after the first
    request fits; without the report the same stroke is backdated; and a report sent
    20 s late dates the start no later than the window allows. A report before the video
    was asked for, or a second one, changes nothing."""
    c = client(settings)
    page = past_practice(c, _watched_practice(c, settings))
    flags, starts = [], []
    for report in ("prompt", "none", "late"):
        view = view_of(page.text)
        c.post(f"/api/views/{view['key']}/playing")  # nothing requested yet: ignored
        c.get(view["video"], headers={"Range": "bytes=0-99"})
        _rewind(settings, view["key"], {"prompt": 3.0, "none": 3.0, "late": 20.0}[report])
        if report != "none":
            for _ in range(2):  # the second report is the first one's
                assert c.post(f"/api/views/{view['key']}/playing").status_code == 200
            if report == "prompt":
                _rewind(settings, view["key"], 0.5)  # the stroke comes 0.5 s into playback
        flags.append(_clock_of(settings, draw(c, view, 0, t0=0.2, t1=0.5)))
        with session_factory(settings.database_url)() as s:
            item = s.scalar(select(SessionItem).where(SessionItem.key == view["key"]))
            starts.append(None if item.playing_at is None else
                          (item.playing_at - item.video_at).total_seconds())
        _rewind(settings, view["key"], 60)
        assert c.post(f"/api/views/{view['key']}/complete").status_code == 200
        page = c.get(view["next"])
    assert flags == [None, "backdated", "backdated"]
    assert starts[0] == pytest.approx(3.0, abs=0.5) and starts[1] is None
    assert starts[2] == pytest.approx(4.0, abs=0.01)  # the window's end, not the report's


def _clock_of(settings, response) -> str | None:
    assert response.status_code == 200
    with session_factory(settings.database_url)() as s:
        return s.scalar(select(Stroke.clock).where(Stroke.uuid == response.json()["uuid"]))


# -- takeover by recruitment ID ---------------------------------------------------------------
def test_a_session_cookie_expires_and_never_opens_a_closed_study(settings, study_id):
    c = client(settings)
    view = view_of(start(c, "EXPIRES").text)
    assert c.get("/s/t1/step").status_code == 200
    with session_factory(settings.database_url)() as s:
        p = s.scalar(select(Participant))
        p.created_at -= dt.timedelta(hours=25)  # the default session_hours: 24
        s.commit()
    r = c.get("/s/t1/step")
    assert r.status_code == 410 and "session is over" in r.text
    assert draw(c, view, 0).status_code == 410
    with session_factory(settings.database_url)() as s:
        s.scalar(select(Participant)).created_at += dt.timedelta(hours=25)
        s.get_one(Study, study_id).status = "closed"
        s.commit()
    assert c.get("/s/t1/step").status_code == 410


def test_a_step_page_asked_for_from_another_site_changes_nothing(settings, study_id):
    """What a foreign link can make a browser do (a GET with the Lax cookie) no longer cuts
    a clip off or moves the session on: only the page's own POST replays."""
    c = client(settings)
    view = view_of(past_practice(c, start(c, "LINKED")).text)
    for _ in range(5):
        c.get("/s/t1/step", headers={"Sec-Fetch-Site": "cross-site"})
    with session_factory(settings.database_url)() as s:
        item = s.scalar(select(SessionItem).where(SessionItem.key == view["key"]))
        assert (item.status, item.replays) == ("started", 0)


# -- races -------------------------------------------------------------------------------------
@pytest.fixture
def live_server(settings, study_id):
    port = free_port()
    proc = start_server(settings, port)
    yield f"http://127.0.0.1:{port}"
    proc.terminate()
    proc.wait(20)


def _watched(c, settings, view: dict) -> None:
    """Play a view's video, guess, and let a minute pass on the server's clock."""
    c.get(view["video"], headers={"Range": "bytes=0-99"})
    draw(c, view, 0)
    _rewind(settings, view["key"], 60)


def _together(n: int, call) -> list[httpx.Response]:
    """`call(k)` for k = 0..n-1, from n threads released at once."""
    gate = threading.Barrier(n)

    def one(k: int):
        gate.wait()
        return call(k)

    with ThreadPoolExecutor(n) as pool:
        return list(pool.map(one, range(n)))


def test_every_race_answers_the_first_answer_or_409_never_500(live_server, settings):
    """The probe's races, each with concurrent requests of one participant: GET /step right
    after the practice (which plans the blocks), demographics, a questionnaire, and
    strokes against the completion of their view. None is a 500; one answer is kept; no
    stroke is stored after its view was completed."""
    def consent(_: int):  # one ID, agreed to in four browsers at once
        with httpx.Client(base_url=live_server, timeout=60) as k:
            return k.post("/s/t1/consent", data={"decision": "agree", "PROLIFIC_PID": "TWIN"})
    codes = [r.status_code for r in _together(4, consent)]
    assert 500 not in codes and 303 in codes and set(codes) <= {303, 409}, codes
    with session_factory(settings.database_url)() as s:
        twins = [p for p in s.scalars(select(Participant))
                 if p.recruitment.get("PROLIFIC_PID") == "twin"]
        assert sum(p.external_id == "twin" for p in twins) == 1
        assert all(p.duplicate_id for p in twins if p.external_id is None)
    with httpx.Client(base_url=live_server, timeout=60) as c:
        c.get("/s/t1?PROLIFIC_PID=RACER")
        c.post("/s/t1/consent", data={"decision": "agree", "PROLIFIC_PID": "RACER"})
        jar = dict(c.cookies)

        def fresh() -> httpx.Client:
            return httpx.Client(base_url=live_server, timeout=60, cookies=jar)

        def demographics(answer: str):
            with fresh() as k:
                return k.post("/s/t1/demographics", data={
                    "age_band": "25-34", "gender": answer, "familiarity": "3",
                    "prior_studies": "no"})
        genders = ["female", "male", "another", "non-binary"]
        codes = [r.status_code for r in _together(4, lambda k: demographics(genders[k]))]
        assert 500 not in codes and codes.count(303) == 1 and set(codes) <= {303, 409}, codes
        practice = view_of(c.get("/s/t1/step", follow_redirects=True).text)
        _watched(c, settings, practice)
        with session_factory(settings.database_url)() as s:
            gender = s.scalar(select(Participant).where(
                Participant.external_id == "racer")).demographics["gender"]
        assert gender in genders
        assert c.post(f"/api/views/{practice['key']}/complete").status_code == 200

        def step(_: int):
            with fresh() as k:
                return k.get("/s/t1/step")
        pages = _together(6, step)
        assert [p.status_code for p in pages] == [200] * 6
        with session_factory(settings.database_url)() as s:
            positions = s.scalars(select(SessionItem.position).join(Participant).where(
                Participant.external_id == "racer")).all()
            assert len(positions) == len(set(positions))
        view = next(view_of(p.text) for p in pages if 'id="view-data"' in p.text)
        _watched(c, settings, view)

        def stroke_or_complete(k: int):
            with fresh() as h:
                if k % 2:
                    return h.post(f"/api/views/{view['key']}/complete")
                return draw(h, view, 1)
        results = _together(12, stroke_or_complete)
        assert all(r.status_code in (200, 409) for r in results), [r.status_code for r in results]
        with session_factory(settings.database_url)() as s:
            item = s.scalar(select(SessionItem).where(SessionItem.key == view["key"]))
            last = s.scalar(select(func.max(Stroke.server_time)).where(Stroke.item_id == item.id))
            assert item.status == "completed"
            assert last.replace(tzinfo=None) <= item.completed_at.replace(tzinfo=None)
        # a questionnaire: finish the block's clips, then four submits at once
        page = c.get("/s/t1/step", follow_redirects=True)
        while 'id="view-data"' in page.text:
            v = view_of(page.text)
            _watched(c, settings, v)
            assert c.post(f"/api/views/{v['key']}/complete").status_code == 200
            page = c.get(v["next"], follow_redirects=True)
        key = page_json(page.text)["page-data"]["key"]

        def likert(_: int):
            with fresh() as k:
                return k.post("/s/t1/likert", data={"key": key, **{f"q{i}": "3"
                                                                   for i in range(1, 7)}})
        codes = [r.status_code for r in _together(4, likert)]
        assert 500 not in codes and codes.count(303) == 1 and set(codes) <= {303, 409}, codes
        with session_factory(settings.database_url)() as s:
            assert s.scalar(select(func.count(LikertAnswer.id))) == 6


# -- exports ------------------------------------------------------------------------------------
def test_recruitment_ids_that_are_formulas_open_as_text(settings, study_id):
    evil = ["=HYPERLINK(\"http://x\",\"y\")", "+cmd|' /C calc'!A0", "@SUM(1+1)", "-2+3"]
    for pid in evil:
        c = client(settings)
        c.post("/s/t1/consent", data={"decision": "agree", "PROLIFIC_PID": pid})
    with session_factory(settings.database_url)() as s:
        exporter = Exporter(s, s.get_one(Study, study_id), settings.clips_dir)
        submissions = pd.read_csv(io.StringIO("".join(exporter.submissions())))
        with zipfile.ZipFile(io.BytesIO(b"".join(exporter.zip_chunks()))) as z:
            every_cell = [cell for name in z.namelist() if name.endswith(".csv")
                          for row in z.read(name).decode().splitlines()[1:]
                          for cell in row.split(",")]
    ids = list(submissions.recruitment_id)
    assert ids == ["'" + pid.lower() for pid in evil]
    assert not any(cell.startswith(("=", "+", "@")) for cell in every_cell)


# -- what a client can grow ---------------------------------------------------------------------
def test_unknown_languages_and_user_names_grow_nothing(settings, study_id):
    """A made-up language is never taken up: each page comes in the source language and
    the server forgets the cookie rather than keep it (so no table of languages grows with
    what clients send); unknown user names are throttled as one."""
    c = client(settings)
    for k in range(300):
        for path, value in (("/s/t1", f"xx-{k}"), ("/nowhere", f"yy-{k}")):
            c.cookies.set("study_language", value)
            r = c.get(path)
            if path == "/s/t1":
                assert '<html lang="en">' in r.text, value
            assert value not in r.headers.get("set-cookie", ""), (path, value)
    with session_factory(settings.database_url)() as s:
        create_user(s, "alice", PASSWORD)
    for k in range(40):
        login(c, f"nobody{k}", "wrong password")
    with session_factory(settings.database_url)() as s:
        # unknown names count as one, throttled per address: a few rows, no audit entries
        assert s.scalar(select(func.count(LoginAttempt.id))) <= 8
        assert s.scalar(select(func.count(AuditEntry.id))) == 0


# -- what the bytes tell --------------------------------------------------------------------------
def test_the_clips_of_a_set_have_one_padded_size_and_still_play(clips_root, tmp_path):
    """A size names no clip: every file of a set is padded to one bucket (a `free` box at
    its end), and a padded file is still the video it was (ffmpeg reads every frame, the
    index still comes first, the server's timeline serves the padding last)."""
    import numpy as np

    from app.services.mp4 import timeline
    from training.video import bucket_sizes, encode, pad_alike, probe

    for clip_set in ("main", "practice"):
        sizes = {f.stat().st_size for f in (clips_root / clip_set).glob("*.mp4")}
        assert len(sizes) == 1 and sizes <= set(bucket_sizes(max(sizes))), (clip_set, sizes)
    paths = []
    for k, n in enumerate((20, 45)):
        frames = [np.random.default_rng(k).integers(0, 255, (120, 160, 3), np.uint8)
                  for _ in range(n)]
        paths.append(tmp_path / f"clip{k}.mp4")
        assert encode(frames, paths[-1], 160, 120, 15) == n
    before = [p.stat().st_size for p in paths]
    size = pad_alike(paths)
    assert size in bucket_sizes(size) and size >= max(before)
    assert [p.stat().st_size for p in paths] == [size, size] and len(set(before)) == 2
    assert pad_alike(paths) == size  # padded already: nothing changes
    for path, n in zip(paths, (20, 45)):
        info, line = probe(path), timeline(path)
        assert (info.frames, info.moov_before_mdat, len(line.starts)) == (n, True, n)
        assert line.size == size
