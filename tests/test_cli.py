"""The `legible` command line."""

import json
import subprocess
import sys

import pytest
from click.testing import CliRunner

from legible.cli import main

COMMANDS = ["demo", "train", "evaluate", "render", "serve", "admin", "export", "analyze",
            "db", "study", "simulate", "calibrate", "power", "reproduce", "sweep"]


@pytest.mark.parametrize("command", COMMANDS)
def test_every_subcommand_has_help(command):
    result = CliRunner().invoke(main, [command, "--help"])
    assert result.exit_code == 0 and "Usage: main " + command in result.output.replace("legible", "main")


def test_evaluate_runs_scripted_episodes():
    result = CliRunner().invoke(main, ["evaluate", "--controller", "scripted", "--episodes", "12",
                                       "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["episodes"] == 12 and summary["run"] == "controller:scripted"
    assert summary["success_rate"] >= 0.9 and summary["collision_rate"] == 0.0
    assert 0.5 < summary["length_ratio_mean"] < 1.5  # the scripted path is nearly straight


def test_evaluate_needs_a_run_or_a_controller():
    result = CliRunner().invoke(main, ["evaluate", "--episodes", "1"])
    assert result.exit_code == 2 and "RUN directory or --controller" in result.output


def test_console_script_is_installed():
    out = subprocess.run([sys.executable, "-m", "legible.cli", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "train" in out and "demo" in out


@pytest.mark.slow
def test_demo_prepares_the_study_and_prints_the_admin_login(demo_run):
    import re

    from fastapi.testclient import TestClient
    from server_fixtures import login

    from app.config import Settings
    from app.main import create_app

    data, output = demo_run
    assert "participant: http://127.0.0.1:8000/s/demo" in output
    user, password = re.search(r"/admin  \(user (\S+), password (\S+)\)", output).groups()
    again = CliRunner().invoke(main, ["demo", "--no-serve", "--draft", "--data", str(data)])
    assert f"password {password})" in again.output  # kept, not regenerated
    assert oct((data / "admin_password").stat().st_mode)[-3:] == "600"
    settings = Settings(database_url=f"sqlite:///{data / 'demo.db'}", clips_dir=data / "clips",
                        data_dir=data)
    c = TestClient(create_app(settings))
    r = login(c, user, password)
    assert r.status_code == 200 and "Legible robot motion (demo)" in r.text
    welcome = c.get("/s/demo")
    assert welcome.status_code == 200
    assert "Questions: the person running this demo" in welcome.text  # the demo names one
    # three scenes per category for each method: no participant sees a scene twice
    from contracts.manifest import Manifest
    from study.protocol import StudyConfig

    clips = Manifest.read(data / "clips" / "demo").clips
    from collections import Counter
    assert set(Counter((k.method, k.category) for k in clips).values()) == {3}
    # browser-ready at the draft's size (test_clips checks the default settings)
    from training.config import DRAFT_RENDER
    from training.video import probe

    info = probe(data / "clips" / "demo" / clips[0].file)
    assert (info.codec, info.pix_fmt, info.width, info.height) == (
        "h264", "yuv420p", DRAFT_RENDER.width, DRAFT_RENDER.height)
    assert info.profile.startswith("High") and info.moov_before_mdat
    from app.db import session_factory
    from app.models import Study

    with session_factory(settings.database_url)() as s:
        labels = StudyConfig.model_validate(s.query(Study).one().config).labels
    assert sorted(labels) == ["effdist", "fastapp", "trajdist"]
    assert sorted(labels.values()) == ["Robot A", "Robot B", "Robot C"]


def test_a_command_on_a_missing_database_says_so_and_creates_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("LEGIBLE_DATABASE_URL", raising=False)
    for args in (["export", "--study", "demo", "--out", "x"], ["admin", "list"]):
        r = CliRunner().invoke(main, args)
        assert r.exit_code == 1 and f"no database at {tmp_path / 'legible.db'}" in r.output, r.output
    assert list(tmp_path.iterdir()) == []  # no legible.db, no secret_key


def test_serve_and_demo_refuse_a_taken_port_before_any_work(tmp_path, monkeypatch, request):
    """A port in use is named with the option to change it, before the demo renders
    anything or prints addresses that would point at whatever holds the port."""
    import socket

    from app.config import get_settings

    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path / 'study.db'}"
    # `serve --db` sets the variable (its workers read it) and clears the settings cache:
    # both are put back after the test
    monkeypatch.setenv("LEGIBLE_DATABASE_URL", db)
    monkeypatch.delenv("LEGIBLE_DATABASE_URL")
    request.addfinalizer(get_settings.cache_clear)
    made = CliRunner().invoke(main, ["db", "upgrade", "--url", db])
    assert made.exit_code == 0 and f"no database at {tmp_path / 'study.db'}: creating it" \
        in made.output
    again = CliRunner().invoke(main, ["db", "upgrade", "--url", db])
    assert again.exit_code == 0 and "creating" not in again.output
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = str(holder.getsockname()[1])
        served = CliRunner().invoke(main, ["serve", "--port", port, "--db", db])
        assert served.exit_code == 1 and f"127.0.0.1:{port} is in use" in served.output
        assert f"--port {int(port) + 1}" in served.output
        demo = CliRunner().invoke(main, ["demo", "--port", port, "--data", str(tmp_path / "d")])
        assert demo.exit_code == 1 and "is in use" in demo.output
        assert "participant:" not in demo.output and not (tmp_path / "d").exists()
    missing = CliRunner().invoke(main, ["serve", "--db", f"sqlite:///{tmp_path / 'none.db'}"])
    assert missing.exit_code == 1 and f"no database at {tmp_path / 'none.db'}" in missing.output


def test_db_upgrade_names_its_revision_and_study_list_shows_every_study(tmp_path, clips_root):
    """`legible db upgrade` says which revision it reached and from where; `legible study
    list` names each study with its status, its participants (completed of enrolled, the
    pilots apart) and its clip sets."""
    from alembic.script import ScriptDirectory
    from server_fixtures import TEST_SECRET, client, complete_session, start, study_config
    from sqlalchemy import select

    from app.config import Settings
    from app.db import alembic_config, session_factory
    from app.models import Participant
    from app.services.studies import create_study

    url = f"sqlite:///{tmp_path / 'study.db'}"
    head = ScriptDirectory.from_config(alembic_config(url)).get_current_head()
    made = CliRunner().invoke(main, ["db", "upgrade", "--url", url])
    assert made.exit_code == 0 and f"revision {head} (from an empty database)" in made.output
    again = CliRunner().invoke(main, ["db", "upgrade", "--url", url])
    assert f"revision {head} (already at it)" in again.output
    empty = CliRunner().invoke(main, ["study", "list", "--db", url])
    assert empty.exit_code == 0 and "no studies yet" in empty.output
    with session_factory(url)() as session:
        create_study(session, study_config(), clips_root)
        create_study(session, study_config(name="t2", title="Other"), clips_root)
        session.commit()
    settings = Settings(database_url=url, clips_dir=clips_root, data_dir=tmp_path,
                        secret_key=TEST_SECRET)
    complete_session(client(settings), "DONE1")
    start(client(settings), "HALFWAY")
    start(client(settings), "PREVIEW")
    with session_factory(url)() as session:  # as the dashboard's preview marks its session
        session.scalar(select(Participant).where(Participant.external_id == "preview")).pilot = True
        session.commit()
    listed = CliRunner().invoke(main, ["study", "list", "--db", url])
    assert listed.exit_code == 0, listed.output
    lines = listed.output.splitlines()
    assert lines[0].split() == ["study", "status", "participants", "clip", "sets"]
    assert lines[1].split() == ["t1", "open", "1/2", "completed", "(+1", "pilot)", "main"]
    assert lines[2].split() == ["t2", "open", "0/0", "completed", "main"]


def test_study_create_needs_a_contact_unless_it_is_a_pilot(tmp_path, clips_root, monkeypatch,
                                                          request):
    """The pages tell participants to write to the researcher: `legible study create`
    refuses a definition without a `contact`, saying what to add, and creates nothing;
    --pilot allows it; with a contact it is created."""
    from app.config import get_settings

    url = f"sqlite:///{tmp_path / 'study.db'}"
    for name, value in (("LEGIBLE_DATABASE_URL", url), ("LEGIBLE_CLIPS_DIR", str(clips_root)),
                        ("LEGIBLE_DATA_DIR", str(tmp_path))):
        monkeypatch.setenv(name, value)
    get_settings.cache_clear()
    request.addfinalizer(get_settings.cache_clear)
    assert CliRunner().invoke(main, ["db", "upgrade", "--url", url]).exit_code == 0
    definition = ('name = "{name}"\ntitle = "T"\nclip_sets = ["main"]\npractice_set = "practice"\n'
                  'practice_clips = 1\nclips_per_category = 1\nmethods = ["fastapp", "effdist"]\n')
    bare = tmp_path / "bare.toml"
    bare.write_text(definition.format(name="bare"))
    refused = CliRunner().invoke(main, ["study", "create", str(bare)])
    assert refused.exit_code == 1 and "names no contact" in refused.output, refused.output
    assert 'contact = "Name, address"' in refused.output and "--pilot" in refused.output
    assert "no studies yet" in CliRunner().invoke(main, ["study", "list"]).output
    trial = CliRunner().invoke(main, ["study", "create", str(bare), "--pilot"])
    assert trial.exit_code == 0 and "study 'bare' created" in trial.output, trial.output
    named = tmp_path / "named.toml"
    named.write_text(definition.format(name="named") + 'contact = "Ada, ada@example.org"\n')
    made = CliRunner().invoke(main, ["study", "create", str(named)])
    assert made.exit_code == 0 and "study 'named' created" in made.output, made.output
