"""The participant's pages: welcome & consent → demographics → instructions → the stored
sequence (practice, clips, Likert blocks) → end page with the completion code."""

from __future__ import annotations

import datetime as dt
import re
from collections.abc import Mapping
from typing import Annotated, Literal

from fastapi import APIRouter, Form, HTTPException, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from pydantic import BaseModel, Field, ValidationError
from sqlalchemy import func, select

from app.cookies import set_language_cookie, set_participant_cookie
from app.deps import (
    EnrolledDep,
    FormDep,
    ParticipantDep,
    SessionDep,
    StudyConfigDep,
    StudyDep,
    client_address,
    participant_from_cookie,
    tokens_match,
)
from app.i18n import request_translator, translator
from app.models import Decline, Participant, ScreenOut, Study, StudyClip
from app.services import flow
from app.services.assignment import enrol
from app.services.participants import (
    client_key,
    credentials_for,
    enrolment_allowed,
    measured_minutes,
    new_credentials,
    record_enrolment,
    simulation_token,
)
from app.services.withdrawal import personal_code
from app.statuses import StudyStatus
from contracts.languages import N_
from study.protocol import StudyConfig, estimated_minutes
from study.steps import step_kind

router = APIRouter(prefix="/s/{study_name}", tags=["participant"])


#: The answers as stored (English); the form shows them in the study's language.
AGE_BANDS = ("18-24", "25-34", "35-44", "45-54", "55-64", "65+", N_("prefer not to say"))
GENDERS = (N_("female"), N_("male"), N_("non-binary"), N_("another"), N_("prefer not to say"))


def render(request: Request, template: str, status_code: int = 200, **context) -> HTMLResponse:
    """A participant page. Each carries `page_data` as JSON (templates/base.html): its kind
    (the template's name) and what a program driving the study needs, so the bots read
    data, not markup."""
    context.setdefault("pilot", getattr(request.state, "pilot", False))
    context["page_data"] = {"page": template.removesuffix(".html"),
                            **context.get("page_data", {})}
    response = request.app.state.templates.TemplateResponse(request, template, context,
                                                            status_code=status_code)
    set_language_cookie(request, response, request_translator(request).language)
    return response


def _t(request: Request, message: str, **values: object) -> str:
    """`message` in the page's language (app/i18n.py), its %(name)s filled from `values`.
    A catalog keyword: `legible i18n update` collects its second argument."""
    text = request_translator(request).gettext(message)
    return text % values if values else text


def redirect(url: str) -> RedirectResponse:
    return RedirectResponse(url, status_code=303)


#: Longest recruitment value kept (the database column's size); Prolific's IDs are 24.
MAX_RECRUITMENT_VALUE = 128


def recruitment_of(source: Mapping[str, str], config: StudyConfig) -> dict[str, str]:
    """The configured recruitment parameters in a query or form; 400 for a value that
    cannot be an ID (too long, control characters) rather than storing a cut one."""
    params = {k: config.normalised_id(k, str(source[k])) for k in config.recruitment_params
              if source.get(k) and str(source[k]).strip()}
    for name, value in params.items():
        if len(value) > MAX_RECRUITMENT_VALUE or not value.isprintable():
            raise HTTPException(400, translator(config.language).gettext(
                "The link's %(name)s is not a valid ID (at most %(chars)s printable "
                "characters). Please use the link you were given.")
                % {"name": name, "chars": MAX_RECRUITMENT_VALUE})
    return params


@router.get("", response_class=HTMLResponse)
def welcome(request: Request, session: SessionDep, study: StudyDep,
            config: StudyConfigDep) -> Response:
    params = recruitment_of(request.query_params, config)
    if participant_from_cookie(request, session, study) is not None:
        return redirect(f"/s/{study.name}/step")
    resumed = _resume_by_recruitment_id(request, session, study, config, params)
    if resumed is not None:
        return resumed
    if study.status != StudyStatus.OPEN:
        return render(request, "closed.html", 503, study=study)
    minutes = config.duration_minutes
    if minutes is None:
        minutes = measured_minutes(session, study)
    if minutes is None:
        mean_clip_s = session.scalar(select(func.avg(StudyClip.video_s)).where(
            StudyClip.study_id == study.id, StudyClip.practice.is_(False))) or 0.0
        minutes = estimated_minutes(config.clips_per_session, len(config.methods), mean_clip_s)
    # the clips' shape, for the page's check of the video size this window would give
    shape = session.execute(select(StudyClip.width, StudyClip.height).where(
        StudyClip.study_id == study.id, StudyClip.practice.is_(False)).limit(1)).first()
    return render(request, "welcome.html", study=study, config=config, params=params,
                  minutes=f"{minutes:g}", shape=tuple(shape) if shape else (4, 3))


