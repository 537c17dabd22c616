"""The participant's pages: welcome & consent → demographics → instructions → the stored
sequence (practice, clips, Likert blocks) → end page with the completion code."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Form, HTTPException, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from pydantic import BaseModel, Field, ValidationError

from app.deps import SessionDep, cookie_name, get_study, participant_from_cookie
from app.models import Decline, Participant
from app.services import flow
from app.services.assignment import enrol
from study.protocol import StudyConfig

router = APIRouter(prefix="/s/{study_name}", tags=["participant"])

AGE_BANDS = ("18-24", "25-34", "35-44", "45-54", "55-64", "65+", "prefer not to say")
GENDERS = ("female", "male", "non-binary", "another", "prefer not to say")


def render(request: Request, template: str, status_code: int = 200, **context) -> HTMLResponse:
    return request.app.state.templates.TemplateResponse(request, template, context,
                                                        status_code=status_code)


def _redirect(url: str) -> RedirectResponse:
    return RedirectResponse(url, status_code=303)


def _participant_or_welcome(request: Request, session, study) -> Participant:
    participant = participant_from_cookie(request, session, study)
    if participant is None:
        raise HTTPException(303, headers={"Location": f"/s/{study.name}"})
    return participant


def _participant_with_demographics(request: Request, session, study) -> Participant:
    """The current participant, sent back to the demographics form until it is answered."""
    participant = _participant_or_welcome(request, session, study)
    if participant.demographics is None:
        raise HTTPException(303, headers={"Location": f"/s/{study.name}/demographics"})
    return participant


@router.get("", response_class=HTMLResponse)
def welcome(study_name: str, request: Request, session: SessionDep) -> Response:
    study = get_study(session, study_name)
    config = StudyConfig.model_validate(study.config)
    params = {k: v[:200] for k, v in request.query_params.items() if k in config.recruitment_params}
    if participant_from_cookie(request, session, study) is not None:
        return _redirect(f"/s/{study.name}/step")
    resumed = _resume_by_recruitment_id(request, session, study, params.get(config.identity_param))
    if resumed is not None:
        return resumed
    if study.status != "open":
        return render(request, "closed.html", 503, study=study)
    return render(request, "welcome.html", study=study, config=config, params=params)


def _set_cookie(request: Request, response: Response, study_name: str, token: str) -> None:
    response.set_cookie(cookie_name(study_name), token, httponly=True, samesite="lax",
                        secure=request.app.state.settings.cookies_secure,
                        max_age=14 * 24 * 3600, path="/")


def _resume_by_recruitment_id(request: Request, session, study, external: str | None) -> Response | None:
    """A returning recruitment ID (e.g. PROLIFIC_PID) goes back to its own session, in a new
    browser too: the redirect carries that participant's cookie. None: no such participant."""
    if not external:
        return None
    participant = session.query(Participant).filter_by(study_id=study.id, external_id=external).first()
    if participant is None or participant.status == "withdrawn":
        return None
    response = _redirect(f"/s/{study.name}/step")
    _set_cookie(request, response, study.name, participant.token)
    return response


async def form_fields(request: Request) -> dict[str, str]:
    """The posted form, parsed on the event loop so that the (blocking, database-using)
    handlers below can run as plain functions in the thread pool. An async handler that
    waited on the database would block the event loop, and with it the request holding
    SQLite's write lock."""
    form = await request.form()
    return {k: str(v)[:500] for k, v in form.items()}


FormDep = Annotated[dict[str, str], Depends(form_fields)]


@router.post("/consent")
def consent(study_name: str, request: Request, session: SessionDep,
            decision: Annotated[str, Form()], form: FormDep) -> Response:
    study = get_study(session, study_name)
    config = StudyConfig.model_validate(study.config)
    if decision == "decline":
        session.add(Decline(study_id=study.id))
        session.commit()
        return render(request, "declined.html", study=study)
    if decision != "agree":
        raise HTTPException(400, "Please choose whether you agree to take part.")
    if study.status != "open":
        return render(request, "closed.html", 503, study=study)
    existing = participant_from_cookie(request, session, study)
    if existing is not None:
        return _redirect(f"/s/{study.name}/step")
    params = {k: form[k][:200] for k in config.recruitment_params if form.get(k)}
    external = params.get(config.identity_param)
    resumed = _resume_by_recruitment_id(request, session, study, external)
    if resumed is not None:
        return resumed
    participant = enrol(session, study.id, params, external)
    response = _redirect(f"/s/{study.name}/demographics")
    _set_cookie(request, response, study.name, participant.token)
    return response


