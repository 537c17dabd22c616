"""The researcher's dashboard under /admin: login, studies, progress, live results,
participants, exports, withdrawal, pilot sessions and the audit log.

Every route except the login page depends on `require_admin`; every state-changing route
(all POSTs) also on `require_csrf`. Anonymous browsers are sent to the login page, other
clients get 401; a POST without the session's CSRF token gets 403. The login form itself is
protected by a double-submit token (a cookie and a form field that must match).
"""

from __future__ import annotations

import datetime as dt
import math
import secrets
from collections.abc import Iterator

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response, StreamingResponse
from pydantic import ValidationError
from sqlalchemy import func, select

from app.cookies import (
    ADMIN_COOKIE,
    DEVICE_COOKIE,
    DEVICE_COOKIE_S,
    LOGIN_COOKIE,
    set_cookie,
    set_participant_cookie,
)
from app.deps import (
    AdminDep,
    CsrfDep,
    FormDep,
    LongCsrfDep,
    LongFormDep,
    SessionDep,
    StudyConfigDep,
    StudyDep,
    client_address,
    end_read,
    get_study,
    reads_only,
    tokens_match,
)
from app.models import AdminSession, AuditEntry, LikertAnswer, Stroke, Study
from app.services import accounts, dashboard, live_results
from app.services import audit as audit_log
from app.services.assignment import enrol, participant_state
from app.services.exports import Exporter, participant_code, view_counts
from app.services.participants import client_key, new_credentials
from app.services.studies import (
    FORM_FIELDS,
    StudyError,
    clip_set_methods,
    create_study,
    definition_from_form,
    definition_toml,
    missing_files,
    named_files,
    study_sets,
    update_draft,
)
from app.services.withdrawal import (
    find_participant,
    participant_by_code,
    personal_code,
    withdraw,
)
from app.statuses import StudyStatus
from contracts.exports import KINDS
from contracts.exports import MEASURE_LABELS as LABELS
from contracts.exports import MEASURE_UNITS as UNITS
from contracts.languages import languages
from study.config import ALPHA, POWER
from study.protocol import StudyConfig

router = APIRouter(prefix="/admin", tags=["admin"], include_in_schema=False,
                   dependencies=[Depends(reads_only)])

def _render(request: Request, template: str, status_code: int = 200, **context) -> HTMLResponse:
    return request.app.state.templates.TemplateResponse(request, f"admin/{template}", context,
                                                        status_code=status_code)


# -- login ------------------------------------------------------------------------------------
@router.get("/login", response_class=HTMLResponse)
def login_form(request: Request) -> Response:
    return _login_page(request)


def _login_page(request: Request, error: str | None = None, status_code: int = 200) -> Response:
    token = request.cookies.get(LOGIN_COOKIE) or secrets.token_urlsafe(24)
    response = _render(request, "login.html", status_code, login_csrf=token, error=error)
    set_cookie(request, response, LOGIN_COOKIE, token, samesite="strict", path="/admin",
               max_age=3600)
    return response


@router.post("/login", response_class=HTMLResponse)
def login(request: Request, session: SessionDep, form: FormDep) -> Response:
    cookie = request.cookies.get(LOGIN_COOKIE, "")
    if not cookie or not tokens_match(form.get("csrf", ""), cookie):
        return _login_page(request, "Your login form expired; please try again.", 403)
    settings = request.app.state.settings
    username, password = form.get("username", "").strip(), form.get("password", "")
    client = client_key(settings.ensure_secret_key(), client_address(request))
    window = dt.timedelta(minutes=settings.login_window_minutes)
    device = accounts.device_token(settings.ensure_secret_key(), username)
    wait = accounts.login_delay(session, username, client, settings.login_max_failures, window,
                                settings.login_account_max_failures,
                                settings.login_account_max_wait_s,
                                known_device=tokens_match(request.cookies.get(DEVICE_COOKIE, ""),
                                                          device))
    if wait.seconds > 0:
        where = "from here" if wait.why == "address" else "for this account"
        return _login_page(request, f"Too many failed logins {where}; try again in "
                                    f"{math.ceil(wait.seconds)} s.", 429)
    user = accounts.authenticate(session, username, password, client)
    if user is None:
        if accounts.counted_name(session, username) != accounts.UNKNOWN_USER:
            audit_log.record(session, username, "login_failed")  # an account's, not any name's
        session.commit()
        return _login_page(request, "Wrong user name or password.", 401)
    audit_log.record(session, user.username, "login")
    raw, _ = accounts.open_session(session, user, settings.admin_session_hours)
    response = RedirectResponse("/admin", status_code=303)
    set_cookie(request, response, ADMIN_COOKIE, raw, samesite="strict",
               max_age=int(settings.admin_session_hours * 3600))
    response.delete_cookie(LOGIN_COOKIE, path="/admin")
    set_cookie(request, response, DEVICE_COOKIE, device, samesite="strict", path="/admin",
               max_age=DEVICE_COOKIE_S)
    return response


