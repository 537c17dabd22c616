"""What every `legible` subcommand shares: the command group, the off-screen backend choice,
Ctrl-C handling, the database option and session, the clips a study holds, and the option
parsers (methods from the registry, observers, integer lists)."""

from __future__ import annotations

import sys
from typing import NoReturn

import click

from app.config import Settings
from contracts import methods as registry
from contracts.names import OBSERVERS


def choose_gl_backend() -> None:
    """Pick MuJoCo's off-screen backend before anything imports mujoco (it reads MUJOCO_GL
    at import), so a machine without one gets the install hint, not MuJoCo's error."""
    from training.video import RenderError, select_gl_backend

    try:
        select_gl_backend()
    except RenderError as exc:
        raise click.ClickException(str(exc)) from exc


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def main() -> None:
    """Legible robot motion: train planners, render clips, run the human study, analyse it."""


def interrupted(hint: str) -> NoReturn:
    """Ctrl-C in a long command: say what is kept and how to go on; exit 130 (SIGINT)."""
    click.echo(f"\nstopped; {hint}", err=True)
    sys.exit(130)


#: The server's own default database (app/config.py), for the commands that name it.
DEFAULT_DATABASE_URL: str = Settings.model_fields["database_url"].default

DB_OPTION = click.option("--db", "db_url", envvar="LEGIBLE_DATABASE_URL",
                         help="Database URL (default: LEGIBLE_DATABASE_URL or "
                              f"{DEFAULT_DATABASE_URL}).")


def database_session(url: str | None):
    """A session on the configured (or given) database, refusing an un-migrated one."""
    from app.config import get_settings
    from app.db import NotMigrated, check_migrated, session_factory

    url = url or get_settings().database_url
    try:
        check_migrated(url)
    except NotMigrated as exc:
        raise click.ClickException(str(exc)) from exc
    return session_factory(url)()


def clips_in_use(url: str | None, clip_set: str) -> set[str]:
    """The files of `clip_set` that a study in the configured (or given) database shows,
    which a render must keep; a SQLite file that is not there holds no study. A database
    that cannot be read stops the render rather than risk deleting a study's clips."""
    from sqlalchemy.exc import SQLAlchemyError

    from app.config import get_settings
    from app.db import NoDatabase, NotMigrated, check_migrated, session_factory
    from app.services.studies import files_in_use

    url = url or get_settings().database_url
    try:
        check_migrated(url)
        with session_factory(url)() as session:
            return files_in_use(session, clip_set)
    except NoDatabase:
        return set()
    except (NotMigrated, SQLAlchemyError) as exc:
        raise click.ClickException(
            f"{exc}\nThe render reads the study database to keep every clip a study shows; "
            "give the right one with --db (or LEGIBLE_DATABASE_URL).") from exc


def method_list(trained_only: bool):
    """The --methods callback: names from the registry (contracts/methods.py; only the
    trained ones where `trained_only`, e.g. for a sweep), the reference among them."""
    def parse(ctx, param, value: str) -> tuple[str, ...]:
        names = tuple(dict.fromkeys(v.strip() for v in value.split(",") if v.strip()))
        known = registry.trained_methods() if trained_only else registry.names()
        unknown = [n for n in names if n not in known]
        if unknown or registry.CONTROL not in names:
            raise click.BadParameter(
                (f"unknown: {', '.join(unknown)}; " if unknown else "")
                + f"the methods come from {', '.join(known)} and include {registry.CONTROL} "
                  "(the reference)", param_hint="--methods")
        return names
    return parse


def methods_option(help_text: str, trained_only: bool = False):
    """The --methods option of the commands that compare methods; default: the registry's
    default set (the paper's three)."""
    return click.option("--methods", default=",".join(registry.default_methods()),
                        show_default=True, callback=method_list(trained_only), help=help_text)


def draft_option(what: str):
    """--draft: the clips at training.config.DRAFT_RENDER instead of the default settings
    (the option's value is the RenderConfig, or None without it)."""
    def settings(ctx, param, value: bool):
        from training.config import DRAFT_RENDER

        return DRAFT_RENDER if value else None

    return click.option("--draft", is_flag=True, callback=settings,
                        help=f"Render {what} small and fast (320x240, 15 fps, no "
                             "anti-aliasing): to try the flow, not for a study.")


def observer_list(ctx, param, value: str) -> tuple[str, ...]:
    """--observer a,b: the observers named, each known, or `calibrated:FILE` (an observer
    file of `legible calibrate`, read and checked here so a bad one fails at once)."""
    from study.config import CALIBRATED_PREFIX, ObserverFileError, read_calibrated

    names = tuple(v.strip() for v in value.split(",") if v.strip())
    for name in names:
        if name.startswith(CALIBRATED_PREFIX):
            try:
                read_calibrated(name)
            except ObserverFileError as exc:
                raise click.BadParameter(str(exc), param_hint="--observer") from exc
    unknown = [n for n in names if n not in OBSERVERS and not n.startswith(CALIBRATED_PREFIX)]
    if unknown or not names:
        raise click.BadParameter(f"{', '.join(unknown) or 'nothing'}: the observers are "
                                 f"{', '.join(OBSERVERS)}, or calibrated:FILE (`legible "
                                 "calibrate`)", param_hint="--observer")
    return names


def one_observer(ctx, param, value: str | None) -> str | None:
    """--observer NAME: one observer (observer_list's rules), or none."""
    if value is None:
        return None
    names = observer_list(ctx, param, value)
    if len(names) != 1:
        raise click.BadParameter("give one observer", param_hint="--observer")
    return names[0]


def int_list(text: str) -> tuple[int, ...]:
    """"1-5" or "1,2,7" as a tuple of ints."""
    try:
        if "-" in text and "," not in text:
            a, b = (int(v) for v in text.split("-", 1))
            return tuple(range(a, b + 1))
        return tuple(int(v) for v in text.split(","))
    except ValueError as exc:
        raise click.BadParameter(f"{text!r}: give seeds as 1-5 or 1,2,7") from exc
