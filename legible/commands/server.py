"""The study server's commands: `legible db`, `legible study`, `legible serve`, `legible demo`,
`legible admin` and `legible export`."""

from __future__ import annotations

import os
import sys
from typing import TYPE_CHECKING

import click

from legible.commands.common import (
    DB_OPTION,
    DEFAULT_DATABASE_URL,
    choose_gl_backend,
    database_session,
    draft_option,
    main,
    methods_option,
)

if TYPE_CHECKING:
    from training.config import RenderConfig


@main.group()
def db() -> None:
    """Database schema (Alembic migrations)."""


@db.command("upgrade")
@click.option("--url", envvar="LEGIBLE_DATABASE_URL", default=DEFAULT_DATABASE_URL,
              show_default=True, help="Database URL (or LEGIBLE_DATABASE_URL).")
def db_upgrade(url: str) -> None:
    """Apply all migrations to the database (a SQLite file that is not there is created,
    saying so)."""
    from app.db import schema_revision, sqlite_file, upgrade

    path = sqlite_file(url)
    before = None
    if path is not None and not path.exists():  # not opened before: upgrade makes it private
        click.echo(f"no database at {path.resolve()}: creating it (give --url or "
                   "LEGIBLE_DATABASE_URL for another)")
    else:
        before, _ = schema_revision(url)
    upgrade(url)
    after, _ = schema_revision(url)
    moved = "already at it" if before == after else f"from {before or 'an empty database'}"
    click.echo(f"database at the latest schema, revision {after} ({moved}): {url}")


@main.group(name="study")
def study_group() -> None:
    """Create and list studies (their definitions: docs/study.md)."""


@study_group.command("create")
@click.argument("toml_file", type=click.Path(exists=True, dir_okay=False))
@click.option("--pilot", is_flag=True,
              help="A trial run: allowed without a contact (the pages tell participants to "
                   "write to the researcher).")
def study_create(toml_file: str, pilot: bool) -> None:
    """Create a study from its TOML definition (docs/study.md, "Running a study"). A study
    needs a `contact` (its welcome and end pages tell participants to write to the
    researcher) unless it is created as a --pilot."""
    from pydantic import ValidationError

    from app.config import get_settings
    from app.db import NotMigrated, check_migrated, session_factory
    from app.services.studies import StudyError, create_study
    from study.protocol import StudyConfig

    settings = get_settings()
    try:
        config = StudyConfig.from_toml(toml_file)
        if config.contact is None and not pilot:
            raise StudyError(
                f"{toml_file}: the study names no contact, and its pages tell participants to "
                'write to the researcher: add contact = "Name, address" (or, for a trial run, '
                "create it with --pilot)")
        check_migrated(settings.database_url)
        with session_factory(settings.database_url)() as session:
            study = create_study(session, config, settings.clips_dir)
            session.commit()
            n = len(study.clips)
    except ValidationError as exc:
        raise click.ClickException(f"{toml_file}: {exc}") from exc
    except (StudyError, NotMigrated) as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(f"study {config.name!r} created with {n} clips: /s/{config.name}")


@study_group.command("list")
@DB_OPTION
def study_list(db_url: str | None) -> None:
    """Every study of the database: its name, status, participants (completed of those
    who consented; pilot sessions apart) and clip sets, counted as the dashboard counts
    them (app.services.dashboard.progress)."""
    from sqlalchemy import select

    from app.models import Study
    from app.services.dashboard import progress

    with database_session(db_url) as session:
        rows = [("study", "status", "participants", "clip sets")]
        for study in session.scalars(select(Study).order_by(Study.id)):
            now = progress(session, study)
            rows.append((study.name, study.status,
                         f"{now.counts['completed']}/{now.counts['consented']} completed"
                         + (f" (+{now.pilots} pilot)" if now.pilots else ""),
                         ", ".join(study.definition.clip_sets)))
    if len(rows) == 1:
        click.echo("no studies yet (create one: legible study create FILE.toml)")
        return
    widths = [max(len(row[i]) for row in rows) for i in range(3)]
    for row in rows:
        click.echo("  ".join(f"{cell:<{w}}" for cell, w in zip(row, widths)) + f"  {row[3]}")


