"""The study server through HTTP (FastAPI TestClient) on real SQLite and PostgreSQL."""

from __future__ import annotations

import re
import uuid
from concurrent.futures import ThreadPoolExecutor

import pytest
from server_fixtures import METHODS, client, draw, past_practice, start, view_of
from sqlalchemy import func, select

from app.db import NotMigrated, session_factory
from app.main import create_app
from app.models import Decline, LikertAnswer, Participant, SessionItem, Stroke, Study, StudyClip
from app.services.assignment import enrol, plan_session
from app.services.participants import new_credentials
from study.bots import page_json


def test_refuses_an_unmigrated_database(tmp_path, clips_root):
    from app.config import Settings

    s = Settings(database_url=f"sqlite:///{tmp_path / 'empty.db'}", clips_dir=clips_root,
                 data_dir=tmp_path, secret_key="x")
    with pytest.raises(NotMigrated, match="legible db upgrade"):
        create_app(s)


def test_a_whole_session(settings, study_id):
    c = client(settings)
    r = start(c)
    assert "Practice video" in r.text
    seen_pages = [r.text]
    views = 0
    while "Thank you!" not in r.text:
        if 'id="view-data"' in r.text:
            view = view_of(r.text)
            video = c.get(view["video"], headers={"Range": "bytes=0-99"})
            assert video.status_code == 206 and len(video.content) == 100
            assert video.headers["content-type"] == "video/mp4"
            # Nothing in the headers dates or fingerprints the clip (they named categories).
            assert "last-modified" not in video.headers and "etag" not in video.headers
            assert c.get(view["video"]).headers.keys() >= {"content-length", "accept-ranges"}
            assert "last-modified" not in c.get(view["video"]).headers
            # Next refuses without a guess; a wrong guess, then the right one replaces it
            assert c.post(f"/api/views/{view['key']}/complete").status_code == 409
            assert draw(c, view, 0, 0.4, 0.8).json()["goal"] == 0
            assert draw(c, view, 2, 1.2, 1.6).json()["goal"] == 2
            assert c.post(f"/api/views/{view['key']}/complete").status_code == 200
            r = c.get(view["next"])
            views += 1
        else:
            assert "How did Robot" in r.text
            key = re.search(r'name="key" value="([^"]+)"', r.text).group(1)
            bad = c.post("/s/t1/likert", data={"key": key, "q1": "9"})
            assert bad.status_code == 422 and "all 6 questions" in bad.text
            r = c.post("/s/t1/likert", data={"key": key, **{f"q{i}": str(i % 5 + 1) for i in range(1, 7)}})
        seen_pages.append(r.text)
    assert "DONE-42" in r.text
    assert views == 1 + 2 * 3  # practice + 2 blocks x 3 clips
    with session_factory(settings.database_url)() as s:
        p = s.scalar(select(Participant))
        assert p.status == "completed" and p.external_id == "pid1"
        assert p.recruitment == {"PROLIFIC_PID": "pid1", "STUDY_ID": "s1",
                                 "SESSION_ID": "pid1-s"}  # case-folded
        assert p.demographics == {"age_band": "25-34", "gender": "female", "familiarity": 3,
                                  "prior_studies": False, "screen": "1440x900",
                                  "viewport": "1280x720", "pointer": "fine"}
        strokes = s.scalars(select(Stroke).order_by(Stroke.id)).all()
        assert len(strokes) == 2 * views
        assert [st.goal for st in strokes] == [0, 2] * views  # re-resolved by the server
        assert strokes[0].start_s == pytest.approx(0.4) and strokes[0].end_s == pytest.approx(0.8)
        clip = s.get(StudyClip, s.get(SessionItem, strokes[0].item_id).study_clip_id)
        gx, gy = clip.goals_px[0]  # stored in video pixels (the display was twice as large)
        assert abs(sum(pt[0] for pt in strokes[0].points[:-1]) / 16 - gx) < 0.5
        answers = s.scalars(select(LikertAnswer)).all()
        assert len(answers) == 12 and {a.value for a in answers} <= {1, 2, 3, 4, 5}
        assert all(i.status == "completed" for i in p.items)
        # Leak rule: nothing a participant received names a method, category, clip or file
        secrets_ = {*METHODS, "same_side", "different_side", "middle", "true_goal"}
        for sc in s.scalars(select(StudyClip)):
            secrets_ |= {sc.clip_id, sc.file}
    for page in seen_pages:
        for secret in secrets_:
            assert secret not in page, secret


