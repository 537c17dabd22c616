"""Study integrity: the smaller items, each over HTTP against a real server
(uvicorn in its own process) on SQLite and PostgreSQL where the server is involved.

(The burst is tests/test_burst.py.)"""

import os
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager

import httpx
import pandas as pd
import pytest
from server_fixtures import (
    PASSWORD,
    circle,
    free_port,
    login,
    past_practice,
    start,
    start_server,
    view_of,
)
from sqlalchemy import func, select

from app.db import session_factory
from app.models import AdminUser, Decline, Participant, Study
from app.services.accounts import create_user


@pytest.fixture
def server(settings, study_id, request):
    """A live server with the settings the test's `server_env` marker gives."""
    marker = request.node.get_closest_marker("server_env")
    env = marker.kwargs if marker else {}
    port = free_port()
    proc = start_server(settings, port, **env)
    yield f"http://127.0.0.1:{port}"
    proc.terminate()
    proc.wait(20)


@contextmanager
def _participant(url: str, pid: str, simulated: bool = True
                 ) -> Iterator[tuple[httpx.Client, httpx.Response]]:
    """A participant through consent and demographics, at their first page."""
    with httpx.Client(base_url=url, follow_redirects=True, timeout=30) as c:
        yield c, start(c, pid, simulated)


def test_a_range_with_thousands_of_digits_is_refused_not_a_500(server):
    with _participant(server, "R1") as (c, page):
        video = view_of(page.text)["video"]
        r = c.get(video, headers={"Range": "bytes=0-" + "9" * 5000})
        assert r.status_code == 416
        assert c.get(video, headers={"Range": "bytes=" + "1" * 5000 + "-"}).status_code == 416


def test_every_participant_page_says_no_store(server):
    with httpx.Client(base_url=server, timeout=30) as anonymous:
        assert anonymous.get("/s/t1").headers["cache-control"] == "no-store"
    with _participant(server, "NS1") as (c, page):
        assert page.headers["cache-control"] == "no-store"  # the practice page and its answer
        for path in ("/s/t1/step", "/s/t1/demographics", "/s/t1/instructions"):
            assert c.get(path).headers.get("cache-control") == "no-store", path


@pytest.mark.server_env(LEGIBLE_ENROL_MAX_PER_CLIENT="3")
def test_declines_count_under_the_per_address_limit(server, settings):
    for _ in range(10):
        with httpx.Client(base_url=server, timeout=30) as c:
            r = c.post("/s/t1/consent", data={"decision": "decline"})
            assert r.status_code == 200 and "chose not to take part" in r.text
    with session_factory(settings.database_url)() as s:
        assert s.scalar(select(func.count()).select_from(Decline)) == 3


@pytest.mark.server_env(LEGIBLE_INTERRUPTED_GRACE_S="1")
def test_an_interrupted_view_takes_no_strokes_once_the_grace_is_over(server, settings,
                                                                     study_id):
    _set_config(settings, study_id, max_interruptions=0)
    with _participant(server, "IV1") as (c, page):
        clip = past_practice(c, page)
        view = view_of(clip.text)
        c.get("/s/t1/step")  # a reload: the clip is offered again
        ended = c.post("/s/t1/replay", data={"key": view["key"], "showing": "0"})
        assert "The study has ended" in ended.text  # no interruption allowed: it ends there

        def stroke():
            gx, gy = view["goals"][0]
            return c.post(f"/api/views/{view['key']}/strokes", json={
                "uuid": str(uuid.uuid4()), "points": circle(gx, gy, t0=0.5, t1=1.0),
                "display": [view["width"], view["height"]], "client_goal": 0})

        assert stroke().status_code == 200  # what the page had queued still arrives
        time.sleep(1.5)
        late = stroke()
        assert late.status_code == 409 and "no longer change" in late.json()["detail"]


