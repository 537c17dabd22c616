"""End to end in a real browser: Debian's Chromium driven by Playwright against a live
uvicorn server. A participant completes 1 practice + 2 blocks x 3 clips by drawing on the
playing videos (changing one guess), answers the Likert items, and the database then holds
exactly the expected strokes and answers. Run on a laptop viewport with a mouse and on a
phone viewport with touch (where autoplay is refused and "tap to start" is used)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import httpx
import pytest
from server_fixtures import free_port, start_server
from sqlalchemy import select

from app.db import session_factory
from app.models import LikertAnswer, Participant, SessionItem, Stroke

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
#: axe-core, vendored (tests/vendor/README.md): every page is checked for accessibility.
AXE = Path(__file__).resolve().parent / "vendor" / "axe-4.14.1.min.js"
ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts"
if os.environ.get("CI") and not Path(CHROMIUM).exists():  # CI must not pass without them
    raise RuntimeError(f"CI needs Debian's chromium at {CHROMIUM} for the browser tests "
                       "(`make browser` installs it)")
pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(),
                                reason="Debian's chromium is not installed (apt-get install chromium)")


def on(database: str):
    """Run a browser test on one database only. The pages do not depend on it: the HTTP
    tests cover every route on both, and the browser tests that are about the data (taps
    and refusals, a server killed mid-session, two workers) still run on both. Of the two
    whole sessions, the laptop runs on SQLite and the phone on PostgreSQL, so each database
    still serves one real browser from consent to completion."""
    return pytest.mark.parametrize("database_url", [database], indirect=True)


def launch(playwright):
    args = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--no-first-run",
            "--autoplay-policy=no-user-gesture-required"]
    return playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=args)


def goal_on_screen(page, goal: int) -> tuple[float, float]:
    box = page.locator("#overlay").bounding_box()
    view = page.evaluate("JSON.parse(document.getElementById('view-data').textContent)")
    gx, gy = view["goals"][goal]
    return box["x"] + gx * box["width"] / view["width"], box["y"] + gy * box["height"] / view["height"]


def circle_points(cx, cy, r=14, n=14):
    import math
    return [(cx + r * math.cos(2 * math.pi * k / n), cy + r * math.sin(2 * math.pi * k / n))
            for k in range(n + 1)]


def draw_mouse(page, goal):
    pts = circle_points(*goal_on_screen(page, goal))
    page.mouse.move(*pts[0])
    page.mouse.down()
    for p in pts[1:]:
        page.mouse.move(*p, steps=2)
    page.mouse.up()


def draw_touch(page, cdp, goal):
    pts = circle_points(*goal_on_screen(page, goal))
    cdp.send("Input.dispatchTouchEvent",
             {"type": "touchStart", "touchPoints": [{"x": pts[0][0], "y": pts[0][1]}]})
    for x, y in pts[1:]:
        cdp.send("Input.dispatchTouchEvent", {"type": "touchMove", "touchPoints": [{"x": x, "y": y}]})
    cdp.send("Input.dispatchTouchEvent", {"type": "touchEnd", "touchPoints": []})


class Audit:
    """axe-core over the pages a test passes through, each kind of page once: the critical
    and serious violations found (rule, impact, the first element), by page. The page's
    context needs `bypass_csp` (axe is injected as a script)."""

    def __init__(self) -> None:
        self.checked: list[str] = []
        self.violations: dict[str, list[str]] = {}

    def __call__(self, page, name: str) -> None:
        if name in self.checked:
            return
        self.checked.append(name)
        page.add_script_tag(path=str(AXE))
        found = page.evaluate("""async () => (await axe.run(document, {resultTypes: ["violations"]}))
            .violations.filter(v => v.impact === "critical" || v.impact === "serious")
            .map(v => `${v.id} (${v.impact}): ${v.nodes[0].target.join(" ")}`)""")
        if found:
            self.violations[name] = found


def same(message: str) -> str:
    """The pages' own language (English): a message is what it says."""
    return message


def page_kind(page) -> str:
    """What the page is, as its data says (templates/base.html), in any language."""
    return page.evaluate("JSON.parse(document.getElementById('page-data').textContent).page")


