"""Device requirements (a study's `min_video_px`, `require_fine_pointer`): a device that
cannot meet them is screened out when its owner agrees, before anything of theirs is
stored, with the study's screen-out code and redirect; the dashboard counts them."""

import pytest
from server_fixtures import client, study_config
from sqlalchemy import func, select

from app.db import session_factory
from app.models import Participant, ScreenOut
from app.services.studies import create_study
from study.protocol import StudyConfig


@pytest.fixture
def devices(settings):
    """A study that needs a 500 px video and a mouse or pen, with a screen-out code."""
    config = study_config(name="dev", min_video_px=500, require_fine_pointer=True,
                          screened_out_code="SCREEN-7",
                          screened_out_redirect_url="https://platform.example/return")
    with session_factory(settings.database_url)() as s:
        create_study(s, config, settings.clips_dir)
        s.commit()
    return settings


def agree(c, **device):
    return c.post("/s/dev/consent", data={"decision": "agree", "PROLIFIC_PID": "D1", **device})


def counts(settings):
    with session_factory(settings.database_url)() as s:
        return (s.scalar(select(func.count()).select_from(Participant)),
                sorted(s.scalars(select(ScreenOut.reason))))


def test_the_welcome_page_carries_the_check(devices):
    page = client(devices).get("/s/dev?PROLIFIC_PID=D1").text
    assert 'data-min-video-px="500"' in page and 'data-fine-pointer="yes"' in page
    assert 'id="probe"' in page and "/static/requirements.js" in page
    assert "at least 500 pixels wide" in page and "a mouse or a pen" in page


@pytest.mark.parametrize("device, reason", [
    ({"video_px": "358", "pointer": "fine"}, "video_size"),
    ({"video_px": "640", "pointer": "coarse"}, "pointer"),
    ({}, "video_size"),  # no script ran: nothing tells that the device can show the clips
])
def test_a_device_short_of_them_is_screened_out_with_the_code(devices, device, reason):
    r = agree(client(devices), **device)
    assert r.status_code == 200 and '"page": "screened_out"' in r.text
    assert "SCREEN-7" in r.text and 'data-redirect="https://platform.example/return"' in r.text
    assert "Nothing about you has been stored" in r.text
    assert counts(devices) == (0, [reason])


def test_a_device_that_meets_them_goes_on_and_the_dashboard_counts_the_others(devices):
    from server_fixtures import login
    from test_admin import make_admin

    assert agree(client(devices), video_px="358", pointer="fine").status_code == 200
    r = agree(client(devices), video_px="720", pointer="fine")
    assert r.status_code == 200 and '"page": "demographics"' in r.text
    assert counts(devices) == (1, ["video_size"])
    make_admin(devices)
    admin = client(devices)
    login(admin)
    assert "0 declined · 1 screened out" in admin.get("/admin").text


def test_a_study_without_requirements_takes_every_device(settings, study_id):
    r = client(settings).post("/s/t1/consent", data={"decision": "agree", "PROLIFIC_PID": "X"})
    assert '"page": "demographics"' in r.text


def test_the_requirements_are_checked_in_the_definition():
    with pytest.raises(ValueError, match="min_video_px"):
        StudyConfig.model_validate({"name": "x", "clip_sets": ["s"], "methods": ["a"],
                                    "min_video_px": 50})
    with pytest.raises(ValueError, match="http"):
        StudyConfig.model_validate({"name": "x", "clip_sets": ["s"], "methods": ["a"],
                                    "screened_out_redirect_url": "javascript:alert(1)"})