@router.post("/logout")
def logout(request: Request, session: SessionDep, admin: CsrfDep) -> Response:
    accounts.close_session(session, request.cookies.get(ADMIN_COOKIE))
    response = RedirectResponse("/admin/login", status_code=303)
    response.delete_cookie(ADMIN_COOKIE, path="/")
    return response


# -- studies ----------------------------------------------------------------------------------
@router.get("", response_class=HTMLResponse)
def studies(request: Request, session: SessionDep, admin: AdminDep) -> Response:
    rows = []
    for study in session.scalars(select(Study).order_by(Study.created_at)):
        rows.append((study, dashboard.progress(session, study)))
    base = str(request.base_url).rstrip("/")
    return _render(request, "studies.html", admin=admin, rows=rows, base=base,
                   statuses=dashboard.STATUSES)


@router.post("/studies/{study_name}/status")
def set_status(request: Request, session: SessionDep, admin: CsrfDep, study: StudyDep,
               form: FormDep) -> Response:
    status = form.get("status", "")
    if status not in dashboard.STATUSES:
        raise HTTPException(400, f"status must be one of {', '.join(dashboard.STATUSES)}")
    if status == StudyStatus.OPEN and (
            missing := missing_files(study, request.app.state.settings.clips_dir)):
        raise HTTPException(409, f"{len(missing)} clip file(s) of this study are missing from "
                                 f"the clips folder ({named_files(missing)}): restore them "
                                 "first")
    audit_log.record(session, admin, "status", study, detail=f"{study.status} -> {status}")
    study.status = status
    session.commit()
    return RedirectResponse("/admin", status_code=303)


# -- a study's definition: create, edit a draft, download ---------------------------------------
def _definition_page(request: Request, admin: AdminSession, values: dict[str, str],
                     errors: list[str], study: Study | None = None,
                     status_code: int = 200) -> HTMLResponse:
    sets = clip_set_methods(request.app.state.settings.clips_dir)
    return _render(request, "definition.html", status_code, admin=admin, values=values,
                   errors=errors, sets=study_sets(sets), all_sets=sets, study=study,
                   defaults=StudyConfig.model_fields, languages=languages())


def _values_of(config: StudyConfig) -> dict[str, str]:
    """A stored definition as the form shows it."""
    data = config.model_dump(mode="json")
    values = {k: "" if data.get(k) is None else str(data[k]) for k in FORM_FIELDS}
    values.update({f"clip_set:{name}": "on" for name in config.clip_sets})
    values["labels"] = "\n".join(f"{m} = {label}" for m, label in config.labels.items())
    return values


def _definition(request: Request, form: dict[str, str], kept: dict | None = None) -> StudyConfig:
    """The posted definition, validated as `legible study create` validates a file;
    `kept`: a stored definition whose fields the form does not show (recruitment
    parameters, categories, Likert items) stay as they were."""
    methods_of = clip_set_methods(request.app.state.settings.clips_dir)
    posted = definition_from_form(form, methods_of)
    if kept is not None and not form.get("toml", "").strip():
        shown = {*FORM_FIELDS, "clip_sets", "labels", "methods"}
        posted = {**{k: v for k, v in kept.items() if k not in shown}, **posted}
    try:
        return StudyConfig.model_validate(posted)
    except ValidationError as exc:
        raise StudyError("; ".join(
            f"{'.'.join(map(str, e['loc'])) or 'definition'}: {e['msg']}"
            for e in exc.errors())) from exc


@router.get("/studies/new", response_class=HTMLResponse)
def new_study_form(request: Request, admin: AdminDep) -> Response:
    defaults = {k: "" if f.default is None or f.is_required() else str(f.default)
                for k, f in StudyConfig.model_fields.items() if k in FORM_FIELDS}
    return _definition_page(request, admin, defaults, [])