def begin(page, base: str, pid: str, study: str = "t1", audit=None, tr=same) -> None:
    """Consent, demographics and instructions, up to the practice clip; `tr` gives a
    button's text in the study's language."""
    audit = audit or (lambda page, name: None)
    page.goto(f"{base}/s/{study}?PROLIFIC_PID={pid}")
    audit(page, "welcome")
    page.click(f"text={tr('I agree, start')}")
    audit(page, "demographics")
    page.select_option("select[name=age_band]", "25-34")
    page.select_option("select[name=gender]", "prefer not to say")
    page.check("input[name=familiarity][value='4']")
    # every choice is a box of at least 44 x 44 px, as the Likert options are
    for choice in ("familiarity", "prior_studies"):
        for box in page.locator(f"input[name={choice}]").evaluate_all(
                "inputs => inputs.map(i => i.closest('label').getBoundingClientRect())"
                ".map(r => [r.width, r.height])"):
            assert min(box) >= 44, (choice, box)
    page.check("input[name=prior_studies][value='no']")
    page.click(f"text={tr('Continue')}")
    page.locator(f"text={tr('Start the practice')}").wait_for()
    audit(page, "instructions")
    with page.expect_navigation():
        page.click(f"text={tr('Start the practice')}")


#: The practice clip's hint once it shows the answer (static/draw.js), right or wrong.
ANSWER_HINTS = ("The robot was reaching for the ball in the green dashed ring: you got it. "
                "Press Next to begin the study.",
                "The robot was reaching for the ball in the green dashed ring, not the one you "
                "chose. Press Next to begin the study.")
DONE_HINT = "Happy with your guess? Press Next (or draw again to change it)."


def run_participant(page, base: str, pid: str, draw, tap_to_start: bool, shot: Path,
                    audit=None, study: str = "t1", tr=same) -> list[tuple[str, int]]:
    """Walk the whole study; returns the (view key, goal) of every stroke drawn. `audit`
    (an Audit) checks each kind of page it passes; `tr` gives a text in the study's
    language."""
    audit = audit or (lambda page, name: None)
    begin(page, base, pid, study=study, audit=audit, tr=tr)
    drawn, clips = [], 0
    while True:
        if page.locator("#view-data").count():
            key = page.evaluate("JSON.parse(document.getElementById('view-data').textContent).key")
            if tap_to_start:
                page.locator("#tap").wait_for(state="visible")
                page.locator("#tap").tap()
            page.wait_for_function("document.getElementById('clip').currentTime > 0.4")
            assert page.locator("#next").is_disabled()
            if clips == 1:  # change one guess: first goal 0, then goal 1
                draw(page, 0)
                drawn.append((key, 0))
                page.wait_for_timeout(200)
            draw(page, 1)
            drawn.append((key, 1))
            if clips == 1 and not shot.exists():
                page.screenshot(path=str(shot))
            page.wait_for_function("!document.getElementById('next').disabled", timeout=30000)
            hint = page.locator("#hint").inner_text()
            audit(page, "practice clip" if clips == 0 else "clip")
            if clips == 0:  # the practice shows its answer once guessed and played
                assert hint in [tr(h) for h in ANSWER_HINTS], hint
                page.screenshot(path=str(shot.with_name(shot.stem + "-practice-answer.png")))
            else:  # a study clip never does
                assert hint == tr(DONE_HINT), hint
            with page.expect_navigation():
                page.click("#next")
            clips += 1
        elif page_kind(page) == "likert":
            boxes = [page.locator(f"input[name=q1][value='{v}']").locator("xpath=..").bounding_box()
                     for v in range(1, 6)]
            assert all(b["width"] >= 44 and b["height"] >= 44 for b in boxes), boxes  # targets
            assert len({round(b["y"]) for b in boxes}) == 1  # one row: no option wraps
            page.screenshot(path=str(shot.with_name(shot.stem + "-likert.png")), full_page=True)
            audit(page, "questionnaire")
            for q in range(1, 7):
                page.check(f"input[name=q{q}][value='{(q % 5) + 1}']")
            with page.expect_navigation():
                page.click(f"text={tr('Continue')}")
        else:
            page.locator("#code").wait_for(state="visible")
            assert page.locator("#code").inner_text() == "DONE-42"
            for code in ("#code", "#personal"):  # each code on one line, even on a phone
                rects = page.locator(code).evaluate("e => e.getClientRects().length")
                assert rects == 1, (code, rects)
            audit(page, "end")
            return drawn