@main.command()
@click.option("--host", default="127.0.0.1", show_default=True)
@click.option("--port", default=8000, show_default=True)
@click.option("--workers", default=1, show_default=True, help="uvicorn worker processes.")
@DB_OPTION
def serve(host: str, port: int, workers: int, db_url: str | None) -> None:
    """Serve the study (settings from LEGIBLE_* environment variables)."""
    from app.config import get_settings
    from app.db import NotMigrated, check_migrated
    from app.serving import PortTaken, check_port
    from app.serving import serve as run_server

    if db_url:  # through the environment, which the app (app/asgi.py) and every worker read
        os.environ["LEGIBLE_DATABASE_URL"] = db_url
        get_settings.cache_clear()
    settings = get_settings()
    try:
        check_migrated(settings.database_url)
        check_clip_files(settings)
        check_port(host, port)
    except (NotMigrated, PortTaken) as exc:
        raise click.ClickException(str(exc)) from exc
    run_server(settings, host, port, workers)


def check_clip_files(settings) -> None:
    """Refuse to serve a study that takes participants (open or paused) while clip files it
    shows are missing from the clips folder, naming them; a draft with missing files is
    only reported (it is checked again when it opens)."""
    from app.db import session_factory
    from app.services.studies import named_files, studies_missing_files
    from app.statuses import StudyStatus

    with session_factory(settings.database_url)() as session:
        found = studies_missing_files(session, settings.clips_dir)
        report = [(study.name, study.status, files) for study, files in found.items()]
    refused = []
    for name, status, files in report:
        line = (f"study {name!r} ({status}): {len(files)} clip file(s) missing under "
                f"{settings.clips_dir.resolve()}: {named_files(files)}")
        if status == StudyStatus.DRAFT:
            click.echo(f"note: {line}", err=True)
        else:
            refused.append(line)
    if refused:
        raise click.ClickException(
            "\n".join(refused) + "\nRestore the files (or point LEGIBLE_CLIPS_DIR at the "
            "folder that holds them), or close the study in the dashboard, then serve again.")


@main.command()
@click.option("--host", default="127.0.0.1", show_default=True)
@click.option("--port", default=8000, show_default=True)
@click.option("--data", "data_dir", default="demo-data", show_default=True,
              type=click.Path(file_okay=False), help="Where the demo keeps clips and its database.")
@click.option("--no-serve", is_flag=True, help="Set everything up, print the addresses, exit.")
@draft_option("the demo's clips")
@methods_option("The study's methods, comma-separated (FastApp is the reference; e.g. add "
                "dragan, the planner).")
def demo(host: str, port: int, data_dir: str, no_serve: bool, draft: RenderConfig | None,
         methods: tuple[str, ...]) -> None:
    """The demo study on SQLite: renders a small clip set from the bundled policies (once),
    creates the study and an admin account, and serves it (Ctrl-C stops it)."""
    from app.serving import PortTaken, check_port

    if not no_serve:
        try:
            check_port(host, port)  # before minutes of rendering, and before printing links
        except PortTaken as exc:
            raise click.ClickException(str(exc)) from exc
    choose_gl_backend()
    from legible.demo import DemoError, prepare_demo

    try:
        url, (user, password) = prepare_demo(data_dir, progress=True, methods=methods,
                                             render=draft,
                                             warn=lambda t: click.echo(f"note: {t}", err=True))
    except DemoError as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(f"participant: http://{host}:{port}/s/demo")
    click.echo(f"admin:       http://{host}:{port}/admin  (user {user}, password {password})")
    if no_serve:
        return
    from app.config import get_settings
    from app.serving import serve as run_server

    os.environ.update(LEGIBLE_DATABASE_URL=url, LEGIBLE_CLIPS_DIR=os.path.join(data_dir, "clips"),
                      LEGIBLE_DATA_DIR=data_dir)
    run_server(get_settings(), host, port)