def test_strokes_are_idempotent(settings, study_id):
    c = client(settings)
    view = view_of(start(c).text)
    uid = str(uuid.uuid4())
    first = draw(c, view, 1, uid=uid)
    again = draw(c, view, 1, uid=uid)
    assert first.json()["created"] is True and again.json()["created"] is False
    with session_factory(settings.database_url)() as s:
        assert s.scalar(select(func.count(Stroke.id))) == 1


def test_declining_stores_only_the_decline(settings, study_id):
    c = client(settings)
    r = c.post("/s/t1/consent", data={"decision": "decline"})
    assert r.status_code == 200 and "Nothing about you has been stored" in r.text
    with session_factory(settings.database_url)() as s:
        assert s.scalar(select(func.count(Participant.id))) == 0
        assert s.scalar(select(func.count(Decline.id))) == 1


def test_the_same_prolific_id_returns_to_the_same_session_only_with_its_secret(settings,
                                                                               study_id):
    first = client(settings)
    start(first, pid="RETURNING")
    with session_factory(settings.database_url)() as s:
        before = s.scalar(select(Participant)).last_seen_at
    unknown = client(settings).get("/s/t1?PROLIFIC_PID=NEVER-SEEN", follow_redirects=False)
    # The ID alone (or with other details, or another secret) is no proof: the answer is
    # an unknown ID's, and agreeing makes a session of its own, never the first one's.
    for query in ("PROLIFIC_PID=RETURNING", "PROLIFIC_PID=returning%20",
                  "PROLIFIC_PID=RETURNING&STUDY_ID=S1&SESSION_ID=guess"):
        stranger = client(settings)
        r = stranger.get(f"/s/t1?{query}", follow_redirects=False)
        assert (r.status_code, page_json(r.text)["page-data"]) == \
            (unknown.status_code, page_json(unknown.text)["page-data"])
        assert not stranger.cookies and "set-cookie" not in r.headers
        r = stranger.post("/s/t1/consent", data={"decision": "agree",
                                                 "PROLIFIC_PID": "RETURNING"},
                          follow_redirects=False)
        assert r.status_code == 303 and r.headers["location"].endswith("/demographics")
        assert stranger.cookies["legible_t1"] != first.cookies["legible_t1"]
    with session_factory(settings.database_url)() as s:
        people = s.scalars(select(Participant).order_by(Participant.id)).all()
        assert people[0].last_seen_at == before and people[0].external_id == "returning"
        assert [p.duplicate_id for p in people] == [False, True, True, True]
        assert all(p.external_id is None for p in people[1:])
    # Every recruitment parameter and the secret as the session started: back to it, in a
    # new browser.
    other_browser = client(settings)
    r = other_browser.get("/s/t1?PROLIFIC_PID=RETURNING&STUDY_ID=S1&SESSION_ID=RETURNING-s")
    assert "Practice video" in r.text or 'id="view-data"' in r.text
    assert other_browser.cookies["legible_t1"] == first.cookies["legible_t1"]