@on("sqlite")
def test_a_reloaded_clip_is_offered_again_and_replays_from_the_start(live):
    """A reload in the middle of a study clip does not skip it: the page says it was
    interrupted and how many more interruptions the study allows, its button shows the
    same clip again from the start, and the replayed view's strokes fit the server's clock."""
    from playwright.sync_api import sync_playwright

    base, settings = live
    shot = artifact("replay.png")
    with sync_playwright() as pw:
        browser = launch(pw)
        page = browser.new_page(viewport={"width": 1280, "height": 800}, bypass_csp=True)
        begin(page, base, "RELOADER")
        page.wait_for_function("document.getElementById('clip').currentTime > 0.3")
        draw_mouse(page, 0)
        page.wait_for_function("!document.getElementById('next').disabled", timeout=30000)
        with page.expect_navigation():
            page.click("#next")
        key = page.evaluate("JSON.parse(document.getElementById('view-data').textContent).key")
        page.wait_for_function("document.getElementById('clip').currentTime > 0.5")
        page.reload()
        assert page_kind(page) == "replay"
        assert "after 3 more interruptions" in page.inner_text("main")
        page.screenshot(path=str(shot))
        with page.expect_navigation():
            page.click("text=Watch it again")
        again = page.evaluate("JSON.parse(document.getElementById('view-data').textContent)")
        assert again["key"] == key and page.evaluate("document.getElementById('clip').currentTime") < 0.5
        page.wait_for_function("document.getElementById('clip').currentTime > 0.5")
        draw_mouse(page, 1)
        page.wait_for_function("!document.getElementById('next').disabled", timeout=30000)
        browser.close()
    with session_factory(settings.database_url)() as s:
        item = s.scalar(select(SessionItem).where(SessionItem.key == key))
        assert (item.status, item.replays) == ("started", 1)
        last = s.scalars(select(Stroke).where(Stroke.item_id == item.id)
                         .order_by(Stroke.id.desc())).first()
        assert last.goal == 1 and last.clock is None


def check_database(settings, pid: str, drawn: list[tuple[str, int]], viewport_width: int) -> None:
    with session_factory(settings.database_url)() as s:
        p = s.scalar(select(Participant).where(Participant.external_id == pid.casefold()))
        assert p.status == "completed"
        rows = s.execute(select(SessionItem.key, Stroke.goal).join(Stroke, Stroke.item_id == SessionItem.id)
                         .where(SessionItem.participant_id == p.id).order_by(Stroke.id)).all()
        assert [tuple(r) for r in rows] == drawn  # exactly the strokes drawn, resolved alike
        strokes = s.scalars(select(Stroke).join(SessionItem).where(SessionItem.participant_id == p.id)).all()
        assert all(st.client_goal == st.goal and st.end_s >= st.start_s > 0 for st in strokes)
        # a real browser's strokes fit the server's clock, within the default tolerance
        assert all(st.clock is None and st.server_lag_s <= 1.0 for st in strokes), \
            [(st.clock, st.server_lag_s) for st in strokes]
        # each stroke keeps the video's size on screen: the clips' 4:3, within the viewport
        assert all(0 < st.display_w <= viewport_width and st.display_h == pytest.approx(
            st.display_w * 3 / 4, rel=0.02) for st in strokes)
        answers = s.scalars(select(LikertAnswer).join(SessionItem)
                            .where(SessionItem.participant_id == p.id)).all()
        assert sorted((a.question, a.value) for a in answers) == sorted(
            [(q, q % 5 + 1) for q in range(1, 7)] * 2)


def artifact(name: str) -> Path:
    """A fresh path for a screenshot kept after the run (test-artifacts/)."""
    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / name
    path.unlink(missing_ok=True)
    return path


@on("sqlite")
def test_participant_on_a_laptop(live):
    from playwright.sync_api import sync_playwright

    base, settings = live
    shot = artifact("drawing-laptop.png")
    with sync_playwright() as pw:
        browser = launch(pw)
        # bypass_csp: Playwright evaluates its waits as strings, which our CSP (rightly) forbids
        page = browser.new_page(viewport={"width": 1280, "height": 900}, bypass_csp=True)
        audit = Audit()
        drawn = run_participant(page, base, "LAPTOP", draw_mouse, False, shot, audit)
        browser.close()
    assert len(drawn) == 8 and shot.stat().st_size > 0
    # axe-core on every participant page: no critical or serious violation
    assert audit.checked == ["welcome", "demographics", "instructions", "practice clip",
                             "clip", "questionnaire", "end"]
    assert audit.violations == {}
    check_database(settings, "LAPTOP", drawn, 1280)
    with session_factory(settings.database_url)() as s:  # the device, as the page saw it
        device = s.scalar(select(Participant).where(Participant.external_id == "laptop")).demographics
    assert device["viewport"] == "1280x900" and device["pointer"] == "fine"


