"""The languages a study can run in: English (the source strings) and every catalog in
translations/<code>/LC_MESSAGES/messages.po (docs/architecture.md, "Languages").

Declared here, below `study` and `app`, because both read it: the study definition refuses
a language that has no catalog, and the server translates its participant pages by it.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from contracts.resources import shipped_folder

#: The language of the source strings (templates, scripts, defaults): it needs no catalog.
SOURCE_LANGUAGE = "en"

#: Where the catalogs are (a checkout's translations/, a wheel's app/translations/).
CATALOGS = shipped_folder("app", "translations")


def N_(message: str) -> str:
    """Mark a constant for the catalogs without translating it here: a default (consent
    text, Table I's items) is stored in English and translated where a page shows it."""
    return message


#: A catalog's place inside its language's folder (gettext's layout).
CATALOG_FILE = "LC_MESSAGES/messages.po"


def po_file(language: str) -> Path:
    """Where `language`'s catalog is (the server reads it, `legible i18n` writes it)."""
    return CATALOGS / language / CATALOG_FILE


@cache
def languages() -> tuple[str, ...]:
    """Every language a study may name: the source language and one per catalog."""
    found = sorted(p.parent.parent.name for p in CATALOGS.glob(f"*/{CATALOG_FILE}"))
    return (SOURCE_LANGUAGE, *found)
