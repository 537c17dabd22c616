"""The admin dashboard: accounts, auth and CSRF on every route, exports, withdrawal, pilots."""

from __future__ import annotations

import io
import json
import re
import zipfile
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner
from server_fixtures import (
    PASSWORD,
    admin_routes,
    client,
    complete_session,
    finish_session,
    login,
    past_practice,
    start,
)
from sqlalchemy import func, select

from app.db import session_factory
from app.main import create_app
from app.models import (
    AdminSession,
    AdminUser,
    AuditEntry,
    LikertAnswer,
    Participant,
    SessionItem,
    Stroke,
    Study,
    StudyClip,
)
from app.services.accounts import create_user
from app.services.exports import Exporter
from contracts.exports import CODEBOOK, KINDS
from legible.cli import main
from study.analysis.power import power_table
from study.analysis.report import analyse
from study.config import PowerConfig
from study.protocol import StudyConfig


def make_admin(settings, name="alice"):
    with session_factory(settings.database_url)() as s:
        create_user(s, name, PASSWORD)



def csrf_of(html: str) -> str:
    return re.search(r'name="csrf" value="([^"]+)"', html).group(1)


def count(s, model):
    return s.scalar(select(func.count()).select_from(model))


def test_every_admin_route_refuses_anonymous_participants_and_missing_csrf(settings, study_id):
    make_admin(settings)
    app = create_app(settings)
    routes = sorted(set(admin_routes(app)))
    assert len(routes) >= 14 and {m for m, _ in routes} == {"GET", "POST"}
    anonymous = client(settings)
    participant = client(settings)
    start(participant, "PX")  # holds a real participant cookie
    assert any(k.startswith("legible_t1") for k in participant.cookies)
    for c in (anonymous, participant):
        for method, path in routes:
            r = c.request(method, path, follow_redirects=False, headers={"Accept": "text/html"})
            if method == "GET":
                assert r.status_code == 303 and r.headers["location"] == "/admin/login", path
            else:
                assert r.status_code == 401, path
            r = c.request(method, path, follow_redirects=False)  # not a browser: 401
            assert r.status_code == 401, (method, path)
    admin = client(settings)
    assert login(admin).status_code == 200
    for method, path in routes:
        if method == "POST":
            r = admin.post(path, data={"csrf": "forged", "status": "paused", "who": "P00001"},
                           follow_redirects=False)
            assert r.status_code == 403 and "security token" in r.text, path
    with session_factory(settings.database_url)() as s:  # nothing changed
        # (the login is the one audit entry)
        assert s.scalars(select(AuditEntry.action)).all() == ["login"]
        assert count(s, AdminSession) == 1
    # An anonymous client learns nothing from a study name either: the login check comes
    # before the study look-up on every route.
    for method, path in routes:
        r = anonymous.request(method, path.replace("/t1", "/no-such-study"),
                              follow_redirects=False)
        assert r.status_code == 401, (method, path)


def test_login_cookie_rate_limit_and_logout(settings, study_id):
    make_admin(settings)
    c = client(settings)
    r = login(c)
    assert r.status_code == 200 and "Studies" in r.text and "Test study" in r.text
    cookie = next(h for h in r.history[0].headers.get_list("set-cookie") if "legible_admin=" in h)
    assert "HttpOnly" in cookie and "SameSite=strict" in cookie and "Max-Age=28800" in cookie
    assert "Secure" not in cookie  # plain HTTP in the test; Secure under HTTPS / production
    with session_factory(settings.database_url)() as s:
        stored = s.scalar(select(AdminSession))
        assert stored.token_hash not in cookie  # only the hash is stored
    # Logout ends the session on the server too
    r = c.post("/admin/logout", data={"csrf": csrf_of(c.get("/admin").text)})
    assert "Researcher login" in r.text
    assert c.get("/admin", follow_redirects=False).status_code == 401
    # A login form without its token is refused
    other = client(settings)
    assert other.post("/admin/login", data={"username": "alice", "password": PASSWORD}
                      ).status_code == 403
    # Five failures, then even the right password waits
    for _ in range(5):
        assert login(other, password="wrong password!").status_code == 401
    r = login(other)
    assert r.status_code == 429 and "Too many failed logins" in r.text