@on("postgresql")
def test_participant_on_a_phone_with_touch(live):
    """A whole session by touch, of one category per block (every kind of page, each clip
    page drawn on with a finger; the laptop walks all three categories)."""
    from playwright.sync_api import sync_playwright
    from server_fixtures import study_config

    from app.services.studies import create_study

    base, settings = live
    with session_factory(settings.database_url)() as s:
        create_study(s, study_config(name="phone", categories=["middle"]), settings.clips_dir)
        s.commit()
    shot = artifact("drawing-phone.png")
    with sync_playwright() as pw:
        browser = launch(pw)
        context = browser.new_context(viewport={"width": 390, "height": 844}, has_touch=True,
                                      is_mobile=True, device_scale_factor=2, bypass_csp=True)
        # iOS refuses play() without a user gesture; headless Chromium plays muted video
        # anyway, so the refusal is emulated: play() rejects unless a gesture is active.
        context.add_init_script("""
            const realPlay = HTMLMediaElement.prototype.play;
            HTMLMediaElement.prototype.play = function () {
              if (!(navigator.userActivation && navigator.userActivation.isActive))
                return Promise.reject(new DOMException("play() needs a user gesture", "NotAllowedError"));
              return realPlay.call(this);
            };""")
        page = context.new_page()
        cdp = context.new_cdp_session(page)
        audit = Audit()
        drawn = run_participant(page, base, "PHONE", lambda p, g: draw_touch(p, cdp, g), True,
                                shot, audit, study="phone")
        browser.close()
    check_database(settings, "PHONE", drawn, 390)
    assert len(audit.checked) == 7 and audit.violations == {}  # axe-core, on the phone too


#: Words of English that no German sentence of the pages holds: one of them on a German
#: page is a string the catalog misses or a page never marked.
ENGLISH_WORDS = {"the", "and", "you", "your", "please", "this", "with", "what", "which",
                 "of", "to", "is", "are", "was", "for", "next", "continue", "thank", "draw"}


@on("sqlite")
def test_a_participant_session_in_german_shows_no_untranslated_string(settings, study_id):
    """A study in German (`language = "de"`, its own texts written in German), walked in
    the browser from consent to the end page, plus an error page outside any study route:
    every page says lang="de", shows no English string of the catalog and no English word,
    and the scripts' hints (the practice answer, the "happy with your guess" hint) come
    from the catalog too. That the catalog covers every marked string of the sources is
    `legible i18n check` (tests/test_languages.py)."""
    import re

    from playwright.sync_api import sync_playwright
    from server_fixtures import study_config

    from app.i18n import translator
    from app.services.studies import create_study
    from legible.catalogs import template

    with session_factory(settings.database_url)() as s:
        # one category per block: every kind of page twice, at a third of the session's
        # real-time playing (the laptop and the phone walk the whole protocol)
        create_study(s, study_config(name="de1", language="de", title="Teststudie",
                                     labels={"fastapp": "Roboter A", "effdist": "Roboter B"},
                                     contact="studie@example.org", categories=["middle"]),
                     settings.clips_dir)
        s.commit()
    tr = translator("de").gettext
    seen: list[tuple[str, str, str]] = []
    audit = Audit()

    def look(page, name: str) -> None:
        codes = [page.locator(c).inner_text() for c in ("#code", "#personal")
                 if page.locator(c).count()]
        text = page.inner_text("body")
        for code in codes:  # the completion and personal codes are no words
            text = text.replace(code, "")
        seen.append((name, text, page.evaluate("document.documentElement.lang")))
        audit(page, name)

    port = free_port()
    base = f"http://127.0.0.1:{port}"
    proc = start_server(settings, port)
    shot = artifact("drawing-german.png")
    try:
        with sync_playwright() as pw:
            browser = launch(pw)
            page = browser.new_page(viewport={"width": 1280, "height": 900}, bypass_csp=True)
            drawn = run_participant(page, base, "DEUTSCH", draw_mouse, False, shot, look,
                                    study="de1", tr=tr)
            # a page of no study's route speaks the language of the study just taken part in
            assert page.goto(f"{base}/s/keine-studie").status == 404
            look(page, "error")
            browser.close()
    finally:
        proc.terminate()
        proc.wait(10)
    check_database(settings, "DEUTSCH", drawn, 1280)
    assert [name for name, _, _ in seen] == ["welcome", "demographics", "instructions",
                                             "practice clip", "clip", "questionnaire", "clip",
                                             "questionnaire", "end", "error"]
    english = set()
    for message in template():
        for text in ([message.id] if isinstance(message.id, str) else message.id or ()):
            if text and "%(" not in text and "<" not in text and tr(text) != text:
                english.add(text)
    for name, text, lang in seen:
        assert lang == "de", name
        left = sorted(m for m in english if re.search(rf"(?<!\w){re.escape(m)}(?!\w)", text))
        assert not left, (name, left)
        words = set(re.findall(r"[a-z]+", text.lower())) & ENGLISH_WORDS
        assert not words, (name, words, text)
    assert "Es dauert etwa" in seen[0][1]  # the welcome page's own sentence, in German
    assert tr("There is no study at this address.") in seen[-1][1]
    assert audit.violations == {}


