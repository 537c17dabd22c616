"""Request limits, as ASGI middleware. Request-body limits: a body over its limit is refused with 413 before
it is read (by its Content-Length), or as soon as a streamed body passes the limit, so a
huge upload neither fills the server's memory nor stalls the requests beside it. Multipart
bodies are refused outright (415): no form here takes files, and Starlette would spool
their parts to disk.
"""

from __future__ import annotations

import asyncio
import json
from collections import deque

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.cookies import PARTICIPANT_PREFIX
from app.services.participants import issued


def _is_stroke(path: str) -> bool:
    return path.startswith("/api/views/") and path.endswith("/strokes")


class BodyLimit:
    def __init__(self, app: ASGIApp, stroke_bytes: int, form_bytes: int) -> None:
        self.app = app
        self.stroke_bytes = stroke_bytes
        self.form_bytes = form_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.stroke_bytes if _is_stroke(scope["path"]) else self.form_bytes
        headers = dict(scope["headers"])
        content_type = headers.get(b"content-type", b"").decode("latin-1").lower()
        declared = headers.get(b"content-length", b"").decode("latin-1")
        refusal: HTTPException | None = None
        if content_type.startswith("multipart/"):
            refusal = HTTPException(415, "forms are sent as application/x-www-form-urlencoded; "
                                         "nothing here takes file uploads")
        elif declared.isdigit() and int(declared) > limit:
            refusal = _too_large(limit)
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            if refusal is not None:  # raised where the app reads the body: its handlers answer
                raise refusal
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise _too_large(limit)
            return message

        await self.app(scope, limited, send)


def _too_large(limit: int) -> HTTPException:
    return HTTPException(413, f"the request is too large (at most {limit:,} bytes)")


# -- requests in flight ---------------------------------------------------------------------------
#: Paths that never touch the database (files served as they are).
_STATIC = ("/static/",)


def _is_video(path: str) -> bool:
    return path.startswith("/v/")


class _ClientGate:
    """One client's requests of one kind: at most `limit` in the app at once, at most
    `queue` more waiting their turn (first come, first served)."""

    __slots__ = ("active", "waiting")

    def __init__(self) -> None:
        self.active = 0
        self.waiting: deque[asyncio.Future[None]] = deque()


def _participant_of(scope: Scope, secret: str | None) -> str | None:
    """The salt of a participant cookie that the server issued (app/services/participants.py
    `issued`: checked by the key alone, no database query), or None. A made-up cookie is
    not one: it cannot buy its sender a gate of its own."""
    if secret is None:
        return None
    for name, value in scope["headers"]:
        if name != b"cookie":
            continue
        for part in value.decode("latin-1").split(";"):
            key, _, cookie = part.strip().partition("=")
            if key.startswith(PARTICIPANT_PREFIX) and issued(secret, cookie.strip('"')):
                return cookie.partition(".")[0]
    return None


class ConcurrencyLimit:
    """Caps on requests in flight, as ASGI middleware, so that one client's burst cannot
    stall everyone else (a study opening on a recruitment platform gets hundreds of
    requests at once; a script can send them from one address).

    - Per participant where the request carries a participant cookie the server issued,
      else per client address (the connection's, or the trusted proxy's forwarded one that
      uvicorn puts in the scope), and per kind (videos, which are held while playback
      catches up, apart from everything else): `per_client` in the app at once, `queue`
      more waiting in order, and beyond that an immediate 429 with Retry-After. The
      client's excess waits on its own queue, not in front of other clients: people
      behind one campus router each have their own, and a script's burst from their
      address is not theirs.
    - Per process, for the requests that use the database (`app.state.db_slots`, also taken
      by the video route around its look-up, not while it waits for playback): at most
      `in_flight` at once, fewer than both the thread pool's threads and the connection
      pool's connections. A request therefore never waits for a connection, and one that
      holds SQLite's write lock always finds a thread for its next step.
    """

    def __init__(self, app: ASGIApp, slots: asyncio.Semaphore | None, per_client: int,
                 queue: int, videos_per_client: int,
                 headers: dict[str, str] | None = None, secret: str | None = None) -> None:
        self.app = app
        #: The server's key, to tell an issued participant cookie (None: by address only).
        self.secret = secret
        #: Headers every response carries (the app's security headers), on the 429 too.
        self.headers = [(k.lower().encode(), v.encode()) for k, v in (headers or {}).items()]
        self.slots = slots
        self.per_client, self.queue, self.videos = per_client, queue, videos_per_client
        self.gates: dict[tuple[str, bool], _ClientGate] = {}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["path"].startswith(_STATIC):
            await self.app(scope, receive, send)
            return
        video = _is_video(scope["path"])
        participant = _participant_of(scope, self.secret)
        client = scope.get("client")
        key = (f"participant:{participant}" if participant is not None
               else client[0] if client else "unknown", video)
        limit = self.videos if video else self.per_client
        gate = self.gates.setdefault(key, _ClientGate())
        if gate.active >= limit:
            if len(gate.waiting) >= self.queue:
                self._forget_if_idle(key, gate)
                await _too_many(scope, send, self.headers)
                return
            turn = asyncio.get_running_loop().create_future()
            gate.waiting.append(turn)
            try:
                await turn  # handed over by a finishing request: `active` already counts it
            except asyncio.CancelledError:
                if turn in gate.waiting:
                    gate.waiting.remove(turn)
                elif turn.done() and not turn.cancelled():
                    self._release(key, gate)  # the slot it was handed is passed on
                raise
        else:
            gate.active += 1
        try:
            if video or self.slots is None:
                await self.app(scope, receive, send)
            else:
                async with self.slots:
                    await self.app(scope, receive, send)
        finally:
            self._release(key, gate)

    def _release(self, key: tuple[str, bool], gate: _ClientGate) -> None:
        while gate.waiting:
            turn = gate.waiting.popleft()
            if not turn.done():
                turn.set_result(None)  # the slot passes to the next in line
                return
        gate.active -= 1
        self._forget_if_idle(key, gate)

    def _forget_if_idle(self, key: tuple[str, bool], gate: _ClientGate) -> None:
        if gate.active <= 0 and not gate.waiting:
            self.gates.pop(key, None)


async def _too_many(scope: Scope, send: Send, headers: list[tuple[bytes, bytes]]) -> None:
    """429 with a message a participant can act on (the app's error page needs the app's
    templates; this answer comes before the app)."""
    text = ("Too many requests at once from your connection. Please wait a moment and reload "
            "the page; your answers so far are saved.")
    html = scope["path"].startswith(("/s/", "/admin"))
    body = (f"<!doctype html><meta charset='utf-8'><title>Please wait</title><p>{text}</p>"
            if html else json.dumps({"detail": text})).encode()
    await send({"type": "http.response.start", "status": 429, "headers": [
        (b"content-type", b"text/html; charset=utf-8" if html else b"application/json"),
        (b"content-length", str(len(body)).encode()), (b"retry-after", b"2"),
        (b"cache-control", b"no-store"), *headers]})
    await send({"type": "http.response.body", "body": body})
