"""Clip videos under opaque per-view URLs, with HTTP Range support (206) for streaming."""

from __future__ import annotations

import os

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse

from app.deps import SessionDep, view_of_cookie

router = APIRouter(tags=["media"])


class ClipResponse(FileResponse):
    """A clip's bytes with no Last-Modified and no ETag: clip files' times follow their
    render order (method, category), so sorting a block's clips by Last-Modified named
    their category, and one ETag for every participant fingerprints a clip."""

    def set_stat_headers(self, stat_result: os.stat_result) -> None:
        self.headers.setdefault("content-length", str(stat_result.st_size))


@router.get("/v/{key}", response_class=ClipResponse)
def video(key: str, request: Request, session: SessionDep) -> ClipResponse:
    view = view_of_cookie(request.cookies, session, key)
    if view.file is None:
        raise HTTPException(404, "no video for this step")
    path = request.app.state.settings.clips_dir / view.clip_set / view.file
    if not path.is_file():
        raise HTTPException(404, "the video file is missing on the server")
    # No filename in the headers: the URL and the response reveal nothing about the clip.
    return ClipResponse(path, media_type="video/mp4",
                        headers={"Cache-Control": "private, max-age=3600"})