def _resume_by_recruitment_id(request: Request, session, study: Study, config: StudyConfig,
                              params: dict[str, str]) -> Response | None:
    """A returning participant goes back to their own session, in a new browser too: the
    redirect carries that participant's cookie. None: no session to resume, and the
    caller answers as for someone new.

    Only where the recruitment ID *and* the study's secret parameters (Prolific's
    SESSION_ID: only the participant's own link has it) match what the session started
    with, and every other recruitment parameter too. A recruitment ID alone is no secret:
    with it anyone could take over someone's session. So an ID that matches without the
    secret gets exactly what an unknown ID gets (a new session, marked as a duplicate of
    the ID when it is made), and nobody can test by the answer who took part."""
    external = params.get(config.identity_param)
    secrets_given = {k: params.get(k) for k in config.secret_params}
    if not external or not any(secrets_given.values()):
        return None
    participant = session.scalar(select(Participant).where(Participant.study_id == study.id,
                                                           Participant.external_id == external))
    if participant is None:
        return None
    stored = participant.recruitment or {}
    if any(stored.get(k) != params.get(k) for k in config.recruitment_params) or \
            any(not stored.get(k) for k in config.secret_params if secrets_given.get(k)):
        return None
    if participant.token_salt is None:
        return None  # enrolled before tokens were derived from the key: no cookie to give
    credentials = credentials_for(request.app.state.settings.ensure_secret_key(),
                                  participant.token_salt)
    if credentials.token_hash != participant.token_hash:
        return None  # enrolled under another secret key
    response = redirect(f"/s/{study.name}/step")
    set_participant_cookie(request, response, study.name, credentials.cookie)
    return response


@router.post("/consent")
def consent(request: Request, session: SessionDep, study: StudyDep, config: StudyConfigDep,
            decision: Annotated[str, Form()], form: FormDep) -> Response:
    settings = request.app.state.settings
    client = client_key(settings.ensure_secret_key(), client_address(request))
    window = dt.timedelta(minutes=settings.enrol_window_minutes)
    def counted(row: Decline | ScreenOut) -> None:
        """Store someone who does not take part, under the same per-address limit as
        enrolments: a script cannot inflate the dashboard's counts. Over it, the page is
        the same and nothing is counted."""
        if enrolment_allowed(session, client, settings.enrol_max_per_client, window):
            record_enrolment(session, client)
            session.add(row)
        session.commit()

    if decision == "decline":
        counted(Decline(study_id=study.id))
        return render(request, "declined.html", study=study, config=config)
    if decision != "agree":
        raise HTTPException(400, N_("Please choose whether you agree to take part."))
    if study.status != StudyStatus.OPEN:
        return render(request, "closed.html", 503, study=study)
    shortfall = config.device_shortfall(_reported_int(form.get("video_px")), form.get("pointer"))
    if shortfall is not None:  # stored before the page sends them on
        counted(ScreenOut(study_id=study.id, reason=shortfall))
        return render(request, "screened_out.html", study=study, config=config,
                      reason=shortfall)
    if participant_from_cookie(request, session, study) is not None:
        return redirect(f"/s/{study.name}/step")
    params = recruitment_of(form, config)
    missing = [k for k in config.required_params if k not in params]
    if missing:
        return render(request, "error.html", 400, message=_t(
            request, "This study must be opened from the link on the recruitment platform; "
            "this link lacks %(missing)s. Please go back to the platform and open the study "
            "from there.", missing=", ".join(missing)))
    resumed = _resume_by_recruitment_id(request, session, study, config, params)
    if resumed is not None:
        return resumed
    if not enrolment_allowed(session, client, settings.enrol_max_per_client, window):
        session.rollback()
        return render(request, "error.html", 429, message=_t(
            request, "Many people have just started this study from your network. Please "
            "try again in a few minutes."))
    record_enrolment(session, client)
    secret = settings.ensure_secret_key()
    credentials = new_credentials(secret)
    external = params.get(config.identity_param)
    taken = external is not None and session.scalar(select(Participant.id).where(
        Participant.study_id == study.id, Participant.external_id == external)) is not None
    simulated = tokens_match(form.get("simulation", ""), simulation_token(secret, study.name))
    enrol(session, study.id, params, None if taken else external, credentials,
          duplicate_id=taken, simulated=simulated)
    response = redirect(f"/s/{study.name}/demographics")
    set_participant_cookie(request, response, study.name, credentials.cookie)
    return response


