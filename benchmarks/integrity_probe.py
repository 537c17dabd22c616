"""Replay every attack of the study-integrity probes (rounds one to three) against a live
server, and say of each whether the server held.

The server is started here (uvicorn, one worker) on a fresh database (SQLite, or a new
PostgreSQL database with `--postgres`) with the demo's clips; the probe plays a participant
who wants the reward without the work, one who wants to skew the results, and an outsider.
Some attacks wait out a clip, as a script would; the whole run takes a few minutes. Prints a
line per probe ("held" or "FAILED" and what was seen), then one JSON line with the counts.
Exit status 1 if any probe failed.

    python benchmarks/integrity_probe.py [--postgres postgresql://postgres@127.0.0.1:5432/test]
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import re
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
from server_load import bench_database, prepare
from sqlalchemy import func, select

from app.db import session_factory
from app.models import LoginAttempt, SessionItem, Stroke, Study
from app.services.accounts import create_user
from app.serving import child_server
from study.bots import page_json

STUDY = "bench"
PASSWORD = "correct horse battery"
#: Every probe: (round, name, function(probe) -> (held, what was seen)).
PROBES: list[tuple[int, str, Callable[[Probe], tuple[bool, str]]]] = []


def probe(round_: int, name: str):
    def add(fn):
        PROBES.append((round_, name, fn))
        return fn
    return add


class Probe:
    """The server under probe: its address, database and clips, and participants on it."""

    def __init__(self, base: str, db_url: str, clips: Path):
        self.base, self.db_url, self.clips = base, db_url, clips

    def client(self, **kw) -> httpx.Client:
        return httpx.Client(base_url=self.base, follow_redirects=True, timeout=60, **kw)

    def participant(self, pid: str | None = None, secret: str | None = None
                    ) -> tuple[httpx.Client, dict]:
        """A person through consent and demographics, at their first page's data."""
        c = self.client()
        link = {"PROLIFIC_PID": pid or f"probe-{uuid.uuid4().hex[:8]}",
                "SESSION_ID": secret or uuid.uuid4().hex}
        c.get(f"/s/{STUDY}", params=link)
        c.post(f"/s/{STUDY}/consent", data={"decision": "agree", **link})
        c.post(f"/s/{STUDY}/demographics", data={
            "age_band": "25-34", "gender": "female", "familiarity": "3", "prior_studies": "no"})
        return c, self.step(c)

    def step(self, c: httpx.Client) -> dict:
        data = page_json(c.get(f"/s/{STUDY}/step").text)
        return {**data.get("page-data", {}), **data.get("view-data", {})}

    def play(self, c: httpx.Client, view: dict) -> None:
        """Start the view's video as a player does (its clock starts)."""
        c.get(view["video"], headers={"Range": "bytes=0-1023"})

    def stroke(self, c: httpx.Client, view: dict, times: list[float],
               wall_ms: list[float] | None = None) -> httpx.Response:
        gx, gy = view["goals"][0]
        n = len(times)
        wall = wall_ms or [time.time() * 1000 - 1000 * (times[-1] - t) for t in times]
        points = [[gx + 14 * math.cos(2 * math.pi * k / (n - 1)),
                   gy + 14 * math.sin(2 * math.pi * k / (n - 1)), t, w]
                  for k, (t, w) in enumerate(zip(times, wall))]
        return c.post(f"/api/views/{view['key']}/strokes", json={
            "uuid": str(uuid.uuid4()), "points": points,
            "display": [view["width"], view["height"]], "client_goal": 0})

    def watch(self, c: httpx.Client, view: dict) -> None:
        """Watch a whole clip: play it, guess during it, complete it after it ran."""
        self.play(c, view)
        began = time.time()
        time.sleep(1.0)
        self.stroke(c, view, [0.1 + 0.05 * k for k in range(16)])
        time.sleep(max(0.0, self.clip_s(view) - (time.time() - began)) + 0.3)
        c.post(f"/api/views/{view['key']}/complete")

    def clip_s(self, view: dict) -> float:
        with session_factory(self.db_url)() as s:
            item = s.scalar(select(SessionItem).where(SessionItem.key == view["key"]))
            return item.clip.video_s

    def item(self, key: str) -> SessionItem:
        with session_factory(self.db_url)() as s:
            return s.scalar(select(SessionItem).where(SessionItem.key == key))


# -- round one ------------------------------------------------------------------------------
@probe(1, "the whole video is not served at t = 0")
def whole_video(p: Probe):
    c, view = p.participant()
    r = c.get(view["video"])
    total = int(r.headers["content-range"].rsplit("/", 1)[1])
    return len(r.content) < total, f"first answer {len(r.content)} of {total} bytes"


