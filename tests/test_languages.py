"""The participant pages' languages (docs/architecture.md, "Languages"): the catalogs
cover every marked string of the sources (and the check names one they miss), a study
names its language and the server speaks it on its pages, its error pages and the
scripts' messages, and an English study stays as it was. The whole session in German, in
a browser, is tests/test_browser.py."""

from __future__ import annotations

import shutil

import pytest
from click.testing import CliRunner
from pydantic import ValidationError
from server_fixtures import client, study_config
from sqlalchemy import select

from app.cookies import LANGUAGE_COOKIE
from app.db import session_factory
from app.i18n import translator
from app.models import Participant
from app.services.studies import create_study
from contracts import languages
from legible import catalogs
from legible.cli import main
from study.bots import page_json

GERMAN = {"name": "de1", "language": "de", "title": "Teststudie",
          "labels": {"fastapp": "Roboter A", "effdist": "Roboter B"}}


def test_every_catalog_translates_every_marked_string():
    r = CliRunner().invoke(main, ["i18n", "check"])
    assert r.exit_code == 0 and "de: 0 untranslated" in r.output, r.output
    # what the sources mark, from every kind of file: a template, a script, a default
    ids = {m.id if isinstance(m.id, str) else m.id[0] for m in catalogs.template()}
    assert {"I agree, start", "Saving…", "The robot moved in a human-like way.",
            "Please answer all %(count)s questions.",
            "After each group of videos you answer %(count)s short question."} <= ids


def test_the_check_names_a_string_a_catalog_leaves_out_and_update_adds_it(tmp_path,
                                                                          monkeypatch):
    shutil.copytree(languages.CATALOGS, tmp_path / "translations")
    monkeypatch.setattr(languages, "CATALOGS", tmp_path / "translations")  # po_file reads it
    german = catalogs.read("de")
    del german["Saving…"]
    catalogs.write(german, "de")
    r = CliRunner().invoke(main, ["i18n", "check", "de"])
    assert r.exit_code == 1 and "de: 1 untranslated\n  Saving…" in r.output, r.output
    assert CliRunner().invoke(main, ["i18n", "update", "de"]).exit_code == 0
    updated = catalogs.read("de")
    assert updated.get("Saving…") is not None and updated.get("Saving…").string == ""
    assert catalogs.untranslated("de") == ["Saving…"]  # added, and not guessed
    assert updated.get("Next").string == "Weiter"  # what was translated stays
    r = CliRunner().invoke(main, ["i18n", "init", "de"])
    assert r.exit_code == 1 and "exists; update it instead" in r.output


def test_a_study_names_a_language_with_a_catalog():
    assert study_config(language="de").language == "de"
    with pytest.raises(ValidationError, match="no catalog for language 'xx'; known: en, de"):
        study_config(language="xx")


def test_the_translator_compiles_the_catalog_and_gives_the_scripts_theirs():
    de = translator("de")
    assert de.gettext("Next") == "Weiter"
    plural = ("After each group of videos you answer %(count)s short question.",
              "After each group of videos you answer %(count)s short questions.")
    assert de.ngettext(*plural, 1).endswith("%(count)s kurze Frage.")
    assert de.ngettext(*plural, 6).endswith("%(count)s kurze Fragen.")
    # the scripts get the messages of static/ only, translated
    assert de.script_messages["Saving…"] == "Wird gespeichert…"
    assert "Next" not in de.script_messages
    assert translator("en").gettext("Next") == "Next" and translator("en").script_messages == {}


def test_a_german_study_speaks_german_on_its_pages_errors_and_messages(settings, study_id):
    with session_factory(settings.database_url)() as s:
        create_study(s, study_config(**GERMAN), settings.clips_dir)
        s.commit()
    c = client(settings)
    r = c.get("/s/de1?PROLIFIC_PID=DE1&STUDY_ID=S1")
    assert r.status_code == 200 and '<html lang="de">' in r.text
    assert "Ich bin einverstanden" in r.text and "Studie zu Roboterbewegungen" not in r.text
    assert "Sie sehen kurze Videos eines Roboterarms" in r.text  # the default consent
    assert c.cookies.get(LANGUAGE_COOKIE) == "de"
    messages = page_json(r.text)["messages"]
    assert messages["Saving…"] == "Wird gespeichert…"
    refused = c.post("/s/de1/consent", data={"decision": "maybe"})
    assert refused.status_code == 400 and "Bitte wählen Sie, ob Sie teilnehmen möchten." \
        in refused.text
    # a page outside any study's route: the language of the study the participant was in
    missing = c.get("/s/no-such-study")
    assert missing.status_code == 404 and "Unter dieser Adresse gibt es keine Studie." \
        in missing.text
    c.post("/s/de1/consent", data={"decision": "agree", "PROLIFIC_PID": "DE1",
                                   "STUDY_ID": "S1"})
    r = c.post("/s/de1/demographics", data={"age_band": "25-34", "gender": "prefer not to say",
                                            "familiarity": "3", "prior_studies": "no"})
    assert "So funktioniert es" in r.text and "6 kurze Fragen" in r.text
    with session_factory(settings.database_url)() as s:  # stored as in any language
        stored = s.scalar(select(Participant).where(Participant.external_id == "de1"))
        assert stored.demographics["gender"] == "prefer not to say"
    step = c.get("/s/de1/step")
    view = page_json(step.text)["view-data"]
    early = c.post(f"/api/views/{view['key']}/complete")  # the scripts show its detail
    assert early.status_code == 409
    assert early.json()["detail"] == "zeichnen Sie zuerst Ihre Vermutung auf das Video"


def test_an_english_study_sets_no_language_cookie_and_takes_back_a_german_one(settings,
                                                                              study_id):
    c = client(settings)
    r = c.get("/s/t1")
    assert r.status_code == 200 and '<html lang="en">' in r.text
    assert LANGUAGE_COOKIE not in c.cookies and "set-cookie" not in r.headers
    with session_factory(settings.database_url)() as s:
        create_study(s, study_config(**GERMAN), settings.clips_dir)
        s.commit()
    c.get("/s/de1")  # a German study leaves its cookie
    assert c.cookies.get(LANGUAGE_COOKIE) == "de"
    r = c.get("/s/t1")
    assert "I agree, start" in r.text and f'{LANGUAGE_COOKIE}=""' in r.headers["set-cookie"]
    assert c.get("/s/no-such-study").text.count("There is no study at this address.") == 1