def test_taps_refused_strokes_and_streamed_playback(settings, study_id):
    """A tap is no guess (a hint says so), a stroke the server refuses is shown as not saved
    (and its highlight removed), and a clip streamed no faster than it plays (a 2 kB head:
    the small test clips are streamed through) still plays through without stalling."""
    from playwright.sync_api import sync_playwright

    port = free_port()
    base = f"http://127.0.0.1:{port}"
    proc = start_server(settings, port, LEGIBLE_VIDEO_HEAD_BYTES="2000",
                        LEGIBLE_VIDEO_LEAD_S="1.0")
    shot = artifact("not-saved.png")
    try:
        with sync_playwright() as pw:
            browser = launch(pw)
            page = browser.new_page(viewport={"width": 1280, "height": 900}, bypass_csp=True)
            page.add_init_script("""
                window.playback = {waiting: 0, stalled_ms: 0, since: null, playing: null, ended: null};
                document.addEventListener("waiting", () => {
                  window.playback.waiting++; window.playback.since = performance.now(); }, true);
                document.addEventListener("playing", () => {
                  const now = performance.now();
                  if (window.playback.since !== null && window.playback.playing !== null)
                    window.playback.stalled_ms += now - window.playback.since;
                  window.playback.since = null;
                  if (window.playback.playing === null) window.playback.playing = now; }, true);
                document.addEventListener("ended", () => window.playback.ended = performance.now(), true);""")
            begin(page, base, "TAPS")
            page.wait_for_function("document.getElementById('clip').currentTime > 0.3")
            x, y = goal_on_screen(page, 0)
            page.mouse.click(x, y)  # a tap on a ball
            assert "That was a tap" in page.locator("#hint").inner_text()
            # the next stroke reaches the real server with a goal the clip does not have
            page.route("**/strokes", lambda route: route.continue_(
                post_data=route.request.post_data.replace('"client_goal":1', '"client_goal":50')))
            draw_mouse(page, 1)
            page.wait_for_function("document.getElementById('status').textContent.includes('not saved')")
            page.screenshot(path=str(shot))
            page.unroute("**/strokes")
            page.wait_for_function("window.playback.ended !== null", timeout=30000)
            assert page.locator("#next").is_disabled()  # the refused guess is no guess
            draw_mouse(page, 2)
            page.wait_for_function("!document.getElementById('next').disabled")
            playback = page.evaluate("window.playback")
            duration = page.evaluate("document.getElementById('clip').duration")
            browser.close()
    finally:
        proc.kill()
        proc.wait(10)
    played = (playback["ended"] - playback["playing"]) / 1000
    # What a viewer would see is the time the picture stood still, not how often the browser
    # said "waiting": on a loaded machine it fires for a few milliseconds now and then (2 in
    # one CI run, with the whole clip played in 4.15 s of its 4.13).
    assert playback["stalled_ms"] < 300 and abs(played - duration) < 0.6, (playback, duration)
    with session_factory(settings.database_url)() as s:
        goals = s.scalars(select(Stroke.goal).order_by(Stroke.id)).all()
    assert goals == [None, 2]  # the tap (no goal) and the last guess; the refused one is not stored


def test_server_killed_mid_session_loses_nothing(settings, study_id):
    """SIGKILL the server while the participant keeps drawing: after a restart the session
    resumes, no acknowledged stroke is missing and the queued one arrives."""
    from playwright.sync_api import sync_playwright

    port = free_port()
    base = f"http://127.0.0.1:{port}"
    proc = start_server(settings, port)
    try:
        with sync_playwright() as pw:
            browser = launch(pw)
            page = browser.new_page(viewport={"width": 1000, "height": 800}, bypass_csp=True)
            begin(page, base, "CRASH")
            key = page.evaluate("JSON.parse(document.getElementById('view-data').textContent).key")
            page.wait_for_function("document.getElementById('clip').currentTime > 0.3")
            draw_mouse(page, 0)
            page.wait_for_function("Outbox.size() === 0")  # acknowledged
            proc.kill()  # SIGKILL: no shutdown, no flush
            proc.wait(10)
            draw_mouse(page, 2)  # drawn while the server is down
            page.wait_for_timeout(1500)
            assert page.evaluate("Outbox.size()") == 1  # kept in localStorage, retrying
            proc = start_server(settings, port)
            page.wait_for_function("Outbox.size() === 0", timeout=40000)  # delivered after restart
            with page.expect_navigation():
                page.reload()  # the participant resumes at their place
            assert page.locator("#view-data").count() == 1
            resumed = page.evaluate("JSON.parse(document.getElementById('view-data').textContent).key")
            browser.close()
    finally:
        proc.kill()
        proc.wait(10)
    assert resumed == key  # the practice starts again where a study clip would move on
    with session_factory(settings.database_url)() as s:
        item = s.scalar(select(SessionItem).where(SessionItem.key == key))
        goals = s.scalars(select(Stroke.goal).where(Stroke.item_id == item.id).order_by(Stroke.id)).all()
        assert goals == [0, 2] and item.status == "started"


