"""Shared set-up for the server tests: real clips, real databases (SQLite; PostgreSQL where
one is reachable — required when CI is set), a migrated schema and a study."""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
import uuid
from pathlib import Path

import psycopg
import pytest
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient
from filelock import FileLock

from app.config import Settings
from app.db import get_engine, session_factory, upgrade
from app.main import create_app
from app.services.participants import simulation_token
from app.services.studies import create_study
from app.serving import ServerDidNotStart, free_port, wait_healthy
from study.analysis.person import circle_points
from study.bots import page_json
from study.protocol import StudyConfig
from training.clips import build_clip_set, build_practice_set
from training.config import EnvConfig, RenderConfig
from training.participant_view import workspace_crop
from training.sources import scripted_source

#: The server key of every test server (TestClient's settings and the live ones alike), so a
#: test can derive what the server derives from it (the simulation token).
TEST_SECRET = "test-secret"
PG_ADMIN = os.environ.get("LEGIBLE_TEST_POSTGRES", "postgresql://postgres@127.0.0.1:5432/test")
#: Method names that must never reach a participant (the leak test looks for them).
METHODS = ("fastapp", "effdist")
#: The tests' clips: small, and without anti-aliasing (a fifth of the time per frame);
#: what the pages and the server do with a clip does not depend on its edges.
SMALL_RENDER = RenderConfig(width=160, height=120, fps=15, antialias=0)
#: The same, cropped to the workspace (`legible render --crop workspace`): the study sets'.
SMALL_CROPPED = dataclasses.replace(SMALL_RENDER,
                                    crop=workspace_crop(EnvConfig(), SMALL_RENDER))


def render_test_clips(root: Path) -> Path:
    """Two methods x 3 categories x 2 scenes, plus 2 practice clips, at 160x120 (a session
    of two blocks of one clip per category needs two scenes per category). The study clips
    are cropped to the workspace (`legible render --crop workspace`), the practice clips are
    not, so the pages and the server are tested with both kinds of camera."""
    sources = [scripted_source(m) for m in METHODS]
    build_clip_set(sources, "main", root, per_category=2, seed=0, render=SMALL_CROPPED,
                   workers=2)
    build_practice_set(root, seed=1000, render=SMALL_RENDER)
    return root


def study_config(**overrides) -> StudyConfig:
    values = {"name": "t1", "title": "Test study", "clip_sets": ["main"],
              "practice_set": "practice", "practice_clips": 1,
              "labels": {"fastapp": "Robot A", "effdist": "Robot B"}, "clips_per_category": 1,
              "completion_code": "DONE-42", "redirect_url": None,
              # the HTTP tests complete views at once; the refusal has tests of its own
              "fast_completion": "flag"}
    values.update(overrides)
    return StudyConfig.model_validate(values)


def postgres_url() -> str | None:
    """A fresh PostgreSQL database for one test, or None (skip) where none is reachable."""
    try:
        with psycopg.connect(PG_ADMIN, autocommit=True, connect_timeout=3) as conn:
            name = f"legible_{uuid.uuid4().hex[:12]}"
            conn.execute(f'CREATE DATABASE "{name}"')
    except psycopg.OperationalError as exc:
        if os.environ.get("CI"):
            raise RuntimeError(f"CI needs PostgreSQL at {PG_ADMIN}: {exc}") from exc
        return None
    return PG_ADMIN.rsplit("/", 1)[0].replace("postgresql://", "postgresql+psycopg://") + "/" + name


def drop_postgres(url: str) -> None:
    name = url.rsplit("/", 1)[1]
    get_engine(url).dispose()
    with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(scope="session")