def test_a_reloaded_practice_starts_again_and_a_reloaded_clip_is_offered_again(settings,
                                                                              study_id):
    """A reload changes nothing by itself: a study clip cut off is offered again, and only
    the page's POST shows it again (counted); the reload after max_interruptions ends the
    session, with no completion code."""
    c = client(settings)
    practice = view_of(start(c).text)
    assert practice["practice"] and practice["answer"] == practice_goal(settings, practice)
    draw(c, practice, 0)
    again = view_of(c.get("/s/t1/step").text)  # a reload of the practice page
    assert again["key"] == practice["key"]  # shown again, not skipped
    first = view_of(past_practice(c, c.get("/s/t1/step")).text)
    assert not first["practice"] and "answer" not in first  # never for a study clip
    draw(c, first, 0)
    for _ in range(2):  # a reload (twice): the same clip is offered again, nothing moves on
        offer = page_json(c.get("/s/t1/step").text)["page-data"]
        assert offer["page"] == "replay" and offer["key"] == first["key"]
    assert draw(c, first, 1).status_code == 200  # its page's queued strokes still arrive
    replayed = c.post("/s/t1/replay", data={"key": first["key"], "showing": "0"})
    assert view_of(replayed.text)["key"] == first["key"]
    # the same button again (a second tab's) replays nothing more
    c.post("/s/t1/replay", data={"key": first["key"], "showing": "0"})
    with session_factory(settings.database_url)() as s:
        item = s.scalar(select(SessionItem).where(SessionItem.key == first["key"]))
        assert (item.status, item.replays, item.video_at) == ("started", 1, None)
        assert s.scalar(select(func.count(Stroke.id)).where(Stroke.item_id == item.id)) == 2
        done = s.scalar(select(SessionItem).where(SessionItem.key == practice["key"]))
        assert done.status == "completed"
    for showing in (1, 2):  # the study allows 3 interruptions
        assert page_json(c.get("/s/t1/step").text)["page-data"]["left"] == 3 - showing
        c.post("/s/t1/replay", data={"key": first["key"], "showing": str(showing)})
    offer = page_json(c.get("/s/t1/step").text)["page-data"]
    assert offer["left"] == 0
    end = c.post("/s/t1/replay", data={"key": first["key"], "showing": "3"})
    assert page_json(end.text)["page-data"] == {"page": "ended", "ended": "interrupted"}
    assert "DONE-42" not in end.text and "DONE-42" not in c.get("/s/t1/step").text
    with session_factory(settings.database_url)() as s:
        p = s.scalar(select(Participant))
        assert (p.ended, p.status) == ("interrupted", "in_progress")
        item = s.scalar(select(SessionItem).where(SessionItem.key == first["key"]))
        assert item.status == "interrupted"


def practice_goal(settings, view: dict) -> int:
    with session_factory(settings.database_url)() as s:
        item = s.scalar(select(SessionItem).where(SessionItem.key == view["key"]))
        return item.clip.true_goal


def test_every_step_kind_declares_its_traits_and_no_measured_view_shows_its_answer():
    """STEP_KINDS is the one declaration of how a kind of step behaves (the reload test
    above holds the flow to it): every stored kind has a row, the database filters'
    MEASURED_KINDS are the rows that measure, and a kind that would show a measured
    view's answer is refused where it is declared."""
    from study.steps import MEASURED_KINDS, STEP_KINDS, ItemKind, StepKind, step_kind

    assert set(STEP_KINDS) == set(ItemKind)
    assert MEASURED_KINDS == (ItemKind.CLIP,)
    assert step_kind("practice").reveals_answer and not step_kind("clip").reveals_answer
    assert {STEP_KINDS[k].page for k in ItemKind} == {"clip", "likert"}
    with pytest.raises(ValueError, match="never shows its answer"):
        StepKind("clip", view=True, measured=True, reveals_answer=True)


def test_one_participant_cannot_touch_anothers_data(settings, study_id):
    a, b = client(settings), client(settings)
    view = view_of(start(a, pid="A").text)
    start(b, pid="B")
    # someone else's view answers as a key that does not exist: nothing tells them it is real
    unknown = {"detail": "unknown view"}
    assert b.get(view["video"]).json() == unknown
    assert draw(b, view, 0).status_code == 404 and draw(b, view, 0).json() == unknown
    assert b.post(f"/api/views/{view['key']}/complete").json() == unknown
    assert client(settings).get(view["video"]).status_code == 404  # no cookie at all
    assert b.get("/v/" + "x" * 32).json() == unknown


@pytest.mark.parametrize("body, expect", [
    ({"uuid": "x", "points": [[1, 2, 0.1, 5]], "display": [100, 100]}, "uuid"),
    ({"uuid": str(uuid.uuid4()), "points": [], "display": [100, 100]}, "points"),
    ({"uuid": str(uuid.uuid4()), "points": [[1, 2, 3]], "display": [100, 100]}, "points"),
    ({"uuid": str(uuid.uuid4()), "points": [[1, 2, 0.1, 1.7e12]], "display": [0, 100]}, "display"),
    ({"uuid": str(uuid.uuid4()), "points": [[1e9, 2, 0.1, 1.7e12]], "display": [100, 100]}, "points"),
])
def test_bad_strokes_get_a_clear_4xx(settings, study_id, body, expect):
    c = client(settings)
    view = view_of(start(c).text)
    r = c.post(f"/api/views/{view['key']}/strokes", json=body)
    assert r.status_code == 422 and expect in r.json()["detail"]
    r = c.post(f"/api/views/{view['key']}/strokes", content=b"{not json",
               headers={"Content-Type": "application/json"})
    assert r.status_code == 422
    assert c.get("/api/health").json() == {"ok": True}