def test_latin_square_rows_are_drawn_among_the_least_used(server, settings):
    """Twenty participants through the practice over HTTP: each pair of them gets both rows
    (the square stays balanced), and which comes first varies (in turn, row 0 always would,
    and one's next session's order were predictable)."""
    slots = []
    for n in range(20):
        with _participant(server, f"SQ{n}") as (c, page):
            past_practice(c, page)  # the row is given with the first study clip
        with session_factory(settings.database_url)() as s:
            slots.append(s.scalar(select(Participant.slot)
                                  .where(Participant.external_id == f"sq{n}")))
    pairs = [tuple(slots[k:k + 2]) for k in range(0, 20, 2)]
    assert all(sorted(pair) == [0, 1] for pair in pairs), slots
    assert {pair[0] for pair in pairs} == {0, 1}, slots  # chance of one first row: 2^-9


def test_admin_names_match_whole_and_are_unique_regardless_of_case(server, settings):
    """Through `legible admin create-user`, the one way to make an account: a name that is
    not whole letters and digits, or that differs from one taken only by case, is refused;
    the account made logs in on the server by its own name only."""

    from click.testing import CliRunner

    from legible.cli import main

    def create(name: str):
        return CliRunner().invoke(main, ["admin", "create-user", name, "--password-stdin",
                                         "--db", settings.database_url],
                                  input=PASSWORD + "\n")

    assert create("admin").exit_code == 0
    for bad in ("bob\n", "bob\nx", " bob"):
        r = create(bad)
        assert r.exit_code == 1 and "letters, digits" in r.output, bad
    r = create("ADMIN")
    assert r.exit_code == 1 and "case-insensitive" in r.output
    with session_factory(settings.database_url)() as s:
        assert s.scalars(select(AdminUser.username)).all() == ["admin"]
    with httpx.Client(base_url=server, timeout=30) as c:
        for name, ok in (("admin", True), ("bob", False)):  # bob's variants were refused
            c.cookies.clear()
            r = login(c, name)
            signed_in = r.status_code == 303 and r.headers["location"] == "/admin"
            assert signed_in == ok, (name, r.status_code)


def test_manifests_are_written_readable_by_their_owner_only(tmp_path, clips_root):
    from contracts.manifest import Manifest

    manifest = Manifest.read(next(clips_root.glob("*/manifest.json")))
    loose = tmp_path / "manifest.json.tmp"
    loose.write_text("{}")
    loose.chmod(0o644)  # a leftover temporary file with looser bits
    path = manifest.write(tmp_path)
    assert os.stat(path).st_mode & 0o777 == 0o600
    assert Manifest.read(tmp_path).clips == manifest.clips


def _backdated_study(settings, study_id) -> None:
    """t1 with a 1 s clock tolerance, fast completions flagged (not refused)."""
    with session_factory(settings.database_url)() as s:
        study = s.get_one(Study, study_id)
        study.config = {**study.config, "clock_tolerance_s": 1.0, "fast_completion": "flag"}
        s.commit()


def test_a_stroke_dated_before_the_server_saw_it_marks_its_view(settings, study_id):
    """A stroke claiming video time 0.55 s arriving seconds after its video was first
    requested is exported with its lag, its view excluded as backdated; a prompt one is
    not."""
    from app.services.exports import Exporter

    _backdated_study(settings, study_id)
    port = free_port()
    proc = start_server(settings, port)
    url = f"http://127.0.0.1:{port}"
    try:
        for pid, wait in (("PROMPT", 0.0), ("LATE", 2.5)):
            with _participant(url, pid, simulated=False) as (c, page):
                view = view_of(past_practice(c, page).text)
                c.get(view["video"], headers={"Range": "bytes=0-99"})  # its clock starts
                time.sleep(wait)
                gx, gy = view["goals"][0]
                r = c.post(f"/api/views/{view['key']}/strokes", json={
                    "uuid": str(uuid.uuid4()), "points": circle(gx, gy, t0=0.2, t1=0.55),
                    "display": [view["width"], view["height"]], "client_goal": 0})
                assert r.status_code == 200
                assert c.post(f"/api/views/{view['key']}/complete").status_code == 200
    finally:
        proc.terminate()
        proc.wait(20)
    with session_factory(settings.database_url)() as s:
        exporter = Exporter(s, s.get_one(Study, study_id), settings.clips_dir)
        strokes, responses = exporter.frame("strokes"), exporter.frame("responses")
        codes = {p.external_id.upper(): f"P{p.id:05d}" for p in s.scalars(select(Participant))}
    lag = dict(zip(strokes.participant, strokes.server_lag_s))
    assert lag[codes["PROMPT"]] < 1.0 and lag[codes["LATE"]] > 1.5  # waited 2.5 s, claimed 0.55
    clock = dict(zip(strokes.participant, strokes.clock))
    assert clock[codes["LATE"]] == "backdated" and pd.isna(clock[codes["PROMPT"]])
    reason = dict(zip(responses.participant, responses.exclusion_reason))
    # (both were completed seconds into a longer clip: unwatched comes first)
    assert reason[codes["LATE"]] in ("unwatched", "backdated")
    assert reason[codes["PROMPT"]] != "backdated"
    assert not responses[responses.participant == codes["LATE"]].effective.any()


