"""The translation catalogs (translations/<code>/LC_MESSAGES/messages.po): what the
participant pages say, collected from the sources by Babel, and how complete each
catalog is (docs/architecture.md, "Languages").

A string is collected where it is marked: `_()` and `{% trans %}` in templates/, `t()` in
static/, `N_()` (a default stored in English) and `_t(request, ...)` in Python. The
server compiles the .po files when it starts (app/i18n.py), so no compiled file is kept.
"""

from __future__ import annotations

from pathlib import Path

from babel.messages.catalog import Catalog
from babel.messages.extract import DEFAULT_KEYWORDS, extract_from_dir
from babel.messages.pofile import read_po, write_po

from contracts.languages import SOURCE_LANGUAGE, languages, po_file

ROOT = Path(__file__).resolve().parent.parent

#: Where participant-facing strings are, and how to read each kind of file.
METHOD_MAP = [("templates/admin/**", "ignore"), ("templates/**.html", "jinja2"),
              ("static/**.js", "javascript"), ("app/**.py", "python"),
              ("study/protocol.py", "python")]
OPTIONS = {"templates/**.html": {"silent": "false"}}
#: Babel's own keywords and ours: the scripts' t() and the routes' _t(request, message).
KEYWORDS = {**DEFAULT_KEYWORDS, "t": None, "_t": (2,)}


class CatalogError(RuntimeError):
    """A catalog that cannot be made or read (no checkout, a language without one)."""


def template() -> Catalog:
    """Every marked string of the participant pages, with where it stands."""
    if not (ROOT / "templates").is_dir():
        raise CatalogError("the catalogs are made from a checkout's sources (templates/, "
                           "static/, app/); this installation has none")
    catalog = Catalog(project="legible", locale=SOURCE_LANGUAGE)
    for filename, lineno, message, comments, context in extract_from_dir(
            ROOT, METHOD_MAP, OPTIONS, KEYWORDS, comment_tags=("Translators:",)):
        catalog.add(message, None, [(filename, lineno)], auto_comments=comments,
                    context=context)
    return catalog


def read(language: str) -> Catalog:
    path = po_file(language)
    if not path.exists():
        raise CatalogError(f"no catalog for {language!r}; start one with legible i18n "
                           f"init {language}")
    with path.open("rb") as f:
        return read_po(f, locale=language)


def write(catalog: Catalog, language: str) -> Path:
    path = po_file(language)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as f:
        write_po(f, catalog, width=96, sort_output=False, omit_header=False)
    return path


def init(language: str) -> Path:
    """A new, empty catalog for `language` (refused where one exists)."""
    if po_file(language).exists():
        raise CatalogError(f"{po_file(language)} exists; update it instead")
    fresh = Catalog(project="legible", locale=language)
    fresh.update(template(), no_fuzzy_matching=True)
    return write(fresh, language)


def update(language: str) -> Path:
    """Bring `language`'s catalog up to the sources: new strings added untranslated, gone
    ones kept as obsolete, none guessed (no fuzzy matching)."""
    catalog = read(language)
    catalog.update(template(), no_fuzzy_matching=True)
    return write(catalog, language)


def untranslated(language: str) -> list[str]:
    """The sources' strings that `language`'s catalog leaves untranslated (absent, empty or
    fuzzy): what a participant would see in English."""
    catalog = read(language)
    out = []
    for message in template():
        if not message.id:
            continue
        found = catalog.get(message.id, context=message.context)
        strings = found.string if found is not None else None
        parts = strings if isinstance(strings, tuple | list) else (strings,)
        if found is None or found.fuzzy or not all(parts):
            out.append(message.id if isinstance(message.id, str) else message.id[0])
    return out


def catalog_languages() -> tuple[str, ...]:
    """The languages with a catalog (the source language needs none)."""
    return tuple(lang for lang in languages() if lang != SOURCE_LANGUAGE)