def test_bad_forms_keep_the_participant_in_place(settings, study_id):
    c = client(settings)
    c.post("/s/t1/consent", data={"decision": "agree"})
    r = c.post("/s/t1/demographics", data={"age_band": "25-34", "familiarity": "7"})
    assert r.status_code == 422 and "Please answer every question" in r.text
    assert c.post("/s/t1/consent", data={"decision": "maybe"}).status_code == 400
    assert c.get("/s/nope").status_code == 404


def _stale(settings, pids):
    import datetime as dt
    with session_factory(settings.database_url)() as s:
        for p in s.scalars(select(Participant).where(Participant.id.in_(pids))):
            p.last_seen_at = p.last_seen_at - dt.timedelta(hours=3)
        s.commit()


def arrive(s, study_id: int, pid: str) -> Participant:
    """A participant enrols and reaches their first clip (when the slot is given)."""
    p = enrol(s, study_id, {}, pid, new_credentials("test-secret"))
    plan_session(s, p)
    s.commit()
    return p


def test_latin_square_over_60_arrivals_with_dropouts(settings, study_id):
    """Every 4th arrival drops out (stale) before the next one comes: their slots are given
    again, so the active participants stay balanced across the square's rows."""
    factory = session_factory(settings.database_url)
    for k in range(60):
        with factory() as s:
            p = arrive(s, study_id, f"P{k}")
        if k % 4 == 3:
            _stale(settings, [p.id])
    with factory() as s:
        study = s.get(Study, study_id)
        from app.services.assignment import active_filter
        from study.protocol import StudyConfig
        cfg = StudyConfig.model_validate(study.config)
        rows = dict(s.execute(select(Participant.slot, func.count()).where(active_filter(study, cfg))
                              .group_by(Participant.slot)).all())
        assert sum(rows.values()) == 45 and set(rows) == {0, 1}
        assert max(rows.values()) - min(rows.values()) <= 1
        # clip exposure among active participants: every (scene, method) pair shown equally
        # often, within one (45 sessions x 6 clips over 12 pairs)
        shown = dict(s.execute(select(SessionItem.study_clip_id, func.count())
                               .join(Participant).where(active_filter(study, cfg),
                                                        SessionItem.kind == "clip")
                               .group_by(SessionItem.study_clip_id)).all())
        assert len(shown) == 12 and max(shown.values()) - min(shown.values()) <= 1
        # and no participant saw a scene twice (the methods' clips of a scene share it)
        for p in s.scalars(select(Participant)):
            scenes = [i.clip.scenario for i in p.items if i.kind == "clip"]
            assert len(scenes) == 6 and len(set(scenes)) == 6


def test_concurrent_arrivals_get_distinct_balanced_slots(settings, study_id):
    factory = session_factory(settings.database_url)

    def one(k):
        with factory() as s:
            return arrive(s, study_id, f"C{k}").slot

    with ThreadPoolExecutor(8) as pool:
        slots = list(pool.map(one, range(24)))
    assert sorted(slots).count(0) == 12 and sorted(slots).count(1) == 12


