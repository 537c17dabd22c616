"""Clip videos under opaque per-view URLs, with HTTP Range support (206) for streaming."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse

from app.deps import SessionDep, view_of_cookie

router = APIRouter(tags=["media"])


@router.get("/v/{key}", response_class=FileResponse)
def video(key: str, request: Request, session: SessionDep) -> FileResponse:
    view = view_of_cookie(request.cookies, session, key)
    if view.file is None:
        raise HTTPException(404, "no video for this step")
    path = request.app.state.settings.clips_dir / view.clip_set / view.file
    if not path.is_file():
        raise HTTPException(404, "the video file is missing on the server")
    # No filename in the headers: the URL and the response reveal nothing about the clip.
    return FileResponse(path, media_type="video/mp4",
                        headers={"Cache-Control": "private, max-age=3600"})
