"""A burst from one client against its neighbours (study integrity, rounds two and three).

One uvicorn server (`--workers N`; SQLite, or a fresh PostgreSQL database with `--postgres`)
with the demo's clips. Three neighbours ask for a page `--bystander` times each, 50 ms
apart, first alone (the baseline) and then while 127.0.0.1 sends wave after wave of
`--pages` simultaneous anonymous requests for the welcome page, and `--videos` video
requests far ahead of playback (which the server holds): an anonymous visitor on 127.0.0.2
(the welcome page), and two participants polling their clip page, one on the burst's own
address (a person behind the same campus router or NAT) and one on 127.0.0.2. Prints one
JSON line: the status codes each side got (a 500 is a failure), each neighbour's p50 / p99
in both phases and the ratio of its loaded p99 to its baseline's. Target: no 500 for
anyone, every neighbour's p99 < 1 s.

    python benchmarks/burst.py [--pages 500] [--videos 200] [--workers 1]
                               [--postgres postgresql://postgres@127.0.0.1:5432/test]
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import concurrent.futures
import multiprocessing
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
from record import emit  # benchmarks/record.py
from server_load import bench_database, prepare

from app.serving import child_server

ATTACKER, BYSTANDER = "127.0.0.1", "127.0.0.2"


#: The neighbours: (name, address, path, whether it has a participant's session).
NEIGHBOURS = (("anonymous", BYSTANDER, "/s/bench", False),
              ("participant_same_address", ATTACKER, "/s/bench/step", True),
              ("participant_other_address", BYSTANDER, "/s/bench/step", True))
#: How often a neighbour asks (a participant's page polling its state).
INTERVAL_S = 0.05


async def _neighbour(base: str, address: str, path: str, cookies: dict | None,
                     n: int) -> tuple[list[float], list[int]]:
    times, codes = [], []
    async with httpx.AsyncClient(base_url=base, timeout=120, cookies=cookies,
                                 transport=httpx.AsyncHTTPTransport(
                                     local_address=address)) as c:
        for _ in range(n):
            start = time.perf_counter()
            codes.append((await c.get(path)).status_code)
            times.append(time.perf_counter() - start)
            await asyncio.sleep(INTERVAL_S)
    return times, codes


async def _neighbours(base: str, n: int, sessions: dict[str, dict]) -> dict:
    results = await asyncio.gather(*[
        _neighbour(base, address, path, sessions.get(name) if session else None, n)
        for name, address, path, session in NEIGHBOURS])
    return {name: r for (name, *_), r in zip(NEIGHBOURS, results)}


async def _burst(base: str, video: str, ahead: int, cookies, args,
                 sessions: dict[str, dict]) -> dict:
    limits = httpx.Limits(max_connections=args.pages + args.videos, max_keepalive_connections=0)

    def client(**kw) -> httpx.AsyncClient:
        return httpx.AsyncClient(base_url=base, timeout=120, limits=limits, **kw,
                                 transport=httpx.AsyncHTTPTransport(local_address=ATTACKER,
                                                                    limits=limits))

    async with client() as pages, client(cookies=cookies) as viewer:
        async def page() -> int:
            return (await pages.get("/s/bench")).status_code

        async def held() -> int:
            return (await viewer.get(video, headers={"Range": f"bytes={ahead}-"})).status_code

        # The bystander runs in a process of its own: in this one it would wait for the
        # burst's own client work (hundreds of requests on one event loop), which a real
        # bystander on another machine never does.
        with concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context(
                "spawn")) as pool:
            bystander = pool.submit(_neighbours_process, base, args.bystander, 0.3,
                                    sessions)
            videos = asyncio.gather(*[held() for _ in range(args.videos)])
            waves: list[int] = []
            while not bystander.done():  # wave after wave, for as long as they measure
                waves += await asyncio.gather(*[page() for _ in range(args.pages)])
            by = bystander.result()
            held_codes = await videos
    return {"pages": collections.Counter(waves), "videos": collections.Counter(held_codes),
            "bystander": by, "waves": len(waves) // args.pages}


def _neighbours_process(base: str, n: int, delay: float, sessions: dict[str, dict]) -> dict:
    time.sleep(delay)  # once the burst is in
    return asyncio.run(_neighbours(base, n, sessions))


def _session(base: str, name: str, address: str) -> tuple[dict, str]:
    """A participant enrolled from `address`, at their first clip: (cookies, its video)."""
    with httpx.Client(base_url=base, follow_redirects=True, timeout=30,
                      transport=httpx.HTTPTransport(local_address=address)) as c:
        c.post("/s/bench/consent", data={"decision": "agree", "PROLIFIC_PID": name})
        c.post("/s/bench/demographics", data={
            "age_band": "18-24", "gender": "female", "familiarity": "2",
            "prior_studies": "no"})
        page = c.get("/s/bench/step").text
        return dict(c.cookies), page.split('"video": "', 1)[1].split('"', 1)[0]


def _ms(values: list[float], q: float) -> float:
    return round(1000 * float(np.quantile(values, q)), 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pages", type=int, default=500)
    parser.add_argument("--videos", type=int, default=200)
    parser.add_argument("--bystander", type=int, default=50, help="bystander requests per phase")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--postgres", help="admin URL of a PostgreSQL server (a fresh database "
                                           "is created and dropped)")
    parser.add_argument("--data", default="demo-data", help="where the demo clips are (rendered "
                                                            "once if missing)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp, bench_database(Path(tmp), args.postgres) as url:
        clips = prepare(url, Path(args.data))
        env = {"LEGIBLE_DATABASE_URL": url, "LEGIBLE_CLIPS_DIR": str(clips),
               "LEGIBLE_DATA_DIR": tmp, "LEGIBLE_SECRET_KEY": "bench"}
        with child_server(env, workers=args.workers) as base:
            cookies, video = _session(base, "V1", ATTACKER)
            sessions = {name: _session(base, name, address)[0]
                        for name, address, _, session in NEIGHBOURS if session}
            with httpx.Client(base_url=base, timeout=30, cookies=cookies) as c:
                head = c.get(video, headers={"Range": "bytes=0-0"})
            ahead = int(head.headers["content-range"].rsplit("/", 1)[1]) * 3 // 4
            alone = asyncio.run(_neighbours(base, args.bystander, sessions))
            loaded = asyncio.run(_burst(base, video, ahead, cookies, args, sessions))
    figures: dict = {}
    codes: list[int] = []
    for name, *_ in NEIGHBOURS:
        (quiet, quiet_codes), (busy, busy_codes) = alone[name], loaded["bystander"][name]
        codes += quiet_codes + busy_codes
        figures |= {f"{name}_codes": dict(collections.Counter(quiet_codes + busy_codes)),
                    f"{name}_alone_p99_ms": _ms(quiet, 0.99),
                    f"{name}_p50_ms": _ms(busy, 0.5), f"{name}_p99_ms": _ms(busy, 0.99),
                    f"{name}_ratio": round(float(np.quantile(busy, 0.99)
                                                 / np.quantile(quiet, 0.99)), 2)}
    database = "postgresql" if args.postgres else "sqlite"
    emit({
        "benchmark": "burst", "database": database,
        "workers": args.workers, "waves": loaded["waves"], "pages": dict(loaded["pages"]),
        "videos": dict(loaded["videos"]), **figures,
        "worst_neighbour_p99_ms": max(figures[f"{n}_p99_ms"] for n, *_ in NEIGHBOURS),
        "errors_500": loaded["pages"].get(500, 0) + loaded["videos"].get(500, 0)
        + codes.count(500)}, name=f"burst_{database}_{args.workers}w")

if __name__ == "__main__":
    main()