def _reported_int(value: str | None) -> int | None:
    """A number the page's script reported (a form field), or None if it did not."""
    try:
        return int(float(value)) if value else None
    except ValueError:
        return None


class Demographics(BaseModel):
    age_band: Literal[AGE_BANDS]  # type: ignore[valid-type]
    gender: Literal[GENDERS]  # type: ignore[valid-type]
    familiarity: int = Field(ge=1, le=5)
    prior_studies: Literal["yes", "no"]


DEVICE_FIELDS = {"screen": re.compile(r"\d{2,5}x\d{2,5}"),
                 "viewport": re.compile(r"\d{2,5}x\d{2,5}"),
                 "pointer": re.compile(r"fine|coarse|none")}


def device_of(form) -> dict[str, str | None]:
    """What the demographics page's script tells of the device (screen and window size in
    CSS px, the primary pointer): kept where well-formed, else blank. It never stops a
    participant: it describes the setting, it is not an answer."""
    out: dict[str, str | None] = {}
    for name, pattern in DEVICE_FIELDS.items():
        value = form.get(name)
        out[name] = value if isinstance(value, str) and pattern.fullmatch(value) else None
    return out


def _demographics_page(request: Request, study: Study, error: str | None = None,
                       status_code: int = 200) -> HTMLResponse:
    return render(request, "demographics.html", status_code, study=study, ages=AGE_BANDS,
                  genders=GENDERS, error=error)


@router.get("/demographics", response_class=HTMLResponse)
def demographics_form(request: Request, current: EnrolledDep) -> Response:
    return _demographics_page(request, current.study)


def _final(request: Request, study: Study, message: str) -> HTMLResponse:
    """409: what was submitted is final (stored answers stay as they are)."""
    message = _t(request, message)  # a flow error's message, a catalog entry
    return render(request, "error.html", 409, message=f"{message[:1].upper()}{message[1:]}.",
                  continue_url=f"/s/{study.name}/step")


@router.post("/demographics", response_class=HTMLResponse)
def demographics(request: Request, session: SessionDep, current: EnrolledDep,
                 form: FormDep) -> Response:
    participant = flow.locked(session, current.participant)  # two submits: the first stands
    if participant.demographics is not None:
        session.commit()
        return _final(request, current.study, "you answered these questions already; your "
                                              "answers are kept")
    try:
        data = Demographics.model_validate({k: form.get(k) for k in Demographics.model_fields})
    except ValidationError:
        session.commit()
        return _demographics_page(request, current.study,
                                  _t(request, "Please answer every question."), 422)
    participant.demographics = {**data.model_dump(), "prior_studies": data.prior_studies == "yes",
                                **device_of(form)}
    flow.touch(participant)
    session.commit()
    return redirect(f"/s/{current.study.name}/instructions")


@router.get("/instructions", response_class=HTMLResponse)
def instructions(request: Request, current: ParticipantDep) -> Response:
    config = current.config
    # the count holds for every block only without attention checks (a block with one has
    # a row more); with them the page says "a few"
    return render(request, "instructions.html", study=current.study,
                  questions=None if config.attention_checks else config.likert_count)


@router.get("/step", response_class=HTMLResponse)
def step(request: Request, session: SessionDep, current: ParticipantDep) -> Response:
    study, config = current.study, current.config
    return _show(request, study, config, current.participant,
                 flow.current_step(session, current.participant))


