"""Attention checks (StudyConfig.attention_checks): instructed-response rows in a block's
questionnaire, the study's rule, the failed-attention outcome with its own code, and the
exclusion the export and the analysis apply, on SQLite and PostgreSQL."""

import asyncio

import pandas as pd
import pytest
from click.testing import CliRunner
from pydantic import ValidationError
from server_fixtures import client, draw, start, start_server, study_config
from sqlalchemy import select

from app.db import session_factory
from app.models import Participant
from app.services.studies import create_study
from app.serving import free_port
from legible.cli import main
from study.analysis.report import analyse
from study.analysis.tidy import read_likert, read_responses
from study.bots import page_json, simulate
from study.config import BotConfig

CHECK = "To show that you read each row, please choose 1 in this one."


def attention_study(**overrides):
    return study_config(attention_checks=[{"text": CHECK, "answer": 1, "block": 1}],
                        failed_attention_code="CFAIL",
                        failed_attention_redirect_url="https://example.org/fail", **overrides)


def test_the_check_sits_in_the_middle_of_its_blocks_questionnaire_and_the_rule_decides():
    config = attention_study()
    rows = config.questionnaire(1)
    assert [q for q, _ in rows] == [1, 2, 3, 7, 4, 5, 6]  # the check is question 6 + 1
    assert dict(rows)[7] == CHECK
    assert [q for q, _ in config.questionnaire(2)] == [1, 2, 3, 4, 5, 6]
    assert config.fails_attention({7: 2}) and not config.fails_attention({7: 1})
    assert not config.fails_attention({1: 5, 2: 1})  # Likert items are no checks
    two = study_config(attention_checks=[{"text": CHECK, "answer": 1, "block": 1},
                                         {"text": CHECK, "answer": 5, "block": 2}],
                       attention_rule="all")
    assert not two.fails_attention({7: 2, 8: 5}) and two.fails_attention({7: 2, 8: 4})
    assert not two.fails_attention({7: 2})  # "all": not before every check is answered
    with pytest.raises(ValidationError, match="asks for 6, beyond the 1-5 scale"):
        study_config(attention_checks=[{"text": CHECK, "answer": 6}])
    with pytest.raises(ValidationError, match="is in block 3; the study has 2 blocks"):
        study_config(attention_checks=[{"text": CHECK, "answer": 1, "block": 3}])


def _through_the_questionnaire(c, pid: str, value: int) -> str:
    """A participant's whole session, answering the check with `value`; the end page."""
    r = start(c, pid)
    while True:
        found = page_json(r.text)
        data = found["page-data"]
        if data["page"] == "end":
            return r.text
        if data["page"] == "clip":
            view = found["view-data"]
            draw(c, view, 0)
            assert c.post(f"/api/views/{view['key']}/complete").status_code == 200
            r = c.get(view["next"])
            continue
        assert data["page"] == "likert"
        answers = {f"q{q}": 3 for q in range(1, 7)}
        for check in data["attention"]:
            answers[f"q{check['question']}"] = value
        if data["attention"]:
            # the instruction is on the page, as the bots read it, numbered by its place
            # (4th of 7), not by its stored number: nothing marks it as the extra row
            assert f"4. {CHECK}" in r.text and "7. " in r.text and "7. To show" not in r.text
            incomplete = c.post("/s/t1/likert", data={"key": data["key"], **{
                k: v for k, v in answers.items() if k != "q7"}})
            # the check must be answered like any row
            assert incomplete.status_code == 422 and "answer all 7 questions" in incomplete.text
        r = c.post("/s/t1/likert", data={"key": data["key"], **answers})


def test_the_instructions_promise_no_count_that_a_check_would_break(settings):
    """Block 1's questionnaire has seven rows with the check, the others six: the
    instructions say "a few short questions" instead of a number one block breaks."""
    with session_factory(settings.database_url)() as session:
        create_study(session, attention_study(), settings.clips_dir)
        session.commit()
    c = client(settings)
    c.post("/s/t1/consent", data={"decision": "agree"})
    r = c.post("/s/t1/demographics", data={"age_band": "25-34", "gender": "female",
                                          "familiarity": "3", "prior_studies": "no"})
    assert "you answer a few short questions" in r.text and "6 short questions" not in r.text


def test_failing_the_check_gives_its_code_and_outcome_and_frees_the_slot(settings):
    with session_factory(settings.database_url)() as session:
        create_study(session, attention_study(), settings.clips_dir)
        session.commit()
    passed = _through_the_questionnaire(client(settings), "PID1", 1)
    assert "DONE-42" in passed and "CFAIL" not in passed
    failed = _through_the_questionnaire(client(settings), "PID2", 4)
    assert "CFAIL" in failed and "https://example.org/fail" in failed and "DONE-42" not in failed
    with session_factory(settings.database_url)() as session:
        people = session.scalars(select(Participant).order_by(Participant.id)).all()
        assert [p.failed_attention for p in people] == [False, True]
        from app.models import Study
        from app.services.assignment import next_slot, participant_state

        study = session.scalars(select(Study)).one()
        config = study.definition
        assert [participant_state(p, config) for p in people] == ["completed",
                                                                  "failed_attention"]
        # the failed participant's Latin square row is handed out again (of the two rows,
        # the passed participant holds one; the next newcomer gets the other, the failed one's)
        assert people[0].slot != people[1].slot
        assert next_slot(session, study, config) == people[1].slot


def test_bots_that_do_not_read_fail_and_the_analysis_leaves_them_out(settings, tmp_path):
    with session_factory(settings.database_url)() as session:
        create_study(session, attention_study(), settings.clips_dir)
        session.commit()
    port = free_port()
    proc = start_server(settings, port)
    try:
        results = asyncio.run(simulate(f"http://127.0.0.1:{port}", "t1", 8,
                                       settings.clips_dir,
                                       BotConfig(("bayes",), careless=0.5, seed=7),
                                       settings.simulation_token("t1")))
    finally:
        proc.terminate()
        proc.wait(10)
    assert all(r.finished for r in results)
    export = tmp_path / "export"
    r = CliRunner().invoke(main, ["export", "--db", settings.database_url, "--study", "t1",
                                  "--clips", str(settings.clips_dir), "--out", str(export)])
    assert r.exit_code == 0, r.output
    attention = pd.read_csv(export / "attention.csv")
    participants = pd.read_csv(export / "participants.csv")
    assert len(attention) == 8 and set(attention.instructed) == {1}
    failed = set(attention.participant[~attention.passed.astype(bool)])
    assert failed and len(failed) < 8  # some careless bots chose otherwise, not all bots
    outcome = dict(zip(participants.participant, participants.outcome, strict=True))
    assert {p for p, o in outcome.items() if o == "failed_attention"} == failed
    responses = read_responses(export / "responses.csv")
    theirs = responses[responses.participant.isin(failed)]
    assert (theirs.exclusion_reason == "failed_attention").all() and not theirs.effective.any()
    likert = read_likert(export / "likert.csv")
    assert set(likert.item) == set(range(1, 7))  # the check is not a Likert item
    analysis = analyse(responses, likert)
    counted = set(analysis.observations.participant) if "participant" in \
        analysis.observations else set()
    assert not (counted & failed)
    reasons = analysis.accuracy.to_string()
    assert "failed_attention" in reasons
