"""Clip videos under opaque per-view URLs, streamed no faster than they play.

A view's video is served only while that view is the participant's current one (410 once it
is completed or interrupted); its first request is recorded (`SessionItem.video_at`: the
view's clock starts then, or when the page reports playback within `clock_startup_s`,
app/services/flow.py `playing_for_s`). It is served only as far as
real-time playback since the page was served could have reached plus a lead
(`streaming.allowance`): a clip's last frame shows the tool at the true goal, so the whole
file at t = 0 would be the answer; and the size an answer names is the one every clip of
its set has (a set's files are padded to one size when it is built). A request for bytes
beyond the allowance waits until playback gets there; suffix ranges (`bytes=-N`, the end of
the file first) are refused. No Last-Modified or ETag (file times follow render order, one
ETag for everyone fingerprints a clip) and no caching, so a finished view cannot be replayed
from the browser's cache either.
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import Response
from sqlalchemy import bindparam, update
from starlette.concurrency import run_in_threadpool

from app.deps import UNKNOWN_VIEW, view_of_cookie
from app.models import SessionItem, aware, now
from app.services import mp4
from app.services.streaming import RangeRefused, StreamPolicy, byte_range
from app.statuses import ItemStatus

router = APIRouter(tags=["media"])


def _lookup(request: Request, key: str):
    with request.app.state.read_sessions() as session:
        return view_of_cookie(request.cookies, session, key)


#: The time of the video's first request (clock.playing_for_s), set once, by whichever
#: request gets there first.
_START_CLOCK = (update(SessionItem).where(SessionItem.id == bindparam("item"),
                                          SessionItem.video_at.is_(None))
                .values(video_at=bindparam("at")))


def _start_clock(request: Request, item_id: int) -> None:
    with request.app.state.sessions() as session:
        session.execute(_START_CLOCK, {"item": item_id, "at": now()})
        session.commit()


@router.get("/v/{key}")
async def video(key: str, request: Request) -> Response:
    async with request.app.state.db_slots:  # not held while waiting for playback below
        view = await run_in_threadpool(_lookup, request, key)
    if view.status in (ItemStatus.COMPLETED, ItemStatus.INTERRUPTED):
        raise HTTPException(410, "this video is over; it cannot be watched again")
    if view.status != ItemStatus.STARTED or view.file is None:
        raise HTTPException(404, UNKNOWN_VIEW)  # not (yet) the current view
    path: Path = request.app.state.settings.clips_dir / view.clip_set / view.file
    if not path.is_file():
        raise HTTPException(404, "the video file is missing on the server")
    if view.video_at is None:
        async with request.app.state.db_slots:
            await run_in_threadpool(_start_clock, request, view.id)
    size = path.stat().st_size
    try:
        start, end = byte_range(request.headers.get("range"), size)
    except RangeRefused as exc:
        raise HTTPException(416, str(exc), headers={"Content-Range": f"bytes */{size}"}) from exc
    policy: StreamPolicy = request.app.state.settings.stream_policy
    started = aware(view.started_at).timestamp() if view.started_at else time.time()
    clip_s = view.video_s
    timeline = mp4.timeline(path)  # the file's own frame times, where it can be read

    def allowance() -> int:
        elapsed = time.time() - started
        return policy.timed_allowance(timeline, elapsed) if timeline else \
            policy.allowance(size, clip_s, elapsed)

    elapsed = time.time() - started
    delay = policy.timed_wait(timeline, start, elapsed) if timeline else \
        policy.wait(start, size, clip_s, elapsed)
    if delay > 0:  # the player asked ahead of playback: answer when playback gets there
        await asyncio.sleep(delay)
    allowed = allowance()
    end = min(end, allowed - 1)
    with path.open("rb") as f:
        f.seek(start)
        body = f.read(end - start + 1)
    # No filename in the headers: the URL and the response reveal nothing about the clip.
    # The size they name is the one every clip of its set has (training.video.pad_alike):
    # an exact size would name the clip (and its goal) to anyone who has seen the set's
    # files. (Naming none, `bytes 0-N/*`, makes Chromium take the first answer's end for the
    # video's: it played 0.9 s of a 4.1 s clip, tests/test_browser.py.)
    return Response(body, status_code=206, media_type="video/mp4", headers={
        "Content-Range": f"bytes {start}-{end}/{size}", "Accept-Ranges": "bytes",
        "Cache-Control": "no-store"})