def test_two_workers_share_assignment_and_idempotency(settings, study_id):
    """Two uvicorn worker processes on one database: concurrent arrivals get balanced,
    distinct enrolments, and one stroke sent many times is stored once."""
    import re
    import uuid
    from concurrent.futures import ThreadPoolExecutor

    port = free_port()
    base = f"http://127.0.0.1:{port}"
    proc = start_server(settings, port, workers=2)

    def stroke(uid: str) -> dict:
        return {"uuid": uid, "points": [[10, 10, 0.5, 1.7e12], [30, 20, 0.6, 1.7e12 + 1],
                                        [10, 40, 0.7, 1.7e12 + 2]],
                "display": [160, 120], "client_goal": 0}

    try:
        def arrive(k):
            with httpx.Client(base_url=base, follow_redirects=True, timeout=30) as c:
                r = c.post("/s/t1/consent", data={"decision": "agree", "PROLIFIC_PID": f"W{k}"})
                assert r.status_code == 200, r.text
                c.post("/s/t1/demographics", data={"age_band": "18-24", "gender": "female",
                                                  "familiarity": "1", "prior_studies": "no"})
                practice = re.search(r'"key": "([^"]+)"', c.get("/s/t1/step").text).group(1)
                c.post(f"/api/views/{practice}/strokes", json=stroke(str(uuid.uuid4())))
                assert c.post(f"/api/views/{practice}/complete").status_code == 200
                page = c.get("/s/t1/step").text  # the first study clip: the slot is given now
                key = re.search(r'"key": "([^"]+)"', page).group(1)
                return dict(c.cookies), key

        with ThreadPoolExecutor(10) as pool:
            sessions = list(pool.map(arrive, range(20)))
        cookies, key = sessions[0]
        uid = str(uuid.uuid4())
        body = stroke(uid)

        def send(_):
            with httpx.Client(base_url=base, cookies=cookies, timeout=30) as c:
                return c.post(f"/api/views/{key}/strokes", json=body).status_code

        with ThreadPoolExecutor(10) as pool:
            codes = list(pool.map(send, range(30)))
    finally:
        proc.terminate()
        proc.wait(10)
    assert codes == [200] * 30
    with session_factory(settings.database_url)() as s:
        slots = [p.slot for p in s.scalars(select(Participant))]
        assert len(slots) == 20 and slots.count(0) == 10 and slots.count(1) == 10
        assert len(s.scalars(select(Stroke).where(Stroke.uuid == uid)).all()) == 1


@on("sqlite")
def test_every_dashboard_page_renders_in_the_browser(live):
    """A researcher logs in through the real form and opens every dashboard page of a study
    with two finished sessions; each page loads with its charts and no console error (a CSP
    violation would be one), and is kept as a screenshot."""
    from playwright.sync_api import sync_playwright
    from server_fixtures import client, complete_session

    from app.services.accounts import create_user

    base, settings = live
    complete_session(client(settings), "PID1")
    # a recruitment ID as long as Prolific's (24 characters): the participants table's
    # widest column, which must not be cut on a 1366 px laptop
    complete_session(client(settings), "5F0C2A9E1B3D4C6A7E8F9012", guesses=(1,))
    with session_factory(settings.database_url)() as s:
        create_user(s, "alice", "correct horse battery")
    pages = {"studies": "/admin", "progress": "/admin/studies/t1",
             "results": "/admin/studies/t1/results",
             "participants": "/admin/studies/t1/participants",
             "participant": "/admin/studies/t1/participants/P00001", "audit": "/admin/audit",
             "new-study": "/admin/studies/new"}
    with sync_playwright() as pw:
        browser = launch(pw)
        ctx = browser.new_context(viewport={"width": 1280, "height": 900}, bypass_csp=True)
        page = ctx.new_page()
        audit = Audit()
        errors: list[str] = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("response", lambda r: errors.append(f"{r.status} {r.url}") if r.status >= 400 else None)
        page.goto(f"{base}/admin/studies/t1")
        assert page.url.endswith("/admin/login")  # anonymous: sent to the login page
        audit(page, "login")
        page.fill("input[name=username]", "alice")
        page.fill("input[name=password]", "correct horse battery")
        with page.expect_navigation():
            page.click("text=Log in")
        for name, path in pages.items():
            page.goto(base + path)
            page.wait_for_load_state("networkidle")
            assert page.locator("h1").count() == 1, name
            broken = page.evaluate("[...document.images].filter(i => !i.naturalWidth).length")
            assert broken == 0, f"{name}: {broken} image(s) did not load"
            page.screenshot(path=str(artifact(f"admin-{name}.png")), full_page=True)
            audit(page, name)
        # a study set up in the form, then piloted with its banner
        page.goto(f"{base}/admin/studies/new")
        page.fill("input[name=name]", "t2")
        page.fill("input[name=title]", "Set up in the browser")
        page.check("input[name='clip_set:main']")
        page.select_option("select[name=practice_set]", "practice")
        page.fill("input[name=clips_per_category]", "1")
        with page.expect_navigation():
            page.click("text=Create as a draft")
        assert page.url.endswith("/admin/studies/t2/edit?saved=1")
        assert page.locator("text=Saved as a draft").count() == 1
        page.screenshot(path=str(artifact("admin-study-draft.png")), full_page=True)
        audit(page, "draft")
        page.goto(f"{base}/admin")
        with page.expect_navigation():
            page.locator("section", has_text="Set up in the browser").locator(
                "text=Run through it (pilot)").click()
        assert page.locator(".pilot-banner").is_visible()
        page.screenshot(path=str(artifact("pilot-banner.png")), full_page=True)
        audit(page, "pilot")
        page.goto(f"{base}/admin/audit")
        assert page.locator("td:text-is('login')").count() == 1  # the audit page: this login
        page.set_viewport_size({"width": 1366, "height": 768})
        page.goto(f"{base}/admin/studies/t1/participants")
        cut = page.evaluate("(() => { const t = document.querySelector('table'); "
                            "return t.scrollWidth - t.clientWidth; })()")
        assert cut <= 0, f"the participants table scrolls {cut} px sideways at 1366 px"
        page.screenshot(path=str(artifact("admin-participants-1366.png")), full_page=True)
        phone = browser.new_context(viewport={"width": 390, "height": 844}, is_mobile=True,
                                    storage_state=ctx.storage_state())
        small = phone.new_page()
        small.goto(f"{base}/admin/studies/t1")
        small.screenshot(path=str(artifact("admin-progress-phone.png")), full_page=True)
        assert small.evaluate("document.documentElement.scrollWidth") <= 400  # no sideways scroll
        browser.close()
    assert errors == [], errors
    # axe-core on every dashboard page: no critical or serious violation
    assert len(audit.checked) == len(pages) + 3 and audit.violations == {}