@pytest.mark.server_env(LEGIBLE_LOGIN_ACCOUNT_MAX_FAILURES="3")
def test_guesses_from_many_addresses_slow_the_account_and_store_no_address(server, settings):
    """Each address stays under its own limit (5); together they reach the account's (3),
    so the next try waits whichever address it comes from. Addresses are stored as HMACs."""
    import re

    from app.models import LoginAttempt

    with session_factory(settings.database_url)() as s:
        create_user(s, "alice", PASSWORD)
        s.commit()

    def attempt(address: str, password: str) -> httpx.Response:
        transport = httpx.HTTPTransport(local_address=address)
        with httpx.Client(base_url=server, transport=transport, timeout=30) as c:
            return login(c, password=password)

    for k in range(3):
        assert attempt(f"127.0.0.{10 + k}", "wrong guess").status_code == 401
    slowed = attempt("127.0.0.20", "wrong guess")
    assert slowed.status_code == 429 and "for this account" in slowed.text
    with session_factory(settings.database_url)() as s:
        stored = s.scalars(select(LoginAttempt.client)).all()
    assert len(stored) == 3 and all(re.fullmatch(r"[0-9a-f]{64}", c) for c in stored)


def _set_config(settings, study_id, **fields) -> None:
    with session_factory(settings.database_url)() as s:
        study = s.get_one(Study, study_id)
        study.config = {**study.config, **fields}
        s.commit()


def test_consent_is_refused_without_a_required_recruitment_parameter(settings, study_id):
    _set_config(settings, study_id, required_params=["PROLIFIC_PID", "SESSION_ID"])
    port = free_port()
    proc = start_server(settings, port)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30) as c:
            r = c.post("/s/t1/consent", data={"decision": "agree", "PROLIFIC_PID": "A1"})
            assert r.status_code == 400 and "lacks SESSION_ID" in r.text
            ok = c.post("/s/t1/consent", data={"decision": "agree", "PROLIFIC_PID": "A1",
                                               "SESSION_ID": "S-1"})
            assert ok.status_code == 303
    finally:
        proc.terminate()
        proc.wait(20)
    with session_factory(settings.database_url)() as s:
        assert s.scalars(select(Participant.external_id)).all() == ["a1"]


def test_id_variants_are_one_participant(server, settings):
    """Case and space variants are one recruitment ID: the later ones are sessions of
    their own, marked as duplicates of it (none takes the first one over)."""
    for variant in ("VICTIM-0001", "victim-0001 ", " victim-0001"):
        with httpx.Client(base_url=server, timeout=30) as c:
            c.post("/s/t1/consent", data={"decision": "agree", "PROLIFIC_PID": variant,
                                          "STUDY_ID": "S1"})
    with session_factory(settings.database_url)() as s:
        people = s.scalars(select(Participant).order_by(Participant.id)).all()
        assert [p.external_id for p in people] == ["victim-0001", None, None]
        assert [p.duplicate_id for p in people] == [False, True, True]
        assert {p.recruitment["PROLIFIC_PID"] for p in people} == {"victim-0001"}