@router.post("/studies/new", response_class=HTMLResponse)
def new_study(request: Request, session: SessionDep, admin: LongCsrfDep,
              form: LongFormDep) -> Response:
    try:
        config = _definition(request, form)
        study = create_study(session, config, request.app.state.settings.clips_dir,
                             status=StudyStatus.DRAFT)
    except StudyError as exc:  # shown with everything typed kept
        session.rollback()
        return _definition_page(request, admin, form, [str(exc)], status_code=422)
    audit_log.record(session, admin, "study_created", study, detail=f"{len(study.clips)} clips")
    session.commit()
    return RedirectResponse(f"/admin/studies/{study.name}/edit?saved=1", status_code=303)


@router.get("/studies/{study_name}/edit", response_class=HTMLResponse)
def edit_study_form(request: Request, admin: AdminDep, study: StudyDep,
                    config: StudyConfigDep) -> Response:
    return _definition_page(request, admin, _values_of(config), [], study)


@router.post("/studies/{study_name}/edit", response_class=HTMLResponse)
def edit_study(request: Request, session: SessionDep, admin: LongCsrfDep, study: StudyDep,
               form: LongFormDep) -> Response:
    try:
        config = _definition(request, {**form, "name": study.name}, kept=study.config)
        pilots = update_draft(session, study, config, request.app.state.settings.clips_dir)
    except StudyError as exc:
        session.rollback()
        return _definition_page(request, admin, form, [str(exc)], study, status_code=422)
    audit_log.record(session, admin, "study_edited", study,
           detail=f"{len(study.clips)} clips; {pilots} pilot session(s) discarded")
    session.commit()
    return RedirectResponse(f"/admin/studies/{study.name}/edit?saved=1", status_code=303)


@router.get("/studies/{study_name}/study.toml")
def study_toml(admin: AdminDep, study: StudyDep, config: StudyConfigDep) -> Response:
    """The definition for the record, as `legible study create` reads it."""
    return Response(definition_toml(config), media_type="application/toml",
                    headers={"Content-Disposition": f'attachment; filename="{study.name}.toml"'})


@router.get("/studies/{study_name}", response_class=HTMLResponse)
def study_progress(request: Request, session: SessionDep, admin: AdminDep, study: StudyDep,
                   config: StudyConfigDep) -> Response:
    prog = dashboard.progress(session, study)
    methods = sorted({m for m, _ in prog.responses} | set(config.labels))
    counts = [e[4] for e in prog.exposure]
    return _render(request, "study.html", admin=admin, study=study, config=config, p=prog,
                   simulation_token=request.app.state.settings.simulation_token(study.name),
                   methods=methods, exposure_range=(min(counts), max(counts)) if counts else None,
                   kinds=list(KINDS))


@router.get("/studies/{study_name}/timeline.png")
def timeline(session: SessionDep, admin: AdminDep, study: StudyDep) -> Response:
    return Response(dashboard.timeline_png(session, study), media_type="image/png")


@router.get("/studies/{study_name}/results", response_class=HTMLResponse)
def results(request: Request, session: SessionDep, admin: AdminDep, study: StudyDep,
            config: StudyConfigDep, include_pilot: bool = False) -> Response:
    """The live analysis; `?include_pilot=true` puts the pilot sessions in (a pilot is what
    a researcher checks the whole chain with before the study opens)."""
    analysis = request.app.state.results.get(session, study,
                                             request.app.state.settings.clips_dir, include_pilot)
    cache, clips_dir = request.app.state.results, request.app.state.settings.clips_dir
    agreements = None if analysis is None else cache.get(session, study, clips_dir,
                                                         include_pilot, kind="agreement")
    pilots = dashboard.pilot_count(session, study)
    power = None if analysis is None else live_results.power_now(analysis, config)
    end_read(session)
    planned = live_results.planned_more(cache.planned(config, study, clips_dir), analysis)
    return _render(request, "results.html", admin=admin, study=study, config=config,
                   a=analysis, labels=LABELS, units=UNITS, power=power, pilots=pilots,
                   include_pilot=include_pilot, alpha=ALPHA, target_power=POWER,
                   agreements=agreements, planned=planned)


