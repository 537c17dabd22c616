"""`legible i18n`: the participant pages' translation catalogs (legible/catalogs.py)."""

from __future__ import annotations

import click

from legible.commands.common import main


@main.group()
def i18n() -> None:
    """Translation catalogs of the participant pages (translations/LANG/)."""


def _catalog_call(action, language: str):
    from legible.catalogs import CatalogError

    try:
        return action(language)
    except CatalogError as exc:
        raise click.ClickException(str(exc)) from exc


@i18n.command("init")
@click.argument("language")
def i18n_init(language: str) -> None:
    """Start a catalog for LANGUAGE (e.g. fr): every string, untranslated."""
    from legible.catalogs import init

    click.echo(f"wrote {_catalog_call(init, language)}; translate its msgstr lines")


@i18n.command("update")
@click.argument("languages", nargs=-1)
def i18n_update(languages: tuple[str, ...]) -> None:
    """Bring the catalogs (default: every one) up to the sources: new strings are added
    untranslated, none is guessed."""
    from legible.catalogs import catalog_languages, update

    for language in languages or catalog_languages():
        click.echo(f"updated {_catalog_call(update, language)}")


@i18n.command("check")
@click.argument("languages", nargs=-1)
def i18n_check(languages: tuple[str, ...]) -> None:
    """Exit 1, listing them, where a catalog leaves a string of the sources untranslated."""
    from legible.catalogs import catalog_languages, untranslated

    failed = False
    for language in languages or catalog_languages():
        missing = _catalog_call(untranslated, language)
        click.echo(f"{language}: {len(missing)} untranslated" + "".join(
            f"\n  {m}" for m in missing))
        failed |= bool(missing)
    if failed:
        raise SystemExit(1)