def test_dashboard_pages_show_the_study(settings, study_id):
    make_admin(settings)
    complete_session(client(settings), "PID1")
    complete_session(client(settings), "PID2", guesses=(1,))
    c = client(settings)
    login(c)
    page = c.get("/admin").text
    assert "2 of 15 completed" in page and "PROLIFIC_PID={{%PROLIFIC_PID%}}" in page
    progress = c.get("/admin/studies/t1").text
    assert "Completed views per method and category" in progress and "row 1: 1" in progress
    assert c.get("/admin/studies/t1/timeline.png").content[:4] == b"\x89PNG"
    results = c.get("/admin/studies/t1/results").text
    assert "Table II so far" in results and "User idle time" in results
    assert "User idle time <span class=\"hint\">(s of motion time)</span>" in results
    # "at this rate you need N more participants", as study.analysis.power computes it on the export
    with session_factory(settings.database_url)() as s:
        exporter = Exporter(s, s.get(Study, study_id), settings.clips_dir)
        analysis = analyse(exporter.frame("responses"), exporter.frame("likert"))
    table = power_table(analysis.observations[analysis.observations.measure == "legibility"],
                        analysis.methods, PowerConfig(simulations=0, clips_per_method=3))
    needed = table.needed_normal.iloc[0]
    expected = ("no realistic number" if needed > 2002 else "enough participants" if needed <= 2
                else f"you need {int(needed) - 2} more participants")
    section = results[results.index('id="power"'):]
    assert "Participants needed" in section and expected in section
    # H1/H2 explained where they are shown, and what the tables rest on
    assert "Legibility is rated higher for both EffDist and TrajDist" in results
    assert "Based on 2 participant(s)" in results
    assert c.get("/admin/studies/t1/results/idle_time_s.png").content[:4] == b"\x89PNG"
    # The page and its plots share one analysis (and one agreement report) until the data
    # change (results cache).
    cache = c.app.state.results
    assert cache.computed == {"analysis": 1, "agreement": 1}
    assert c.get("/admin/studies/t1/results/time_ratio.png").status_code == 200
    assert c.get("/admin/studies/t1/results").status_code == 200
    assert cache.computed == {"analysis": 1, "agreement": 1}
    complete_session(client(settings), "PID3")  # another participant on another app
    again = c.get("/admin/studies/t1/results").text
    assert cache.computed == {"analysis": 2, "agreement": 2} and "Table II so far" in again
    people = c.get("/admin/studies/t1/participants").text
    assert "P00001" in people and "pid1" in people  # recruitment IDs are stored case-folded
    # the per-person summary, sortable: accuracy and median time ratio as the export has them
    with session_factory(settings.database_url)() as s:
        r = Exporter(s, s.get(Study, study_id), settings.clips_dir).frame("responses")
    answered = r[r.effective | (r.exclusion_reason == "incorrect")]
    accuracy = (answered.groupby("participant").effective.mean() * 100).round().astype(int)
    by_accuracy = c.get("/admin/studies/t1/participants?sort=accuracy&desc=1").text
    shown = re.findall(r'participants/(P\d+)">P\d+</a></td>\s*<td>[^<]*</td><td>[^<]*</td>\s*'
                       r'<td>(\d+) / 6</td>\s*<td>(\d+) %</td>', by_accuracy)
    assert [(code, int(pct)) for code, _, pct in shown] == sorted(
        accuracy.items(), key=lambda kv: -kv[1])
    assert all(int(done) == 6 for _, done, _ in shown)
    assert 'aria-sort="descending"' in by_accuracy and "median time ratio" in by_accuracy
    one = c.get("/admin/studies/t1/participants/P00001").text
    assert one.count("<polyline") == 2 * 7 and "Block 2 questions" in one
    assert c.get("/admin/studies/t1/participants/P99999").status_code == 404
    assert c.get("/admin/studies/t1/participants/P" + "9" * 20).status_code == 404  # no overflow
    r = c.post("/admin/studies/t1/status", data={"csrf": csrf_of(page), "status": "paused"})
    assert 'badge paused' in r.text
    assert client(settings).get("/s/t1").status_code == 503  # recruitment paused


def test_every_time_in_the_codebook_names_its_time_base():
    """Two clocks tick in a view (the video's and the motion's, motion_start_s apart) and two
    more outside it (the participant's and the server's): each time column says which."""
    bases = ("motion time", "video time", "participant's clock", "server clock")
    times = [(kind, column) for kind, columns in KINDS.items() for column in columns
             if re.search(r"_(s|ms|at)$", column)]
    assert len(times) >= 12
    unlabelled = [(k, c) for k, c in times if not any(b in CODEBOOK[k][c] for b in bases)]
    assert unlabelled == []
    assert "motion time" in CODEBOOK["notes"] and "video time" in CODEBOOK["notes"]


