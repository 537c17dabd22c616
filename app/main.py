"""The FastAPI application factory.

The app keeps no state in its process beyond configuration: everything a participant does
is in the database, so several workers (or machines behind a proxy) can share one
PostgreSQL. It refuses to start on a database that is not migrated to the latest schema.
"""

from __future__ import annotations

import gc
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import HTTPException, RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates

from app.config import Settings, get_settings
from app.db import check_migrated, session_factory
from app.deps import LoginRequired, Redirect
from app.routes import admin, api, media, participant
from app.services.dashboard import ResultsCache
from app.writer import BatchWriter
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
    app.state.writer = writer
    app.state.results = ResultsCache()
    app.state.templates = Jinja2Templates(directory=str(shipped_folder("app", "templates")))
    app.mount("/static", StaticFiles(directory=str(shipped_folder("app", "static"))),
              name="static")
    for router in (participant.router, api.router, media.router, admin.router):
        app.include_router(router)

    @app.middleware("http")
    async def security_headers(request: Request, call_next):
        response = await call_next(request)
        for name, value in SECURITY_HEADERS.items():
            response.headers.setdefault(name, value)
        if request.url.path.startswith("/admin"):  # dashboard pages and exports: never cached
            response.headers["Cache-Control"] = "no-store"
        return response

    def wants_html(request: Request) -> bool:
        return request.url.path.startswith(("/s/", "/admin"))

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
        if not wants_html(request):
            return JSONResponse({"detail": exc.detail}, exc.status_code, headers=exc.headers)
        return app.state.templates.TemplateResponse(
            request, "error.html", {"message": exc.detail}, status_code=exc.status_code)

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError):
        problems = "; ".join(f"{'.'.join(str(p) for p in e['loc'][1:]) or 'request'}: {e['msg']}"
                             for e in exc.errors())
        if wants_html(request):
            return app.state.templates.TemplateResponse(
                request, "error.html", {"message": f"Please check your answer ({problems})."},
                status_code=422)
        return JSONResponse({"detail": problems}, 422)

    @app.exception_handler(Exception)
    async def unexpected(request: Request, exc: Exception):
        """Never a traceback to a participant: a page that says their answers are safe."""
        import logging

        logging.getLogger("legible").exception("unhandled error on %s", request.url.path)
        if wants_html(request):
            return app.state.templates.TemplateResponse(
                request, "error.html", {"message": "Something went wrong on our side. Your "
                                        "answers so far are saved; please reload the page."},
                status_code=500)
        return JSONResponse({"detail": "internal error; please retry"}, 500)

    return app
