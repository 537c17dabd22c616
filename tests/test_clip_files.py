"""A study's clip files stay where its participants and its analysis need them: a render keeps
every file a study shows, `legible serve` and opening a study check that they are there, and
a participant whose video cannot be shown goes on without it (the view marked, left out of
the analysis)."""

from __future__ import annotations

import re
import shutil
import socket
from pathlib import Path

import pytest
from click.testing import CliRunner
from server_fixtures import PASSWORD, client, login, past_practice, start, study_config, view_of
from sqlalchemy import select

from app.config import Settings, get_settings
from app.db import session_factory, upgrade
from app.models import SessionItem, Study, StudyClip
from app.services.accounts import create_user
from app.services.exports import Exporter
from app.services.studies import create_study
from app.statuses import StudyStatus
from legible.cli import main

#: `legible render` options that give the server tests' clip set (render_test_clips).
RENDER_MAIN = ["render", "--controller", "fastapp=scripted", "--controller", "effdist=scripted",
               "--set", "main", "--seed", "0", "--width", "160", "--height", "120", "--fps",
               "15", "--antialias", "0", "--crop", "workspace", "--workers", "1"]


@pytest.fixture
def own_clips(clips_root: Path, tmp_path: Path) -> Path:
    """A copy of the test clips that a test may change."""
    return Path(shutil.copytree(clips_root, tmp_path / "clips"))


@pytest.fixture
def own(settings, own_clips) -> Settings:
    """The server's settings (SQLite, PostgreSQL) on that copy."""
    return settings.model_copy(update={"clips_dir": own_clips})


def make_study(url: str, clips: Path, status: StudyStatus = StudyStatus.OPEN) -> None:
    upgrade(url)
    with session_factory(url)() as session:
        create_study(session, study_config(), clips, status=status)
        session.commit()


def remove_a_clip(url: str, clips: Path) -> str:
    """Delete one of the study's clip files; its name."""
    gone = sorted(in_use(url))[0]
    (clips / "main" / gone).unlink()
    return gone


def in_use(url: str) -> set[str]:
    with session_factory(url)() as session:
        return set(session.scalars(select(StudyClip.file).where(StudyClip.clip_set == "main")))


def test_a_render_keeps_every_clip_a_study_shows(clips_root, own, tmp_path):
    """A smaller selection re-rendered into a set a study uses deletes none of the study's
    files; the same render with no study in its database deletes the clips it dropped."""
    url, own_clips = own.database_url, own.clips_dir
    make_study(url, own_clips)
    shown = in_use(url)
    assert len(shown) == 12
    runner = CliRunner()
    result = runner.invoke(main, [*RENDER_MAIN, "--per-category", "1", "--out", str(own_clips),
                                  "--db", url])
    assert result.exit_code == 0, result.output
    assert result.output.strip().endswith(f"{own_clips / 'main' / 'manifest.json'}")
    assert "6 clips" in result.output
    on_disk = {p.name for p in (own_clips / "main").glob("*.mp4")}
    assert shown <= on_disk  # the study's twelve are all still there

    # no study in the database (a SQLite file not there): the six dropped clips go
    fresh = Path(shutil.copytree(clips_root, tmp_path / "fresh"))
    elsewhere = f"sqlite:///{tmp_path / 'none.db'}"
    result = runner.invoke(main, [*RENDER_MAIN, "--per-category", "1", "--out", str(fresh),
                                  "--db", elsewhere])
    assert result.exit_code == 0, result.output
    assert len(list((fresh / "main").glob("*.mp4"))) == 6
    assert not (tmp_path / "none.db").exists()  # looking did not create it


def test_a_render_refuses_when_it_cannot_read_the_study_database(own_clips, tmp_path):
    empty = tmp_path / "empty.db"
    empty.touch()  # there, but no schema: which clips its studies show cannot be known
    before = sorted(p.name for p in (own_clips / "main").iterdir())
    result = CliRunner().invoke(main, [*RENDER_MAIN, "--per-category", "1", "--out",
                                       str(own_clips), "--db", f"sqlite:///{empty}"])
    assert result.exit_code == 1
    assert "keep every clip a study shows" in result.output and "--db" in result.output
    assert sorted(p.name for p in (own_clips / "main").iterdir()) == before