def exported(c, kind: str) -> pd.DataFrame:
    r = c.get(f"/admin/studies/t1/export/{kind}.csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    return pd.read_csv(io.StringIO(r.text))


def test_exports_equal_the_database_row_by_row(settings, study_id, tmp_path):
    make_admin(settings)
    complete_session(client(settings), "PID1", guesses=(0, 2))
    complete_session(client(settings), "PID2", guesses=(1,))
    c = client(settings)
    login(c)
    strokes, likert, responses = (exported(c, k) for k in ("strokes", "likert", "responses"))
    assert list(strokes.columns) == KINDS["strokes"] and list(likert.columns) == KINDS["likert"]
    with session_factory(settings.database_url)() as s:
        rows = s.execute(
            select(Participant.id, StudyClip.clip_id, SessionItem.position, Stroke.start_s,
                   Stroke.end_s, Stroke.goal, Stroke.points, StudyClip.motion_start_s)
            .join(SessionItem, SessionItem.id == Stroke.item_id)
            .join(Participant, Participant.id == SessionItem.participant_id)
            .join(StudyClip, StudyClip.id == SessionItem.study_clip_id)
            .where(SessionItem.kind == "clip")
            .order_by(Participant.id, SessionItem.position, Stroke.end_s)).all()
        answers = s.execute(select(Participant.id, SessionItem.method, LikertAnswer.question,
                                   LikertAnswer.value)
                            .join(SessionItem, SessionItem.id == LikertAnswer.item_id)
                            .join(Participant, Participant.id == SessionItem.participant_id)
                            .order_by(Participant.id, SessionItem.position,
                                      LikertAnswer.question)).all()
        views = s.scalar(select(func.count()).select_from(SessionItem)
                         .where(SessionItem.kind == "clip", SessionItem.status == "completed"))
    assert len(strokes) == len(rows) == 2 * 6 + 1 * 6
    for (_, row), db in zip(strokes.iterrows(), rows):
        pid, clip, position, s0, s1, goal, points, offset = db
        assert (row["participant"], row["clip"], row["view"]) == (f"P{pid:05d}", clip, position)
        assert row.start_s == pytest.approx(s0 - offset, abs=1e-12)
        assert row.end_s == pytest.approx(s1 - offset, abs=1e-12)
        assert (row.goal, row.n_points) == (goal, len(points))
    # the fixture draws on a video shown at twice its size
    assert (strokes.display_w_px == 2 * 160).all() and (strokes.display_h_px == 2 * 120).all()
    assert [tuple(r) for r in likert[["participant", "method", "item", "value"]].itertuples(
        index=False)] == [(f"P{p:05d}", m, q, v) for p, m, q, v in answers]
    assert len(responses) == views == 12  # practice views are not exported
    assert set(responses.exclusion_reason.dropna()) <= {"incorrect"}
    # every stroke point, in video pixels and both time bases, re-resolves to its goal
    points = exported(c, "points")
    assert list(points.columns) == KINDS["points"]
    assert len(points) == sum(len(db[6]) for db in rows)
    first = points[(points.participant == strokes.participant[0]) & (points.view == strokes.view[0])
                   & (points.stroke == 1)]
    pid, clip, position, s0, s1, goal, stored, offset = rows[0]
    assert first[["x_px", "y_px", "video_time_s", "wall_clock_ms"]].values.tolist() == stored
    assert (first.video_time_s - first.motion_time_s).tolist() == pytest.approx([offset] * len(first))
    from study.protocol import resolve_guess
    with session_factory(settings.database_url)() as s:
        goals_px = s.scalar(select(StudyClip.goals_px).where(StudyClip.clip_id == clip))
    assert resolve_guess(first[["x_px", "y_px"]].values.tolist(), goals_px) == goal
    # one row per participant: session and demographics
    people = exported(c, "participants")
    assert list(people.participant) == ["P00001", "P00002"]
    assert set(people.status) == {"completed"} and set(people.latin_square_row) == {0, 1}
    assert (people.views_completed == 6).all() and (people.session_s > 0).all()
    assert people.age_band[0] == "25-34" and people.familiarity[0] == 3
    assert (people.screen[0], people.viewport[0], people.pointer[0]) == ("1440x900", "1280x720",
                                                                         "fine")
    assert set(people.video_display) == {"320x240"}
    # The ZIP holds the same files and a codebook of every column
    z = zipfile.ZipFile(io.BytesIO(c.get("/admin/studies/t1/export.zip").content))
    assert sorted(z.namelist()) == ["attention.csv", "codebook.json", "likert.csv",
                                    "participants.csv", "points.csv", "responses.csv",
                                    "strokes.csv"]
    assert z.read("strokes.csv").decode() == c.get("/admin/studies/t1/export/strokes.csv").text
    book = json.loads(z.read("codebook.json"))
    for kind, columns in KINDS.items():
        assert set(book[kind]) == set(columns) == set(CODEBOOK[kind])
    # `legible export` writes the same; `legible analyze --db` equals analysing the CSVs
    runner = CliRunner()
    out = tmp_path / "export"
    r = runner.invoke(main, ["export", "--study", "t1", "--out", str(out), "--db",
                             settings.database_url, "--clips", str(settings.clips_dir)])
    assert r.exit_code == 0, r.output
    assert (out / "responses.csv").read_text() == c.get("/admin/studies/t1/export/responses.csv").text
    a, b = tmp_path / "from-db", tmp_path / "from-csv"
    r1 = runner.invoke(main, ["analyze", "--db", settings.database_url, "--study", "t1",
                              "--clips", str(settings.clips_dir), "--out", str(a)])
    r2 = runner.invoke(main, ["analyze", "--responses", str(out / "responses.csv"),
                              "--likert", str(out / "likert.csv"), "--out", str(b)])
    assert r1.exit_code == 0 and r2.exit_code == 0, (r1.output, r2.output)
    for table in ("table2.csv", "table3.csv", "normality.csv"):
        assert (a / table).read_text() == (b / table).read_text(), table
    unknown = runner.invoke(main, ["export", "--study", "nope", "--out", str(out), "--db",
                                   settings.database_url])
    assert unknown.exit_code == 1 and "no study named 'nope' (studies: t1)" in unknown.output


def test_withdrawal_deletes_that_participant_and_nothing_else(settings, study_id):
    from app.services.withdrawal import find_participant

    make_admin(settings)
    first = client(settings)
    complete_session(first, "PID1")
    complete_session(client(settings), "PID2")
    models = (Participant, SessionItem, Stroke, LikertAnswer)
    with session_factory(settings.database_url)() as s:
        before = {m: count(s, m) for m in models}
        gone = s.scalar(select(Participant).where(Participant.external_id == "pid1"))
        # the session token a participant quotes is their cookie's value, or its token part
        cookie = first.cookies["legible_t1"]
        study = s.get_one(Study, study_id)
        assert find_participant(s, study, cookie).id == gone.id
        assert find_participant(s, study, cookie.split(".")[1]).id == gone.id
        gone_id, gone_slot = gone.id, gone.slot
        kept = s.scalar(select(Participant).where(Participant.external_id == "pid2"))
        kept_items = [i.id for i in kept.items]
        kept_strokes = count(s, Stroke) // 2
    c = client(settings)
    login(c)
    page = c.get("/admin/studies/t1/participants").text
    code = f"P{gone_id:05d}"
    # the first step shows whom the code names and deletes nothing
    ask = c.post("/admin/studies/t1/withdraw", data={"csrf": csrf_of(page), "who": "PID1"})
    assert ask.status_code == 200 and f"Withdraw {code}?" in ask.text and "pid1" in ask.text
    wrong = c.post("/admin/studies/t1/withdraw", data={"csrf": csrf_of(page), "who": "PID1",
                                                        "confirm": f"P{kept.id:05d}"})
    assert wrong.status_code == 200 and f"Withdraw {code}?" in wrong.text
    with session_factory(settings.database_url)() as s:
        assert {m: count(s, m) for m in models} == before
    r = c.post("/admin/studies/t1/withdraw", data={"csrf": csrf_of(ask.text), "who": code,
                                                    "confirm": code})
    assert r.status_code == 200 and f"{code} withdrawn" in r.text
    with session_factory(settings.database_url)() as s:
        assert s.get(Participant, gone_id) is None
        assert count(s, Participant) == before[Participant] - 1
        assert count(s, SessionItem) == before[SessionItem] - len(kept_items)
        assert count(s, Stroke) == kept_strokes
        assert count(s, LikertAnswer) == before[LikertAnswer] // 2
        assert sorted(i.id for i in s.scalars(select(SessionItem))) == sorted(kept_items)
        entry = s.scalar(select(AuditEntry).where(AuditEntry.action == "withdraw"))
        assert (entry.actor, entry.action, entry.participant_code) == ("alice", "withdraw",
                                                                        f"P{gone_id:05d}")
        assert "pid1" not in json.dumps([entry.detail, entry.participant_code]).lower()
    assert "withdraw" in c.get("/admin/audit").text
    # The freed Latin-square row goes to the next arrival (given at their first clip)
    newcomer = client(settings)
    past_practice(newcomer, start(newcomer, "PID3"))
    with session_factory(settings.database_url)() as s:
        assert s.scalar(select(Participant.slot).where(Participant.external_id == "pid3")) == gone_slot
    missing = c.post("/admin/studies/t1/withdraw", data={"csrf": csrf_of(page), "who": "PID1"})
    assert missing.status_code == 404


def test_pilot_sessions_are_flagged_and_left_out_of_exports(settings, study_id, tmp_path):
    make_admin(settings)
    c = client(settings)
    login(c)
    r = c.post("/admin/studies/t1/preview", data={"csrf": csrf_of(c.get("/admin").text)})
    assert "About you" in r.text  # the researcher walks through the real pages
    assert 'class="pilot-banner"' in r.text  # each of which says it is a pilot
    r = c.post("/s/t1/demographics", data={"age_band": "25-34", "gender": "female",
                                          "familiarity": "3", "prior_studies": "no"})
    step = c.get("/s/t1/step")
    assert "Pilot run-through" in step.text
    with session_factory(settings.database_url)() as s:  # finish_session draws at once, as
        s.scalar(select(Participant)).simulated = True  # only a simulated clock allows
        s.commit()
    assert "Thank you!" in finish_session(c, step)
    assert "pilot-banner" not in start(client(settings), "REAL").text  # a participant: none
    with session_factory(settings.database_url)() as s:
        pilot = s.scalar(select(Participant))
        assert pilot.pilot and pilot.slot is None and pilot.status == "completed"
    assert len(exported(c, "likert")) == 0 and len(exported(c, "responses")) == 0
    with_pilot = c.get("/admin/studies/t1/export/likert.csv?include_pilot=true").text
    assert len(with_pilot.strip().splitlines()) == 1 + 12
    assert "0 of 15 completed" in c.get("/admin").text and "1 pilot" in c.get("/admin").text
    # the live results leave the pilot out, say so, and show it when asked
    plain = c.get("/admin/studies/t1/results").text
    assert "1 pilot session left out" in plain and "No effective responses yet" in plain
    shown = c.get("/admin/studies/t1/results?include_pilot=true").text
    assert "Including 1 pilot session" in shown and "Table II so far" in shown
    plot = re.search(r'src="(/admin/studies/t1/results/[a-z_]+\.png\?include_pilot=true)"',
                     shown).group(1)
    assert c.get(plot).status_code == 200
    assert c.get(plot.split("?")[0]).status_code == 404  # without pilots: nothing to plot
    # `legible analyze` on the default export (pilots left out) says how to analyse a pilot
    folder = tmp_path / "export"
    folder.mkdir()
    (folder / "responses.csv").write_text(exported(c, "responses").to_csv(index=False))
    r = CliRunner().invoke(main, ["analyze", "--responses", str(folder / "responses.csv"),
                                  "--out", str(tmp_path / "out")])
    assert r.exit_code == 1 and "--include-pilot" in r.output


def test_admin_cli_accounts(settings):
    runner = CliRunner()
    db = ["--db", settings.database_url]
    r = runner.invoke(main, ["admin", "create-user", "bob", "--password-stdin", *db],
                      input=PASSWORD + "\n")
    assert r.exit_code == 0, r.output
    assert PASSWORD not in r.output
    again = runner.invoke(main, ["admin", "create-user", "bob", "--password-stdin", *db],
                          input=PASSWORD + "\n")
    assert again.exit_code == 1 and "exists" in again.output
    short = runner.invoke(main, ["admin", "create-user", "carol", "--password-stdin", *db],
                          input="short\n")
    assert short.exit_code == 1 and "at least 10 characters" in short.output
    prompted = runner.invoke(main, ["admin", "create-user", "dave", *db],
                             input=f"{PASSWORD}\n{PASSWORD}\n")
    assert prompted.exit_code == 0, prompted.output
    listed = runner.invoke(main, ["admin", "list", *db])
    assert "bob" in listed.output and "dave" in listed.output and "carol" not in listed.output
    c = client(settings)
    assert login(c, "bob").status_code == 200
    r = runner.invoke(main, ["admin", "reset-password", "bob", "--password-stdin", *db],
                      input="another long password\n")
    assert r.exit_code == 0
    assert c.get("/admin", follow_redirects=False).status_code == 401  # sessions ended
    assert login(client(settings), "bob", "another long password").status_code == 200
    with session_factory(settings.database_url)() as s:
        from app.models import AdminUser

        hashes = [u.password_hash for u in s.scalars(select(AdminUser))]
        assert all(h.startswith("$argon2id$") for h in hashes)


def test_an_unknown_user_name_takes_as_long_as_a_wrong_password(settings, study_id,
                                                               monkeypatch):
    """The argon2 check runs for unknown names too, once, against a dummy hash of the same
    cost parameters: timing does not tell which admin names exist. Checked on the work done
    (the real hasher's calls and the hashes' parameters), not on wall times, which a shared
    machine makes noisy."""
    from app.services import accounts

    make_admin(settings)
    verified: list[str] = []
    real = accounts._hasher

    class Counted:  # the real hasher, its verify calls recorded
        def verify(self, hash_: str, password: str) -> bool:
            verified.append(hash_)
            return real.verify(hash_, password)

    monkeypatch.setattr(accounts, "_hasher", Counted())
    with session_factory(settings.database_url)() as s:
        stored = s.scalar(select(AdminUser.password_hash))
        for name in ("alice", "nobody-by-that-name"):
            assert accounts.authenticate(s, name, "not the password", "127.0.0.1") is None
    assert len(verified) == 2 and verified[0] == stored and verified[1] != stored

    def cost(hash_: str) -> str:  # "$argon2id$v=19$m=65536,t=3,p=4$salt$hash" -> its params
        return hash_.split("$")[3]

    assert cost(verified[1]) == cost(stored) == cost(real.hash("x"))


def test_admin_pages_and_exports_are_never_cached_and_production_has_no_api_docs(settings,
                                                                                  study_id):
    make_admin(settings)
    c = client(settings)
    login(c)
    for path in ("/admin", "/admin/studies/t1", "/admin/studies/t1/export/strokes.csv",
                 "/admin/studies/t1/export.zip", "/admin/login"):
        r = c.get(path)
        assert r.status_code == 200 and r.headers["cache-control"] == "no-store", path
    assert c.get("/openapi.json").status_code == 200  # development: the docs are there
    production = client(settings.model_copy(update={"production": True, "secret_key": "s" * 32}))
    for path in ("/docs", "/redoc", "/openapi.json"):
        assert production.get(path).status_code == 404, path


def test_the_audit_log_records_logins_failed_logins_and_exports(settings, study_id):
    make_admin(settings)
    c = client(settings)
    assert login(c, password="wrong password!").status_code == 401
    assert login(c).status_code == 200
    c.get("/admin/studies/t1/export/points.csv")
    c.get("/admin/studies/t1/export.zip?include_pilot=true")
    with session_factory(settings.database_url)() as s:
        entries = [(e.actor, e.action, e.detail) for e in s.scalars(
            select(AuditEntry).order_by(AuditEntry.id))]
    assert entries == [("alice", "login_failed", None), ("alice", "login", None),
                       ("alice", "export", "points.csv"), ("alice", "export", "ZIP with pilots")]
    assert "login_failed" in c.get("/admin/audit").text


def test_a_study_is_set_up_edited_and_downloaded_on_the_dashboard(settings):
    """Create from the form (the same checks as StudyConfig), keep every typed value on an
    error, edit the draft (its pilots discarded), download the TOML, paste one."""
    import tomllib

    make_admin(settings)
    c = client(settings)
    login(c)
    page = c.get("/admin/studies/new").text
    assert 'name="clip_set:main"' in page and 'name="clip_set:practice"' not in page
    consent = "Please read this. " * 200  # longer than a plain form field may be
    fields = {"csrf": csrf_of(page), "name": "t2", "title": "Second study",
              "practice_set": "practice", "practice_clips": "1", "clips_per_category": "1",
              "consent_text": consent, "target_participants": "20", "labels": "",
              "completion_code": "T2-OK", "fast_completion": "flag"}
    bad = c.post("/admin/studies/new", data={**fields, "clips_per_category": "40"})
    assert bad.status_code == 422 and "Not saved" in bad.text
    assert "clip_sets" in bad.text or "clips_per_category" in bad.text
    assert "Second study" in bad.text and consent.strip() in bad.text  # nothing typed is lost
    r = c.post("/admin/studies/new", data={**fields, "clip_set:main": "on"},
               follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/admin/studies/t2/edit?saved=1"
    with session_factory(settings.database_url)() as s:
        study = s.scalar(select(Study).where(Study.name == "t2"))
        assert study.status == "draft" and study.config["consent_text"] == consent.strip()
        assert sorted(study.config["labels"].values()) == ["Robot A", "Robot B"]
        assert len(study.clips) == 2 * 3 * 2 + 3  # the set's clips and its practice
    with session_factory(settings.database_url)() as s:  # a field the form does not show
        study = s.scalar(select(Study).where(Study.name == "t2"))
        study.config = {**study.config, "recruitment_params": ["PROLIFIC_PID"]}
        s.commit()
    # a pilot, then an edit: the pilot ran the old definition and goes
    c.post("/admin/studies/t2/preview", data={"csrf": csrf_of(c.get("/admin").text)})
    edit = c.get("/admin/studies/t2/edit").text
    assert 'value="Second study"' in edit and "fastapp = Robot" in edit
    assert '<option value="de" >de</option>' in edit and '<option value="en" selected>' in edit
    form = {**fields, "csrf": csrf_of(edit), "title": "Second study, v2", "language": "de",
            "labels": "fastapp = Robot X\neffdist = Robot Y", "clip_set:main": "on"}
    assert c.post("/admin/studies/t2/edit", data=form, follow_redirects=False).status_code == 303
    with session_factory(settings.database_url)() as s:
        study = s.scalar(select(Study).where(Study.name == "t2"))
        assert study.title == "Second study, v2"
        assert study.config["labels"] == {"fastapp": "Robot X", "effdist": "Robot Y"}
        assert study.config["recruitment_params"] == ["PROLIFIC_PID"]  # kept by the edit
        assert study.config["language"] == "de"  # the participants' language, from the form
        assert s.scalar(select(func.count()).select_from(Participant)) == 0
        entry = s.scalar(select(AuditEntry).where(AuditEntry.action == "study_edited"))
        assert "1 pilot session(s) discarded" in entry.detail
    # the record, as `legible study create` reads it; and pasted back as a new study
    text = c.get("/admin/studies/t2/study.toml").text
    stored = StudyConfig.model_validate(tomllib.loads(text))
    assert stored.title == "Second study, v2" and stored.consent_text == consent.strip()
    pasted = text.replace('name = "t2"', 'name = "t3"')
    r = c.post("/admin/studies/new", data={"csrf": csrf_of(page), "toml": pasted},
               follow_redirects=False)
    assert r.status_code == 303
    # an open study's definition is final
    c.post("/admin/studies/t2/status", data={"csrf": csrf_of(page), "status": "open"})
    final = c.post("/admin/studies/t2/edit", data=form)
    assert final.status_code == 422 and "only a draft can be edited" in final.text
    broken = c.post("/admin/studies/new", data={"csrf": csrf_of(page), "toml": "name = ["})
    assert broken.status_code == 422 and "does not parse" in broken.text


def test_the_end_page_gives_a_personal_code_that_names_that_participant_only(settings, study_id):
    """The end page shows a personal code (not the guessable P-code); the withdrawal form
    finds its participant by it, dashes and case aside, and a code one digit off finds
    nobody."""
    make_admin(settings)
    first, second = client(settings), client(settings)
    complete_session(first, "ME1")
    complete_session(second, "ME2")
    end = first.get("/s/t1/step").text
    personal = re.search(r'id="personal">([0-9A-F]{4}-[0-9A-F]{4}-[0-9A-F]{4})<', end).group(1)
    assert personal not in second.get("/s/t1/step").text
    c = client(settings)
    login(c)
    page = c.get("/admin/studies/t1/participants").text
    with session_factory(settings.database_url)() as s:
        mine = s.scalar(select(Participant).where(Participant.external_id == "me1"))
        code = f"P{mine.id:05d}"
    for typed in (personal, personal.lower().replace("-", " ")):
        ask = c.post("/admin/studies/t1/withdraw", data={"csrf": csrf_of(page), "who": typed})
        assert ask.status_code == 200 and f"Withdraw {code}?" in ask.text, typed
    off = personal[:-1] + ("0" if personal[-1] != "0" else "1")
    assert c.post("/admin/studies/t1/withdraw",
                  data={"csrf": csrf_of(page), "who": off}).status_code == 404


def test_an_empty_study_s_timeline_shows_no_dates(settings, study_id):
    """Without participants the timeline says so instead of matplotlib's empty date axis
    (which read 1970-01-01); with one, its dates are today's."""
    import datetime as dt

    import matplotlib.pyplot as plt

    from app.services.dashboard import timeline_figure

    def labels(fig):
        fig.canvas.draw()
        texts = [t.get_text() for ax in fig.axes for t in ax.get_xticklabels()]
        texts += [t.get_text() for ax in fig.axes for t in ax.texts]
        plt.close(fig)
        return " ".join(texts)

    with session_factory(settings.database_url)() as s:
        empty = labels(timeline_figure(s, s.get_one(Study, study_id)))
    assert "1970" not in empty and "nobody has taken part yet" in empty
    start(client(settings), "TL1")
    with session_factory(settings.database_url)() as s:
        one = labels(timeline_figure(s, s.get_one(Study, study_id)))
    assert "1970" not in one and str(dt.datetime.now(dt.UTC).year) in one


def test_the_dashboard_pages_query_the_same_for_more_participants(settings, study_id):
    """No N+1: the studies list, a study's page, the participants list, a participant's
    page and the exports issue as many SQL statements with five finished participants as
    with two (each list is read in a fixed number of queries, whatever its length; the
    exports in batches of Exporter.BATCH people)."""
    from sqlalchemy import event
    from sqlalchemy.engine import Engine

    make_admin(settings)
    admin = client(settings)
    login(admin)
    pages = ["/admin", "/admin/studies/t1", "/admin/studies/t1/participants",
             "/admin/studies/t1/participants/P00001", "/admin/studies/t1/export/strokes.csv",
             "/admin/studies/t1/export/submissions.csv"]
    statements: list[str] = []

    def counted(conn, cursor, statement, *args):
        statements.append(statement)

    def queries() -> dict[str, int]:
        counts = {}
        for page in pages:
            admin.get(page)  # warm: the first request also reads the session's admin row
            statements.clear()
            event.listen(Engine, "before_cursor_execute", counted)
            try:
                assert admin.get(page).status_code == 200, page
            finally:
                event.remove(Engine, "before_cursor_execute", counted)
            counts[page] = len(statements)
        return counts

    for k in range(2):
        complete_session(client(settings), f"N{k}")
    few = queries()
    for k in range(2, 5):
        complete_session(client(settings), f"N{k}")
    assert queries() == few


def test_submissions_for_bulk_approval_and_outcomes_in_participants_csv(settings, study_id):
    """submissions.csv: each participant's recruitment ID and outcome, a download of its own
    (the analysis ZIP holds no platform ID); participants.csv says the same outcome."""
    import csv

    make_admin(settings)
    complete_session(client(settings), "DONE1")
    start(client(settings), "HALF1")  # consented, in the middle of it
    admin = client(settings)
    login(admin)
    r = admin.get("/admin/studies/t1/export/submissions.csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert "t1-submissions.csv" in r.headers["content-disposition"]
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert [(row["recruitment_id"], row["outcome"]) for row in rows] == \
        [("done1", "completed"), ("half1", "in_progress")]
    people = list(csv.DictReader(io.StringIO(admin.get("/admin/studies/t1/export/"
                                                       "participants.csv").text)))
    assert {p["participant"]: p["outcome"] for p in people} == \
        {row["participant"]: row["outcome"] for row in rows}
    with zipfile.ZipFile(io.BytesIO(admin.get("/admin/studies/t1/export.zip").content)) as z:
        assert not any("done1" in z.read(name).decode() for name in z.namelist())
    assert "submissions.csv" in admin.get("/admin/audit").text
    from click.testing import CliRunner

    from legible.cli import main

    out, file = Path(settings.data_dir) / "export", Path(settings.data_dir) / "subs.csv"
    r = CliRunner().invoke(main, ["export", "--db", settings.database_url, "--study", "t1",
                                  "--clips", str(settings.clips_dir), "--out", str(out),
                                  "--submissions", str(file)])
    assert r.exit_code == 0, r.output
    assert file.read_text() == admin.get("/admin/studies/t1/export/submissions.csv").text
    assert not (out / "submissions.csv").exists()


def test_a_practice_set_is_offered_as_the_practice_not_as_a_study_set(settings, study_id):
    """The new-study form lists a practice set (its clips' method is "practice") only as
    the practice choice; a definition that names it as a study set is refused, saying why
    (it would have become a method of its own, with a label)."""
    from server_fixtures import study_config

    from app.services.studies import StudyError, create_study

    make_admin(settings)
    admin = client(settings)
    login(admin)
    form = admin.get("/admin/studies/new").text
    assert 'name="clip_set:main"' in form and 'name="clip_set:practice"' not in form
    assert re.search(r'<select name="practice_set">.*<option\s*>practice</option>', form, re.S)
    with session_factory(settings.database_url)() as s, \
            pytest.raises(StudyError, match="'practice' holds practice clips"):
        create_study(s, study_config(name="t2", clip_sets=["main", "practice"]),
                     settings.clips_dir)