@on("sqlite")
@pytest.mark.parametrize("width, height", [(1366, 657), (1280, 720), (844, 390), (390, 844)])
def test_the_clip_and_next_fit_the_screen(live, width, height):
    """Laptop screens and a phone either way up: the whole video and Next are visible
    without scrolling (screenshots kept). A phone sideways puts Next beside the video, which
    then takes the height: larger than upright, which asks to be turned."""
    from playwright.sync_api import sync_playwright

    base, _ = live
    with sync_playwright() as pw:
        browser = launch(pw)
        phone = max(width, height) < 900
        page = browser.new_page(viewport={"width": width, "height": height}, bypass_csp=True,
                                has_touch=phone, is_mobile=phone)
        begin(page, base, f"FIT{width}")
        page.wait_for_function("document.getElementById('clip').readyState >= 1")
        stage, button = page.locator("#stage").bounding_box(), page.locator("#next").bounding_box()
        page.screenshot(path=str(artifact(f"fit-{width}x{height}.png")))
        scrolls = page.evaluate("document.documentElement.scrollHeight > window.innerHeight")
        rotate = page.locator("#rotate").is_visible()
        browser.close()
    assert stage["y"] >= 0 and stage["y"] + stage["height"] <= height
    assert stage["x"] >= 0 and stage["x"] + stage["width"] <= width
    assert button["y"] + button["height"] <= height and not scrolls, (stage, button)
    assert stage["width"] / stage["height"] == pytest.approx(160 / 120, rel=0.02)
    # the video takes all the room there is: the page's width, or the height left over
    # (sideways on a phone, with the hint and Next beside it: nearly the whole height)
    assert stage["width"] >= min(width - 34, 960) or stage["height"] >= height - 15 * 16 - 2
    if (width, height) == (844, 390):
        assert stage["height"] >= height - 4 * 16 and button["x"] > stage["x"] + stage["width"]
    assert rotate == (width == 390)  # a phone held upright is asked to turn sideways


