"""A burst from one client stalls nobody else (study integrity).

Against a real server (uvicorn in its own process) on SQLite and on PostgreSQL (4 workers):
500 simultaneous anonymous requests for the welcome page and 200 held video requests,
all from one address, give no 500 to anyone; the client's excess is told to wait (429 with
Retry-After), and a bystander on another address gets every page it asks for meanwhile.
(How fast the bystander is served is measured by benchmarks/burst.py, not asserted here.)
"""

import asyncio

import httpx
import pytest
from server_fixtures import free_port, start, start_server, view_of

ATTACKER, BYSTANDER = "127.0.0.1", "127.0.0.2"


async def _burst(url: str, video: str, ahead: int, cookies, n_pages: int, n_videos: int,
                 bystander_pages: int) -> tuple[list[int], list[int], list[int], int]:
    """The burst's answers, the bystander's, and how many of the burst's requests were in
    flight when the bystander asked: it asks, all its pages at once, as soon as a hundred
    of them are out and unanswered, so each of its pages waits among them."""
    limits = httpx.Limits(max_connections=n_pages + n_videos, max_keepalive_connections=0)
    attacker = httpx.AsyncClient(base_url=url, limits=limits, timeout=120,
                                 transport=httpx.AsyncHTTPTransport(local_address=ATTACKER,
                                                                    limits=limits))
    viewer = httpx.AsyncClient(base_url=url, limits=limits, timeout=120, cookies=cookies,
                               transport=httpx.AsyncHTTPTransport(local_address=ATTACKER,
                                                                  limits=limits))
    bystander = httpx.AsyncClient(base_url=url, timeout=120,
                                  transport=httpx.AsyncHTTPTransport(local_address=BYSTANDER))
    underway = asyncio.Event()
    in_flight = [0]

    def sent() -> None:
        in_flight[0] += 1
        if in_flight[0] >= 100:
            underway.set()

    async def page() -> int:
        sent()
        try:
            return (await attacker.get("/s/t1")).status_code
        finally:
            in_flight[0] -= 1

    async def held_video() -> int:  # far ahead of playback: the server holds it
        sent()
        try:
            return (await viewer.get(video, headers={"Range": f"bytes={ahead}-"})).status_code
        finally:
            in_flight[0] -= 1

    async def bystanding() -> tuple[list[int], int]:
        await asyncio.wait_for(underway.wait(), timeout=60)
        during = in_flight[0]  # all of its pages are asked for now, in the burst's midst
        pages = await asyncio.gather(*[bystander.get("/s/t1") for _ in range(bystander_pages)])
        return [r.status_code for r in pages], during

    async with attacker, viewer, bystander:
        results = await asyncio.gather(*[page() for _ in range(n_pages)],
                                       *[held_video() for _ in range(n_videos)], bystanding())
    codes, during = results[-1]
    return list(results[:n_pages]), list(results[n_pages:-1]), codes, during


@pytest.mark.parametrize("workers", [1, 4])
def test_a_burst_from_one_client_gives_no_500_and_spares_a_bystander(settings, study_id,
                                                                      database_url, workers):
    if workers > 1 and not database_url.startswith("postgresql"):
        pytest.skip("several workers share a study on PostgreSQL (SQLite: one worker)")
    port = free_port()
    proc = start_server(settings, port, workers=workers)
    url = f"http://127.0.0.1:{port}"
    try:
        with httpx.Client(base_url=url, follow_redirects=True, timeout=30) as participant:
            view = view_of(start(participant, "BURST-1").text)
            cookies = dict(participant.cookies)
            head = participant.get(view["video"], headers={"Range": "bytes=0-0"})
            size = int(head.headers["content-range"].rsplit("/", 1)[1])
        pages, videos, bystander, during = asyncio.run(
            _burst(url, view["video"], size * 3 // 4, cookies, 500, 200, 10))
        assert 500 not in pages + videos + bystander
        assert set(pages) <= {200, 429} and set(videos) <= {206, 410, 429}
        assert pages.count(200) >= 8 and pages.count(429) > 0  # served in turn, the excess told
        assert bystander == [200] * 10
        assert during >= 100  # asked for while a hundred of the burst's requests were out
        # The server is still there for the participant whose video was being asked for.
        with httpx.Client(base_url=url, follow_redirects=True, timeout=30,
                          cookies=cookies) as participant:
            assert participant.get("/s/t1/step").status_code == 200
    finally:
        proc.terminate()
        proc.wait(20)