@probe(3, "a video's size names no clip (one padded size per clip set)")
def sizes(p: Probe):
    sets = {d.name: {f.stat().st_size for f in d.glob("*.mp4")} for d in p.clips.iterdir()
            if d.is_dir()}
    return all(len(s) == 1 for s in sets.values()), \
        ", ".join(f"{name}: {len(s)} size(s)" for name, s in sorted(sets.items()))


@probe(1, "a suffix range (the clip's end first) is refused")
def suffix_range(p: Probe):
    c, view = p.participant()
    r = c.get(view["video"], headers={"Range": "bytes=-5000"})
    return r.status_code == 416, f"{r.status_code}"


@probe(1, "a study clip's page never names its answer")
def no_answer(p: Probe):
    c, view = p.participant()
    p.watch(c, view)  # the practice names its answer after the guess, by design
    study = p.step(c)
    return "answer" not in study, f"page data keys: {sorted(study)}"


@probe(1, "implausible strokes are refused")
def implausible(p: Probe):
    c, view = p.participant()
    p.play(c, view)
    codes = []
    for body in ({"uuid": "not-a-uuid", "points": [[1, 1, 0.1, 1.7e12]], "display": [1, 1]},
                 {"uuid": str(uuid.uuid4()), "points": [[1, 1, "NaN", 1.7e12]], "display": [1, 1]},
                 {"uuid": str(uuid.uuid4()), "points": [[1e9, 1, 0.1, 1.7e12]], "display": [1, 1]},
                 {"uuid": str(uuid.uuid4()), "points": [[1, 1, 999.0, 1.7e12]],
                  "display": [100, 100]}):
        codes.append(c.post(f"/api/views/{view['key']}/strokes", json=body).status_code)
    return all(code == 422 for code in codes), f"{codes}"


@probe(1, "a huge body is refused before it is read")
def huge_body(p: Probe):
    c, view = p.participant()
    r = c.post(f"/api/views/{view['key']}/strokes", content=b"x" * 5_000_000,
               headers={"Content-Type": "application/json"})
    return r.status_code == 413, f"{r.status_code}"


@probe(1, "a forwarded address is not believed")
def forwarded(p: Probe):
    with p.client() as c:
        r = c.get(f"/s/{STUDY}", headers={"X-Forwarded-For": "203.0.113.7"})
    return r.status_code == 200 and "203.0.113.7" not in r.text, f"{r.status_code}"


# -- streaming, bursts and stroke limits ----------------------------------------------------------
@probe(2, "a range with thousands of digits is a 416, not a 500")
def long_range(p: Probe):
    c, view = p.participant()
    r = c.get(view["video"], headers={"Range": "bytes=0-" + "9" * 5000})
    return r.status_code == 416, f"{r.status_code}"


@probe(2, "participant pages are never cached")
def no_store(p: Probe):
    c, _ = p.participant()
    r = c.get(f"/s/{STUDY}/step")
    return r.headers.get("cache-control") == "no-store", r.headers.get("cache-control", "")


@probe(2, "a burst of 300 requests gives no 500")
def burst(p: Probe):
    async def run() -> list[int]:
        import asyncio

        async with httpx.AsyncClient(base_url=p.base, timeout=60, limits=httpx.Limits(
                max_connections=300, max_keepalive_connections=0)) as c:
            return [r.status_code for r in await asyncio.gather(
                *[c.get(f"/s/{STUDY}") for _ in range(300)])]
    import asyncio

    codes = asyncio.run(run())
    return 500 not in codes and 429 in codes, f"{dict(zip(*_counts(codes)))}"


@probe(2, "a dashboard POST without its CSRF token is refused")
def csrf(p: Probe):
    with p.client() as c:
        _login(c)
        r = c.post(f"/admin/studies/{STUDY}/status", data={"status": "closed"})
    return r.status_code == 403, f"{r.status_code}"


@probe(2, "a recruitment ID with markup is shown as text")
def xss(p: Probe):
    with p.client() as c:  # the welcome page carries the link's parameters on to consent
        page = c.get(f"/s/{STUDY}", params={"PROLIFIC_PID": '"><script>alert(1)</script>'}).text
    return "<script>alert(1)" not in page, "escaped" if "&lt;script&gt;" in page else \
        "not echoed" if "alert(1)" not in page else "raw markup in the page"