def _show(request: Request, study: Study, config: StudyConfig, participant: Participant,
          now: flow.Step) -> Response:
    """The page of a step: a clip, a questionnaire, a cut-off clip's replay offer, or the
    end (a completion code only for a session whose every study clip was completed)."""
    item = now.item
    if item is None:
        if now.ended is not None:
            return render(request, "ended.html", study=study, code=config.interrupted_code,
                          redirect=config.interrupted_redirect_url, contact=config.contact,
                          personal=personal_code(participant),
                          page_data={"ended": now.ended})
        failed = participant.failed_attention and config.failed_attention_code
        return render(request, "end.html", study=study,
                      code=config.failed_attention_code if failed else config.completion_code,
                      redirect=(config.failed_attention_redirect_url if failed
                                else config.redirect_url),
                      contact=config.contact, personal=personal_code(participant))
    kind = step_kind(item.kind)
    if kind.questionnaire:
        return _likert_page(request, study, config, item)
    if now.cut_off:
        left = config.max_interruptions - flow.interruptions(participant)
        return render(request, "replay.html", study=study, key=item.key,
                      showing=item.replays, left=left,
                      page_data={"key": item.key, "showing": item.replays, "left": left})
    clip = item.clip
    assert clip is not None, "a view's item always has its clip"
    practice = not kind.measured
    return render(request, "clip.html", study=study, item=item, practice=practice,
                  number=now.block_number, total=now.block_total, block=now.block,
                  blocks=now.blocks,
                  page_data={"number": now.clip_number, "total": now.clip_total,
                             "practice": practice},
                  label=config.labels.get(item.method or "", ""),
                  view={"key": item.key, "video": f"/v/{item.key}", "width": clip.width,
                        "height": clip.height, "goals": clip.goals_px,
                        "min_stroke_px": config.min_stroke_px,
                        "practice": practice,
                        # the answer only where the kind shows it (never a measured
                        # clip's), and only after the guess
                        **({"answer": clip.true_goal} if kind.reveals_answer else {}),
                        "next": f"/s/{study.name}/step"})


@router.post("/replay", response_class=HTMLResponse)
def replay(request: Request, session: SessionDep, current: ParticipantDep,
           form: FormDep) -> Response:
    """Watch a cut-off clip again from the start (or, past the study's interruptions, end
    the session): a POST, so that no link on another site can do it (the participant's
    cookie is SameSite=Lax, sent with another site's links but not its forms)."""
    study, config = current.study, current.config
    showing = _reported_int(form.get("showing"))
    if showing is None:
        raise HTTPException(400, N_("Please use the button on the page."))
    flow.replay_view(session, current.participant, str(form.get("key", "")), showing, config)
    return redirect(f"/s/{study.name}/step")


def _likert_page(request: Request, study: Study, config: StudyConfig, item,
                 error: str | None = None, status_code: int = 200) -> HTMLResponse:
    rows = config.questionnaire(item.block)
    # the attention checks' instructed answers are in their visible text anyway; the page
    # data names them for the bots (study/bots.py), the way a reader takes them in
    checks = [{"question": q, "instructed": check.answer} for q, _ in rows
              if (check := config.attention_check(q)) is not None]
    return render(request, "likert.html", status_code, study=study, item=item,
                  label=config.labels[item.method], error=error, block=item.block,
                  questions=rows, points=config.likert_points, blocks=len(config.methods),
                  page_data={"key": item.key, "questions": config.likert_count,
                             "points": config.likert_points, "scales": config.likert_scales,
                             "attention": checks})


@router.post("/likert", response_class=HTMLResponse)
def likert(request: Request, session: SessionDep, current: EnrolledDep,
           form: FormDep) -> Response:
    study, participant, config = current.study, current.participant, current.config
    key = str(form.get("key", ""))
    try:
        block = flow.item_of(participant, key).block
        answers = {q: int(form.get(f"q{q}", "")) for q, _ in config.questionnaire(block)}
        flow.answer_likert(session, participant, key, answers, config)
    except flow.AlreadyAnswered as exc:
        return _final(request, study, str(exc))
    except (ValueError, LookupError, flow.FlowError):
        now = flow.current_step(session, participant)
        if now.item is None or not step_kind(now.item.kind).questionnaire:
            return redirect(f"/s/{study.name}/step")
        count = len(config.questionnaire(now.item.block))
        return _likert_page(request, study, config, now.item,
                            _t(request, "Please answer all %(count)s questions.",
                               count=count), 422)
    return redirect(f"/s/{study.name}/step")