def serve(url: str, clips: Path, monkeypatch):
    """`legible serve` on a port this test holds: it never gets to serve (the port check
    comes after the clip files' check). The command puts --db into the environment for the
    server's workers; monkeypatch takes it out again after the test."""
    monkeypatch.setenv("LEGIBLE_DATABASE_URL", url)
    get_settings.cache_clear()
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        try:
            return CliRunner().invoke(main, ["serve", "--db", url, "--port", str(port)],
                                      env={"LEGIBLE_CLIPS_DIR": str(clips)})
        finally:
            get_settings.cache_clear()


def test_serve_refuses_an_open_study_with_a_missing_clip(own, monkeypatch):
    make_study(own.database_url, own.clips_dir)
    gone = remove_a_clip(own.database_url, own.clips_dir)
    result = serve(own.database_url, own.clips_dir, monkeypatch)
    assert result.exit_code == 1, result.output
    assert "study 't1' (open): 1 clip file(s) missing" in result.output
    assert f"main/{gone}" in result.output and "Restore the files" in result.output


def test_serve_notes_a_draft_with_a_missing_clip_and_goes_on(own, monkeypatch):
    """A draft's missing file is reported but does not stop the server: it goes on to the
    port check (which the held port fails)."""
    make_study(own.database_url, own.clips_dir, status=StudyStatus.DRAFT)
    remove_a_clip(own.database_url, own.clips_dir)
    result = serve(own.database_url, own.clips_dir, monkeypatch)
    assert "note: study 't1' (draft): 1 clip file(s) missing" in result.output
    assert "Restore the files" not in result.output and "is in use" in result.output


def test_a_draft_with_a_missing_clip_cannot_be_opened(own):
    make_study(own.database_url, own.clips_dir, status=StudyStatus.DRAFT)
    with session_factory(own.database_url)() as session:
        create_user(session, "alice", PASSWORD)
    remove_a_clip(own.database_url, own.clips_dir)
    c = client(own)
    login(c)
    page = c.get("/admin")
    token = re.search(r'name="csrf" value="([^"]+)"', page.text).group(1)
    r = c.post("/admin/studies/t1/status", data={"csrf": token, "status": "open"})
    assert r.status_code == 409 and "1 clip file(s) of this study are missing" in r.text
    with session_factory(own.database_url)() as session:
        assert session.scalar(select(Study.status)) == StudyStatus.DRAFT


def test_a_view_whose_video_cannot_be_shown_is_passed_over_and_left_out(own):
    """The page reports the failure (static/draw.js): the view is completed without a guess,
    marked with why (the server knows whether it had the file), counted on the participant
    and exported as unwatched, so the analysis leaves it out."""
    make_study(own.database_url, own.clips_dir)
    c = client(own)
    first = view_of(past_practice(c, start(c, "PID-FAIL")).text)
    with session_factory(own.database_url)() as session:
        item = session.scalar(select(SessionItem).where(SessionItem.key == first["key"]))
        (own.clips_dir / "main" / item.clip.file).unlink()
    assert c.get(first["video"]).status_code == 404
    assert c.post(f"/api/views/{first['key']}/failed").status_code == 200
    assert c.post(f"/api/views/{first['key']}/failed").status_code == 200  # idempotent
    second = view_of(c.get(first["next"]).text)
    assert second["key"] != first["key"]
    assert c.post(f"/api/views/{second['key']}/failed").status_code == 200  # file is there
    with session_factory(own.database_url)() as session:
        items = {i.key: i for i in session.scalars(select(SessionItem))}
        assert (items[first["key"]].status, items[first["key"]].video_failed) == (
            "completed", "missing")
        assert items[second["key"]].video_failed == "player"
        passed = {items[first["key"]].clip.clip_id, items[second["key"]].clip.clip_id}
        exporter = Exporter(session, session.scalar(select(Study)), own.clips_dir)
        responses, people = exporter.frame("responses"), exporter.frame("participants")
    assert people["views_failed"].tolist() == [2]
    assert set(responses["clip"]) == passed  # the two views reached, both passed over
    assert (responses["exclusion_reason"] == "unwatched").all()


def test_only_the_current_view_can_be_passed_over(own):
    make_study(own.database_url, own.clips_dir)
    c = client(own)
    r = past_practice(c, start(c, "PID-NOTNOW"))
    with session_factory(own.database_url)() as session:
        later = session.scalars(select(SessionItem).where(SessionItem.status == "pending")
                                .order_by(SessionItem.position)).first()
    refused = c.post(f"/api/views/{later.key}/failed")
    assert refused.status_code == 409 and "not the current view" in refused.text
    other = client(own)  # another browser, without the participant's cookie
    assert other.post(f"/api/views/{view_of(r.text)['key']}/failed").status_code == 404