@main.group()
def admin() -> None:
    """Admin accounts of the dashboard (/admin)."""


def _password(stdin: bool) -> str:
    if stdin:
        return sys.stdin.readline().rstrip("\n")
    return click.prompt("Password", hide_input=True, confirmation_prompt=True)


def _with_password(action: str, name: str, password_stdin: bool, db_url: str | None) -> None:
    from app.services import accounts

    with database_session(db_url) as session:
        try:
            getattr(accounts, action)(session, name, _password(password_stdin))
        except accounts.AccountError as exc:
            raise click.ClickException(str(exc)) from exc


@admin.command("create-user")
@click.argument("name")
@click.option("--password-stdin", is_flag=True, help="Read the password from standard input.")
@DB_OPTION
def admin_create_user(name: str, password_stdin: bool, db_url: str | None) -> None:
    """Create an admin account (the password is prompted twice, or read from stdin)."""
    _with_password("create_user", name, password_stdin, db_url)
    click.echo(f"admin {name!r} created; log in at /admin")


@admin.command("reset-password")
@click.argument("name")
@click.option("--password-stdin", is_flag=True, help="Read the password from standard input.")
@DB_OPTION
def admin_reset_password(name: str, password_stdin: bool, db_url: str | None) -> None:
    """Set a new password (the user's open sessions end)."""
    _with_password("reset_password", name, password_stdin, db_url)
    click.echo(f"password of {name!r} changed")


@admin.command("unlock")
@click.argument("name")
@DB_OPTION
def admin_unlock(name: str, db_url: str | None) -> None:
    """Forget a user's failed logins, so that no wait holds their next login."""
    from app.services.accounts import unlock

    with database_session(db_url) as session:
        n = unlock(session, name)
    click.echo(f"{n} failed login(s) of {name!r} forgotten")


@admin.command("list")
@DB_OPTION
def admin_list(db_url: str | None) -> None:
    """List the admin accounts."""
    from app.services.accounts import list_users

    with database_session(db_url) as session:
        users = list_users(session)
    for user in users:
        click.echo(f"{user.username}\tcreated {user.created_at:%Y-%m-%d %H:%M}")
    if not users:
        click.echo("no admin accounts yet: legible admin create-user NAME")


@main.command()
@click.option("--study", "study_name", required=True, help="Study name.")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output folder.")
@click.option("--include-pilot", is_flag=True, help="Also export pilot (preview) sessions.")
@click.option("--clips", "clips_dir", type=click.Path(file_okay=False),
              help="Clips folder (default: LEGIBLE_CLIPS_DIR): the manifests give the measures.")
@click.option("--submissions", "submissions_file", type=click.Path(dir_okay=False),
              help="Also write each participant's recruitment ID and outcome to this file, "
                   "for the platform's bulk approval (kept out of --out: it holds platform "
                   "IDs, which the tidy files never do).")
@DB_OPTION
def export(study_name: str, out: str, include_pilot: bool, clips_dir: str | None,
           submissions_file: str | None, db_url: str | None) -> None:
    """Write the tidy files (responses, strokes, likert, points, participants) and
    codebook.json of a study."""
    from pathlib import Path

    from app.config import get_settings
    from app.services.exports import Exporter, study_named
    from study.analysis.manifest import ManifestError

    with database_session(db_url) as session:
        try:
            study = study_named(session, study_name)
            exporter = Exporter(session, study, Path(clips_dir or get_settings().clips_dir),
                                include_pilot)
            paths = exporter.write(Path(out))
            if submissions_file:
                Path(submissions_file).write_text("".join(exporter.submissions()),
                                                  encoding="utf-8")
                paths["submissions"] = Path(submissions_file)
        except (LookupError, ManifestError) as exc:
            raise click.ClickException(str(exc)) from exc
    click.echo("wrote " + ", ".join(str(p) for p in paths.values()))
