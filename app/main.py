"""The FastAPI application factory.

The app keeps no state in its process beyond configuration: everything a participant does
is in the database, so several workers (or machines behind a proxy) can share one
PostgreSQL. It refuses to start on a database that is not migrated to the latest schema.
"""

from __future__ import annotations

import asyncio
import gc
import logging
from contextlib import asynccontextmanager
from urllib.parse import unquote

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates
from jinja2 import Environment, FileSystemLoader
from sqlalchemy.exc import IntegrityError
from starlette.exceptions import HTTPException

from app.config import Settings, get_settings
from app.cookies import ADMIN_COOKIE, LOGIN_COOKIE
from app.db import check_migrated, read_session_factory, session_factory
from app.deps import LoginRequired, Redirect
from app.i18n import request_translator, template_context
from app.limits import BodyLimit, ConcurrencyLimit
from app.routes import admin, api, media, participant
from app.services.live_results import ResultsCache
from app.writer import BatchWriter
from contracts.languages import N_
from contracts.resources import shipped_folder

SECURITY_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; script-src 'self'; style-src 'self'; "
                               "img-src 'self' data:; media-src 'self'; frame-ancestors 'none'; "
                               "base-uri 'none'; form-action 'self'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "X-Frame-Options": "DENY",
}


def create_app(settings: Settings | None = None, check_schema: bool = True) -> FastAPI:
    settings = settings or get_settings()
    settings.ensure_secret_key()
    if check_schema:
        check_migrated(settings.database_url)
    sessions = session_factory(settings.database_url)
    writer = BatchWriter(sessions)

    @asynccontextmanager
    async def lifespan(_app: FastAPI):
        """At start, put what is loaded so far (numpy, pandas, SQLAlchemy: ~170 k objects) out
        of the garbage collector's reach: its full collections walked them all, took 80-170 ms
        and stalled every request in flight, the stroke p99's worst cause (measured with
        benchmarks/server_load.py). At shutdown, after uvicorn has finished the requests in
        flight, store what the writer still holds."""
        gc.freeze()
        yield
        writer.close()

    # The API's docs describe every route to anyone: in production they are off.
    docs = not settings.production
    app = FastAPI(title="Legible study server", version="0.1.0", lifespan=lifespan,
                  docs_url="/docs" if docs else None, redoc_url="/redoc" if docs else None,
                  openapi_url="/openapi.json" if docs else None)
    app.state.settings = settings
    app.state.sessions = sessions
    app.state.read_sessions = read_session_factory(settings.database_url)
    app.state.writer = writer
    app.state.results = ResultsCache()
    app.state.templates = Jinja2Templates(
        env=Environment(loader=FileSystemLoader(shipped_folder("app", "templates")),
                        autoescape=True, extensions=["jinja2.ext.i18n"]),
        context_processors=[template_context])
    app.mount("/static", StaticFiles(directory=str(shipped_folder("app", "static"))),
              name="static")
    for router in (participant.router, api.router, media.router, admin.router):
        app.include_router(router)

    app.add_middleware(BodyLimit, stroke_bytes=settings.max_stroke_bytes,
                       form_bytes=settings.max_form_bytes)

    def wants_html(request: Request) -> bool:
        return request.url.path.startswith(("/s/", "/admin"))

    def error_page(request: Request, status: int, message: str, json_message: str | None = None):
        """The error as a page (participant and dashboard paths) or as JSON `detail` (the
        pages' scripts show it), in the participant's language where the message is a
        catalog entry (the constant messages are; one with details filled in shows as is)."""
        gettext = request_translator(request).gettext
        message = gettext(message)
        if wants_html(request):
            # "your answers are saved" only to someone who has a session to have answers in
            answering = any(name.startswith("legible_") and name not in (ADMIN_COOKIE, LOGIN_COOKIE)
                            for name in request.cookies)
            return app.state.templates.TemplateResponse(
                request, "error.html", {"message": message, "answering": answering},
                status_code=status)
        return JSONResponse({"detail": gettext(json_message) if json_message else message},
                            status)

    @app.middleware("http")
    async def guard(request: Request, call_next):
        """Security headers on every response, the error pages included. A NUL character in
        the path or query is refused here (PostgreSQL cannot store one; no URL needs it).
        An unexpected error becomes a 500 page *here*, not in Starlette's outermost error
        middleware: that one re-raises, and the server then drops the connection, so the
        next request on the keep-alive connection failed too."""
        if "\x00" in unquote(request.url.path) or "%00" in request.url.query \
                or "\x00" in request.url.query:
            response = error_page(request, 400, N_("This address is not valid."))
        else:
            try:
                response = await call_next(request)
            except Exception:
                logging.getLogger("legible").exception("unhandled error on %s", request.url.path)
                response = error_page(request, 500, N_("Something went wrong on our side. "
                                      "Your answers so far are saved; please reload the "
                                      "page."),
                                      "internal error; please retry")
        for name, value in SECURITY_HEADERS.items():
            response.headers.setdefault(name, value)
        # Dashboard pages, exports and every participant page (the end page carries the
        # completion code, the practice page its answer): never kept in a cache.
        if request.url.path.startswith(("/admin", "/s/")):
            response.headers["Cache-Control"] = "no-store"
        return response

    @app.exception_handler(Redirect)
    async def redirect(request: Request, exc: Redirect):
        return RedirectResponse(exc.url, status_code=303)

    @app.exception_handler(LoginRequired)
    async def login_required(request: Request, exc: LoginRequired):
        """Browsers asking for a page go to the login form; anything else gets 401."""
        if request.method == "GET" and "text/html" in request.headers.get("accept", ""):
            return RedirectResponse("/admin/login", status_code=303)
        return JSONResponse({"detail": "log in as an admin first"}, 401)

    @app.exception_handler(HTTPException)
    async def http_error(request: Request, exc: HTTPException):
        response = error_page(request, exc.status_code, str(exc.detail))
        response.headers.update(exc.headers or {})
        return response

    @app.exception_handler(IntegrityError)
    async def lost_race(request: Request, exc: IntegrityError):
        """Two requests that stored the same thing at once (the flow locks a participant's
        row, so this is the last line, not the rule): the first one's answer stands."""
        return error_page(request, 409, N_("This was saved already, by another request at "
                                           "the same moment. Your answers so far are saved; "
                                           "please reload the page."))

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError):
        problems = "; ".join(f"{'.'.join(str(p) for p in e['loc'][1:]) or 'request'}: {e['msg']}"
                             for e in exc.errors())
        return error_page(request, 422, f"Please check your answer ({problems}).", problems)

    # Outermost (added last): a request over its client's limit is answered before any
    # other middleware spends time on it, so a burst costs the event loop little.
    app.state.db_slots = asyncio.Semaphore(settings.max_requests_in_flight)
    app.add_middleware(ConcurrencyLimit, slots=app.state.db_slots,
                       per_client=settings.client_max_requests,
                       queue=settings.client_max_queued,
                       videos_per_client=settings.client_max_videos,
                       headers=SECURITY_HEADERS, secret=settings.ensure_secret_key())
    return app