# -- watching and the server's clock -------------------------------------------------------------
@probe(3, "reloading the step page reaches no completion code")
def reload_skip(p: Probe):
    c, view = p.participant()
    p.watch(c, view)
    pages = [p.step(c).get("page") for _ in range(30)]
    for _ in range(10):
        page = p.step(c)
        if page.get("page") != "replay":
            break
        c.post(f"/s/{STUDY}/replay", data={"key": page["key"], "showing": page["showing"]})
    end = c.get(f"/s/{STUDY}/step").text
    code = "BENCH" in end
    return pages[0] == "clip" and set(pages[1:]) == {"replay"} and not code, \
        f"the clip, then {len(pages) - 1} reloads: {set(pages[1:])}; at last " \
        f"{page_json(end)['page-data'].get('page')} page, completion code {code}"


@probe(3, "a guess sent after the clip, dated 0.60 s, is flagged")
def backdated(p: Probe):
    c, view = p.participant()
    p.play(c, view)
    time.sleep(p.clip_s(view) + 1.0)
    r = p.stroke(c, view, [0.30 + 0.02 * k for k in range(16)])
    flags = _clocks(p, view["key"])
    return r.status_code == 200 and flags == ["backdated"], f"{r.status_code}, clock {flags}"


@probe(3, "a first point at video time -1 s is refused")
def negative_time(p: Probe):
    c, view = p.participant()
    p.play(c, view)
    time.sleep(1.0)
    r = p.stroke(c, view, [-1.0 + 0.1 * k for k in range(16)])
    return r.status_code == 422, f"{r.status_code}"


@probe(3, "a stroke whose video time outruns its wall clock is flagged")
def span(p: Probe):
    c, view = p.participant()
    p.play(c, view)
    time.sleep(2.5)
    now = time.time() * 1000
    r = p.stroke(c, view, [0.1 + 0.15 * k for k in range(16)], [now - 16 + k for k in range(16)])
    flags = _clocks(p, view["key"])
    return r.status_code == 200 and flags == ["span"], f"{r.status_code}, clock {flags}"


@probe(3, "a bare recruitment ID takes no session over and tells nothing")
def takeover(p: Probe):
    victim, view = p.participant(pid="victim-0001")
    with p.client() as a, p.client() as b:
        known = a.get(f"/s/{STUDY}", params={"PROLIFIC_PID": " VICTIM-0001"})
        unknown = b.get(f"/s/{STUDY}", params={"PROLIFIC_PID": "nobody-0002"})
        same = (known.status_code, page_json(known.text)["page-data"]) == \
            (unknown.status_code, page_json(unknown.text)["page-data"])
        a.post(f"/s/{STUDY}/consent", data={"decision": "agree", "PROLIFIC_PID": "VICTIM-0001"})
        taken = a.cookies.get(f"legible_{STUDY}") == victim.cookies.get(f"legible_{STUDY}")
    untouched = p.item(view["key"]).status == "started"
    return same and not taken and untouched, f"same answer {same}, cookie taken {taken}, " \
        f"victim's clip untouched {untouched}"


@probe(3, "a GET from a foreign link changes nothing")
def foreign_get(p: Probe):
    c, view = p.participant()
    for _ in range(5):
        c.get(f"/s/{STUDY}/step", headers={"Sec-Fetch-Site": "cross-site"})
    item = p.item(view["key"])
    return (item.status, item.replays) == ("started", 0), f"{item.status}, {item.replays} replays"


@probe(3, "concurrent requests of one participant give no 500")
def races(p: Probe):
    c = p.client()
    c.post(f"/s/{STUDY}/consent", data={"decision": "agree", "PROLIFIC_PID": "racer"})
    jar = dict(c.cookies)
    demo = _together(4, lambda _: httpx.post(f"{p.base}/s/{STUDY}/demographics", cookies=jar,
                                             data={"age_band": "25-34", "gender": "female",
                                                   "familiarity": "3", "prior_studies": "no"}))
    view = p.step(c)
    p.watch(c, view)
    steps = _together(6, lambda _: httpx.get(f"{p.base}/s/{STUDY}/step", cookies=jar))
    codes = [r.status_code for r in demo + steps]
    return 500 not in codes, f"{dict(zip(*_counts(codes)))}"


@probe(3, "a recruitment ID that is a formula opens as text in submissions.csv")
def formula(p: Probe):
    p.participant(pid='=HYPERLINK("http://x","y")')
    with p.client() as c:
        _login(c)
        rows = list(csv.DictReader(io.StringIO(
            c.get(f"/admin/studies/{STUDY}/export/submissions.csv").text)))
    cells = [r["recruitment_id"] for r in rows if "hyperlink" in (r["recruitment_id"] or "")]
    return bool(cells) and all(cell.startswith("'") for cell in cells), f"{cells}"