class Demographics(BaseModel):
    age_band: str = Field(json_schema_extra={"enum": list(AGE_BANDS)})
    gender: str = Field(json_schema_extra={"enum": list(GENDERS)})
    familiarity: int = Field(ge=1, le=5)
    prior_studies: bool


@router.get("/demographics", response_class=HTMLResponse)
def demographics_form(study_name: str, request: Request, session: SessionDep) -> Response:
    study = get_study(session, study_name)
    _participant_or_welcome(request, session, study)
    return render(request, "demographics.html", study=study, ages=AGE_BANDS, genders=GENDERS,
                  error=None)


@router.post("/demographics", response_class=HTMLResponse)
def demographics(study_name: str, request: Request, session: SessionDep, form: FormDep) -> Response:
    study = get_study(session, study_name)
    participant = _participant_or_welcome(request, session, study)
    try:
        data = Demographics(age_band=form.get("age_band", ""), gender=form.get("gender", ""),
                            familiarity=form.get("familiarity") or 0,
                            prior_studies=form.get("prior_studies", "") == "yes")
        if data.age_band not in AGE_BANDS or data.gender not in GENDERS:
            raise ValueError
        if form.get("prior_studies") not in ("yes", "no"):
            raise ValueError
    except (ValidationError, ValueError):
        return render(request, "demographics.html", 422, study=study, ages=AGE_BANDS,
                      genders=GENDERS, error="Please answer every question.")
    participant.demographics = data.model_dump()
    flow.touch(participant)
    session.commit()
    return _redirect(f"/s/{study.name}/instructions")


@router.get("/instructions", response_class=HTMLResponse)
def instructions(study_name: str, request: Request, session: SessionDep) -> Response:
    study = get_study(session, study_name)
    _participant_with_demographics(request, session, study)
    return render(request, "instructions.html", study=study)


@router.get("/step", response_class=HTMLResponse)
def step(study_name: str, request: Request, session: SessionDep) -> Response:
    study = get_study(session, study_name)
    participant = _participant_with_demographics(request, session, study)
    config = StudyConfig.model_validate(study.config)
    current = flow.current_step(session, participant)
    item = current.item
    labels = config.labels
    if item is None:
        return render(request, "end.html", study=study, code=config.completion_code,
                      redirect=config.redirect_url)
    if item.kind == "likert":
        return _likert_page(request, study, config, item)
    clip = item.clip
    return render(request, "clip.html", study=study, item=item, practice=item.kind == "practice",
                  number=current.clip_number, total=current.clip_total,
                  label=labels.get(item.method or "", ""),
                  view={"key": item.key, "video": f"/v/{item.key}", "width": clip.width,
                        "height": clip.height, "goals": clip.goals_px,
                        "next": f"/s/{study.name}/step"})


def _likert_page(request: Request, study, config: StudyConfig, item, error: str | None = None,
                 status_code: int = 200) -> HTMLResponse:
    return render(request, "likert.html", status_code, study=study, item=item,
                  label=config.labels[item.method], error=error, block=item.block,
                  questions=list(enumerate(config.likert_items, start=1)),
                  blocks=len(config.methods))


@router.post("/likert", response_class=HTMLResponse)
def likert(study_name: str, request: Request, session: SessionDep, form: FormDep) -> Response:
    study = get_study(session, study_name)
    participant = _participant_or_welcome(request, session, study)
    key = str(form.get("key", ""))
    try:
        answers = {q: int(form.get(f"q{q}", "")) for q in range(1, 7)}
        flow.answer_likert(session, participant, key, answers)
    except (ValueError, LookupError, flow.FlowError):
        config = StudyConfig.model_validate(study.config)
        current = flow.current_step(session, participant)
        if current.item is None or current.item.kind != "likert":
            return _redirect(f"/s/{study.name}/step")
        return _likert_page(request, study, config, current.item,
                            "Please answer all six questions.", 422)
    return _redirect(f"/s/{study.name}/step")
