"""Request-body limits, as ASGI middleware: a body over its limit is refused with 413 before
it is read (by its Content-Length), or as soon as a streamed body passes the limit, so a
huge upload neither fills the server's memory nor stalls the requests beside it. Multipart
bodies are refused outright (415): no form here takes files, and Starlette would spool
their parts to disk.
"""

from __future__ import annotations

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send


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