@router.get("/studies/{study_name}/results/{measure}.png")
def result_plot(measure: str, request: Request, session: SessionDep, admin: AdminDep,
                study: StudyDep, include_pilot: bool = False) -> Response:
    if measure not in LABELS:
        raise HTTPException(404, "no such measure")
    analysis = request.app.state.results.get(session, study,
                                             request.app.state.settings.clips_dir, include_pilot)
    if analysis is None or measure not in set(analysis.observations.measure):
        raise HTTPException(404, "no data for this measure yet")
    return Response(dashboard.box_png(analysis, measure), media_type="image/png")


# -- participants -----------------------------------------------------------------------------
@router.get("/studies/{study_name}/participants", response_class=HTMLResponse)
def participants(request: Request, session: SessionDep, admin: AdminDep, study: StudyDep,
                 config: StudyConfigDep, page: int = 1) -> Response:
    """Every participant, sorted as asked, Settings.admin_people_per_page a page (sorting
    needs every row's measures; the page renders only its own), read before rendering."""
    sort = request.query_params.get("sort", "code")
    sort = sort if sort in dashboard.PERSON_SORTS else "code"
    descending = request.query_params.get("desc") == "1"
    analysis = request.app.state.results.get(session, study,
                                             request.app.state.settings.clips_dir)
    rows = dashboard.people_summary(session, study, config, analysis, sort, descending)
    end_read(session)
    page, pages, shown = paged(rows, page, request.app.state.settings.admin_people_per_page)
    order = f"sort={sort}" + ("&desc=1" if descending else "")
    return _render(request, "participants.html", admin=admin, study=study, rows=shown,
                   total=len(rows), sort=sort, descending=descending,
                   sorts=dashboard.PERSON_SORTS, page=page, pages=pages, order=order)