def test_the_server_process_loads_no_simulator_and_no_analysis(tmp_path):
    """app/ never imports training/ (docs/architecture.md, "Layers"): a worker starts without torch or
    mujoco, and pandas and scipy load only when the dashboard's results ask for them."""
    import subprocess
    import sys

    url = f"sqlite:///{tmp_path / 'layers.db'}"
    code = ("import sys\n"
            "from app.db import upgrade\n"
            f"upgrade({url!r})\n"
            "from app.config import Settings\n"
            "from app.main import create_app\n"
            f"create_app(Settings(database_url={url!r}))\n"
            "heavy = ('torch', 'mujoco', 'training', 'stable_baselines3', 'pandas', 'scipy',\n"
            "         'matplotlib')\n"
            "print(' '.join(m for m in heavy if m in sys.modules) or 'none')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.stdout.strip() == "none", out.stdout + out.stderr


def test_given_answers_are_final(settings, study_id):
    """A completed view's guess, a submitted questionnaire and the demographics cannot be
    rewritten: 409 with a message, the stored data unchanged (a retry of a stored stroke is
    still answered, idempotently)."""
    c = client(settings)
    r = start(c)
    view = view_of(r.text)
    first = draw(c, view, 0, uid="11111111-2222-3333-4444-555555555555")
    assert c.post(f"/api/views/{view['key']}/complete").status_code == 200
    late = draw(c, view, 2)
    assert late.status_code == 409 and "finished" in late.json()["detail"]
    retry = draw(c, view, 0, uid="11111111-2222-3333-4444-555555555555")
    assert retry.status_code == 200 and retry.json() == {**first.json(), "created": False}
    again = c.post("/s/t1/demographics", data={"age_band": "65+", "gender": "male",
                                               "familiarity": "5", "prior_studies": "yes"},
                   follow_redirects=False)
    assert again.status_code == 409 and "answered these questions already" in again.text
    # Through the clips to the first questionnaire, answered once ...
    r = c.get("/s/t1/step")
    while 'name="q1"' not in r.text:
        v = view_of(r.text)
        draw(c, v, 1)
        assert c.post(f"/api/views/{v['key']}/complete").status_code == 200
        r = c.get("/s/t1/step")
    key = re.search(r'name="key" value="([^"]+)"', r.text).group(1)
    ones = {f"q{i}": "1" for i in range(1, 7)}
    assert c.post("/s/t1/likert", data={"key": key, **ones}).status_code == 200
    fives = {f"q{i}": "5" for i in range(1, 7)}
    rewrite = c.post("/s/t1/likert", data={"key": key, **fives}, follow_redirects=False)
    assert rewrite.status_code == 409 and "answered these questions already" in rewrite.text
    with session_factory(settings.database_url)() as s:
        p = s.scalar(select(Participant))
        assert p.demographics["age_band"] == "25-34" and not p.demographics["prior_studies"]
        assert {a.value for a in s.scalars(select(LikertAnswer))} == {1}
        strokes = s.scalars(select(Stroke).join(SessionItem).where(SessionItem.key == view["key"]))
        assert [st.goal for st in strokes] == [0]


def test_the_migrations_build_exactly_the_models_schema(settings):
    """Alembic's autogenerate finds nothing to add or drop after `upgrade` (a model change
    without its migration, or the reverse, would show here)."""
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from app.db import get_engine
    from app.models import Base

    with get_engine(settings.database_url).connect() as conn:
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []


def test_migration_0003_carries_older_studies_over(database_url):
    """Clips of a study created before 0003 get a running time and a scene each, and a
    participant's clear token becomes its hash (so their cookie keeps working)."""
    import hashlib

    from sqlalchemy import text

    from app.db import get_engine, upgrade

    upgrade(database_url, "0002")
    with get_engine(database_url).begin() as c:
        c.execute(text("INSERT INTO studies (id, name, title, status, config, created_at) "
                       "VALUES (1, 's', 't', 'open', '{}', '2026-01-01')"))
        c.execute(text(
            "INSERT INTO study_clips (study_id, clip_id, clip_set, file, method, category, "
            "true_goal, goals_px, width, height, motion_start_s, duration_s, practice) VALUES "
            "(1, 'c1', 'set', 'f', 'm', 'middle', 0, '[]', 1, 1, 0.5, 4.0, false)"))
        c.execute(text("INSERT INTO participants (study_id, token, recruitment, status, "
                       "position, pilot, created_at, last_seen_at) VALUES (1, 'tok', '{}', "
                       "'consented', 0, false, '2026-01-01', '2026-01-01')"))
    upgrade(database_url)
    with get_engine(database_url).connect() as c:
        assert c.execute(text("SELECT video_s, scenario FROM study_clips")).one() == (5.5, "legacy:c1")
        assert c.execute(text("SELECT token_hash, token_salt FROM participants")).one() == (
            hashlib.sha256(b"tok").hexdigest(), None)


def test_device_details_are_kept_when_well_formed_and_never_stop_anyone(settings, study_id):
    c = client(settings)
    c.get("/s/t1")
    c.post("/s/t1/consent", data={"decision": "agree"})
    r = c.post("/s/t1/demographics", data={
        "age_band": "25-34", "gender": "female", "familiarity": "3", "prior_studies": "no",
        "screen": "390x844", "viewport": "<script>", "pointer": "laser"})
    assert r.status_code == 200 and "How it works" in r.text  # on to the instructions
    with session_factory(settings.database_url)() as s:
        answers = s.scalar(select(Participant)).demographics
    assert (answers["screen"], answers["viewport"], answers["pointer"]) == ("390x844", None, None)


def test_an_error_page_says_answers_are_saved_only_to_someone_answering(settings, study_id):
    anonymous = client(settings)
    page = anonymous.get("/s/no-such-study")
    assert page.status_code == 404 and "answers so far are saved" not in page.text
    assert "go back to the link you were given" in page.text
    participant = client(settings)
    start(participant, "ERR1")
    page = participant.get("/s/no-such-study")
    assert page.status_code == 404 and "answers so far are saved" in page.text


def test_the_clip_page_has_a_heading_and_the_dashboard_says_yes_or_no(settings, study_id):
    from server_fixtures import login

    from app.services.accounts import create_user

    c = client(settings)
    page = start(c, "HEAD1")
    assert re.search(r"<h1[^>]*>Practice video</h1>", page.text)
    # a study clip's heading names its block and its place in the block
    clip = past_practice(c, page)
    headings = []
    while len(headings) < 4:
        if 'id="view-data"' in clip.text:
            headings.append(re.search(r"<h1[^>]*>([^<]*)</h1>", clip.text).group(1))
            view = view_of(clip.text)
            draw(c, view, 0)
            assert c.post(f"/api/views/{view['key']}/complete").status_code == 200
            clip = c.get(view["next"])
        else:  # the block's questionnaire
            key = re.search(r'name="key" value="([^"]+)"', clip.text).group(1)
            clip = c.post("/s/t1/likert", data={"key": key, **{f"q{i}": "3" for i in range(1, 7)}})
    assert [h.split(" · ", 1)[1] for h in headings] == [
        "block 1 of 2 · clip 1 of 3", "block 1 of 2 · clip 2 of 3",
        "block 1 of 2 · clip 3 of 3", "block 2 of 2 · clip 1 of 3"]
    assert headings[0].split(" · ")[0] in ("Robot A", "Robot B")
    with session_factory(settings.database_url)() as s:
        create_user(s, "alice", "correct horse battery")
        s.commit()
        p = s.scalar(select(Participant))
        p.demographics = {**p.demographics, "prior_studies": False}
        s.commit()
        code = f"P{p.id:05d}"
    admin = client(settings)
    assert login(admin).status_code == 200
    html = admin.get(f"/admin/studies/t1/participants/{code}").text
    assert "prior studies <strong>no</strong>" in html
    listing = admin.get("/admin/studies/t1/participants?sort=views").text
    assert re.search(r'<th aria-sort="ascending"><a href="\?sort=views&amp;desc=1">', listing)


def test_declining_gives_the_no_consent_code_and_sends_the_participant_on(settings, study_id):
    """A decline gets the study's "no consent" code and is sent to its address (Prolific's
    return link), as the end page does with the completion code; only web addresses are
    accepted for either redirect."""
    from pydantic import ValidationError

    from study.protocol import StudyConfig

    c = client(settings)
    plain = c.post("/s/t1/consent", data={"decision": "decline"}).text
    assert "You can close this page" in plain and 'id="code"' not in plain
    with session_factory(settings.database_url)() as s:
        study = s.get_one(Study, study_id)
        study.config = {**study.config, "no_consent_code": "NOCONSENT-7",
                        "no_consent_redirect_url": "https://app.prolific.com/submissions/x"}
        s.commit()
        config = study.config
    page = c.post("/s/t1/consent", data={"decision": "decline"}).text
    assert '<b class="code" id="code">NOCONSENT-7</b>' in page
    assert 'data-redirect="https://app.prolific.com/submissions/x"' in page
    assert 'href="https://app.prolific.com/submissions/x"' in page and "redirect.js" in page
    for field in ("redirect_url", "no_consent_redirect_url"):
        with pytest.raises(ValidationError, match="http:// or https://"):
            StudyConfig.model_validate({**config, field: "javascript:alert(1)"})