def test_a_study_clip_set_gets_a_128_bit_seed_that_its_scenes_can_store(tmp_path):
    """`legible render` without --seed draws 128 bits (31 were searched in hours from one
    clip's goal positions), keeps it private until the manifest holds it, and a resumed
    render reuses it; the scene key the server stores still fits its column."""
    from app.models import StudyClip
    from training.clips import PENDING_SEED, clip_set_seed

    folder = tmp_path / "s"
    seed = clip_set_seed(folder)  # what `legible render` calls when no --seed is given
    assert seed.bit_length() > 100  # 2^-28 chance for a uniform 128-bit draw
    assert os.stat(folder / PENDING_SEED).st_mode & 0o777 == 0o600
    assert clip_set_seed(folder) == seed and clip_set_seed(tmp_path / "t") != seed
    longest = f"{seed}:different_side:999"
    assert len(longest) <= StudyClip.__table__.c.scenario.type.length


@pytest.mark.server_env(LEGIBLE_MAX_POINTS_PER_VIEW="40", LEGIBLE_MAX_STROKES_PER_PARTICIPANT="4")
def test_strokes_are_capped_per_view_and_per_participant(server, settings, study_id):
    _set_config(settings, study_id, fast_completion="flag")  # complete without waiting
    with _participant(server, "CAP1") as (c, page):
        view = view_of(past_practice(c, page).text)

        def stroke(v, uid=None):
            gx, gy = v["goals"][0]
            return c.post(f"/api/views/{v['key']}/strokes", json={
                "uuid": uid or str(uuid.uuid4()), "points": circle(gx, gy, n=16),
                "display": [v["width"], v["height"]], "client_goal": 0})

        first, second = str(uuid.uuid4()), str(uuid.uuid4())
        assert stroke(view, first).status_code == 200
        assert stroke(view, second).status_code == 200  # 32 of the view's 40 points
        over = stroke(view)
        assert over.status_code == 409 and "as many strokes as it can take" in over.json()["detail"]
        again = stroke(view, second)  # a retry of a stored stroke is still acknowledged
        assert again.status_code == 200 and again.json()["created"] is False
        assert c.post(f"/api/views/{view['key']}/complete").status_code == 200
        nxt = view_of(c.get(view["next"]).text)
        assert stroke(nxt).status_code == 200  # the participant's fourth (one in the practice)
        full = stroke(nxt)
        assert full.status_code == 409 and "session already holds" in full.json()["detail"]