def page_bounds(total: int, page: int, size: int) -> tuple[int, int, int]:
    """(page, pages, offset of its first row) for `total` rows, `size` a page: pages count
    from 1, a page out of range shows the nearest one."""
    pages = max(1, -(-total // size))
    page = min(max(page, 1), pages)
    return page, pages, (page - 1) * size


def paged(rows: list, page: int, size: int) -> tuple[int, int, list]:
    """(page, pages, the rows of that page) of a list read whole."""
    page, pages, first = page_bounds(len(rows), page, size)
    return page, pages, rows[first:first + size]


@router.get("/studies/{study_name}/participants/{code}", response_class=HTMLResponse)
def participant_page(code: str, request: Request, session: SessionDep, admin: AdminDep,
                     study: StudyDep, config: StudyConfigDep, page: int = 1) -> Response:
    """One participant's session, Settings.admin_items_per_page items a page: their strokes (drawn
    thinned) and answers in one query each, read before the page is rendered so that no
    transaction (SQLite's write lock) is held while it is."""
    p = participant_by_code(session, study, code)
    if p is None:
        raise HTTPException(404, "no such participant in this study")
    page, pages, shown = paged(p.items, page, request.app.state.settings.admin_items_per_page)
    ids = [item.id for item in shown]
    strokes: dict[int, list] = {i: [] for i in ids}
    for stroke in session.scalars(select(Stroke).where(Stroke.item_id.in_(ids))
                                  .order_by(Stroke.end_s, Stroke.id)):
        strokes[stroke.item_id].append(dashboard.drawn(stroke))
    answers: dict[int, list] = {i: [] for i in ids}
    for answer in session.scalars(select(LikertAnswer).where(LikertAnswer.item_id.in_(ids))
                                  .order_by(LikertAnswer.question)):
        answers[answer.item_id].append(answer)
    views = [(item, strokes[item.id], answers[item.id]) for item in shown]
    state = participant_state(p, config)
    end_read(session)
    return _render(request, "participant.html", admin=admin, study=study, config=config,
                   p=p, code=participant_code(p), views=views, state=state, page=page,
                   pages=pages)


@router.post("/studies/{study_name}/withdraw")
def withdraw_participant(request: Request, session: SessionDep, admin: CsrfDep,
                         study: StudyDep, config: StudyConfigDep, form: FormDep) -> Response:
    """Delete every row of one participant, in two steps: the first shows whom the code
    names and asks again (a mistyped code must not delete someone else), the second, whose
    form repeats that participant's P-code, deletes. The audit log keeps who did it."""
    p = find_participant(session, study, form.get("who", ""))
    if p is None:
        raise HTTPException(404, "no participant with that personal code, P-code, session "
                                 "token or recruitment ID")
    code = participant_code(p)
    if form.get("confirm") != code:
        state = participant_state(p, config)
        end_read(session)
        return _render(request, "withdraw.html", admin=admin, study=study, p=p, code=code,
                       personal=personal_code(p), state=state,
                       views=view_counts(p)["views_completed"])
    withdraw(session, p)
    audit_log.record(session, admin, "withdraw", study, code)
    session.commit()
    return RedirectResponse(f"/admin/studies/{study.name}/participants?withdrawn={code}",
                            status_code=303)


@router.post("/studies/{study_name}/preview")
def preview(request: Request, session: SessionDep, admin: CsrfDep, study: StudyDep) -> Response:
    """A pilot session for the researcher: flagged, outside the Latin square and the exports."""
    credentials = new_credentials(request.app.state.settings.ensure_secret_key())
    p = enrol(session, study.id, {}, None, credentials, pilot=True)
    audit_log.record(session, admin, "pilot", study, participant_code(p))
    session.commit()
    response = RedirectResponse(f"/s/{study.name}/demographics", status_code=303)
    set_participant_cookie(request, response, study.name, credentials.cookie)
    return response


# -- exports ----------------------------------------------------------------------------------
def _streamed(request: Request, name: str, include_pilot: bool, produce) -> Iterator:
    """Chunks of an export from a session of its own: the request's session is closed
    before a streamed body is sent, and the exporter reads while it streams."""
    with request.app.state.read_sessions() as session:
        study = get_study(session, name)
        exporter = Exporter(session, study, request.app.state.settings.clips_dir, include_pilot)
        yield from produce(exporter)


def _export(request: Request, admin: AdminSession, study: Study, include_pilot: bool,
            detail: str, produce, media_type: str, filename: str) -> StreamingResponse:
    """An export: its audit entry in a short write of its own (the one write of a dashboard
    GET), then the chunks streamed from a read-only session, which holds no lock."""
    with request.app.state.sessions() as writer:
        audit_log.record(writer, admin, "export", study,
               detail=detail + (" with pilots" if include_pilot else ""))
        writer.commit()
    return StreamingResponse(_streamed(request, study.name, include_pilot, produce),
                             media_type=media_type,
                             headers={"Content-Disposition": f'attachment; filename="{filename}"'})


@router.get("/studies/{study_name}/export/submissions.csv")
def export_submissions(request: Request, admin: AdminDep, study: StudyDep) -> Response:
    """Recruitment IDs with their outcomes, for the platform's bulk approval (before
    `export/{kind}.csv`, whose pattern it would match)."""
    return _export(request, admin, study, False, "submissions.csv", lambda e: e.submissions(),
                   "text/csv; charset=utf-8", f"{study.name}-submissions.csv")


@router.get("/studies/{study_name}/export/{kind}.csv")
def export_csv(kind: str, request: Request, admin: AdminDep, study: StudyDep,
               include_pilot: bool = False) -> Response:
    """(StudyDep: a 404 now, not a broken download later.)"""
    if kind not in KINDS:
        raise HTTPException(404, f"exports are {', '.join(KINDS)}")
    return _export(request, admin, study, include_pilot, f"{kind}.csv",
                   lambda e: e.csv_chunks(kind), "text/csv; charset=utf-8", f"{kind}.csv")


@router.get("/studies/{study_name}/export.zip")
def export_zip(request: Request, admin: AdminDep, study: StudyDep,
               include_pilot: bool = False) -> Response:
    return _export(request, admin, study, include_pilot, "ZIP", lambda e: e.zip_chunks(),
                   "application/zip", f"{study.name}.zip")


@router.get("/audit", response_class=HTMLResponse)
def audit(request: Request, session: SessionDep, admin: AdminDep, page: int = 1) -> Response:
    """The whole audit log, newest first, Settings.admin_audit_per_page entries a page (it
    showed the latest 500 and no more)."""
    size = request.app.state.settings.admin_audit_per_page
    total = session.scalar(select(func.count()).select_from(AuditEntry)) or 0
    page, pages, first = page_bounds(total, page, size)
    entries = session.scalars(select(AuditEntry).order_by(AuditEntry.at.desc(), AuditEntry.id.desc())
                              .offset(first).limit(size)).all()
    names = dict(session.execute(select(Study.id, Study.name)).all())
    end_read(session)
    return _render(request, "audit.html", admin=admin, entries=entries, names=names,
                   page=page, pages=pages, total=total)