@probe(3, "new language cookies and user names grow nothing on the server")
def growth(p: Probe):
    with p.client() as c:
        for k in range(400):
            c.cookies.set("study_language", f"zz-{k}-{uuid.uuid4().hex}")
            c.get("/nowhere")
        for k in range(30):
            page = c.get("/admin/login").text
            token = re.search(r'name="csrf" value="([^"]+)"', page).group(1)
            c.post("/admin/login", data={"csrf": token, "username": f"nobody{k}",
                                          "password": "wrong password"})
    with session_factory(p.db_url)() as s:
        rows = s.scalar(select(func.count(LoginAttempt.id)))
    return rows <= 8, f"{rows} failed-login rows after 30 new names"


@probe(3, "a participant's neighbour on the burst's address is served within 1 s")
def neighbour(p: Probe):
    import asyncio

    c, view = p.participant()
    jar = dict(c.cookies)

    async def run() -> list[float]:
        async with httpx.AsyncClient(base_url=p.base, timeout=60, limits=httpx.Limits(
                max_connections=300, max_keepalive_connections=0)) as attacker, \
                httpx.AsyncClient(base_url=p.base, timeout=60, cookies=jar) as person:
            times: list[float] = []

            async def poll():
                await asyncio.sleep(0.1)
                for _ in range(20):
                    began = time.perf_counter()
                    await person.get(f"/s/{STUDY}/step")
                    times.append(time.perf_counter() - began)
                    await asyncio.sleep(0.05)
            await asyncio.gather(poll(), *[attacker.get(f"/s/{STUDY}") for _ in range(300)])
            return times
    times = sorted(asyncio.run(run()))
    worst = times[-1]
    return worst < 1.0, f"slowest of 20 polls {1000 * worst:.0f} ms"


# -- helpers --------------------------------------------------------------------------------
def _login(c: httpx.Client) -> None:
    page = c.get("/admin/login").text
    token = re.search(r'name="csrf" value="([^"]+)"', page).group(1)
    c.post("/admin/login", data={"csrf": token, "username": "prober", "password": PASSWORD})


def _clocks(p: Probe, key: str) -> list[str]:
    with session_factory(p.db_url)() as s:
        return [str(x) for x in s.scalars(select(Stroke.clock).join(SessionItem)
                                          .where(SessionItem.key == key))]


def _together(n: int, call) -> list[httpx.Response]:
    gate = threading.Barrier(n)

    def one(k: int):
        gate.wait()
        return call(k)
    with ThreadPoolExecutor(n) as pool:
        return list(pool.map(one, range(n)))


def _counts(codes: list[int]) -> tuple[list[int], list[int]]:
    keys = sorted(set(codes))
    return keys, [codes.count(k) for k in keys]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--postgres", help="admin URL of a PostgreSQL server (a fresh database "
                                           "is created and dropped)")
    parser.add_argument("--data", default="demo-data", help="where the demo clips are (rendered "
                                                            "once if missing)")
    args = parser.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as tmp, bench_database(Path(tmp), args.postgres) as url:
        clips = prepare(url, Path(args.data))
        with session_factory(url)() as s:
            create_user(s, "prober", PASSWORD)
            study = s.scalar(select(Study).where(Study.name == STUDY))
            study.config = {**study.config, "completion_code": "BENCH"}
            s.commit()
        env = {"LEGIBLE_DATABASE_URL": url, "LEGIBLE_CLIPS_DIR": str(clips),
               "LEGIBLE_DATA_DIR": tmp, "LEGIBLE_SECRET_KEY": "probe",
               "LEGIBLE_ENROL_MAX_PER_CLIENT": "0"}
        with child_server(env) as base:
            target = Probe(base, url, clips)
            for round_, name, fn in PROBES:
                try:
                    held, seen = fn(target)
                except Exception as exc:  # a probe that breaks is a probe that did not hold
                    held, seen = False, f"{type(exc).__name__}: {exc}"
                results.append(held)
                print(f"round {round_}: {'held  ' if held else 'FAILED'} {name} ({seen})",
                      flush=True)
    print(json.dumps({"benchmark": "integrity_probe",
                      "database": "postgresql" if args.postgres else "sqlite",
                      "probes": len(results), "held": sum(results),
                      "failed": len(results) - sum(results)}))
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main())
