"""Participant pages in the study's language: gettext catalogs compiled from the .po files
(Babel) when first used, the gettext callables a page renders with, and the messages the
pages' scripts show (docs/architecture.md, "Languages").

A study's language is in its definition (`StudyConfig.language`). Every participant page
renders with it and sets a cookie with it, so that a page outside any study's route (an
error page of the server's middleware) speaks the language of the study the participant
was in. Text a researcher wrote into the definition is shown as written; the defaults
(consent, withdrawal, Table I's items) are catalog entries and so are translated.
"""

from __future__ import annotations

import gettext
import io
from dataclasses import dataclass
from functools import cache

from babel.messages.mofile import write_mo
from babel.messages.pofile import read_po
from fastapi import Request

from app.cookies import LANGUAGE_COOKIE
from contracts.languages import SOURCE_LANGUAGE, languages, po_file


@dataclass(frozen=True)
class Translator:
    """One language's gettext callables and its scripts' messages."""

    language: str
    translations: gettext.NullTranslations
    #: msgid → translation of every message the scripts in static/ show (t("...")).
    script_messages: dict[str, str]

    def gettext(self, message: str) -> str:
        return self.translations.gettext(message)

    def ngettext(self, singular: str, plural: str, n: int) -> str:
        return self.translations.ngettext(singular, plural, n)

    def context(self) -> dict:
        """What a template renders with: the i18n extension's callables and the language."""
        return {"gettext": self.gettext, "ngettext": self.ngettext,
                "language": self.language, "script_messages": self.script_messages}


@cache
def translator(language: str) -> Translator:
    """The translator of `language` (the source language's translates nothing). A language
    without a catalog falls back to the source language's: the study definition refuses
    one, so only a catalog removed after a study was created gets here."""
    if language == SOURCE_LANGUAGE or language not in languages():
        return Translator(SOURCE_LANGUAGE, gettext.NullTranslations(), {})
    with open(po_file(language), "rb") as f:
        catalog = read_po(f, locale=language)
    compiled = io.BytesIO()
    write_mo(compiled, catalog)
    compiled.seek(0)
    scripts = {str(m.id): str(m.string) for m in catalog
               if m.id and m.string and any(path.startswith("static/") for path, _ in m.locations)}
    return Translator(language, gettext.GNUTranslations(compiled), scripts)


def request_translator(request: Request) -> Translator:
    """The language a page is shown in: the study's, where the route named one (the study
    dependency sets `request.state.language`); for a page of no study route (an error page)
    the study the participant was last in (its cookie); the dashboard's is English."""
    if request.url.path.startswith("/admin"):
        return translator(SOURCE_LANGUAGE)
    language = getattr(request.state, "language", None) or request.cookies.get(LANGUAGE_COOKIE)
    # Only a language with a catalog reaches the cache: the cookie is the client's to
    # write, and every new value of it would otherwise be kept for good.
    return translator(language if language in languages() else SOURCE_LANGUAGE)


def template_context(request: Request) -> dict:
    """The templates' context processor (app/main.py): every page renders with the gettext
    callables of its language."""
    return request_translator(request).context()