@pytest.mark.server_env(LEGIBLE_ADMIN_ITEMS_PER_PAGE="4")
def test_a_participants_page_is_paginated(server, settings):
    """A session's items come a page at a time (a participant's page was 74 MB and held
    the database for 12 s under a flood of strokes)."""

    from server_fixtures import complete_session

    with session_factory(settings.database_url)() as s:
        create_user(s, "alice", PASSWORD)
        s.commit()
    with httpx.Client(base_url=server, follow_redirects=True, timeout=60) as c:
        complete_session(c, "PAGE1")
    with session_factory(settings.database_url)() as s:
        p = s.scalar(select(Participant))
        code, items = f"P{p.id:05d}", len(p.items)
    with httpx.Client(base_url=server, follow_redirects=True, timeout=60) as admin:
        login(admin)
        first = admin.get(f"/admin/studies/t1/participants/{code}").text
        pages = -(-items // 4)
        assert pages >= 2 and f"Page 1 of {pages}" in first
        last = admin.get(f"/admin/studies/t1/participants/{code}?page={pages}").text
        assert f"Page {pages} of {pages}" in last
        shown = [first.count('class="card view"'), last.count('class="card view"')]
        assert shown[0] == 4 and 1 <= shown[1] <= 4


@pytest.mark.server_env(LEGIBLE_ADMIN_PEOPLE_PER_PAGE="2")
def test_the_participants_list_comes_a_page_at_a_time_in_its_sort_order(server, settings):
    """LEGIBLE_ADMIN_PEOPLE_PER_PAGE rows a page on a live server; the page links keep the
    sort order, and a page out of range shows the nearest one."""
    import re

    with session_factory(settings.database_url)() as s:
        create_user(s, "alice", PASSWORD)
        s.commit()
    for n in range(5):
        with httpx.Client(base_url=server, timeout=30) as c:
            c.post("/s/t1/consent", data={"decision": "agree", "PROLIFIC_PID": f"PEOPLE{n}",
                                          "STUDY_ID": "S1"})
    with httpx.Client(base_url=server, follow_redirects=True, timeout=60) as admin:
        login(admin)
        codes = []
        for page in (1, 2, 3):
            html = admin.get(f"/admin/studies/t1/participants?sort=code&desc=1&page={page}").text
            assert f"Page {page} of 3" in html and "5 participants" in html
            assert 'href="?sort=code&amp;desc=1&amp;page=' in html  # the order kept
            codes += re.findall(r'participants/(P\d{5})">', html)
        assert codes == sorted(codes, reverse=True) and len(set(codes)) == 5
        rows = [len(re.findall(r'participants/P\d{5}">', admin.get(
            f"/admin/studies/t1/participants?page={n}").text)) for n in (1, 3, 99)]
        assert rows == [2, 1, 1]


def test_every_dashboard_page_reads_while_a_writer_holds_the_lock(server, settings):
    """The dashboard's GETs read in read-only transactions (app/db.py), on a live server: on
    SQLite every page answers while another process's connection holds the write lock (a
    page that took it would wait out the 30 s busy timeout and fail); an export's one write
    is its audit entry, before it streams; on both databases a write through a read-only
    session is refused."""
    import sqlite3

    from server_fixtures import admin_routes, complete_session
    from sqlalchemy import text

    from app.db import read_session_factory, sqlite_file
    from app.main import create_app
    from app.models import AuditEntry

    with session_factory(settings.database_url)() as s:
        create_user(s, "alice", PASSWORD)
        s.commit()
    with httpx.Client(base_url=server, follow_redirects=True, timeout=60) as c:
        complete_session(c, "LOCK1")
    gets = sorted(path for method, path in set(admin_routes(create_app(settings)))
                  if method == "GET")
    assert len(gets) >= 12
    with read_session_factory(settings.database_url)() as s, pytest.raises(Exception) as refused:
        s.execute(text("UPDATE studies SET title = 'x'"))
        s.commit()
    assert "read" in str(refused.value).lower()  # "readonly database" / "read-only transaction"
    with httpx.Client(base_url=server, timeout=20) as admin:
        assert login(admin).status_code == 303
        path = sqlite_file(settings.database_url)
        holder = sqlite3.connect(path, isolation_level=None, timeout=1) if path else None
        if holder is not None:  # PostgreSQL: readers never wait for writers (MVCC)
            holder.execute("BEGIN IMMEDIATE")  # another process's writer, holding the lock
        try:
            for page in (g for g in gets if "/export" not in g):
                assert admin.get(page).status_code == 200, page
        finally:
            if holder is not None:
                holder.execute("ROLLBACK")
                holder.close()
        for export in (g for g in gets if "/export" in g):
            assert admin.get(export).status_code == 200, export
    with session_factory(settings.database_url)() as s:
        assert s.scalar(select(func.count()).select_from(AuditEntry)
                        .where(AuditEntry.action == "export")) == len([g for g in gets if "/export" in g])


@pytest.mark.server_env(LEGIBLE_ADMIN_AUDIT_PER_PAGE="3")
def test_the_whole_audit_log_comes_a_page_at_a_time_newest_first(server, settings):
    """Every entry, LEGIBLE_ADMIN_AUDIT_PER_PAGE a page, newest first (the page showed the
    latest 500 and hid the rest)."""
    import datetime as dt
    import re

    from app.models import AuditEntry

    with session_factory(settings.database_url)() as s:
        create_user(s, "alice", PASSWORD)
        base = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
        s.add_all(AuditEntry(actor="alice", action="export", detail=f"entry-{k}",
                             at=base + dt.timedelta(minutes=k)) for k in range(6))
        s.commit()
    with httpx.Client(base_url=server, timeout=30) as admin:
        login(admin)  # entry 7
        seen = []
        for page in (1, 2, 3):
            html = admin.get(f"/admin/audit?page={page}").text
            assert f"Page {page} of 3" in html and "7 entries" in html
            seen += re.findall(r"<td>(entry-\d|)</td></tr>", html)
    assert seen == ["", "entry-5", "entry-4", "entry-3", "entry-2", "entry-1", "entry-0"]