@on("sqlite")
def test_a_phone_is_screened_out_of_a_study_that_needs_a_larger_video(settings, study_id):
    """A study that needs its videos 500 px wide and a mouse: upright on a phone the page
    says so before consent and, on agreeing, shows the screen-out code; on a laptop it
    says nothing and the study starts. What the welcome page measures is the width the
    clip page then gives the video (checked on the laptop)."""
    from playwright.sync_api import sync_playwright
    from server_fixtures import study_config

    from app.services.studies import create_study

    with session_factory(settings.database_url)() as s:
        create_study(s, study_config(name="dev", min_video_px=500, require_fine_pointer=True,
                                     screened_out_code="SCREEN-7"), settings.clips_dir)
        s.commit()
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    proc = start_server(settings, port)
    try:
        with sync_playwright() as pw:
            browser = launch(pw)
            phone = browser.new_page(viewport={"width": 390, "height": 844}, has_touch=True,
                                     is_mobile=True, bypass_csp=True)
            phone.goto(f"{base}/s/dev?PROLIFIC_PID=PH1")
            assert phone.locator("#device-notice").is_visible()
            measured = int(phone.locator("input[name=video_px]").input_value())
            assert 300 <= measured < 390 and "pixels" in phone.locator("#device-px").inner_text()
            phone.screenshot(path=str(artifact("screen-out-notice-phone.png")), full_page=True)
            audit = Audit()
            audit(phone, "welcome with the device notice")
            phone.click("text=I agree, start")
            phone.wait_for_selector("#code")
            assert phone.locator("#code").inner_text() == "SCREEN-7"
            phone.screenshot(path=str(artifact("screened-out-phone.png")))
            audit(phone, "screened out")
            phone.goto(f"{base}/s/dev/no-such-page")
            audit(phone, "not found")
            assert audit.violations == {}
            laptop = browser.new_page(viewport={"width": 1366, "height": 768}, bypass_csp=True)
            laptop.goto(f"{base}/s/dev?PROLIFIC_PID=LT1")
            assert not laptop.locator("#device-notice").is_visible()
            welcome_px = int(laptop.locator("input[name=video_px]").input_value())
            begin(laptop, base, "LT1", "dev")
            laptop.wait_for_selector("#stage")
            stage_px = laptop.locator("#stage").bounding_box()["width"]
            browser.close()
    finally:
        proc.kill()
        proc.wait(10)
    assert abs(stage_px - welcome_px) <= 16, (stage_px, welcome_px)  # a scrollbar at most
    with session_factory(settings.database_url)() as s:
        assert s.scalars(select(Participant.external_id)).all() == ["lt1"]  # case-folded


def test_the_accessibility_audit_finds_what_it_should():
    """The audit that the page tests rely on does fail: an image without alt text and a
    form field without a label are critical violations to axe-core."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = launch(pw)
        page = browser.new_page(bypass_csp=True)
        page.set_content('<html lang="en"><head><title>t</title></head><body><main><h1>t</h1>'
                         '<img src="data:image/gif;base64,R0lGODlhAQABAAAAACw="><input type="text">'
                         "</main></body></html>")
        audit = Audit()
        audit(page, "broken")
        browser.close()
    found = " ".join(audit.violations["broken"])
    assert "image-alt (critical)" in found and "label (critical)" in found


@on("sqlite")
def test_a_video_that_cannot_load_is_explained_and_the_participant_goes_on(settings, tmp_path):
    """The study clips' files gone from the server: the page says the video could not be
    loaded, and its one button takes the participant on without it; the view is marked."""
    from playwright.sync_api import sync_playwright
    from server_fixtures import study_config

    from app.services.studies import create_study

    clips = Path(shutil.copytree(settings.clips_dir, tmp_path / "clips"))
    settings = settings.model_copy(update={"clips_dir": clips})
    with session_factory(settings.database_url)() as s:
        create_study(s, study_config(), clips)
        s.commit()
    for video in (clips / "main").glob("*.mp4"):
        video.unlink()
    port = free_port()
    proc = start_server(settings, port)
    shot = artifact("video-failed.png")
    try:
        with sync_playwright() as pw:
            browser = launch(pw)
            page = browser.new_page(viewport={"width": 1280, "height": 800}, bypass_csp=True)
            begin(page, f"http://127.0.0.1:{port}", "NOVIDEO")
            page.wait_for_function("document.getElementById('clip').currentTime > 0.3")
            draw_mouse(page, 0)  # the practice clip is there
            page.wait_for_function("!document.getElementById('next').disabled", timeout=30000)
            with page.expect_navigation():
                page.click("#next")
            key = page.evaluate("JSON.parse(document.getElementById('view-data').textContent).key")
            page.wait_for_function("!document.getElementById('next').disabled", timeout=10000)
            assert page.locator("#next").inner_text() == "Go on without this video"
            assert page.locator("#status").inner_text().startswith(
                "The video could not be loaded. Reload the page to try again, or go on")
            page.screenshot(path=str(shot))
            with page.expect_navigation():
                page.click("#next")
            assert page.evaluate(
                "JSON.parse(document.getElementById('view-data').textContent).key") != key
            browser.close()
    finally:
        proc.kill()
        proc.wait(10)
    with session_factory(settings.database_url)() as s:
        item = s.scalar(select(SessionItem).where(SessionItem.key == key))
        assert (item.status, item.video_failed, item.kind) == ("completed", "missing", "clip")