def clips_root(tmp_path_factory) -> Path:
    """The test clips, rendered once per run. Under pytest-xdist each worker has a session
    of its own, so the first to get here renders into a folder they share while the others
    wait on its lock (the tests only read it)."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return render_test_clips(tmp_path_factory.mktemp("server-clips"))
    shared = tmp_path_factory.getbasetemp().parent / "server-clips"
    with FileLock(f"{shared}.lock"):
        if not (shared / "rendered").exists():
            render_test_clips(shared)
            (shared / "rendered").touch()
    return shared


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request, tmp_path):
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'study.db'}"
        return
    url = postgres_url()
    if url is None:
        pytest.skip(f"no PostgreSQL reachable at {PG_ADMIN}")
    yield url
    drop_postgres(url)


@pytest.fixture
def settings(database_url, clips_root, tmp_path) -> Settings:
    upgrade(database_url)
    return Settings(database_url=database_url, clips_dir=clips_root, data_dir=tmp_path,
                    secret_key=TEST_SECRET)


@pytest.fixture
def study_id(settings) -> int:
    with session_factory(settings.database_url)() as session:
        study = create_study(session, study_config(), settings.clips_dir)
        session.commit()
        return study.id


# -- a live server (uvicorn in its own process) -------------------------------------------------
def start_server(settings, port: int, workers: int = 1, **env_vars: str) -> subprocess.Popen:
    env = {**os.environ, "LEGIBLE_DATABASE_URL": settings.database_url,
           "LEGIBLE_CLIPS_DIR": str(settings.clips_dir), "LEGIBLE_DATA_DIR": str(settings.data_dir),
           "LEGIBLE_SECRET_KEY": TEST_SECRET, **env_vars}
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "app.asgi:app", "--host", "127.0.0.1",
                             "--port", str(port), "--workers", str(workers), "--log-level", "warning"],
                            env=env)
    return await_server(proc, port)


def await_server(proc: subprocess.Popen, port: int) -> subprocess.Popen:
    """The server process once it answers on `port` (killed if it never does)."""
    try:
        wait_healthy(f"http://127.0.0.1:{port}", proc, timeout_s=30)
    except ServerDidNotStart:
        proc.kill()
        raise
    return proc


@pytest.fixture
def live(settings, study_id):
    port = free_port()
    proc = start_server(settings, port)
    yield f"http://127.0.0.1:{port}", settings
    proc.terminate()
    proc.wait(10)


# -- driving a participant through HTTP ---------------------------------------------------------
def client(settings) -> TestClient:
    return TestClient(create_app(settings), follow_redirects=True)


def view_of(html: str) -> dict:
    return page_json(html)["view-data"]


def circle(cx, cy, r=12, n=16, t0=0.5, t1=1.0):
    return circle_points(cx, cy, t0, t1, r=r, n=n, wall_ms=1_700_000_000_000)


def draw(c: TestClient, view: dict, goal: int, t0=0.5, t1=1.0, uid=None, display=None):
    """Draw a circle around a goal (in displayed pixels of a display twice the video size)."""
    display = display or (2 * view["width"], 2 * view["height"])
    sx, sy = display[0] / view["width"], display[1] / view["height"]
    gx, gy = view["goals"][goal]
    body = {"uuid": uid or str(uuid.uuid4()), "points": circle(gx * sx, gy * sy, t0=t0, t1=t1),
            "display": list(display), "client_goal": goal, "client_time": "2026-12-13T12:00:00Z"}
    return c.post(f"/api/views/{view['key']}/strokes", json=body)


def start(c: TestClient, pid: str | None = "PID1", simulated: bool = True):
    """Through consent and demographics to the first step. `simulated`: as a bot of
    `legible simulate` (the study's simulation token): the helpers below draw and complete
    at once, with made-up video times, which only a simulated participant's clock allows;
    the tests of the server's clock enrol as people."""
    query = f"?PROLIFIC_PID={pid}&STUDY_ID=S1&SESSION_ID={pid}-s" if pid else ""
    r = c.get(f"/s/t1{query}")
    assert r.status_code == 200 and "I agree" in r.text
    form = {"decision": "agree"}
    if pid:
        form.update(PROLIFIC_PID=pid, STUDY_ID="S1", SESSION_ID=f"{pid}-s")
    if simulated:
        form["simulation"] = simulation_token(TEST_SECRET, "t1")
    r = c.post("/s/t1/consent", data=form)
    assert r.status_code == 200 and "About you" in r.text
    r = c.post("/s/t1/demographics", data={"age_band": "25-34", "gender": "female",
                                          "familiarity": "3", "prior_studies": "no",
                                          "screen": "1440x900", "viewport": "1280x720",
                                          "pointer": "fine"})
    assert r.status_code == 200 and "How it works" in r.text
    return c.get("/s/t1/step")


#: The admin password the tests log in with.
PASSWORD = "correct horse battery"


def login(c: TestClient, name: str = "alice", password: str = PASSWORD):
    """Log in through the real form (its CSRF token from the login page)."""
    page = c.get("/admin/login")
    token = re.search(r'name="csrf" value="([^"]+)"', page.text).group(1)
    return c.post("/admin/login", data={"csrf": token, "username": name, "password": password})


def past_practice(c: TestClient, r):
    """From the practice clip's page to the first study clip's (where the slot is given)."""
    view = view_of(r.text)
    draw(c, view, 0)
    assert c.post(f"/api/views/{view['key']}/complete").status_code == 200
    return c.get(view["next"])


def finish_session(c: TestClient, r, guesses=(0, 2)) -> str:
    """From a step page to the end: `guesses` drawn on every view, Likert answered."""
    while "Thank you!" not in r.text:
        if 'id="view-data"' in r.text:
            view = view_of(r.text)
            for k, goal in enumerate(guesses):
                draw(c, view, goal, 0.4 + k, 0.8 + k)
            assert c.post(f"/api/views/{view['key']}/complete").status_code == 200
            r = c.get(view["next"])
        else:
            key = re.search(r'name="key" value="([^"]+)"', r.text).group(1)
            r = c.post("/s/t1/likert", data={"key": key, **{f"q{i}": str(i % 5 + 1)
                                                             for i in range(1, 7)}})
    return r.text


def complete_session(c: TestClient, pid: str | None, guesses=(0, 2)) -> str:
    """A whole session from the welcome page; returns the end page."""
    return finish_session(c, start(c, pid), guesses)


#: Values for the admin routes' path parameters (the tests that walk every route).
PATH_VALUES = {"study_name": "t1", "kind": "responses", "code": "P00001", "measure": "idle_time_s"}


def every_route(routes):
    """All routes of the app, through included routers (FastAPI >= 0.16x wraps them)."""
    for route in routes:
        inner = getattr(route, "original_router", None)
        yield from every_route(inner.routes) if inner is not None else [route]


def admin_routes(app):
    """(method, path) of every dashboard route but the login form, its parameters filled."""
    for route in every_route(app.routes):
        if isinstance(route, APIRoute) and route.path.startswith("/admin"):
            for method in route.methods:
                if route.path != "/admin/login":
                    yield method, route.path.format(**PATH_VALUES)




# -- a whole study of a clip set: bots on a live server, the export, the analysis -------------
def bot_study(tmp_path: Path, clips: Path, clip_set: str, methods: list[str], bots: int,
              seed: int, behaviour=None, per_category: int = 1, **definition
              ) -> tuple[str, StudyConfig, Path, Path]:
    """A study of `clip_set` (`per_category` clips per category and block, a block per
    method) taken by `bots` Bayes bots (or bots that behave as the BotConfig `behaviour`
    says) through a live server, exported and analysed with the CLI; returns (database URL,
    definition, export folder, analysis folder). `definition`: more of the study's fields.
    The tests of a study with more methods than the paper's, and of a calibration, use it."""
    import asyncio

    from click.testing import CliRunner

    from app.serving import child_server
    from contracts.methods import paper_methods
    from legible.cli import main
    from study.bots import simulate
    from study.config import BotConfig

    url = f"sqlite:///{tmp_path / 'study.db'}"
    upgrade(url)
    config = StudyConfig.model_validate({
        "name": "four", "title": "Four methods", "clip_sets": [clip_set],
        "practice_set": "practice", "practice_clips": 1, "clips_per_category": per_category,
        "methods": methods, "fast_completion": "flag", **definition})
    with session_factory(url)() as session:
        create_study(session, config, clips)
        session.commit()
    env = {"LEGIBLE_DATABASE_URL": url, "LEGIBLE_CLIPS_DIR": str(clips),
           "LEGIBLE_DATA_DIR": str(tmp_path), "LEGIBLE_SECRET_KEY": TEST_SECRET}
    with child_server(env) as base:
        results = asyncio.run(simulate(base, config.name, bots, clips,
                                       behaviour or BotConfig(("bayes",), seed=seed),
                                       simulation_token(TEST_SECRET, config.name),
                                       concurrency=2))
    assert all(r.finished for r in results)
    runner = CliRunner()
    export, out = tmp_path / "export", tmp_path / "analysis"
    r = runner.invoke(main, ["export", "--db", url, "--study", config.name, "--clips",
                             str(clips), "--out", str(export)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(main, ["analyze", "--responses", str(export / "responses.csv"),
                             "--likert", str(export / "likert.csv"), "--out", str(out)])
    assert r.exit_code == 0, r.output
    if set(paper_methods()) <= set(methods):  # the paper's hypotheses, on its methods
        assert "H1: not evaluated" not in r.output
    return url, config, export, out
